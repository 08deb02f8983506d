"""Scheme ``hydrodynamic``: fully well balanced, moving steady states kept to round-off.

Smooth steady states with flow have constant discharge ``q`` and constant Bernoulli head
``E = q^2/(2 h^2) + g (h + Z)``. In each pair, each particle is carried along its own steady state
to ``Z* = max(Z_i, Z_j)``: ``q*_k = q_k`` and ``h*_k`` the root of ``q_k^2/(2 h^2) + g (h + Z*) = E_k`` on the branch of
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

With ``q = 0`` the reconstruction is the hydrostatic one (``h* = max(0, H - Z*)``), so the lake at
rest stays exact bit for bit.

Reference: C. Berthon, V. Michel-Dansac, "A fully well-balanced hydrodynamic reconstruction",
arXiv:2501.03975 (2024); the steady states' critical-depth condition after Castro, Pares and
co-workers.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._stored import stored_then
from ..space.operators import PairOperator, abs_pair_sum
from ..space.weights import KernelGradients
from ._pairs import (FILM_DEPTH, Fields, PairInputs, Tendency, conservative_sums, hydrostatic_inputs,
                     pair_terms, rows, safe_sqrt)
from ._scheme import Scheme
from .fluxes import wave_speeds

#: hydrostatic reconstruction where ``|Fr^2 - 1| <= CRITICAL_BAND``, fully hydrodynamic beyond
#: ``CRITICAL_BAND + CRITICAL_RAMP`` (:func:`critical_ramp`)
CRITICAL_BAND = 0.2
CRITICAL_RAMP = 0.4
#: Newton iterations of the steady-state reconstruction after the linear first one
NEWTON_STEPS = 8
#: a pair whose last Newton update exceeds this times ``sqrt(eps) h`` falls back
NEWTON_TOLERANCE = 1e-2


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
    derivative). A narrower ramp (0.2) left bump-shock on 30 %-jittered particles in a limit
    cycle."""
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
    least the critical head ``3/2 h_c`` with ``h_c^3 = q^2/g`` (Berthon & Michel-Dansac 2024), tested as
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


def steady_depth_change(h, q2, dz, g, newton_steps=NEWTON_STEPS, kinetic=None, inv_slope=None):
    """Depth change ``d`` from bed ``Z`` to bed ``Z + dz`` on the steady state through ``(h, q)``
    (constant ``q`` and Bernoulli head ``E = q^2/(2 h^2) + g (h + Z)``): the root of
    :func:`_bernoulli_residual` on the branch of ``h``, and the size of the last Newton update.

    Newton from ``d = 0`` converges monotonically where the root exists
    (:func:`has_steady_root`), since ``r`` is convex in ``h + d``; ``dz = 0`` gives ``d = 0``
    exactly. The ``newton_steps`` iterations carry no derivatives; one more step with frozen
    slope does (:func:`_implicit_step`), which gives the implicit-function derivative
    ``dd/dtheta = -r_theta / r'`` at the root (exact up to the residual), at the cost of a single
    differentiated step. ``kinetic = q^2/(2 g h^2)`` and ``inv_slope = 1/(g - q^2/h^3)``, where
    known (per particle), are not computed again."""
    kinetic = q2 / (2.0 * g * h * h) if kinetic is None else kinetic
    inv_slope = 1.0 / (g - q2 / h**3) if inv_slope is None else inv_slope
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
    d, moved = steady_depth_change(low.h, low.q2, dz_low, g, kinetic=low.kinetic, inv_slope=low.inv_slope)
    converged = moved <= NEWTON_TOLERANCE * jnp.sqrt(jnp.finfo(d.dtype).eps) * low.h
    h_low = low.h + d
    h_high = high.h - g * dz_high * high.inv_slope
    h_l = jnp.where(left_lower, h_low, h_high)
    h_r = jnp.where(left_lower, h_high, h_low)
    ratio = h_low / low.h
    change = jnp.abs(ratio - 1.0)  # the reconstruction may move a depth by up to 100 %
    theta = jnp.minimum(jnp.minimum(sl.share, sr.share),
                        jnp.minimum(critical_ramp(low.q2 / (g * h_low**3)), smoothstep(2.0 * (1.0 - change))))
    theta = jnp.where(possible & converged, theta, 0.0)
    u_l, u_r = L.q / h_l, R.q / h_r
    s_l, s_r = wave_speeds(u_l, safe_sqrt(g * h_l), u_r, safe_sqrt(g * h_r))
    a_l, a_r = L.q * u_l, R.q * u_r
    hydro = PairInputs((h_l, L.q), (h_r, R.q), a_l, a_r, h_l, h_r, s_l, s_r)
    static = hydrostatic_inputs(L, R, g)
    pair = jax.tree_util.tree_map(lambda a, b: theta * a + (1.0 - theta) * b, hydro, static)
    kinetic_l = theta * a_l + (1.0 - theta) * L.q * L.u
    kinetic_r = theta * a_r + (1.0 - theta) * R.q * R.u
    growth = jnp.where(theta > 0, jnp.maximum(1.0, ratio), 1.0)
    return pair, kinetic_l, kinetic_r, growth, theta


def _hydrodynamicrows(f: Fields, op: PairOperator, g):
    """:func:`_hydrodynamic_pair` for every stencil row."""
    candidates = steady_candidates(f, g)
    return [_hydrodynamic_pair(L, R, sl, sr, g)
            for (L, R), (sl, sr) in zip(rows(f, op.offsets, op.n), rows(candidates, op.offsets, op.n))]


def hydrodynamic(f: Fields, op: PairOperator, g, flux) -> Tendency:
    """The fully well-balanced tendency (see the module docstring)."""
    mass, mom_l, mom_r, lam = [], [], [], []
    for pair, kinetic_l, kinetic_r, growth, _ in _hydrodynamicrows(f, op, g):
        f_h, t_l, t_r, speed = pair_terms(pair, g, flux)
        mass.append(f_h)
        mom_l.append(t_l - kinetic_l)
        mom_r.append(t_r - kinetic_r)
        lam.append(speed * growth)
    return stored_then(conservative_sums(op), (mass, mom_l, mom_r, lam), f.h)


def hydrodynamic_pairs(f: Fields, op: PairOperator, g):
    """Per interior particle, the mean hydrodynamic share ``theta`` of its pairs (weighted by
    ``w_j |Psi_ij|``): 1 where the scheme is fully well balanced, 0 where every pair uses the
    hydrostatic reconstruction. A diagnostic for plots (where does the rule switch?)."""
    used = [row[-1] for row in _hydrodynamicrows(f, op, g)]
    return abs_pair_sum(op, used) / abs_pair_sum(op, [jnp.ones_like(theta) for theta in used])


HYDRODYNAMIC = Scheme("hydrodynamic", hydrodynamic, KernelGradients(),
                      "fully well balanced: moving steady states (constant q and Bernoulli head) "
                      "exact; hydrostatic near Fr = 1 and at fronts; mass conservative",
                      share=hydrodynamic_pairs, orders=(1,), blocks=True,
                      claims=("lake-at-rest", "wet-dry-lake", "moving-steady", "positive", "mass"),
                      threads_from=10_000)  # heavy kernels: every core pays from 1e4 (measured: docs/lab-notes.md)
