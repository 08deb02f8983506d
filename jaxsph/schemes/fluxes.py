"""Two-point numerical fluxes for 2x2 shallow-water-type systems.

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

from .._defaults import DEFAULT_FLUX
from .._errors import JaxsphError
from .._minmax import maximum, minimum


def davis_bounds(u_l, c_l, u_r, c_r):
    """Davis's bounds ``(min(u_L - c_L, u_R - c_R), max(u_L + c_L, u_R + c_R))`` (minima and
    maxima as selects, :mod:`jaxsph._minmax`)."""
    return minimum(u_l - c_l, u_r - c_r), maximum(u_l + c_l, u_r + c_r)


def wave_speeds(u_l, c_l, u_r, c_r):
    """Davis bounds clipped to include zero: ``(s_L, s_R)`` with ``s_L <= 0 <= s_R``."""
    lo, hi = davis_bounds(u_l, c_l, u_r, c_r)
    return minimum(lo, 0.0), maximum(hi, 0.0)


def max_speed(s_l, s_r):
    """``lambda = max(|s_L|, |s_R|)``: the pair's fastest signal (used by the CFL rule)."""
    return maximum(-s_l, s_r)


def hll_parts(phi_l, phi_r, f_l, f_r, s_l, s_r):
    """HLL's pieces: whether ``s_R - s_L > 0`` (``separated``), ``1 / (s_R - s_L)`` there (1
    elsewhere), and per component ``w = s_R (Phi_R - Phi_L) - (f_R - f_L)``."""
    spread = s_r - s_l
    separated = spread > 0
    inv = 1.0 / jnp.where(separated, spread, 1.0)
    w = tuple(s_r * (pr - pl) - (fr - fl) for pl, pr, fl, fr in zip(phi_l, phi_r, f_l, f_r))
    return separated, inv, w


def hll(phi_l, phi_r, f_l, f_r, s_l, s_r):
    """HLL flux, component by component: ``f_L + s_L w / (s_R - s_L)`` (see the module docstring
    and :func:`hll_parts`)."""
    separated, inv, w = hll_parts(phi_l, phi_r, f_l, f_r, s_l, s_r)
    return tuple(fl + jnp.where(separated, s_l * wi * inv, 0.0) for fl, wi in zip(f_l, w))


def rusanov(phi_l, phi_r, f_l, f_r, s_l, s_r):
    """Rusanov (local Lax-Friedrichs) flux, component by component."""
    lam = max_speed(s_l, s_r)
    return tuple(
        0.5 * (fl + fr) - 0.5 * lam * (pr - pl)
        for pl, pr, fl, fr in zip(phi_l, phi_r, f_l, f_r)
    )


FLUXES = {"hll": hll, "rusanov": rusanov}


def get_flux(name: str):
    try:
        return FLUXES[name]
    except KeyError:
        raise JaxsphError(f"unknown flux {name!r}; choose one of: {', '.join(FLUXES)}") from None
