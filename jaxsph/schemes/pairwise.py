"""Schemes written pair by pair: the pair's terms in, the tendency out.

Most schemes of the form ``dU_i/dt = -sum_j 2 w_j T_ij Psi_ij`` differ only in what one pair
contributes. A *pair function* gives that contribution::

    pair(L, R, g, flux, midpoints=None) -> PairTerms(mass, mom_left, mom_right, speed)

``L`` and ``R`` are the :class:`~jaxsph.schemes.Fields` (``h, q, Z, H, u, c, X``) of the two
particles of the pairs ``(a, a + k)`` of one stencil row, each field an array over the row;
``g`` is gravity and ``flux`` the two-point flux (:mod:`jaxsph.schemes.fluxes`, called as
``flux(phi_l, phi_r, f_l, f_r, s_l, s_r)``). At second order ``midpoints`` is the pair's
reconstructed ``(L, R)`` (the particle states at shoreline pairs), else ``None``. The terms:

* ``mass``: the mass flux ``F^h`` from ``L`` to ``R``;
* ``mom_left``, ``mom_right``: the momentum term ``T`` seen from each end;
* ``speed``: the pair's largest wave speed ``lambda`` (for the CFL rate).

:func:`pairwise` turns a pair function into a scheme's tendency; jaxsph does the stencil, the
weights, the boundaries (ghost particles) and the sums::

    dh_i/dt = -2 sum_j w_j F^h_ij Psi_ij
    dq_i/dt = -2 sum_j w_j T_ij Psi_ij          (T seen from i)
    rate_i  =  2 sum_j w_j |Psi_ij| lambda_ij

Per-particle quantities. A scheme may need, before its pair terms, a quantity of each particle
computed once from the fields or from the particle's neighbourhood (the poster's ``Xbar_i`` is
one). ``pairwise(pair, per_particle)`` takes it::

    per_particle(fields, operator, g) -> P
    pair(L, R, g, flux, midpoints, PL, PR) -> PairTerms

    T_ij = T(U_i, U_j, P_i, P_j),  the sums above unchanged

``P`` is a pytree of arrays (one array, a tuple, a NamedTuple, ...), each with one entry per
particle of the extended set, ghosts included: length ``len(fields.h) = n + 2 K`` (``n =
operator.n`` interior particles, ``K = operator.offsets`` stencil rows); any other length is
refused with one :class:`~jaxsph.JaxsphError` line. ``per_particle`` runs once per evaluation of
the tendency, on the particle fields (also at second order, never on the midpoint states). For
row ``k``, whose pairs are ``(a, a + k)`` with ``a = 0 .. n + K - 1``, the pair function gets
``PL = P[a]`` and ``PR = P[a + k]`` leaf by leaf, sliced exactly as ``L`` and ``R``. A
neighbourhood quantity is built with the tendency's own tools, importable from here:
``rows(fields, K, n)`` (the ``(L, R)`` of each row) and ``pair_sum(operator, left, right)``
(``sum_j w_j T_ij Psi_ij`` at the ``n`` interior particles, from lists over the rows of ``T`` seen
from each end). Put such interior values into an extended array, choosing the ghosts' values,
e.g. ``fields.X.at[K:K + n].set(xbar)``. A ``P`` that reads neighbours needs the whole set: do not
declare ``Scheme(blocks=True)`` for it (a block's window would compute ``P`` at its edges from
too few neighbours). Without ``per_particle`` the call stays ``pair(L, R, g, flux, midpoints)``.

A pair at rest must give exact zeros for a lake at rest to stay at rest: write the momentum
term in difference form (:func:`reconstruction_terms` does, for any reconstructed depths).
``hydrostatic``, ``fv`` and ``naive`` are written this way (:mod:`jaxsph.schemes.hydrostatic`,
:mod:`jaxsph.schemes.naive`).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from .._errors import JaxsphError
from .._stored import stored_then
from ..space.operators import PairOperator, pair_sum
from ._pairs import (Fields, Tendency, conservative_sums, pair_terms, reconstructed, reconstruction_inputs,
                     rows)


class PairTerms(NamedTuple):
    """One stencil row's pair terms (see the module docstring)."""

    mass: jnp.ndarray
    mom_left: jnp.ndarray
    mom_right: jnp.ndarray
    speed: jnp.ndarray


def pairwise(pair: Callable, per_particle: Callable | None = None) -> Callable:
    """The tendency ``(fields, operator, g, flux, pairs=None) -> Tendency`` of the scheme whose
    pair function is ``pair``, with per-particle quantities from ``per_particle`` if given (see
    the module docstring); ``.pair`` and ``.per_particle`` hold them."""
    def tendency(f: Fields, op: PairOperator, g, flux, pairs=None) -> Tendency:
        pair_rows = rows(f, op.offsets, op.n)
        per_row = [()] * len(pair_rows)  # no per-particle quantities: nothing more to pass
        if per_particle is not None:
            per_row = _particle_rows(per_particle, per_particle(f, op, g), f.h.shape[0], op.offsets, op.n)
        terms = []
        for (L, R), rec, sides in zip(pair_rows, pairs or [None] * len(pair_rows), per_row):
            midpoints = None if rec is None else reconstructed(rec, L, R)
            terms.append(PairTerms(*pair(L, R, g, flux, midpoints, *sides)))
        mass, mom_l, mom_r, speed = ([t[i] for t in terms] for i in range(4))
        return stored_then(conservative_sums(op), (mass, mom_l, mom_r, speed), f.h)

    tendency.pair = pair
    tendency.per_particle = per_particle
    tendency.__name__ = getattr(pair, "__name__", "pairwise")
    tendency.__doc__ = getattr(pair, "__doc__", None)
    return tendency


def _particle_rows(per_particle, P, size: int, offsets: int, n: int):
    """``(PL, PR)`` of each stencil row: the pytree ``P`` that ``per_particle`` returned (arrays
    of length ``size``, the extended set) sliced as :func:`jaxsph.schemes._pairs.rows` slices
    the fields."""
    name = getattr(per_particle, "__name__", "")
    for leaf in jax.tree_util.tree_leaves(P):
        if jnp.ndim(leaf) == 0 or jnp.shape(leaf)[0] != size:
            raise JaxsphError(f"per_particle {name!r} returned an array of shape {jnp.shape(leaf)}; it "
                              f"must have one entry per particle of the extended set (ghosts "
                              f"included): length {size}")
    m = n + offsets
    return [(jax.tree_util.tree_map(lambda v: v[:m], P), jax.tree_util.tree_map(lambda v: v[k : k + m], P))
            for k in range(1, offsets + 1)]


def reconstruction_terms(L: Fields, R: Fields, h_l, h_r, g, flux) -> PairTerms:
    """The pair terms of a hydrostatic-type reconstruction with depths ``h_l``, ``h_r`` (each
    particle's depth brought to some pair bed): the flux of ``(h*, h* u)``, and the momentum
    term ``F^q - P(h*_i) - q_i u_i`` seen from each end, which equals
    ``F^q + g/2 (h_i^2 - h*_i^2) - (q_i^2/h_i + g h_i^2/2)`` and is exactly 0 for a pair at rest
    with equal ``h*`` (Audusse et al. 2004)."""
    mass, t_l, t_r, speed = pair_terms(reconstruction_inputs(L, R, h_l, h_r, g), g, flux)
    return PairTerms(mass, t_l - L.q * L.u, t_r - R.q * R.u, speed)


__all__ = ["PairTerms", "pair_sum", "pairwise", "reconstruction_inputs", "reconstruction_terms", "rows"]
