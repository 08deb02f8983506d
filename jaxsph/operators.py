"""Pair weights ``Psi_ij`` and the pair sums built from them.

Every scheme in jaxsph has the form ``dU_i/dt = -sum_j 2 w_j T_ij Psi_ij (+ sources)`` with
antisymmetric pair weights ``Psi_ji = -Psi_ij``. On the offset stencil of
:mod:`jaxsph.neighbours` a pair ``(a, a + k)`` has one stored weight
``psi_k[a] = Psi_{a, a+k} >= 0`` (the left particle's view; the right one sees ``-psi``).

Two families of weights:

* SPH kernel gradients (DESIGN section 2): ``Psi_ij = sign(x_i - x_j) W'(|x_i - x_j|, l)``,
  so ``psi = -W'(r, l)``; optionally with the symmetric first-moment correction
  ``Psi_ij (1/m1_i + 1/m1_j)/2``, ``m1_i = sum_j w_j (x_j - x_i) Psi_ij``, which removes the
  wave-speed factor ``m1`` on a lattice (Lanson & Vila 2008, in its symmetric form).
* Finite volumes on the Voronoi cells: nearest neighbours only, ``psi = 1/(2 w_a w_{a+1})``,
  which turns ``-sum_j 2 w_j F_ij Psi_ij`` into ``-(F_{i+1/2} - F_{i-1/2}) / w_i``.

The stored arrays are the weights already multiplied by the partner's quadrature weight, so
that :func:`pair_sum` is a pure sum of slices.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import jax.numpy as jnp

from ._errors import JaxsphError
from .kernels import Kernel
from .neighbours import Neighbourhood


class PairOperator(NamedTuple):
    """``right_weighted[k-1, a] = w_{a+k} psi_k[a]``, ``left_weighted[k-1, a] = w_a psi_k[a]``."""

    right_weighted: jnp.ndarray
    left_weighted: jnp.ndarray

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


def _weighted(nb: Neighbourhood, psi) -> PairOperator:
    K, n = nb.offsets, nb.n
    w = jnp.asarray(nb.w, dtype=psi.dtype)
    right = jnp.stack([w[k : k + n + K] for k in range(1, K + 1)]) * psi
    left = w[: n + K][None, :] * psi
    return PairOperator(right, left)


def extend_interior(nb: Neighbourhood, values):
    """Give ghosts the value of their source particle (e.g. ``m1`` of a mirror image)."""
    return jnp.concatenate([values[nb.left_source], values, values[nb.right_source]])


def first_moment(op: PairOperator, nb: Neighbourhood, dtype):
    """``m1_i = sum_j w_j (x_j - x_i) Psi_ij`` (1 for an exact derivative)."""
    r = jnp.asarray(nb.distance, dtype=dtype)
    rows = [r[k] for k in range(op.offsets)]
    return pair_sum(op, rows, [-v for v in rows])


def zeroth_moment(op: PairOperator):
    """``S_i = sum_j w_j Psi_ij`` (0 for a consistent gradient; the poster's defect)."""
    ones = [jnp.ones(op.right_weighted.shape[1], op.right_weighted.dtype)] * op.offsets
    return pair_sum(op, ones, ones)


CORRECTIONS = ("m1", "none")


def sph_operator(nb: Neighbourhood, kernel: Kernel, width, correction: str = "m1", dtype=jnp.float64):
    """Kernel-gradient pair weights for kernel width ``width`` (differentiable in it)."""
    if correction not in CORRECTIONS:
        raise JaxsphError(f"unknown correction {correction!r}; choose one of: {', '.join(CORRECTIONS)}")
    r = jnp.asarray(nb.distance, dtype=dtype)
    psi = -kernel.derivative(r, width)
    op = _weighted(nb, psi)
    if correction == "none":
        return op
    m1 = extend_interior(nb, first_moment(op, nb, dtype))
    K, n = nb.offsets, nb.n
    inv = 1.0 / m1
    factor = 0.5 * (inv[None, : n + K] + jnp.stack([inv[k : k + n + K] for k in range(1, K + 1)]))
    return _weighted(nb, psi * factor)


def fv_operator(nb: Neighbourhood, dtype=jnp.float64):
    """Nearest-neighbour finite-volume weights ``psi = 1 / (2 w_a w_{a+1})``."""
    if nb.offsets != 1:
        raise JaxsphError("finite-volume weights need a nearest-neighbour stencil (offsets = 1)")
    w = jnp.asarray(nb.w, dtype=dtype)
    n = nb.n
    psi = (0.5 / (w[: n + 1] * w[1 : n + 2]))[None, :]
    return _weighted(nb, psi)
