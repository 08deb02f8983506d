"""Space discretisations: the right-hand side ``dU_i/dt`` of each scheme (DESIGN section 2).

All schemes share one pattern: per stencil row ``k`` they evaluate a two-point flux for every
pair ``(a, a + k)`` once, form the pair terms ``T`` seen from the left and from the right
particle, and collect them with :func:`jaxsph.operators.pair_sum`. Notation: ``P(H) = g H^2/2``,
``X = h / H`` the water volume fraction, ``H = h + Z`` the free surface.

``wb`` (default; exactly balanced on any particle set, wet/dry included)::

    dh_i/dt = - sum_j 2 w_j X_ij F^H_ij Psi_ij
    dq_i/dt = - sum_j 2 w_j X_ij (F^Hu_ij - P(H_i)) Psi_ij

with ``F`` the flux of the flat system ``Phi = (H, Hu)`` and ``X_ij`` upwind in ``F^H``. At a lake
at rest every pair term is exactly zero.

All of ``H``, ``X`` and ``F`` above are taken in the pair's own frame. Datum-free: inside pair
``(i, j)`` everything is measured from the local datum
``Z_ref = min(Z_i, Z_j)``: ``H' = H - Z_ref``, ``X' = h / H'``, and the flat flux is evaluated on
``(H', H' u)``; only differences of ``Z`` enter, so adding a constant to the topography changes
the result by round-off only. Equal ``H`` give equal ``H'`` bit for bit (lake at rest exact).

Shorelines: every pair with one side at most ``FILM_DEPTH`` deep uses the
hydrostatic-reconstruction pair terms instead (``F^h``, ``F^q - P(h*_i)`` of
:func:`_hydrostatic_inputs`): water reaches a dry particle only once the free surface is above its
bed, so no films run ahead of an advancing front, and a dry bank no longer pushes a thinning film
with a full ``g dZ^2/4``. The switch is per pair, so the mass flux stays single-valued
(conservative), and both branches vanish at rest.

Exact zeros: every momentum pair term ``F^mom - P_i`` is evaluated by :func:`_pair_fluxes` as the
flux of ``f - P_i`` (see there), so that a pair at rest gives an exact zero whatever fused
multiply-adds the compiler forms.

``poster`` (faithful reconstruction of the poster's source discretisation)::

    dq_i/dt = - sum_j 2 w_j X_ij F^Hu_ij Psi_ij + s_i
    s_i     = g sum_j w_j (hZ)_ij Psi_ij - 2 g Xbar_i H_i sum_j w_j (Z_ij - Ztilde_i) Psi_ij
    (hZ)_ij = X_ij (1 - X_ij) H_ij^2,  Z_ij = (1 - X_ij) H_ij,  Ztilde_i = (1 - X_i) H_i
    Xbar_i  = sum_j w_j X_ij^2 Psi_ij / (2 sum_j w_j (X_ij - X_i) Psi_ij)

Guard (documented behaviour): where the denominator of ``Xbar_i`` is at round-off level,
``|den| <= POSTER_GUARD * sum_j w_j |Psi_ij|`` (X locally constant, e.g. every flat-bottom
region), ``Xbar_i := X_i``. There the scheme leaves the residual ``-g H^2 X^2 S_i`` with
``S_i = sum_j w_j Psi_ij``: zero on the lattice, not on disordered particles.

``naive``: HLL on the physical system ``(h, q)`` with the source
``-g h_i sum_j w_j (Z_j - Z_i) Psi_ij``; consistent but not well balanced.

``hydrostatic`` (Audusse et al. 2004, per pair): ``Z* = max(Z_i, Z_j)``,
``h*_k = max(0, H_k - Z*)``, physical flux of ``(h*, h* u)``, momentum in difference form::

    dq_i/dt = - sum_j 2 w_j (F^q_ij - P(h*_i) - q_i u_i) Psi_ij

which equals DESIGN's ``F^q + g/2 (h_i^2 - h*_i^2) - (q_i^2/h_i + g h_i^2/2)``, written so
that a pair at rest gives an exact zero.

``fv``: the hydrostatic pair terms with nearest-neighbour finite-volume weights on the Voronoi
cells, i.e. first-order finite volumes with hydrostatic reconstruction.

``hydrodynamic`` (fully well balanced; DESIGN section 7, after Berthon & Michel-Dansac 2024):
each particle of a pair is carried along its own steady state to ``Z* = max(Z_i, Z_j)``:
``q*_k = q_k`` and ``h*_k`` the root of ``q_k^2/(2 h^2) + g (h + Z*) = E_k`` on the branch of
``h_k`` (:func:`steady_depth_change`), then::

    dh_i/dt = - sum_j 2 w_j F^h(U*_i, U*_j) Psi_ij
    dq_i/dt = - sum_j 2 w_j (F^q(U*_i, U*_j) - q_i u*_i - g h*_i^2/2) Psi_ij

On a smooth steady state (``q`` and ``E`` constant) the two reconstructed states of every pair
coincide and every momentum pair term vanishes; the mass line leaves ``-2 q S_i``, zero on the
lattice and with ``fvpm`` weights. Rule (where the reconstruction is not used): the pair's
hydrodynamic share is ``theta = min`` of :func:`critical_ramp` over ``Fr^2`` of both particles and
of the reconstructed state (0 within ``CRITICAL_BAND`` of ``Fr^2 = 1``, 1 beyond
``CRITICAL_BAND + CRITICAL_RAMP``), of a depth ramp (0 at ``h <= FILM_DEPTH``, 1 from twice
that) and of a ramp in the depth change (1 while ``|h*/h - 1| <= 1/2``, 0 from 1); and
``theta = 0`` unless both particles are moving, lie on the same branch, a steady root exists and
Newton has converged. The pair then uses the blend ``theta U* + (1 - theta) U^hydrostatic`` of the
two reconstructions (flux inputs and kinetic terms); ``theta = 0`` is exactly the ``hydrostatic``
scheme (lake at rest bit for bit, fronts and dry beds as there). The ramps make ``theta``
continuous in the state except at a change of branch, where no steady root exists, and where
Newton fails (which the depth-change ramp keeps away from the pairs it weights); a hard switch
instead of the ramps caused limit cycles at hydraulic jumps. Positivity: the reconstructed depth may exceed
``h_k`` (supercritical branch), so a pair's CFL speed is scaled by ``max(1, h*_k / h_k)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from ._errors import JaxsphError
from ._minmax import maximum, minimum
from ._stored import anywhere, stored_then
from .fluxes import hll, max_speed, wave_speeds
from .operators import PairOperator, abs_pair_sum, pair_sum
from .wb_adjoint import wb_tendency
from .weights import KernelGradients, Voronoi

#: depth below which the velocity ``q/h`` is taken as zero (metres)
DRY_DEPTH = 1e-10
#: ``wb``: depth at or below which a particle counts as a shoreline film (metres)
FILM_DEPTH = 1e-6
#: ``hydrodynamic``: hydrostatic reconstruction where ``|Fr^2 - 1| <= CRITICAL_BAND``, fully
#: hydrodynamic beyond ``CRITICAL_BAND + CRITICAL_RAMP`` (:func:`critical_ramp`)
CRITICAL_BAND = 0.2
CRITICAL_RAMP = 0.4
#: ``hydrodynamic``: Newton iterations of the steady-state reconstruction after the linear first one
NEWTON_STEPS = 8
#: ``hydrodynamic``: a pair whose last Newton update exceeds this times ``sqrt(eps) h`` falls back
NEWTON_TOLERANCE = 1e-2
#: relative size of the poster's ``Xbar`` denominator below which it counts as zero
POSTER_GUARD = 1e-12


class Fields(NamedTuple):
    """Per-particle quantities over the extended (ghost + interior) set."""

    h: jnp.ndarray
    q: jnp.ndarray
    Z: jnp.ndarray
    H: jnp.ndarray
    u: jnp.ndarray
    c: jnp.ndarray
    X: jnp.ndarray


def _safe_sqrt(v):
    """``sqrt(max(v, 0))`` with a finite gradient at 0 (double-where)."""
    pos = v > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, v, 1.0)), 0.0)


def _safe_divide(a, b, ok):
    return jnp.where(ok, a / jnp.where(ok, b, 1.0), 0.0)


def fields(h, q, Z, g) -> Fields:
    """``H = h + Z``, ``u = q/h`` (0 below ``DRY_DEPTH``), ``c = sqrt(g h)``, and
    ``X = h / max(H, DRY_DEPTH)``: ``h/H`` wherever ``H >= DRY_DEPTH`` (always where ``Z > 0`` or
    the water is not a sub-``DRY_DEPTH`` film), 0 where ``h = 0``, and with a bounded gradient
    ``|dX/dZ| <= 1/DRY_DEPTH`` on films over ``Z = 0`` (where ``h/H`` itself jumps from 1 to 0)."""
    H = h + Z
    return Fields(
        h=h,
        q=q,
        Z=Z,
        H=H,
        u=_safe_divide(q, h, h > DRY_DEPTH),
        c=_safe_sqrt(g * h),
        X=h / jnp.maximum(H, DRY_DEPTH),
    )


def fields_from_reconstruction(h, H, u, g) -> Fields:
    """:class:`Fields` of reconstructed ``h``, ``H``, ``u`` (:mod:`jaxsph.reconstruction`):
    ``Z = H - h``, ``u`` set to 0 below ``DRY_DEPTH``, ``q = h u``, ``c``, ``X`` as in :func:`fields`."""
    u = jnp.where(h > DRY_DEPTH, u, 0.0)
    return Fields(h=h, q=h * u, Z=H - h, H=H, u=u, c=_safe_sqrt(g * h), X=h / jnp.maximum(H, DRY_DEPTH))


def _rows(f, offsets: int, n: int):
    """Left and right values of the pairs ``(a, a + k)`` for each row ``k`` (``f``: any
    NamedTuple of per-particle arrays over the extended set, e.g. :class:`Fields`)."""
    m = n + offsets
    kind = type(f)
    left = kind(*(v[:m] for v in f))
    return [(left, kind(*(v[k : k + m] for v in f))) for k in range(1, offsets + 1)]


def _pressure(H, g):
    return 0.5 * g * H * H


def upwind(mass_flux, left, right):
    """Upwind value with respect to the mass flux; the mean where the flux is exactly zero."""
    return jnp.where(mass_flux > 0, left, jnp.where(mass_flux < 0, right, 0.5 * (left + right)))


def flat_flux(L: Fields, R: Fields, g, flux):
    """Flux of the flat system ``Phi = (H, H u)``, speeds from the physical depth."""
    s_l, s_r = wave_speeds(L.u, L.c, R.u, R.c)
    hu_l, hu_r = L.H * L.u, R.H * R.u
    f_l = (hu_l, hu_l * L.u + _pressure(L.H, g))
    f_r = (hu_r, hu_r * R.u + _pressure(R.H, g))
    mass, mom = flux((L.H, hu_l), (R.H, hu_r), f_l, f_r, s_l, s_r)
    return mass, mom, max_speed(s_l, s_r)


def physical_flux(h_l, u_l, h_r, u_r, g, flux):
    """Flux of the physical system ``U = (h, h u)``."""
    c_l, c_r = _safe_sqrt(g * h_l), _safe_sqrt(g * h_r)
    s_l, s_r = wave_speeds(u_l, c_l, u_r, c_r)
    q_l, q_r = h_l * u_l, h_r * u_r
    f_l = (q_l, q_l * u_l + _pressure(h_l, g))
    f_r = (q_r, q_r * u_r + _pressure(h_r, g))
    mass, mom = flux((h_l, q_l), (h_r, q_r), f_l, f_r, s_l, s_r)
    return mass, mom, max_speed(s_l, s_r)


class Tendency(NamedTuple):
    """``dh/dt``, ``dq/dt`` at the interior particles and the CFL rate
    ``sum_j 2 w_j |Psi_ij| lambda_ij`` (``dt <= CFL / max rate``).

    ``damping`` (``None`` unless a stiff effect such as friction is declared) is a rate
    ``k >= 0`` with ``dq/dt = dq - k q``, applied semi-implicitly by the integrators (see
    :mod:`jaxsph.integrators`)."""

    dh: jnp.ndarray
    dq: jnp.ndarray
    rate: jnp.ndarray
    damping: jnp.ndarray | None = None


def _rate(op, speeds):
    return 2.0 * abs_pair_sum(op, speeds)


def _conservative_sums(op):
    """The sums of pair terms ``(mass, mom_l, mom_r, lam)`` (lists over the stencil rows) into a
    tendency: ``dh = -2 sum_j w_j F^h_ij Psi_ij``, ``dq = -2 sum_j w_j T_ij Psi_ij`` (``T`` seen
    from each end, :func:`jaxsph.operators.pair_sum`) and the CFL rate ``2 sum_j w_j |Psi_ij|
    lambda_ij``. Schemes call it through :func:`jaxsph._stored.stored_then`, so that the pair
    terms are computed once, not again inside each kernel of the sums."""
    def sums(terms):
        mass, mom_l, mom_r, lam = terms
        return Tendency(-2.0 * pair_sum(op, mass, mass), -2.0 * pair_sum(op, mom_l, mom_r), _rate(op, lam))

    return sums


def _frame_at(F: Fields, z_ref) -> Fields:
    """``F`` measured from the datum ``z_ref``: ``H' = H - z_ref``, ``X' = h / H'``."""
    big_h = F.H - z_ref
    return F._replace(H=big_h, X=_safe_divide(F.h, big_h, big_h > 0))


def _local_frame(L: Fields, R: Fields):
    """Pair-local datum ``Z_ref = min(Z_L, Z_R)``: ``H' = H - Z_ref`` (from ``H``, so equal free
    surfaces stay bitwise equal) and ``X' = h / H'`` (0 where ``H' = 0``; ``1 +- eps`` for the
    lower particle, left unclipped so that its gradient is not cut)."""
    z_ref = minimum(L.Z, R.Z)
    return [_frame_at(F, z_ref) for F in (L, R)]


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


def _pair_fluxes(pair: PairInputs, g, flux):
    """Mass flux ``F^h``, the momentum term ``F^mom - P_L`` and ``dp = P_R - P_L`` of a pair.

    HLL and Rusanov are linear in ``(f_L, f_R)`` with ``F(c, c) = c``, so
    ``F(f) - P_L = F(f - P_L)`` and ``F(f) - P_R = F(f - P_L) - (P_R - P_L)``. With
    ``P_R - P_L = g/2 (p_R - p_L)(p_R + p_L)``, equal states give exact zeros however the
    compiler contracts ``a * b - c`` into fused multiply-adds."""
    dp = 0.5 * g * (pair.p_r - pair.p_l) * (pair.p_r + pair.p_l)
    mass, mom_l = flux(pair.phi_l, pair.phi_r, (pair.phi_l[1], pair.a_l),
                       (pair.phi_r[1], pair.a_r + dp), pair.s_l, pair.s_r)
    return mass, mom_l, dp


def _pair_terms(pair: PairInputs, g, flux):
    """Mass flux and the momentum terms ``F^mom - P_L`` and ``F^mom - P_R`` of a pair, and its
    speed (:func:`_pair_fluxes`)."""
    mass, mom_l, dp = _pair_fluxes(pair, g, flux)
    return mass, mom_l, mom_l - dp, max_speed(pair.s_l, pair.s_r)


def _hydrostatic_inputs(L: Fields, R: Fields, g) -> PairInputs:
    """Hydrostatic reconstruction at ``Z* = max(Z_L, Z_R)``: ``h* = max(0, H - Z*)``, velocity kept."""
    z_star = maximum(L.Z, R.Z)
    h_l = maximum(L.H - z_star, 0.0)
    h_r = maximum(R.H - z_star, 0.0)
    s_l, s_r = wave_speeds(L.u, _safe_sqrt(g * h_l), R.u, _safe_sqrt(g * h_r))
    q_l, q_r = h_l * L.u, h_r * R.u
    return PairInputs((h_l, q_l), (h_r, q_r), q_l * L.u, q_r * R.u, h_l, h_r, s_l, s_r)


def _flat_inputs(Lp: Fields, Rp: Fields) -> PairInputs:
    """The flat system ``Phi = (H', H' u)`` in the pair's frame, speeds from the physical depth."""
    s_l, s_r = wave_speeds(Lp.u, Lp.c, Rp.u, Rp.c)
    hu_l, hu_r = Lp.H * Lp.u, Rp.H * Rp.u
    return PairInputs((Lp.H, hu_l), (Rp.H, hu_r), hu_l * Lp.u, hu_r * Rp.u, Lp.H, Rp.H, s_l, s_r)


def _calm(f: Fields, film) -> Fields:
    """``f`` with films (``film``: ``h <= FILM_DEPTH``) replaced by a metre of still water: the
    input of ``wb``'s wet branch, which shoreline pairs evaluate but do not use. Without it the
    unused branch's derivatives (of order ``1/h``) overflow over a rollout and ``0 * inf`` turns
    the gradient into NaN."""
    return f._replace(h=jnp.where(film, 1.0, f.h), H=jnp.where(film, f.Z + 1.0, f.H))


def wb(f: Fields, op: PairOperator, g, flux, pairs=None, custom_adjoint=True, native=True) -> Tendency:
    if custom_adjoint and pairs is None and flux is hll:  # same values; hand-written reverse mode
        # (native: the forward pass by jaxsph.native's compiled kernel, where it applies)
        return Tendency(*wb_tendency(f.h, f.q, f.Z, op.right_weighted, op.left_weighted, g, native))
    film = f.h <= FILM_DEPTH
    # no film anywhere: no shoreline pair, and the hydrostatic branch is left out
    return jax.lax.cond(anywhere(film), partial(_wb_sums, True, g, flux),
                        partial(_wb_sums, False, g, flux), f, op, pairs, film)


class _WbRow(NamedTuple):
    """One stencil row of ``wb``'s pair quantities, stored before :func:`_wb_row_terms` and the
    pair sums read them (:func:`_wb_sums`). ``extra_l``/``extra_r``: the pressure changes of a
    reconstruction (``None`` at first order); ``shore``: ``None`` where no pair is a shoreline pair;
    ``speed``: ``None`` where it is taken from the particles' speeds (:func:`_wb_sums`)."""

    mass_flux: jnp.ndarray
    mom_l: jnp.ndarray
    dp: jnp.ndarray
    x_l: jnp.ndarray
    x_r: jnp.ndarray
    speed: jnp.ndarray | None
    shore: jnp.ndarray | None
    extra_l: jnp.ndarray | None
    extra_r: jnp.ndarray | None


def _wb_row_terms(row: _WbRow):
    """The pair terms ``(X F^h, X (F^mom - P_L), X (F^mom - P_R), lambda)`` of one row, ``X``
    upwind in ``F^h`` (1 on shoreline pairs)."""
    x = upwind(row.mass_flux, row.x_l, row.x_r)
    if row.shore is not None:
        x = jnp.where(row.shore, 1.0, x)
    t_l, t_r = row.mom_l, row.mom_l - row.dp
    if row.extra_l is not None:  # F - P(H'_i) = (F - P(H'_i,ij)) + (P(H'_i,ij) - P(H'_i))
        t_l, t_r = t_l + row.extra_l, t_r + row.extra_r
    return x * row.mass_flux, x * t_l, x * t_r, row.speed


def _wb_sums(shoreline: bool, g, flux, f: Fields, op: PairOperator, pairs, film) -> Tendency:
    """:func:`wb`'s pair terms and sums; ``shoreline=False``: no pair is a shoreline pair (the
    hydrostatic branch is left out, and films need no calm replacement: there are none).

    What is stored for the sums (:mod:`jaxsph._stored`) is each row's fluxes, ``dp``, upwind
    candidates and speed, not the four pair terms: XLA's CPU backend computes each stored array
    in its own loop, so storing the pair terms computed the flux again for each of them (three
    times per row). The few products that make the pair terms from these are fused into the sums.

    At first order without shoreline pairs the CFL speed of a pair is
    ``max(-s_L, s_R) = max(|u_L| + c_L, |u_R| + c_R)`` (the same number: ``c >= 0``, and negating a
    difference is exact), so the sums read the particles' ``u`` and ``c`` instead of a stored
    speed per pair. ``|u| + c`` is taken as ``max(u + c, c - u)``, whose derivative at ``u = 0``
    is 0 as that of ``max(-s_L, s_R)`` is (``jnp.abs`` would give 1 there)."""
    calm = _calm(f, film) if shoreline else f
    particle_speed = (f.u, f.c) if not shoreline and pairs is None else None
    rows = _rows(f, op.offsets, op.n)
    m = op.n + op.offsets
    films = [(film[:m], film[k : k + m]) for k in range(1, op.offsets + 1)]
    stored = []
    for (L, R), (L_wet, R_wet), rec, sides in zip(rows, _rows(calm, op.offsets, op.n),
                                                  pairs or [None] * len(rows), films):
        Lp, Rp = _local_frame(L_wet, R_wet)
        if rec is None:
            Lr, Rr = Lp, Rp
        else:  # the reconstructed states in the same frame (films: calm, unused)
            z_ref = minimum(L.Z, R.Z)
            Lr, Rr = (_frame_at(_calm(state, side), z_ref) for state, side in
                      ((rec.left, sides[0]), (rec.right, sides[1])))
        pair = _flat_inputs(Lr, Rr)
        shore = None
        if shoreline:
            shore = minimum(L.h, R.h) <= FILM_DEPTH
            pair = jax.tree_util.tree_map(lambda d, w: jnp.where(shore, d, w),
                                          _hydrostatic_inputs(L, R, g), pair)
        f_h, t_l, dp = _pair_fluxes(pair, g, flux)
        extra_l = extra_r = None
        if rec is not None:
            extra_l, extra_r = (_pressure_change(new.H, old.H, g) for new, old in ((Lr, Lp), (Rr, Rp)))
            if shore is not None:
                extra_l, extra_r = (jnp.where(shore, 0.0, e) for e in (extra_l, extra_r))
        speed = max_speed(pair.s_l, pair.s_r) if particle_speed is None else None
        stored.append(_WbRow(f_h, t_l, dp, Lr.X, Rr.X, speed, shore, extra_l, extra_r))

    def sums(operands):
        rows_, u_and_c = operands
        if u_and_c is not None:  # |u| + c, as max(u + c, c - u) for JAX's tie rule at u = 0
            u, c = u_and_c
            speeds = maximum(u + c, c - u)
            rows_ = [row._replace(speed=maximum(speeds[:m], speeds[k : k + m]))
                     for k, row in enumerate(rows_, start=1)]
        terms = [_wb_row_terms(row) for row in rows_]
        return _conservative_sums(op)(tuple(list(t) for t in zip(*terms)))

    return stored_then(sums, (stored, particle_speed), f.h)


def _pressure_change(p_new, p_old, g):
    """``P(p_new) - P(p_old) = g/2 (p_new - p_old)(p_new + p_old)``: exactly 0 for equal depths."""
    return 0.5 * g * (p_new - p_old) * (p_new + p_old)


def poster(f: Fields, op: PairOperator, g, flux) -> Tendency:
    K, n = op.offsets, op.n
    mass, mom, hz, dz_l, dz_r, x2, dx_l, dx_r, ones, lam = ([] for _ in range(10))
    for L, R in _rows(f, K, n):
        f_h, f_hu, speed = flat_flux(L, R, g, flux)
        x = upwind(f_h, L.X, R.X)
        big_h = upwind(f_h, L.H, R.H)
        z_pair = (1.0 - x) * big_h
        mass.append(x * f_h)
        mom.append(x * f_hu)
        hz.append(x * (1.0 - x) * big_h * big_h)
        dz_l.append(z_pair - (1.0 - L.X) * L.H)
        dz_r.append(z_pair - (1.0 - R.X) * R.H)
        x2.append(x * x)
        dx_l.append(x - L.X)
        dx_r.append(x - R.X)
        ones.append(jnp.ones_like(x))
        lam.append(speed)
    X_i = f.X[K : K + n]
    H_i = f.H[K : K + n]
    numerator = pair_sum(op, x2, x2)
    denominator = 2.0 * pair_sum(op, dx_l, dx_r)
    scale = abs_pair_sum(op, ones)
    x_bar = jnp.where(
        jnp.abs(denominator) > POSTER_GUARD * scale,
        numerator / jnp.where(jnp.abs(denominator) > POSTER_GUARD * scale, denominator, 1.0),
        X_i,
    )
    source = g * pair_sum(op, hz, hz) - 2.0 * g * x_bar * H_i * pair_sum(op, dz_l, dz_r)
    return Tendency(
        -2.0 * pair_sum(op, mass, mass), -2.0 * pair_sum(op, mom, mom) + source, _rate(op, lam)
    )


def _reconstructed(rec, L: Fields, R: Fields):
    """The pair's reconstructed states where both particles are wet (deeper than
    ``FILM_DEPTH``), else the particle states: shoreline pairs stay first order, so that a
    dry bank's extrapolated free surface never opens a pair to water that first order keeps
    at rest (an emerged lake stays exact)."""
    if rec is None:
        return L, R
    wet = jnp.minimum(L.h, R.h) > FILM_DEPTH
    return tuple(jax.tree_util.tree_map(lambda a, b: jnp.where(wet, a, b), r, p)
                 for r, p in ((rec.left, L), (rec.right, R)))


def naive(f: Fields, op: PairOperator, g, flux, pairs=None) -> Tendency:
    K, n = op.offsets, op.n
    mass, mom, dz_l, dz_r, lam = [], [], [], [], []
    rows = _rows(f, K, n)
    for (L, R), rec in zip(rows, pairs or [None] * len(rows)):
        Lr, Rr = _reconstructed(rec, L, R)
        f_h, f_q, speed = physical_flux(Lr.h, Lr.u, Rr.h, Rr.u, g, flux)
        mass.append(f_h)
        mom.append(f_q)
        dz_l.append(R.Z - L.Z)
        dz_r.append(L.Z - R.Z)
        lam.append(speed)

    def sums(terms):
        mass, mom, dz_l, dz_r, lam = terms
        source = -g * f.h[K : K + n] * pair_sum(op, dz_l, dz_r)
        return Tendency(
            -2.0 * pair_sum(op, mass, mass), -2.0 * pair_sum(op, mom, mom) + source, _rate(op, lam)
        )

    return stored_then(sums, (mass, mom, dz_l, dz_r, lam), f.h)


def hydrostatic(f: Fields, op: PairOperator, g, flux, pairs=None) -> Tendency:
    mass, mom_l, mom_r, lam = [], [], [], []
    rows = _rows(f, op.offsets, op.n)
    for (L, R), rec in zip(rows, pairs or [None] * len(rows)):
        if rec is None:
            f_h, t_l, t_r, speed = _pair_terms(_hydrostatic_inputs(L, R, g), g, flux)
        else:  # Audusse et al. (2004) section 4: the centred term g/2 (h_i + h_i,ij)(H_i,ij - H_i)
            Lr, Rr = _reconstructed(rec, L, R)
            f_h, t_l, t_r, speed = _pair_terms(_hydrostatic_inputs(Lr, Rr, g), g, flux)
            t_l = t_l + 0.5 * g * (L.h + Lr.h) * (Lr.H - L.H)
            t_r = t_r + 0.5 * g * (R.h + Rr.h) * (Rr.H - R.H)
        mass.append(f_h)
        mom_l.append(t_l - L.q * L.u)
        mom_r.append(t_r - R.q * R.u)
        lam.append(speed)
    return stored_then(_conservative_sums(op), (mass, mom_l, mom_r, lam), f.h)


class SteadyCandidate(NamedTuple):
    """Per particle: how far it may take part in a hydrodynamic pair (``share``, see
    :func:`critical_ramp`; 0 where dry, at rest or near ``Fr = 1``), is it subcritical
    (``sub``), the depth and squared discharge its steady-state reconstruction starts from (a calm
    ``h = 1``, ``q^2 = g/4`` where ``share = 0``, so that the unused branch stays finite, with
    finite derivatives), its kinetic head ``q^2/(2 g h^2)`` and ``1 / r'(0) = 1/(g (1 - Fr^2))``
    (computed once per particle rather than once per pair)."""

    share: jnp.ndarray
    sub: jnp.ndarray
    h: jnp.ndarray
    q2: jnp.ndarray
    kinetic: jnp.ndarray
    inv_slope: jnp.ndarray


def smoothstep(t):
    """``t^2 (3 - 2 t)`` on ``t`` clipped to ``[0, 1]``: 0 below 0, 1 above 1, C1 in between."""
    t = jnp.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def critical_ramp(froude2):
    """``0`` for ``|Fr^2 - 1| <= CRITICAL_BAND``, ``1`` beyond ``CRITICAL_BAND + CRITICAL_RAMP``,
    :func:`smoothstep` of ``t = (|Fr^2 - 1| - band) / ramp`` between (continuous with its
    derivative). A ramp of 0.2 (instead of 0.4) left bump-shock on 30 %-jittered particles at
    N = 100 (seed 3) in a limit cycle."""
    return smoothstep((jnp.abs(froude2 - 1.0) - CRITICAL_BAND) / CRITICAL_RAMP)


def steady_candidates(f: Fields, g) -> SteadyCandidate:
    """Which particles may use the hydrodynamic reconstruction (see :class:`SteadyCandidate`)."""
    wet_moving = (f.h > FILM_DEPTH) & (f.q != 0)
    h = jnp.where(wet_moving, f.h, 1.0)
    froude2 = jnp.where(wet_moving, f.q * f.q, 0.25 * g) / (g * h**3)
    share = jnp.where(wet_moving, critical_ramp(froude2) * smoothstep(f.h / FILM_DEPTH - 1.0), 0.0)
    used = share > 0
    h = jnp.where(used, h, 1.0)
    q2 = jnp.where(used, f.q * f.q, 0.25 * g)
    froude2 = jnp.where(used, froude2, 0.25)  # that of the calm (h, q^2) = (1, g/4) elsewhere
    return SteadyCandidate(share, froude2 < 1.0, h, q2, froude2 * h / 2.0,
                           jax.lax.stop_gradient(1.0 / (g * (1.0 - froude2))))


def _bernoulli_residual(d, h, kinetic, dz, g):
    """``r(d) = q^2/2 (1/(h + d)^2 - 1/h^2) + g (d + dz)``, factored so that ``r(0) = g dz``
    exactly: ``d (g - g k (2 h + d) / (h + d)^2) + g dz`` with the kinetic head
    ``k = q^2/(2 g h^2)``."""
    s = h + d
    return d * (g - g * kinetic * (2.0 * h + d) / (s * s)) + g * dz


def has_steady_root(h, q2, dz, g, kinetic=None):
    """Whether the bed can rise by ``dz >= 0`` along the steady state through ``(h, q)``: the
    convex ``r`` has a root iff the head left at ``Z + dz``, ``e = q^2/(2 g h^2) + h - dz``, is at
    least the critical head ``3/2 h_c`` with ``h_c^3 = q^2/g`` (DESIGN section 7), tested as
    ``g (2 e / 3)^3 >= q^2`` (no cube root; ``kinetic``: ``q^2/(2 g h^2)`` if known). A test
    only: no derivative flows through it."""
    kinetic = q2 / (2.0 * g * h * h) if kinetic is None else kinetic
    kinetic, h, q2, dz = (jax.lax.stop_gradient(v) for v in (kinetic, h, q2, dz))
    head = kinetic + h - dz
    third = 2.0 * head / 3.0
    return (head > 0) & (g * third * third * third >= q2)


def _newton_root(h, q2, kinetic, inv_slope, dz, g, newton_steps):
    """Root of :func:`_bernoulli_residual` by Newton, without derivatives, and the size of the
    last update. The first step from ``d = 0`` is the linearisation ``d = -g dz / r'(0)``
    (``inv_slope = 1/r'(0)``, ``kinetic = q^2/(2 g h^2)``); ``newton_steps`` more follow. With
    ``s = h + d`` each is ``r / r' = s (s^2 r) / (s^3 r')``, one division:
    ``s^2 r = d (g s^2 - g k (2 h + d)) + g dz s^2`` (``k`` the kinetic head) and
    ``s^3 r' = g s^3 - q^2``."""
    h, q2, kinetic, inv_slope, dz = (jax.lax.stop_gradient(v) for v in (h, q2, kinetic, inv_slope, dz))
    half = g * kinetic  # q^2 / (2 h^2)
    d = -g * dz * inv_slope
    update = d
    for _ in range(newton_steps):
        s = h + d
        s2 = s * s
        update = s * (d * (g * s2 - half * (2.0 * h + d)) + g * dz * s2) / (g * s2 * s - q2)
        d = d - update
    return d, jnp.abs(update)


def _implicit_step(d, h, q2, kinetic, dz, g):
    """One Newton step from the (undifferentiated) root ``d`` with frozen slope: the value moves by
    round-off only, and the derivative is the implicit-function one, ``-r_theta / r'``
    (``kinetic``: ``q^2/(2 g h^2)``)."""
    d = jax.lax.stop_gradient(d)
    s = h + d
    slope = jax.lax.stop_gradient(g - q2 / (s * s * s))
    return d - _bernoulli_residual(d, h, kinetic, dz, g) / slope


def steady_depth_change(h, q2, dz, g, newton_steps=NEWTON_STEPS):
    """Depth change ``d`` from bed ``Z`` to bed ``Z + dz`` on the steady state through ``(h, q)``
    (constant ``q`` and Bernoulli head ``E = q^2/(2 h^2) + g (h + Z)``): the root of
    :func:`_bernoulli_residual` on the branch of ``h``, and the size of the last Newton update.

    Newton from ``d = 0`` converges monotonically where the root exists
    (:func:`has_steady_root`), since ``r`` is convex in ``h + d``; ``dz = 0`` gives ``d = 0``
    exactly. The ``newton_steps`` iterations carry no derivatives; one more step with frozen
    slope does (:func:`_implicit_step`), which gives the implicit-function derivative
    ``dd/dtheta = -r_theta / r'`` at the root (exact up to the residual), at the cost of a single
    differentiated step."""
    kinetic = q2 / (2.0 * g * h * h)
    inv_slope = 1.0 / (g - q2 / h**3)
    d, update = _newton_root(h, q2, kinetic, inv_slope, dz, g, newton_steps)
    return _implicit_step(d, h, q2, kinetic, dz, g), update


def _hydrodynamic_pair(L: Fields, R: Fields, sl: SteadyCandidate, sr: SteadyCandidate, g):
    """Pair inputs, the kinetic terms subtracted from the momentum lines, a CFL factor, and the
    pair's hydrodynamic share ``theta`` (see :func:`hydrodynamic`).

    Only the lower particle of the pair moves along its steady state (the higher one already
    sits at ``Z*``, where its depth change is exactly 0), so one root per pair is found. The
    higher one still takes the differentiated step (``d = -g dz / r'(0)``, 0 in value) with its
    own ``dz = Z* - Z``: at equal beds the derivative is then the mean of the one-sided ones, as
    ``max(Z_i, Z_j)`` gives the hydrostatic reconstruction."""
    left_lower = L.Z < R.Z
    low, high = (jax.tree_util.tree_map(lambda a, b: jnp.where(left_lower, a, b), x, y)
                 for x, y in ((sl, sr), (sr, sl)))
    z_star = jnp.maximum(L.Z, R.Z)
    dz_l, dz_r = z_star - L.Z, z_star - R.Z
    dz_low = jnp.where(left_lower, dz_l, dz_r)
    dz_high = jnp.where(left_lower, dz_r, dz_l)
    possible = ((sl.share > 0) & (sr.share > 0) & (sl.sub == sr.sub)
                & has_steady_root(low.h, low.q2, dz_low, g, low.kinetic))
    dz_low, dz_high = (jnp.where(possible, v, 0.0) for v in (dz_low, dz_high))
    d, moved = _newton_root(low.h, low.q2, low.kinetic, low.inv_slope, dz_low, g, NEWTON_STEPS)
    converged = moved <= NEWTON_TOLERANCE * jnp.sqrt(jnp.finfo(d.dtype).eps) * low.h
    h_low = low.h + _implicit_step(d, low.h, low.q2, low.kinetic, dz_low, g)
    h_high = high.h - g * dz_high * high.inv_slope
    h_l = jnp.where(left_lower, h_low, h_high)
    h_r = jnp.where(left_lower, h_high, h_low)
    ratio = h_low / low.h
    change = jnp.abs(ratio - 1.0)  # the reconstruction may move a depth by up to 100 %
    theta = jnp.minimum(jnp.minimum(sl.share, sr.share),
                        jnp.minimum(critical_ramp(low.q2 / (g * h_low**3)), smoothstep(2.0 * (1.0 - change))))
    theta = jnp.where(possible & converged, theta, 0.0)
    u_l, u_r = L.q / h_l, R.q / h_r
    s_l, s_r = wave_speeds(u_l, _safe_sqrt(g * h_l), u_r, _safe_sqrt(g * h_r))
    a_l, a_r = L.q * u_l, R.q * u_r
    hydro = PairInputs((h_l, L.q), (h_r, R.q), a_l, a_r, h_l, h_r, s_l, s_r)
    static = _hydrostatic_inputs(L, R, g)
    pair = jax.tree_util.tree_map(lambda a, b: theta * a + (1.0 - theta) * b, hydro, static)
    kinetic_l = theta * a_l + (1.0 - theta) * L.q * L.u
    kinetic_r = theta * a_r + (1.0 - theta) * R.q * R.u
    growth = jnp.where(theta > 0, jnp.maximum(1.0, ratio), 1.0)
    return pair, kinetic_l, kinetic_r, growth, theta


def _hydrodynamic_rows(f: Fields, op: PairOperator, g):
    """:func:`_hydrodynamic_pair` for every stencil row."""
    candidates = steady_candidates(f, g)
    return [_hydrodynamic_pair(L, R, sl, sr, g)
            for (L, R), (sl, sr) in zip(_rows(f, op.offsets, op.n), _rows(candidates, op.offsets, op.n))]


def hydrodynamic(f: Fields, op: PairOperator, g, flux) -> Tendency:
    mass, mom_l, mom_r, lam = [], [], [], []
    for pair, kinetic_l, kinetic_r, growth, _ in _hydrodynamic_rows(f, op, g):
        f_h, t_l, t_r, speed = _pair_terms(pair, g, flux)
        mass.append(f_h)
        mom_l.append(t_l - kinetic_l)
        mom_r.append(t_r - kinetic_r)
        lam.append(speed * growth)
    return stored_then(_conservative_sums(op), (mass, mom_l, mom_r, lam), f.h)


def hydrodynamic_pairs(f: Fields, op: PairOperator, g):
    """Per interior particle, the mean hydrodynamic share ``theta`` of its pairs (weighted by
    ``w_j |Psi_ij|``): 1 where the scheme is fully well balanced, 0 where every pair uses the
    hydrostatic reconstruction. A diagnostic for plots (where does the rule switch?)."""
    used = [row[-1] for row in _hydrodynamic_rows(f, op, g)]
    return abs_pair_sum(op, used) / abs_pair_sum(op, [jnp.ones_like(theta) for theta in used])


@dataclass(frozen=True)
class Scheme:
    """A named space discretisation and the facts a study needs about it."""

    name: str
    tendency: Callable
    weights: object  # its default weight family (jaxsph.weights) on a lattice
    summary: str
    datum_free: bool = True  # uses differences of Z only: any datum, negative Z included
    share: Callable | None = None  # (fields, operator, g) -> per-particle reconstruction share
    orders: tuple = (1, 2)  # spatial orders it supports (2: tendency(..., pairs) takes
    #                         the midpoint states of jaxsph.reconstruction.Muscl)
    blocks: bool = False  # may be evaluated block by block over the particles (jaxsph.blocks):
    #                       only schemes whose tendency at a particle reads nothing beyond its
    #                       stencil, and whose exactness survives (poster's does not)
    threads_from: int | None = None  # forward runs of at least this many particles use every
    #                                   core (jaxsph.threads.threads_for); None: the size rule there
    native: bool = False  # its first-order HLL forward pass is jaxsph.native's compiled kernel
    #                       where that was built: "auto" then evaluates it whole (no blocks) and
    #                       gives it every core from jaxsph.native.THREADS_FROM particles on


SCHEMES = {
    "wb": Scheme("wb", wb, KernelGradients(),
                 "well balanced on any particle set (wet/dry too); mass conservative", blocks=True,
                 native=True),
    "poster": Scheme("poster", poster, KernelGradients(),
                     "the poster's source term; balanced where Xbar exists (lattice), not on disordered particles",
                     datum_free=False, orders=(1,)),  # not blocked: exact flat lakes need whole-set fusion
    "naive": Scheme("naive", naive, KernelGradients(),
                    "physical HLL + pointwise source; not well balanced (error O(dx))", blocks=True),
    "hydrostatic": Scheme("hydrostatic", hydrostatic, KernelGradients(),
                          "Audusse hydrostatic reconstruction per pair; well balanced, mass conservative",
                          blocks=True),
    "hydrodynamic": Scheme("hydrodynamic", hydrodynamic, KernelGradients(),
                           "fully well balanced: moving steady states (constant q and Bernoulli head) "
                           "exact; hydrostatic near Fr = 1 and at fronts; mass conservative",
                           share=hydrodynamic_pairs, orders=(1,), blocks=True,
                           threads_from=10_000),  # heavy kernels: two threads paid at 1e4-1e6
    "fv": Scheme("fv", hydrostatic, Voronoi(),
                 "first-order finite volumes + hydrostatic reconstruction on the Voronoi cells", blocks=True),
}
DEFAULT_SCHEME = "wb"


def wb_autodiff(f: Fields, op: PairOperator, g, flux, pairs=None) -> Tendency:
    """:func:`wb` differentiated by JAX's own rules instead of :mod:`jaxsph.wb_adjoint`: the same
    values, a slower and larger reverse pass, but forward mode (``jax.jvp``, ``jax.jacfwd``)
    works, which a ``jax.custom_vjp`` does not allow."""
    return wb(f, op, g, flux, pairs, custom_adjoint=False)


#: ``setup(..., scheme=WB_AUTODIFF)``: the ``wb`` scheme for forward-mode derivatives
WB_AUTODIFF = Scheme("wb", wb_autodiff, KernelGradients(), SCHEMES["wb"].summary
                     + " (JAX's own derivatives: forward mode works)", blocks=True)


def wb_xla(f: Fields, op: PairOperator, g, flux, pairs=None) -> Tendency:
    """:func:`wb` with its forward pass in XLA's code everywhere (never :mod:`jaxsph.native`'s
    kernel): the reference the kernel is checked against, and the path a GPU takes."""
    return wb(f, op, g, flux, pairs, native=False)


#: ``setup(..., scheme=WB_XLA)``: the ``wb`` scheme without the compiled kernel
WB_XLA = Scheme("wb", wb_xla, KernelGradients(), SCHEMES["wb"].summary + " (XLA code only)", blocks=True)


def get_scheme(name: str | Scheme) -> Scheme:
    if isinstance(name, Scheme):
        return name
    try:
        return SCHEMES[name]
    except KeyError:
        raise JaxsphError(f"unknown scheme {name!r}; choose one of: {', '.join(SCHEMES)}") from None
