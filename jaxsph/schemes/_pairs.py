"""The pair toolkit every scheme is built from: one place for each shared formula.

Every scheme evaluates, per stencil row ``k``, a two-point flux for every pair ``(a, a + k)`` once,
forms the pair terms ``T`` seen from the left and from the right particle, and collects them with
:func:`jaxsph.space.operators.pair_sum` into ``dU_i/dt = -sum_j 2 w_j T_ij Psi_ij``. This module
holds what they share:

* the depths :data:`DRY_DEPTH` (no velocity below it) and :data:`FILM_DEPTH` (a shoreline film),
  which the compiled ``wb`` kernel and the friction laws read from here too;
* the per-particle :class:`Fields` (``H = h + Z``, ``u``, ``c = sqrt(g h)``, ``X = h / H``);
* the safe square root and division (double ``where``: finite derivatives at 0), the upwind
  choice, the pressure ``P(p) = g p^2 / 2`` and the pressure difference
  ``P(a) - P(b) = g/2 (a - b)(a + b)`` (exactly 0 for equal depths, however the compiler contracts
  multiply-adds);
* the pair inputs of the two reconstructions at a pair's datum (hydrostatic: Audusse et al. 2004;
  the flat system ``(H', H' u)`` of ``wb``), the pair fluxes and terms, and the sums of pair terms
  into a :class:`Tendency`.

Notation: ``P(H) = g H^2/2``, ``X = h / H`` the water volume fraction, ``H = h + Z`` the free
surface; ``L`` and ``R`` the left (smaller ``x``) and right particle of a pair.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._minmax import maximum, minimum
from ..space.operators import PairOperator, abs_pair_sum, pair_sum
from .fluxes import max_speed, wave_speeds

#: depth below which the velocity ``q/h`` is taken as zero (metres)
DRY_DEPTH = 1e-10
#: depth at or below which a particle counts as a shoreline film (metres): ``wb``'s shoreline
#: pairs, the hydrodynamic reconstruction's depth ramp and second order's wet pairs
FILM_DEPTH = 1e-6


class Fields(NamedTuple):
    """Per-particle quantities over the extended (ghost + interior) set."""

    h: jnp.ndarray
    q: jnp.ndarray
    Z: jnp.ndarray
    H: jnp.ndarray
    u: jnp.ndarray
    c: jnp.ndarray
    X: jnp.ndarray


def safe_sqrt(v):
    """``sqrt(max(v, 0))`` with a finite gradient at 0 (double-where)."""
    pos = v > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, v, 1.0)), 0.0)


def safe_divide(a, b, ok):
    """``a / b`` where ``ok``, else 0, with finite derivatives on both branches."""
    return jnp.where(ok, a / jnp.where(ok, b, 1.0), 0.0)


def velocity(q, h):
    """``u = q / h``, 0 at or below :data:`DRY_DEPTH`."""
    return safe_divide(q, h, h > DRY_DEPTH)


def fields(h, q, Z, g) -> Fields:
    """``H = h + Z``, ``u = q/h`` (0 below ``DRY_DEPTH``), ``c = sqrt(g h)``, and
    ``X = h / max(H, DRY_DEPTH)``: ``h/H`` wherever ``H >= DRY_DEPTH`` (always where ``Z > 0`` or
    the water is not a sub-``DRY_DEPTH`` film), 0 where ``h = 0``, and with a bounded gradient
    ``|dX/dZ| <= 1/DRY_DEPTH`` on films over ``Z = 0`` (where ``h/H`` itself jumps from 1 to 0)."""
    H = h + Z
    return Fields(h=h, q=q, Z=Z, H=H, u=velocity(q, h), c=safe_sqrt(g * h),
                  X=h / jnp.maximum(H, DRY_DEPTH))


def fields_from_reconstruction(h, H, u, g) -> Fields:
    """:class:`Fields` of reconstructed ``h``, ``H``, ``u`` (:mod:`jaxsph.space.reconstruction`):
    ``Z = H - h``, ``u`` set to 0 below ``DRY_DEPTH``, ``q = h u``, ``c``, ``X`` as in :func:`fields`."""
    u = jnp.where(h > DRY_DEPTH, u, 0.0)
    return Fields(h=h, q=h * u, Z=H - h, H=H, u=u, c=safe_sqrt(g * h), X=h / jnp.maximum(H, DRY_DEPTH))


def pair_fields(midpoints, g):
    """The midpoint states of a reconstruction (rows of
    :class:`jaxsph.space.reconstruction.PairStates` holding ``(h, H, u)``) as rows of
    :class:`Fields` (:func:`fields_from_reconstruction`); ``None`` (first order) stays ``None``."""
    if midpoints is None:
        return None
    return [type(row)(*(fields_from_reconstruction(*side, g) for side in row)) for row in midpoints]


def rows(f, offsets: int, n: int):
    """Left and right values of the pairs ``(a, a + k)`` for each row ``k`` (``f``: any
    NamedTuple of per-particle arrays over the extended set, e.g. :class:`Fields`)."""
    m = n + offsets
    kind = type(f)
    left = kind(*(v[:m] for v in f))
    return [(left, kind(*(v[k : k + m] for v in f))) for k in range(1, offsets + 1)]


def pressure(p, g):
    """``P(p) = g p^2 / 2``."""
    return 0.5 * g * p * p


def pressure_difference(p_new, p_old, g):
    """``P(p_new) - P(p_old) = g/2 (p_new - p_old)(p_new + p_old)``: exactly 0 for equal depths."""
    return 0.5 * g * (p_new - p_old) * (p_new + p_old)


def upwind(mass_flux, left, right):
    """Upwind value with respect to the mass flux; the mean where the flux is exactly zero."""
    return jnp.where(mass_flux > 0, left, jnp.where(mass_flux < 0, right, 0.5 * (left + right)))


def flux_of(phi_l, phi_r, p_l, p_r, g, flux, speeds):
    """The two-point ``flux`` of the system ``(p, p u)`` with momentum flux ``p u^2 + P(p)``:
    ``phi`` the conserved pair ``(p, p u)`` of each side, ``speeds = (u_l, c_l, u_r, c_r)``;
    returns ``(mass, momentum, lambda)``."""
    s_l, s_r = wave_speeds(*speeds)
    u_l, u_r = speeds[0], speeds[2]
    f_l = (phi_l[1], phi_l[1] * u_l + pressure(p_l, g))
    f_r = (phi_r[1], phi_r[1] * u_r + pressure(p_r, g))
    mass, mom = flux(phi_l, phi_r, f_l, f_r, s_l, s_r)
    return mass, mom, max_speed(s_l, s_r)


def flat_flux(L: Fields, R: Fields, g, flux):
    """Flux of the flat system ``Phi = (H, H u)``, speeds from the physical depth."""
    return flux_of((L.H, L.H * L.u), (R.H, R.H * R.u), L.H, R.H, g, flux, (L.u, L.c, R.u, R.c))


def physical_flux(h_l, u_l, h_r, u_r, g, flux):
    """Flux of the physical system ``U = (h, h u)``."""
    speeds = (u_l, safe_sqrt(g * h_l), u_r, safe_sqrt(g * h_r))
    return flux_of((h_l, h_l * u_l), (h_r, h_r * u_r), h_l, h_r, g, flux, speeds)


class Tendency(NamedTuple):
    """``dh/dt``, ``dq/dt`` at the interior particles and the CFL rate
    ``sum_j 2 w_j |Psi_ij| lambda_ij`` (``dt <= CFL / max rate``).

    ``damping`` (``None`` unless a stiff effect such as friction is declared) is a rate
    ``k >= 0`` with ``dq/dt = dq - k q``, applied semi-implicitly by the integrators (see
    :mod:`jaxsph.stepping.integrators`)."""

    dh: jnp.ndarray
    dq: jnp.ndarray
    rate: jnp.ndarray
    damping: jnp.ndarray | None = None


def cfl_rate(op: PairOperator, speeds):
    """``2 sum_j w_j |Psi_ij| lambda_ij`` for the pair speeds ``lambda`` (a list over the rows)."""
    return 2.0 * abs_pair_sum(op, speeds)


def conservative_sums(op: PairOperator):
    """The sums of pair terms ``(mass, mom_l, mom_r, lam)`` (lists over the stencil rows) into a
    tendency: ``dh = -2 sum_j w_j F^h_ij Psi_ij``, ``dq = -2 sum_j w_j T_ij Psi_ij`` (``T`` seen
    from each end, :func:`jaxsph.space.operators.pair_sum`) and the CFL rate ``2 sum_j w_j |Psi_ij|
    lambda_ij``. Schemes call it through :func:`jaxsph._stored.stored_then`, so that the pair
    terms are computed once, not again inside each kernel of the sums."""
    def sums(terms):
        mass, mom_l, mom_r, lam = terms
        return Tendency(-2.0 * pair_sum(op, mass, mass), -2.0 * pair_sum(op, mom_l, mom_r), cfl_rate(op, lam))

    return sums


def frame_at(F: Fields, z_ref) -> Fields:
    """``F`` measured from the datum ``z_ref``: ``H' = H - z_ref``, ``X' = h / H'``."""
    big_h = F.H - z_ref
    return F._replace(H=big_h, X=safe_divide(F.h, big_h, big_h > 0))


def local_frame(L: Fields, R: Fields):
    """Pair-local datum ``Z_ref = min(Z_L, Z_R)``: ``H' = H - Z_ref`` (from ``H``, so equal free
    surfaces stay bitwise equal) and ``X' = h / H'`` (0 where ``H' = 0``; ``1 +- eps`` for the
    lower particle, left unclipped so that its gradient is not cut)."""
    z_ref = minimum(L.Z, R.Z)
    return [frame_at(F, z_ref) for F in (L, R)]


class PairInputs(NamedTuple):
    """What a pair's two-point flux needs: conserved states ``phi = (p, p u)``, the advective
    momentum flux ``a = p u^2`` and the pressure depth ``p`` (momentum flux ``a + g p^2/2``) on
    both sides, and the wave speeds ``s_L <= 0 <= s_R``."""

    phi_l: tuple
    phi_r: tuple
    a_l: jnp.ndarray
    a_r: jnp.ndarray
    p_l: jnp.ndarray
    p_r: jnp.ndarray
    s_l: jnp.ndarray
    s_r: jnp.ndarray


def pair_fluxes(pair: PairInputs, g, flux):
    """Mass flux ``F^h``, the momentum term ``F^mom - P_L`` and ``dp = P_R - P_L`` of a pair.

    HLL and Rusanov are linear in ``(f_L, f_R)`` with ``F(c, c) = c``, so
    ``F(f) - P_L = F(f - P_L)`` and ``F(f) - P_R = F(f - P_L) - (P_R - P_L)``. With
    ``P_R - P_L`` from :func:`pressure_difference`, equal states give exact zeros however the
    compiler contracts ``a * b - c`` into fused multiply-adds."""
    dp = pressure_difference(pair.p_r, pair.p_l, g)
    mass, mom_l = flux(pair.phi_l, pair.phi_r, (pair.phi_l[1], pair.a_l),
                       (pair.phi_r[1], pair.a_r + dp), pair.s_l, pair.s_r)
    return mass, mom_l, dp


def pair_terms(pair: PairInputs, g, flux):
    """Mass flux and the momentum terms ``F^mom - P_L`` and ``F^mom - P_R`` of a pair, and its
    speed (:func:`pair_fluxes`)."""
    mass, mom_l, dp = pair_fluxes(pair, g, flux)
    return mass, mom_l, mom_l - dp, max_speed(pair.s_l, pair.s_r)


def hydrostatic_depths(L: Fields, R: Fields):
    """Hydrostatic reconstruction at ``Z* = max(Z_L, Z_R)``: ``h*_k = max(0, H_k - Z*)``."""
    z_star = maximum(L.Z, R.Z)
    return maximum(L.H - z_star, 0.0), maximum(R.H - z_star, 0.0)


def reconstruction_inputs(L: Fields, R: Fields, h_l, h_r, g) -> PairInputs:
    """The two-point flux's inputs for reconstructed depths ``h_l``, ``h_r`` with the particles'
    velocities: conserved states ``(h*, h* u)``, wave speeds from ``h*``."""
    s_l, s_r = wave_speeds(L.u, safe_sqrt(g * h_l), R.u, safe_sqrt(g * h_r))
    q_l, q_r = h_l * L.u, h_r * R.u
    return PairInputs((h_l, q_l), (h_r, q_r), q_l * L.u, q_r * R.u, h_l, h_r, s_l, s_r)


def hydrostatic_inputs(L: Fields, R: Fields, g) -> PairInputs:
    """Hydrostatic reconstruction at ``Z* = max(Z_L, Z_R)`` (:func:`hydrostatic_depths`), velocity kept."""
    return reconstruction_inputs(L, R, *hydrostatic_depths(L, R), g)


def flat_inputs(Lp: Fields, Rp: Fields) -> PairInputs:
    """The flat system ``Phi = (H', H' u)`` in the pair's frame, speeds from the physical depth."""
    s_l, s_r = wave_speeds(Lp.u, Lp.c, Rp.u, Rp.c)
    hu_l, hu_r = Lp.H * Lp.u, Rp.H * Rp.u
    return PairInputs((Lp.H, hu_l), (Rp.H, hu_r), hu_l * Lp.u, hu_r * Rp.u, Lp.H, Rp.H, s_l, s_r)


def calm(f: Fields, film) -> Fields:
    """``f`` with films (``film``: ``h <= FILM_DEPTH``) replaced by a metre of still water: the
    input of ``wb``'s wet branch, which shoreline pairs evaluate but do not use. Without it the
    unused branch's derivatives (of order ``1/h``) overflow over a rollout and ``0 * inf`` turns
    the gradient into NaN."""
    return f._replace(h=jnp.where(film, 1.0, f.h), H=jnp.where(film, f.Z + 1.0, f.H))


def reconstructed(rec, L: Fields, R: Fields):
    """The pair's reconstructed states where both particles are wet (deeper than
    ``FILM_DEPTH``), else the particle states: shoreline pairs stay first order, so that a
    dry bank's extrapolated free surface never opens a pair to water that first order keeps
    at rest (an emerged lake stays exact)."""
    if rec is None:
        return L, R
    wet = jnp.minimum(L.h, R.h) > FILM_DEPTH
    return tuple(jax.tree_util.tree_map(lambda a, b: jnp.where(wet, a, b), r, p)
                 for r, p in ((rec.left, L), (rec.right, R)))
