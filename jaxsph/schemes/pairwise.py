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

A pair at rest must give exact zeros for a lake at rest to stay at rest: write the momentum
term in difference form (:func:`reconstruction_terms` does, for any reconstructed depths).
``hydrostatic``, ``fv`` and ``naive`` are written this way (:mod:`jaxsph.schemes.hydrostatic`,
:mod:`jaxsph.schemes.naive`).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import jax.numpy as jnp

from .._stored import stored_then
from ..space.operators import PairOperator
from ._pairs import (Fields, Tendency, conservative_sums, pair_terms, reconstructed, reconstruction_inputs,
                     rows)


class PairTerms(NamedTuple):
    """One stencil row's pair terms (see the module docstring)."""

    mass: jnp.ndarray
    mom_left: jnp.ndarray
    mom_right: jnp.ndarray
    speed: jnp.ndarray


def pairwise(pair: Callable) -> Callable:
    """The tendency ``(fields, operator, g, flux, pairs=None) -> Tendency`` of the scheme whose
    pair function is ``pair`` (see the module docstring); ``.pair`` holds it."""
    def tendency(f: Fields, op: PairOperator, g, flux, pairs=None) -> Tendency:
        terms = []
        pair_rows = rows(f, op.offsets, op.n)
        for (L, R), rec in zip(pair_rows, pairs or [None] * len(pair_rows)):
            midpoints = None if rec is None else reconstructed(rec, L, R)
            terms.append(PairTerms(*pair(L, R, g, flux, midpoints)))
        mass, mom_l, mom_r, speed = ([t[i] for t in terms] for i in range(4))
        return stored_then(conservative_sums(op), (mass, mom_l, mom_r, speed), f.h)

    tendency.pair = pair
    tendency.__name__ = getattr(pair, "__name__", "pairwise")
    tendency.__doc__ = getattr(pair, "__doc__", None)
    return tendency


def reconstruction_terms(L: Fields, R: Fields, h_l, h_r, g, flux) -> PairTerms:
    """The pair terms of a hydrostatic-type reconstruction with depths ``h_l``, ``h_r`` (each
    particle's depth brought to some pair bed): the flux of ``(h*, h* u)``, and the momentum
    term ``F^q - P(h*_i) - q_i u_i`` seen from each end, which equals
    ``F^q + g/2 (h_i^2 - h*_i^2) - (q_i^2/h_i + g h_i^2/2)`` and is exactly 0 for a pair at rest
    with equal ``h*`` (Audusse et al. 2004)."""
    mass, t_l, t_r, speed = pair_terms(reconstruction_inputs(L, R, h_l, h_r, g), g, flux)
    return PairTerms(mass, t_l - L.q * L.u, t_r - R.q * R.u, speed)


__all__ = ["PairTerms", "pairwise", "reconstruction_inputs", "reconstruction_terms"]
