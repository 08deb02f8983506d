"""Two-point numerical fluxes for 2x2 shallow-water-type systems (DESIGN section 2).

A flux takes the conserved pair ``Phi = (Phi0, Phi1)`` and physical flux ``f = (f0, f1)`` of the
left and right states (left = smaller ``x``) together with the wave-speed bounds

    s_L = min(u_L - c_L, u_R - c_R, 0),    s_R = max(u_L + c_L, u_R + c_R, 0),

and returns the numerical flux, one array per component.

HLL (Harten, Lax & van Leer 1983), written as a correction of the left flux,

    F = f_L + s_L (s_R (Phi_R - Phi_L) - (f_R - f_L)) / (s_R - s_L)     (F = f_L if s_R = s_L),

so that equal states return exactly ``f`` (bit for bit): the second term is an exact zero.
Because ``s_L <= 0 <= s_R`` this single formula also covers the upwind cases ``F = f_L``
(``s_L = 0``) and ``F = f_R`` (``s_R = 0``).

Rusanov (local Lax-Friedrichs), ``F = (f_L + f_R)/2 - lambda/2 (Phi_R - Phi_L)`` with
``lambda = max(-s_L, s_R) = max(|u_L| + c_L, |u_R| + c_R)``; also exact on equal states.
"""

from __future__ import annotations

import jax.numpy as jnp

from ._errors import JaxsphError
from ._minmax import maximum, minimum


def wave_speeds(u_l, c_l, u_r, c_r):
    """Davis bounds clipped to include zero: ``(s_L, s_R)`` with ``s_L <= 0 <= s_R`` (minima and
    maxima as selects, :mod:`jaxsph._minmax`)."""
    s_l = minimum(minimum(u_l - c_l, u_r - c_r), 0.0)
    s_r = maximum(maximum(u_l + c_l, u_r + c_r), 0.0)
    return s_l, s_r


def max_speed(s_l, s_r):
    """``lambda = max(|s_L|, |s_R|)``: the pair's fastest signal (used by the CFL rule)."""
    return maximum(-s_l, s_r)


def hll(phi_l, phi_r, f_l, f_r, s_l, s_r):
    """HLL flux, component by component (see the module docstring)."""
    spread = s_r - s_l
    separated = spread > 0
    inv = 1.0 / jnp.where(separated, spread, 1.0)
    return tuple(
        fl + jnp.where(separated, s_l * (s_r * (pr - pl) - (fr - fl)) * inv, 0.0)
        for pl, pr, fl, fr in zip(phi_l, phi_r, f_l, f_r)
    )


def rusanov(phi_l, phi_r, f_l, f_r, s_l, s_r):
    """Rusanov (local Lax-Friedrichs) flux, component by component."""
    lam = max_speed(s_l, s_r)
    return tuple(
        0.5 * (fl + fr) - 0.5 * lam * (pr - pl)
        for pl, pr, fl, fr in zip(phi_l, phi_r, f_l, f_r)
    )


FLUXES = {"hll": hll, "rusanov": rusanov}
DEFAULT_FLUX = "hll"


def get_flux(name: str):
    try:
        return FLUXES[name]
    except KeyError:
        raise JaxsphError(f"unknown flux {name!r}; choose one of: {', '.join(FLUXES)}") from None
