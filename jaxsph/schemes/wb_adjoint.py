"""Reverse mode of the ``wb`` scheme at first order with HLL, written out by hand.

``jax.grad`` of a rollout differentiates every step's right-hand side. Left to itself, JAX keeps
some two hundred intermediate arrays per step for the backward pass, and XLA runs the transposed
step as several hundred small kernels. :func:`with_adjoint` wraps a forward implementation of
``wb``'s first-order HLL tendency (XLA's code or the compiled kernel: their values agree to
round-off) in a ``jax.custom_vjp`` whose backward pass keeps only the step's inputs
``(h, q, Z, weights)``, recomputes the pair quantities with the functions of
:mod:`jaxsph.schemes._pairs` and :mod:`jaxsph.schemes.fluxes` on all stencil rows at once, and
applies the chain rule below. Its per-pair cotangents are stored before they are summed onto the
particles (:mod:`jaxsph._stored`), and where no particle is a film it takes a branch without
shoreline pairs. A gradient is then cheaper in time, and much cheaper in memory, than JAX's own
reverse mode of the same step (measured: ``docs/lab-notes.md``).

Notation as in :mod:`jaxsph.schemes.wb`; per row ``k`` the pairs ``(a, a + k)`` have a left (L) and
a right (R) particle, ``bar`` marks a cotangent. With the pair terms ``M = x F0``,
``T_L = x F1``, ``T_R = x (F1 - dp)``, the speed ``lambda = max(-s_L, s_R)`` and the pair sums
``dh = -2 S(M, M)``, ``dq = -2 S(T_L, T_R)``, ``rate = 2 |S|(lambda)``:

* pair sums: ``Mbar = -2 (w_R dh_L - w_L dh_R)``, ``T_Lbar = -2 w_R dq_L``,
  ``T_Rbar = 2 w_L dq_R``, ``lambdabar = 2 (|w_R| r_L + |w_L| r_R)``, where ``dh_L`` is the
  cotangent of ``dh`` at the pair's left particle (``K + p = a``) and ``dh_R`` at its right one,
  ``w_R, w_L`` the stored weights; and ``w_Rbar = -2 (dh_L M + dq_L T_L) + 2 sign(w_R) r_L lambda``,
  ``w_Lbar = 2 (dh_R M + dq_R T_R) + 2 sign(w_L) r_R lambda`` (the kernel-width path; ``sign(0) = 1``, as JAX differentiates ``|x|``);
* pair terms: ``xbar = Mbar F0 + T_Lbar F1 + T_Rbar (F1 - dp)``, ``F0bar = x Mbar``,
  ``F1bar = x (T_Lbar + T_Rbar)``, ``dpbar = -x T_Rbar``; the upwind ``x`` passes ``xbar`` to the
  upwind side's ``X'`` (half to each where ``F0 = 0``, as ``jnp.where`` of the mean does);
* HLL, ``F = f_L + s_L w / sigma`` with ``w = s_R (phi_R - phi_L) - (f_R - f_L)`` and
  ``sigma = s_R - s_L`` (where ``sigma > 0``): ``s_Lbar += Fbar w / sigma``,
  ``wbar = Fbar s_L / sigma``, ``sigmabar = -Fbar s_L w / sigma^2``, and ``w`` passes ``wbar``
  on to ``s_R``, ``phi`` and ``f``;
* ``dp = g/2 (p_R - p_L)(p_R + p_L)``: ``p_Rbar += g p_R dpbar``, ``p_Lbar -= g p_L dpbar``;
* the branch select (shoreline pairs take the hydrostatic inputs) sends each cotangent to the
  branch in use; ``min``/``max`` send it to the smaller/larger argument and split it evenly on
  a tie, and ``sqrt(max(v, 0))`` has derivative 0 at 0, all as JAX's own rules do, so that the
  gradient (kinks included) is the one ``jax.vjp`` of the scheme gives;
* per particle: ``H = h + Z``, ``u = q / h`` (0 below ``DRY_DEPTH``), ``c = sqrt(g h)``, and the
  calm replacement of films (``h = 1``, ``H = Z + 1``) that only the unused wet branch of
  shoreline pairs reads.

``tests/schemes/test_wb_adjoint.py`` checks this backward pass against ``jax.vjp`` of the XLA
code on wet, dry, moving, tied and resting states, to round-off.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from .._minmax import share
from .._stored import anywhere, stored_then
from ._pairs import (DRY_DEPTH, FILM_DEPTH, calm, fields, flat_inputs, hydrostatic_depths,
                     hydrostatic_inputs, local_frame, pressure_difference, safe_sqrt, upwind)
from .fluxes import davis_bounds, hll_parts, max_speed


def _abs_slope(x):
    """``d|x|/dx`` as JAX takes it: 1 for ``x >= 0`` (zero included), -1 below."""
    return jnp.where(x >= 0, 1.0, -1.0)


def _pad_at(values, before: int, length: int):
    """``values`` placed at ``[before, before + len)`` of a zero array of ``length``."""
    return jnp.pad(values, (before, length - before - values.shape[0]))


def _shift_into(total, values, start: int):
    """``total[start : start + len(values)] += values``."""
    return total + _pad_at(values, start, total.shape[0])


@partial(jax.custom_vjp, nondiff_argnums=(5, 6))
def with_adjoint(h, q, Z, right_weighted, left_weighted, g, forward):
    """``forward(h, q, Z, right_weighted, left_weighted) = (dh, dq, rate)``, ``wb``'s first-order
    HLL tendency over the extended arrays and the stored pair weights, differentiated by the
    hand-written backward pass of this module (``forward``: any implementation of it)."""
    return forward(h, q, Z, right_weighted, left_weighted)


def _wb_fwd(h, q, Z, right_weighted, left_weighted, g, forward):
    return forward(h, q, Z, right_weighted, left_weighted), (h, q, Z, right_weighted, left_weighted)


def _wb_bwd(g, forward, saved, cotangents):
    """Where no particle is a film (``h <= FILM_DEPTH``), no pair is a shoreline pair and the
    hydrostatic branch is left out (the same cotangents: that branch only adds zeros there)."""
    shoreline = anywhere(saved[0] <= FILM_DEPTH)
    return jax.lax.cond(shoreline, partial(_cotangents, g, True), partial(_cotangents, g, False),
                        saved, cotangents)


def _cotangents(g, shoreline: bool, saved, cotangents):
    """The backward pass; ``shoreline=False``: no pair is a shoreline pair (the mask is then a
    constant, so XLA folds its selects and drops the hydrostatic branch)."""
    h, q, Z, right_weighted, left_weighted = saved
    g_dh, g_dq, g_rate = cotangents
    K, m = right_weighted.shape

    # per-particle fields (the scheme's own functions), and the masks their derivatives need
    f = fields(h, q, Z, g)
    u, c = f.u, f.c
    wet = h > DRY_DEPTH
    h_safe = jnp.where(wet, h, 1.0)
    positive = g * h > 0
    film = h <= FILM_DEPTH
    wet_fields = calm(f, film)

    # every stencil row at once: left particles a (the same for each row, shape (1, m)) and
    # right particles a + k (row k - 1 of a (K, m) array)
    rows = range(1, K + 1)

    def left(v):
        return v[None, :m]

    def right(v):
        return jnp.stack([v[k : k + m] for k in rows])

    def as_right(cotangent):
        """The cotangent of an interior sum at each pair's right particle, per row."""
        return jnp.stack([_pad_at(cotangent, K - k, m) for k in rows])

    def onto_particles(at_left, at_right):
        """Per-pair cotangents of the left and right particles summed onto the particles."""
        at_left, at_right = jnp.broadcast_to(at_left, (K, m)), jnp.broadcast_to(at_right, (K, m))
        # rows added one by one, not by jnp.sum: XLA hands a reduction with pads to YNNPACK,
        # which made it a large part of the backward step (measured: docs/lab-notes.md)
        total = _pad_at(at_left[0], 0, h.shape[0])
        for k in rows:
            if k > 1:
                total = _shift_into(total, at_left[k - 1], 0)
            total = _shift_into(total, at_right[k - 1], k)
        return total

    L, R = (type(f)(*(side(v) for v in f)) for side in (left, right))
    hL, hR, ZL, ZR, HL, HR = L.h, R.h, L.Z, R.Z, L.H, R.H
    uL, uR, cL, cR = L.u, R.u, L.c, R.c
    shore = (jnp.minimum(hL, hR) <= FILM_DEPTH) if shoreline else jnp.zeros((K, m), bool)
    z_ref, z_star = jnp.minimum(ZL, ZR), jnp.maximum(ZL, ZR)

    # wet branch: the flat system in the pair's frame (calm films)
    Lp, Rp = local_frame(*(type(f)(*(side(v) for v in wet_fields)) for side in (left, right)))
    HpL, HpR, XL, XR = Lp.H, Rp.H, Lp.X, Rp.X
    okL, okR = HpL > 0, HpR > 0
    HpL_safe, HpR_safe = jnp.where(okL, HpL, 1.0), jnp.where(okR, HpR, 1.0)
    a_w, b_w, c_w, d_w = uL - cL, uR - cR, uL + cL, uR + cR
    lo_w, hi_w = davis_bounds(uL, cL, uR, cR)

    # dry branch: hydrostatic reconstruction at z_star
    raw_l, raw_r = HL - z_star, HR - z_star
    sL, sR = hydrostatic_depths(L, R)
    pos_l, pos_r = g * sL > 0, g * sR > 0
    csL, csR = safe_sqrt(g * sL), safe_sqrt(g * sR)
    a_d, b_d, c_d, d_d = uL - csL, uR - csR, uL + csL, uR + csR
    lo_d, hi_d = davis_bounds(uL, csL, uR, csR)

    # the pair's inputs (phi = (p, q), a = q u, speeds), as the scheme selects them
    pair = flat_inputs(Lp, Rp)
    if shoreline:
        pair = jax.tree_util.tree_map(lambda d, w: jnp.where(shore, d, w), hydrostatic_inputs(L, R, g), pair)
    pl, pr, ql, qr, al, ar = pair.p_l, pair.p_r, pair.phi_l[1], pair.phi_r[1], pair.a_l, pair.a_r
    lo = jnp.where(shore, lo_d, lo_w)
    hi = jnp.where(shore, hi_d, hi_w)
    s_l, s_r = pair.s_l, pair.s_r

    # HLL pair terms (schemes._pairs.pair_fluxes, fluxes.hll)
    dp = pressure_difference(pr, pl, g)
    sep, inv, (w0, w1) = hll_parts((pl, ql), (pr, qr), (ql, al), (qr, ar + dp), s_l, s_r)
    n0, n1 = s_l * w0, s_l * w1
    F0 = ql + jnp.where(sep, n0 * inv, 0.0)
    F1 = al + jnp.where(sep, n1 * inv, 0.0)
    pos, neg = F0 > 0, F0 < 0
    x = jnp.where(shore, 1.0, upwind(F0, XL, XR))
    M, TL, TR = x * F0, x * F1, x * (F1 - dp)
    speed = max_speed(s_l, s_r)

    # pair sums: the cotangents seen by the pair at its left (K + p = a) and right ends
    rw, lw = right_weighted, left_weighted
    dh_l, dh_r = _pad_at(g_dh, K, m)[None], as_right(g_dh)
    dq_l, dq_r = _pad_at(g_dq, K, m)[None], as_right(g_dq)
    r_l, r_r = _pad_at(g_rate, K, m)[None], as_right(g_rate)
    bar_M = -2.0 * (rw * dh_l - lw * dh_r)
    bar_TL, bar_TR = -2.0 * rw * dq_l, 2.0 * lw * dq_r
    bar_speed = 2.0 * (jnp.abs(rw) * r_l + jnp.abs(lw) * r_r)
    bar_rw = (-2.0 * (dh_l * M + dq_l * TL) + 2.0 * _abs_slope(rw) * r_l * speed)
    bar_lw = (2.0 * (dh_r * M + dq_r * TR) + 2.0 * _abs_slope(lw) * r_r * speed)

    # pair terms
    bar_x = bar_M * F0 + bar_TL * F1 + bar_TR * (F1 - dp)
    bar_F0 = x * bar_M
    bar_F1 = x * (bar_TL + bar_TR)
    bar_dp = -x * bar_TR
    bar_up = jnp.where(shore, 0.0, bar_x)
    bar_XL = jnp.where(pos, bar_up, jnp.where(neg, 0.0, 0.5 * bar_up))
    bar_XR = jnp.where(pos, 0.0, jnp.where(neg, bar_up, 0.5 * bar_up))
    bar_sl = -bar_speed * share(-s_l, speed, s_r)
    bar_sr = bar_speed * share(s_r, speed, -s_l)

    # HLL
    g0, g1 = jnp.where(sep, bar_F0, 0.0), jnp.where(sep, bar_F1, 0.0)
    bar_ql, bar_al = bar_F0, bar_F1
    bar_n0, bar_n1 = g0 * inv, g1 * inv
    bar_spread = jnp.where(sep, -(g0 * n0 + g1 * n1) * inv * inv, 0.0)
    bar_sr = bar_sr + bar_spread
    bar_sl = bar_sl - bar_spread + bar_n0 * w0 + bar_n1 * w1
    bar_w0, bar_w1 = bar_n0 * s_l, bar_n1 * s_l
    bar_sr = bar_sr + bar_w0 * (pr - pl) + bar_w1 * (qr - ql)
    bar_pr, bar_pl = bar_w0 * s_r, -bar_w0 * s_r
    bar_qr, bar_ql = -bar_w0 + bar_w1 * s_r, bar_ql + bar_w0 - bar_w1 * s_r
    bar_ar, bar_al = -bar_w1, bar_al + bar_w1
    bar_dp = bar_dp - bar_w1
    bar_pr = bar_pr + g * pr * bar_dp
    bar_pl = bar_pl - g * pl * bar_dp

    # a = q u, q = p u
    bar_ql = bar_ql + bar_al * uL
    bar_qr = bar_qr + bar_ar * uR
    bar_uL = bar_al * ql + bar_ql * pl
    bar_uR = bar_ar * qr + bar_qr * pr
    bar_pl = bar_pl + bar_ql * uL
    bar_pr = bar_pr + bar_qr * uR

    # speeds s_L = min(lo, 0), s_R = max(hi, 0), then the branch select
    bar_lo = bar_sl * share(lo, s_l, 0.0)
    bar_hi = bar_sr * share(hi, s_r, 0.0)
    bar_lo_w, bar_lo_d = jnp.where(shore, 0.0, bar_lo), jnp.where(shore, bar_lo, 0.0)
    bar_hi_w, bar_hi_d = jnp.where(shore, 0.0, bar_hi), jnp.where(shore, bar_hi, 0.0)
    bar_HpL, bar_sL = jnp.where(shore, 0.0, bar_pl), jnp.where(shore, bar_pl, 0.0)
    bar_HpR, bar_sR = jnp.where(shore, 0.0, bar_pr), jnp.where(shore, bar_pr, 0.0)

    # wet speeds: lo = min(u_L - c_L, u_R - c_R), hi = max(u_L + c_L, u_R + c_R)
    bar_a, bar_b = bar_lo_w * share(a_w, lo_w, b_w), bar_lo_w * share(b_w, lo_w, a_w)
    bar_c_, bar_d = bar_hi_w * share(c_w, hi_w, d_w), bar_hi_w * share(d_w, hi_w, c_w)
    bar_uL = bar_uL + bar_a + bar_c_
    bar_uR = bar_uR + bar_b + bar_d
    bar_cL, bar_cR = bar_c_ - bar_a, bar_d - bar_b
    # dry speeds, with c* = sqrt(g s)
    bar_a, bar_b = bar_lo_d * share(a_d, lo_d, b_d), bar_lo_d * share(b_d, lo_d, a_d)
    bar_c_, bar_d = bar_hi_d * share(c_d, hi_d, d_d), bar_hi_d * share(d_d, hi_d, c_d)
    bar_uL = bar_uL + bar_a + bar_c_
    bar_uR = bar_uR + bar_b + bar_d
    bar_csL, bar_csR = bar_c_ - bar_a, bar_d - bar_b
    bar_sL = bar_sL + jnp.where(pos_l, 0.5 * g * bar_csL / jnp.where(pos_l, csL, 1.0), 0.0)
    bar_sR = bar_sR + jnp.where(pos_r, 0.5 * g * bar_csR / jnp.where(pos_r, csR, 1.0), 0.0)
    bar_raw_l = bar_sL * share(raw_l, sL, 0.0)
    bar_raw_r = bar_sR * share(raw_r, sR, 0.0)

    # X' = h / H' of the calm states (0 where H' = 0)
    bar_hcL = jnp.where(okL, bar_XL / HpL_safe, 0.0)
    bar_hcR = jnp.where(okR, bar_XR / HpR_safe, 0.0)
    bar_HpL = bar_HpL - jnp.where(okL, bar_XL * XL / HpL_safe, 0.0)
    bar_HpR = bar_HpR - jnp.where(okR, bar_XR * XR / HpR_safe, 0.0)

    # datums: H' = H_calm - z_ref, s = H - z_star
    bar_z_ref = -(bar_HpL + bar_HpR)
    bar_z_star = -(bar_raw_l + bar_raw_r)
    bar_ZL = bar_z_ref * share(ZL, z_ref, ZR) + bar_z_star * share(ZL, z_star, ZR)
    bar_ZR = bar_z_ref * share(ZR, z_ref, ZL) + bar_z_star * share(ZR, z_star, ZL)

    # back onto the particles at both ends of the pairs (the per-pair cotangents stored first:
    # see jaxsph._stored)
    def all_onto(ends):
        return tuple(onto_particles(at_left, at_right) for at_left, at_right in ends)

    bar_u, bar_c, bar_H, bar_Hc, bar_hc, bar_Z = stored_then(all_onto, (
        (bar_uL, bar_uR), (bar_cL, bar_cR), (bar_raw_l, bar_raw_r), (bar_HpL, bar_HpR),
        (bar_hcL, bar_hcR), (bar_ZL, bar_ZR)), h)

    # per particle: calm films, H = h + Z, u = q / h, c = sqrt(g h)
    bar_h = jnp.where(film, 0.0, bar_hc)
    bar_Z = bar_Z + jnp.where(film, bar_Hc, 0.0)
    bar_H = bar_H + jnp.where(film, 0.0, bar_Hc)
    bar_h = bar_h + bar_H
    bar_Z = bar_Z + bar_H
    bar_q = jnp.where(wet, bar_u / h_safe, 0.0)
    bar_h = bar_h - jnp.where(wet, bar_u * u / h_safe, 0.0)
    bar_h = bar_h + jnp.where(positive, 0.5 * g * bar_c / jnp.where(positive, c, 1.0), 0.0)
    return bar_h, bar_q, bar_Z, bar_rw, bar_lw


with_adjoint.defvjp(_wb_fwd, _wb_bwd)
