"""Bottom friction, applied semi-implicitly (Delestre et al. 2013, SWASHES 3.2).

Each law is a friction slope ``S_f`` in the momentum equation ``dq/dt = ... + S_f`` of the form
``S_f = -k(h, q) q`` with a damping rate ``k >= 0``:

=================== ===================================== ======================================
law                 ``S_f``                               ``k``
=================== ===================================== ======================================
Manning ``n``       ``-g n^2 q |q| / h^(7/3)``            ``g n^2 |q| / h^(7/3)``
Chezy ``C``         ``-g q |q| / (C^2 h^2)``              ``g |q| / (C^2 h^2)``
Darcy-Weisbach ``f`` ``-f q |q| / (8 h^2)``               ``f |q| / (8 h^2)``
=================== ===================================== ======================================

The integrators apply ``k`` semi-implicitly, ``q_new = (q + dt L_q) / (1 + dt k)`` (see
:mod:`jaxsph.stepping.integrators`): friction alone then gives ``q_new = q / (1 + dt k)``, which keeps the
sign of ``q``, never increases ``|q|`` and stays finite as ``h -> 0``. The depth in ``k`` is
taken as ``max(h, DRY_DEPTH)`` (``1e-10`` m), so ``k`` is finite on dry particles too. At rest
(``q = 0``) the rate is exactly 0 and the update divides by exactly 1: the lake at rest stays
bit for bit.

The coefficient (``n``, ``C`` or ``f``) is the effect's differentiable parameter.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from .._errors import JaxsphError
from ..schemes import DRY_DEPTH
from ._base import Term


def cube_root(h):
    """``h^(1/3)`` for ``h > 0``: a single-precision estimate refined by two Newton steps
    ``y <- y - (y^3 - h) / (3 y^2)`` in the working precision (relative error ~1e-7, then ~1e-14,
    then a few ulps). On XLA:CPU this is cheaper than ``jnp.cbrt`` in float64 (measured:
    ``docs/lab-notes.md``), and its gradient is that of the converged root (the Newton map is
    flat at its fixed point)."""
    xp = np if isinstance(h, (np.ndarray, np.generic)) else jnp  # NumPy for host-side checks
    y = xp.exp(xp.log(h.astype(np.float32)) / 3.0).astype(h.dtype)
    for _ in range(2):
        y = y - (y * y * y - h) / (3.0 * y * y)
    return y


class _FrictionLaw:
    """What the three laws share; a law sets ``law`` (for labels), ``symbol`` (its coefficient's
    field), ``name`` (its scope) and :meth:`rate`, the ``k`` of the table above."""

    law: str
    symbol: str
    positive = False  # must the coefficient be > 0 (Chezy: C = 0 is infinite friction)?

    def __post_init__(self):
        value = getattr(self, self.symbol)
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise JaxsphError(f"{self.law} coefficient {self.symbol} must be a number, got {value!r}") from None
        if not (0 <= value < float("inf")):
            raise JaxsphError(f"{self.law} coefficient {self.symbol} must be finite and non-negative, got {value}")
        if self.positive and value == 0:
            raise JaxsphError(f"{self.law} coefficient {self.symbol} must be positive")
        object.__setattr__(self, self.symbol, value)

    @property
    def label(self) -> str:
        return f"{self.law.lower()}({self.symbol}={getattr(self, self.symbol):g})"

    def parameters(self, x, dtype):
        """The coefficient in ``dtype``, refused if the law's rate ``k`` is not finite at the
        dry-depth floor for a unit discharge (``h = DRY_DEPTH``, ``|q| = 1`` m^2/s, ``g = 9.81``):
        e.g. ``Chezy(1e-300)``, whose ``C^2`` is 0 in float64, would give ``0 / 0`` on still
        water and a NaN in the first step."""
        value = getattr(self, self.symbol)
        one = np.dtype(dtype).type
        with np.errstate(all="ignore"):
            floor = self.rate(one(value), one(1.0), one(DRY_DEPTH), one(9.81))
        if not np.isfinite(floor):
            raise JaxsphError(f"{self.law} coefficient {self.symbol} = {value:g} is out of range in "
                              f"{np.dtype(dtype).name}: the friction rate at the dry-depth floor "
                              f"(h = {DRY_DEPTH:g} m, |q| = 1 m^2/s) overflows")
        return jnp.asarray(value, dtype)

    def term(self, t, state, fields, coefficient):
        h = jnp.maximum(state.h, DRY_DEPTH)
        return Term(damping=self.rate(coefficient, jnp.abs(state.q), h, fields.g))


@dataclass(frozen=True)
class Manning(_FrictionLaw):
    """Manning friction, ``S_f = -g n^2 q |q| / h^(7/3)`` (``n`` in s m^(-1/3))."""

    n: float
    law, symbol, name = "Manning", "n", "manning_friction"

    @staticmethod
    def rate(n, abs_q, h, g):
        return g * n * n * abs_q / (h * h * cube_root(h))


@dataclass(frozen=True)
class Chezy(_FrictionLaw):
    """Chezy friction, ``S_f = -g q |q| / (C^2 h^2)`` (``C`` in m^(1/2)/s, positive)."""

    C: float
    law, symbol, name = "Chezy", "C", "chezy_friction"
    positive = True

    @staticmethod
    def rate(C, abs_q, h, g):
        return g * abs_q / (C * C * h * h)


@dataclass(frozen=True)
class DarcyWeisbach(_FrictionLaw):
    """Darcy-Weisbach friction, ``S_f = -f q |q| / (8 h^2)`` (``f`` dimensionless)."""

    f: float
    law, symbol, name = "Darcy-Weisbach", "f", "darcy_weisbach_friction"

    @staticmethod
    def rate(f, abs_q, h, g):
        return f * abs_q / (8.0 * h * h)
