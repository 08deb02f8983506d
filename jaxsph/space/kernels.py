"""Smoothing kernels in one dimension.

Every kernel is written as ``W(r, l) = (alpha / l) * f(r / l)`` with compact support
``|r| < kappa * l`` and normalised so that ``int_R W(r, l) dr = 1``.  Both the value and the
radial derivative ``dW/dr`` are pure ``jax.numpy`` functions of ``r >= 0`` and of the width
``l``, so they can be differentiated with respect to ``l`` (kernel-width calibration).

References: Wendland (1995), *Adv. Comput. Math.* 4, 389-396 (C2 and C4 functions);
Monaghan & Lattanzio (1985), *Astron. Astrophys.* 149, 135 (cubic B-spline, M4).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import jax.numpy as jnp

from .._defaults import DEFAULT_KERNEL
from .._errors import JaxsphError


@dataclass(frozen=True)
class Kernel:
    """A normalised 1D kernel with support radius ``kappa * l``.

    ``value(r, l)`` returns ``W(|r|, l)``; ``derivative(r, l)`` returns ``dW/dr`` at ``r >= 0``
    (it is <= 0 there: all kernels here decrease monotonically). ``knots`` are the interior
    break points of its polynomial pieces in units of ``l`` (besides ``0`` and ``kappa``), which
    quadratures of kernel products must split at.
    """

    name: str
    kappa: float
    value: Callable
    derivative: Callable
    knots: tuple = ()

    def support(self, l):
        """Support radius ``R = kappa * l``."""
        return self.kappa * l


def _inside(q, kappa):
    return q < kappa


# --- Wendland C2:  W = 5/(8l) (1 - q/2)^3 (1 + 3q/2),  q = r/l < 2 ------------------------


def _wendland_c2_value(r, l):
    q = r / l
    s = jnp.clip(1.0 - 0.5 * q, 0.0, None)
    return jnp.where(_inside(q, 2.0), 5.0 / (8.0 * l) * s**3 * (1.0 + 1.5 * q), 0.0)


def _wendland_c2_derivative(r, l):
    # dW/dr = -15/(8 l^2) q (1 - q/2)^2
    q = r / l
    s = jnp.clip(1.0 - 0.5 * q, 0.0, None)
    return jnp.where(_inside(q, 2.0), -15.0 / (8.0 * l * l) * q * s**2, 0.0)


# --- Wendland C4:  W = 3/(4l) (1 - q/2)^5 (1 + 5q/2 + 2q^2),  q < 2 ----------------------


def _wendland_c4_value(r, l):
    q = r / l
    s = jnp.clip(1.0 - 0.5 * q, 0.0, None)
    return jnp.where(_inside(q, 2.0), 0.75 / l * s**5 * (1.0 + 2.5 * q + 2.0 * q * q), 0.0)


def _wendland_c4_derivative(r, l):
    # dW/dr = -21/(8 l^2) q (1 - q/2)^4 (1 + 2q)
    q = r / l
    s = jnp.clip(1.0 - 0.5 * q, 0.0, None)
    return jnp.where(_inside(q, 2.0), -21.0 / (8.0 * l * l) * q * s**4 * (1.0 + 2.0 * q), 0.0)


# --- cubic B-spline (M4):  W = 2/(3l) {1 - 3q^2/2 + 3q^3/4 (q<1);  (2-q)^3/4 (1<=q<2)} -----


def _cubic_spline_value(r, l):
    q = r / l
    inner = 1.0 - 1.5 * q * q + 0.75 * q**3
    outer = 0.25 * jnp.clip(2.0 - q, 0.0, None) ** 3
    return 2.0 / (3.0 * l) * jnp.where(q < 1.0, inner, outer)


def _cubic_spline_derivative(r, l):
    q = r / l
    inner = -3.0 * q + 2.25 * q * q
    outer = -0.75 * jnp.clip(2.0 - q, 0.0, None) ** 2
    return 2.0 / (3.0 * l * l) * jnp.where(q < 1.0, inner, outer)


KERNELS = {
    "wendland-c2": Kernel("wendland-c2", 2.0, _wendland_c2_value, _wendland_c2_derivative),
    "wendland-c4": Kernel("wendland-c4", 2.0, _wendland_c4_value, _wendland_c4_derivative),
    "cubic-spline": Kernel("cubic-spline", 2.0, _cubic_spline_value, _cubic_spline_derivative, knots=(1.0,)),
}


def get_kernel(name: str | Kernel) -> Kernel:
    """Look a kernel up by name (``jaxsph list`` shows the names)."""
    if isinstance(name, Kernel):
        return name
    try:
        return KERNELS[name]
    except KeyError:
        raise JaxsphError(
            f"unknown kernel {name!r}; choose one of: {', '.join(KERNELS)}"
        ) from None
