"""Pair weights ``Psi_ij`` and the pair sums built from them.

Every scheme in jaxsph has the form ``dU_i/dt = -sum_j 2 w_j T_ij Psi_ij (+ sources)`` with
antisymmetric pair weights ``Psi_ji = -Psi_ij``. On the offset stencil of
:mod:`jaxsph.space.neighbours` a pair ``(a, a + k)`` has one stored weight ``psi_k[a] = Psi_{a, a+k}``
(the left particle's view; the right one sees ``-psi``), so antisymmetry is exact in floating
point. The weight families that fill it (kernel gradients, Voronoi finite volumes, the
finite-volume particle method) live in :mod:`jaxsph.space.weights`.

The stored arrays are the weights already multiplied by the partner's quadrature weight, so
that :func:`pair_sum` is a pure sum of slices.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import jax.numpy as jnp

from .neighbours import Neighbourhood, take


class PairOperator(NamedTuple):
    """``right_weighted[k-1, a] = w_{a+k} psi_k[a]``, ``left_weighted[k-1, a] = w_a psi_k[a]``,
    and the volumes ``w_i`` of the interior particles (the quadrature weights of this family:
    mass is ``sum_i w_i h_i``)."""

    right_weighted: jnp.ndarray
    left_weighted: jnp.ndarray
    volumes: jnp.ndarray

    @property
    def offsets(self) -> int:
        return self.right_weighted.shape[0]

    @property
    def n(self) -> int:
        return self.right_weighted.shape[1] - self.offsets


def pair_sum(op: PairOperator, left: Sequence, right: Sequence):
    """``S_i = sum_j w_j T_ij Psi_ij`` for every interior particle ``i``.

    ``left[k-1][a]`` is ``T`` of pair ``(a, a+k)`` seen from its left particle ``a`` and
    ``right[k-1][a]`` seen from its right particle ``a + k``. Particle ``p`` (extended index
    ``K + p``) is the left end of pair ``a = K + p`` and the right end of pair ``a = K + p - k``.
    """
    K, n = op.offsets, op.n
    total = 0.0
    for k in range(1, K + 1):
        as_left = op.right_weighted[k - 1, K : K + n] * left[k - 1][K : K + n]
        as_right = op.left_weighted[k - 1, K - k : K - k + n] * right[k - 1][K - k : K - k + n]
        total = total + (as_left - as_right)
    return total


def abs_pair_sum(op: PairOperator, values: Sequence):
    """``sum_j w_j |Psi_ij| v_ij`` for a symmetric pair quantity ``v`` (e.g. a wave speed)."""
    K, n = op.offsets, op.n
    total = 0.0
    for k in range(1, K + 1):
        total = total + jnp.abs(op.right_weighted[k - 1, K : K + n]) * values[k - 1][K : K + n]
        total = total + jnp.abs(op.left_weighted[k - 1, K - k : K - k + n]) * values[k - 1][K - k : K - k + n]
    return total


def extend_interior(nb: Neighbourhood, values):
    """Give ghosts the value of their source particle (e.g. ``m1`` of a mirror image)."""
    return jnp.concatenate([take(values, nb.left_source), values, take(values, nb.right_source)])


def first_moment(op: PairOperator, nb: Neighbourhood, dtype):
    """``m1_i = sum_j w_j (x_j - x_i) Psi_ij`` (1 for an exact derivative)."""
    r = jnp.asarray(nb.distance, dtype=dtype)
    rows = [r[k] for k in range(op.offsets)]
    return pair_sum(op, rows, [-v for v in rows])
