"""Scheme ``wb``, the default: exactly well balanced on any particle set, wet/dry included.

With ``F`` the flux of the flat system ``Phi = (H, H u)`` and ``X_ij`` upwind in ``F^H``::

    dh_i/dt = - sum_j 2 w_j X_ij F^H_ij Psi_ij
    dq_i/dt = - sum_j 2 w_j X_ij (F^Hu_ij - P(H_i)) Psi_ij

At a lake at rest every pair term is exactly zero (the flux of two equal states at rest is exactly
``(0, P(H))``), on any particle set and for any antisymmetric pair weights.

Datum-free: ``H``, ``X`` and ``F`` are taken in the pair's own frame, measured from the local datum
``Z_ref = min(Z_i, Z_j)``: ``H' = H - Z_ref``, ``X' = h / H'``, and the flat flux is evaluated on
``(H', H' u)``. Only differences of ``Z`` enter, so adding a constant to the topography changes the
result by round-off only; equal ``H`` give equal ``H'`` bit for bit (the lake at rest stays exact).

Shorelines: every pair with one side at most ``FILM_DEPTH`` deep uses the hydrostatic-reconstruction
pair terms instead (``F^h``, ``F^q - P(h*_i)`` of :func:`jaxsph.schemes._pairs.hydrostatic_inputs`):
water reaches a dry particle only once the free surface is above its bed, so no films run ahead of
an advancing front, and a dry bank does not push a thinning film with a full ``g dZ^2/4``. The
switch is per pair, so the mass flux stays single-valued (conservative), and both branches vanish
at rest.

Exact zeros: every momentum pair term ``F^mom - P_i`` is the flux of ``f - P_i``
(:func:`jaxsph.schemes._pairs.pair_fluxes`), so that a pair at rest gives an exact zero whatever
fused multiply-adds the compiler forms.

Second order: the flux is evaluated on the midpoint states of the reconstruction, in the same
pair frame, plus the pressure change ``P(H'_i,ij) - P(H'_i)`` between the particle and its
midpoint state (the centred term of Audusse et al. 2004, section 4, in ``wb``'s variables).

Implementations: this module's XLA code; at first order with HLL its reverse pass is written by
hand (:mod:`jaxsph.schemes.wb_adjoint`), and its forward pass may run the compiled C++ kernel
(:mod:`jaxsph.schemes.wb_kernel`). ``tests/schemes/test_wb_kernel.py`` (the kernel against the
XLA code) and ``tests/schemes/test_wb_adjoint.py`` (the reverse pass against ``jax.vjp``) check
that the three agree to round-off. Variants: ``wb-xla`` (never the kernel) and ``wb-autodiff`` (JAX's own derivatives, so
that forward mode works).

Reference: the poster's reformulation with ``H = h + Z`` and ``X = h / H``; the flat-system flux
after Vila's SPH-ALE (Vila 1999).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._minmax import maximum, minimum
from .._stored import anywhere, stored_then
from ..space.operators import PairOperator
from ..space.weights import KernelGradients
from . import wb_kernel
from ._pairs import (FILM_DEPTH, Fields, Tendency, calm, conservative_sums, fields, flat_inputs,
                     frame_at, hydrostatic_inputs, local_frame, pair_fluxes, pressure_difference, rows,
                     upwind)
from ._scheme import Scheme
from .fluxes import hll, max_speed
from .wb_adjoint import with_adjoint
from .wb_kernel import kernel_path


def wb(f: Fields, op: PairOperator, g, flux, pairs=None, custom_adjoint=True, native=True) -> Tendency:
    """``wb``'s tendency (see the module docstring). At first order with HLL and
    ``custom_adjoint``, the hand-written reverse pass; ``native``: its forward pass may run the
    compiled kernel, where :func:`jaxsph.schemes.wb_kernel.kernel_path` says it does."""
    if custom_adjoint and pairs is None and flux is hll:
        dtypes = [v.dtype for v in (f.h, f.q, f.Z, op.right_weighted, op.left_weighted)]
        compiled = kernel_path(native, 1, flux, dtypes, op.offsets).compiled
        forward = _kernel_forward if compiled else _xla_forward
        return Tendency(*with_adjoint(f.h, f.q, f.Z, op.right_weighted, op.left_weighted, g,
                                      partial(forward, g)))
    return xla_tendency(f, op, g, flux, pairs)


def xla_tendency(f: Fields, op: PairOperator, g, flux, pairs=None) -> Tendency:
    """``wb``'s tendency in XLA's code; where no particle is a film, no pair is a shoreline pair
    and the hydrostatic branch is left out (a ``lax.cond`` per call)."""
    film = f.h <= FILM_DEPTH
    return jax.lax.cond(anywhere(film), partial(_wb_sums, True, g, flux),
                        partial(_wb_sums, False, g, flux), f, op, pairs, film)


def _xla_forward(g, h, q, Z, right_weighted, left_weighted):
    """First-order HLL ``(dh, dq, rate)`` over extended arrays, XLA's code."""
    op = PairOperator(right_weighted, left_weighted, jnp.zeros(0, h.dtype))
    k = xla_tendency(fields(h, q, Z, g), op, g, hll)
    return k.dh, k.dq, k.rate


def _kernel_forward(g, h, q, Z, right_weighted, left_weighted):
    """The compiled kernel wherever no particle is a shoreline film, XLA's code otherwise."""
    xla = partial(_xla_forward, g)
    compiled = partial(wb_kernel.wb_tendency, g=g, fallback=xla)
    return jax.lax.cond(anywhere(h <= FILM_DEPTH), xla, compiled, h, q, Z, right_weighted, left_weighted)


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
    in its own loop, so storing the pair terms would compute the flux again for each of them. The
    few products that make the pair terms from these are fused into the sums.

    At first order without shoreline pairs the CFL speed of a pair is
    ``max(-s_L, s_R) = max(|u_L| + c_L, |u_R| + c_R)`` (the same number: ``c >= 0``, and negating a
    difference is exact), so the sums read the particles' ``u`` and ``c`` instead of a stored
    speed per pair. ``|u| + c`` is taken as ``max(u + c, c - u)``, whose derivative at ``u = 0``
    is 0 as that of ``max(-s_L, s_R)`` is (``jnp.abs`` would give 1 there)."""
    wet = calm(f, film) if shoreline else f
    particle_speed = (f.u, f.c) if not shoreline and pairs is None else None
    pair_rows = rows(f, op.offsets, op.n)
    m = op.n + op.offsets
    films = [(film[:m], film[k : k + m]) for k in range(1, op.offsets + 1)]
    stored = []
    for (L, R), (L_wet, R_wet), rec, sides in zip(pair_rows, rows(wet, op.offsets, op.n),
                                                  pairs or [None] * len(pair_rows), films):
        Lp, Rp = local_frame(L_wet, R_wet)
        if rec is None:
            Lr, Rr = Lp, Rp
        else:  # the reconstructed states in the same frame (films: calm, unused)
            z_ref = minimum(L.Z, R.Z)
            Lr, Rr = (frame_at(calm(state, side), z_ref) for state, side in
                      ((rec.left, sides[0]), (rec.right, sides[1])))
        pair = flat_inputs(Lr, Rr)
        shore = None
        if shoreline:
            shore = minimum(L.h, R.h) <= FILM_DEPTH
            pair = jax.tree_util.tree_map(lambda d, w: jnp.where(shore, d, w),
                                          hydrostatic_inputs(L, R, g), pair)
        f_h, t_l, dp = pair_fluxes(pair, g, flux)
        extra_l = extra_r = None
        if rec is not None:
            extra_l, extra_r = (pressure_difference(new.H, old.H, g) for new, old in ((Lr, Lp), (Rr, Rp)))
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
        return conservative_sums(op)(tuple(list(t) for t in zip(*terms)))

    return stored_then(sums, (stored, particle_speed), f.h)


def wb_xla(f: Fields, op: PairOperator, g, flux, pairs=None) -> Tendency:
    """:func:`wb` with its forward pass in XLA's code everywhere (never the compiled kernel): the
    reference the kernel is checked against, and the path a GPU takes."""
    return wb(f, op, g, flux, pairs, native=False)


def wb_autodiff(f: Fields, op: PairOperator, g, flux, pairs=None) -> Tendency:
    """:func:`wb` differentiated by JAX's own rules instead of :mod:`jaxsph.schemes.wb_adjoint`:
    the same values, a slower and larger reverse pass, but forward mode (``jax.jvp``,
    ``jax.jacfwd``) works, which a ``jax.custom_vjp`` does not allow."""
    return xla_tendency(f, op, g, flux, pairs)


SUMMARY = "well balanced on any particle set (wet/dry too); mass conservative"
#: what wb claims (and wb-xla and wb-autodiff, the same scheme)
CLAIMS = frozenset(("lake-at-rest", "wet-dry-lake", "positive", "mass"))
WB = Scheme("wb", wb, KernelGradients(), SUMMARY, orders=(1, 2), blocks=True, native=True, claims=CLAIMS)
#: ``setup(..., scheme="wb-xla")``: ``wb`` without the compiled kernel
WB_XLA = Scheme("wb-xla", wb_xla, KernelGradients(), SUMMARY + " (XLA code only)", orders=(1, 2),
                blocks=True, claims=CLAIMS)
#: ``setup(..., scheme="wb-autodiff")``: ``wb`` with JAX's own derivatives (forward mode works)
WB_AUTODIFF = Scheme("wb-autodiff", wb_autodiff, KernelGradients(),
                     SUMMARY + " (JAX's own derivatives: forward mode works)", orders=(1, 2),
                     blocks=True, claims=CLAIMS)
