"""Pair-weight families: how a particle set turns into the pair weights ``Psi_ij`` and volumes.

Every scheme is a pair sum ``dU_i/dt = -sum_j 2 w_j T_ij Psi_ij`` (:mod:`jaxsph.space.operators`); a
weight family decides ``Psi_ij`` and the quadrature weights (volumes) ``w_i``. A family is a
value with

* ``name`` (what ``weights=`` and ``--weights`` accept),
* ``reach(kernel, width)``: the distance up to which pairs interact (``None``: nearest
  neighbours only), so the neighbourhood is built for it and a wider kernel is refused,
* ``bridge(kernel, width)``: the gaps between neighbouring particles the weights bridge are
  those shorter than this (``None``: any gap); a narrower kernel would cut the particle set into
  pieces that exchange no water, so it is refused,
* ``operator(nb, kernel, width, dtype)``: the :class:`~jaxsph.space.operators.PairOperator`, carrying
  its volumes; differentiable in ``width``.

Families (``WEIGHTS``):

``sph``   kernel gradients ``Psi_ij = sign(x_i - x_j) W'(|x_i - x_j|, l)`` with the symmetric
          first-moment correction (Lanson & Vila 2008), on Voronoi volumes. On a lattice
          ``S_i = sum_j w_j Psi_ij = 0``; on disordered particles ``S_i = O(jitter / dx)``.
``fv``    finite volumes on the Voronoi cells: nearest neighbours, ``Psi = 1/(2 w_i w_j)``.
``fvpm``  the finite-volume particle method (Hietel, Steiner & Struckmeier 2000; Junk 2003;
          Quinlan et al. 2006): partition of unity ``psi_i = W_i / sum_k W_k``,
          volumes ``w_i = int psi_i dx``, interface weights
          ``beta_ij = int (psi_i psi_j' - psi_j psi_i') dx`` and ``Psi_ij = beta_ij / (2 w_i w_j)``.
          ``sum_j beta_ij = -int psi_i' dx = 0`` for every particle whose support lies inside
          the ghost-extended set, so ``S_i = 0`` on any particle set; pairs reach ``2 R``.

Adding a family means one class here and one line in ``WEIGHTS``.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import JaxsphError
from .kernels import Kernel
from .neighbours import Neighbourhood
from .operators import PairOperator, extend_interior, first_moment


def _weighted(nb: Neighbourhood, psi, volumes) -> PairOperator:
    """Operator from stored ``psi_k[a] = Psi_{a, a+k}`` and extended volumes."""
    K, n = nb.offsets, nb.n
    right = jnp.stack([volumes[k : k + n + K] for k in range(1, K + 1)]) * psi
    left = volumes[: n + K][None, :] * psi
    return PairOperator(right, left, volumes[K : K + n])


# -- kernel gradients ------------------------------------------------------------------------


CORRECTIONS = ("m1", "none")


@dataclass(frozen=True)
class KernelGradients:
    """SPH kernel-gradient weights on Voronoi volumes, ``correction`` "m1" (default) or "none".

    ``Psi_ij = sign(x_i - x_j) W'(|x_i - x_j|, l)``, i.e. ``psi = -W'(r, l)`` per stored pair;
    with "m1" multiplied by ``(1/m1_i + 1/m1_j)/2``, ``m1_i = sum_j w_j (x_j - x_i) Psi_ij``
    (Lanson & Vila 2008, symmetric form), which removes the wave-speed factor ``m1`` on a lattice.
    """

    correction: str = "m1"
    name = "sph"

    def __post_init__(self):
        if self.correction not in CORRECTIONS:
            raise JaxsphError(f"unknown correction {self.correction!r}; choose one of: {', '.join(CORRECTIONS)}")

    def reach(self, kernel: Kernel, width):
        return kernel.support(width)

    def bridge(self, kernel: Kernel, width):
        """``W'(r) = 0`` from the support radius ``R`` on: neighbours must be closer than ``R``."""
        return kernel.support(width)

    def operator(self, nb: Neighbourhood, kernel: Kernel, width, dtype) -> PairOperator:
        r = jnp.asarray(nb.distance, dtype=dtype)
        psi = -kernel.derivative(r, width)
        volumes = jnp.asarray(nb.w, dtype=dtype)
        op = _weighted(nb, psi, volumes)
        if self.correction == "none":
            return op
        m1 = extend_interior(nb, first_moment(op, nb, dtype))
        K, n = nb.offsets, nb.n
        inv = 1.0 / m1
        factor = 0.5 * (inv[None, : n + K] + jnp.stack([inv[k : k + n + K] for k in range(1, K + 1)]))
        return _weighted(nb, psi * factor, volumes)


# -- Voronoi finite volumes -------------------------------------------------------------------


@dataclass(frozen=True)
class Voronoi:
    """Nearest-neighbour finite-volume weights ``Psi = 1 / (2 w_a w_{a+1})`` on Voronoi cells:
    ``-sum_j 2 w_j F_ij Psi_ij = -(F_{i+1/2} - F_{i-1/2}) / w_i``."""

    name = "fv"

    def reach(self, kernel: Kernel, width):
        return None

    def bridge(self, kernel: Kernel, width):
        return None  # neighbouring cells always share a face

    def operator(self, nb: Neighbourhood, kernel: Kernel, width, dtype) -> PairOperator:
        if nb.offsets != 1:
            raise JaxsphError("finite-volume weights need a nearest-neighbour stencil (offsets = 1)")
        w = jnp.asarray(nb.w, dtype=dtype)
        n = nb.n
        psi = (0.5 / (w[: n + 1] * w[1 : n + 2]))[None, :]
        return _weighted(nb, psi, w)


# -- finite-volume particle method -----------------------------------------------------------


def _pieces(x_ext: np.ndarray, kernel: Kernel, width):
    """Breakpoints of the partition of unity, sorted: the particles, both ends of every support
    and the kernel's interior knots around every particle.

    Between two consecutive breakpoints every ``W(x - x_k)`` is one polynomial, so Gauss-Legendre
    quadrature on each piece converges exponentially. The breakpoints carry no gradient: the
    integrands are continuous across them, so moving a breakpoint changes no integral to first
    order (Leibniz's boundary terms cancel between neighbouring pieces).
    """
    x = jnp.asarray(x_ext, dtype=width.dtype)
    radii = [kernel.support(width)] + [knot * width for knot in kernel.knots]
    ends = jnp.concatenate([x] + [x + s * r for r in radii for s in (-1.0, 1.0)])
    ends = jnp.clip(jax.lax.stop_gradient(ends), x[0], x[-1])
    return jnp.sort(ends)


@dataclass(frozen=True)
class FiniteVolumeParticles:
    """Finite-volume particle weights (see the module docstring), by composite Gauss-Legendre
    quadrature with ``nodes`` points on every piece between kernel breakpoints."""

    nodes: int = 16
    name = "fvpm"

    def __post_init__(self):
        if not isinstance(self.nodes, (int, np.integer)) or isinstance(self.nodes, bool) or self.nodes < 2:
            raise JaxsphError(f"fvpm quadrature needs at least 2 nodes per piece, got {self.nodes!r}")

    def reach(self, kernel: Kernel, width):
        return 2.0 * kernel.support(width)

    def bridge(self, kernel: Kernel, width):
        """``psi_i`` and ``psi_j`` overlap, and ``sum_k W_k > 0`` in between, only where the gap
        is shorter than the support diameter ``2 R``."""
        return 2.0 * kernel.support(width)

    def integrals(self, nb: Neighbourhood, kernel: Kernel, width, dtype):
        """``(beta, volumes)``: ``beta[k-1, a] = beta_{a, a+k}`` and ``volumes[a] = int psi_a``
        over the extended set (exact for every particle whose support the ghost layer covers)."""
        K = nb.offsets
        x_ext = np.asarray(nb.x, dtype=np.float64)
        m_ext = x_ext.size
        width = jnp.asarray(width, dtype)
        cuts = _pieces(x_ext, kernel, width)
        lo, hi = cuts[:-1], cuts[1:]
        t, omega = np.polynomial.legendre.leggauss(int(self.nodes))
        half = 0.5 * (hi - lo)
        xq = (0.5 * (hi + lo))[:, None] + half[:, None] * jnp.asarray(t, dtype)[None, :]
        wq = half[:, None] * jnp.asarray(omega, dtype)[None, :]
        # the particles that can see a piece: a window of 2K + 2 indices around the interval
        # [x_m, x_{m+1}] holding it (a point within R of x_k lies within 2R of x_m and x_{m+1})
        mid = jax.lax.stop_gradient(0.5 * (hi + lo))
        m = jnp.clip(jnp.searchsorted(jnp.asarray(x_ext, dtype), mid, side="right") - 1, 0, m_ext - 2)
        window = m[:, None] + jnp.arange(-K, K + 2)[None, :]
        valid = (window >= 0) & (window < m_ext)
        xk = jnp.asarray(x_ext, dtype)[jnp.clip(window, 0, m_ext - 1)]
        r = xq[:, :, None] - xk[:, None, :]
        dist = jnp.abs(r)
        inside = valid[:, None, :]
        W = jnp.where(inside, kernel.value(dist, width), 0.0)
        dW = jnp.where(inside, jnp.sign(r) * kernel.derivative(dist, width), 0.0)
        S = jnp.sum(W, axis=-1, keepdims=True)
        dS = jnp.sum(dW, axis=-1, keepdims=True)
        psi = W / S
        dpsi = (dW * S - W * dS) / (S * S)
        wq3 = wq[:, :, None]
        volumes = jnp.zeros(m_ext, dtype).at[window].add(jnp.sum(wq3 * psi, axis=1), mode="drop")
        rows = []
        for k in range(1, K + 1):
            a, b = slice(0, 2 * K + 2 - k), slice(k, 2 * K + 2)
            term = jnp.sum(wq3 * (psi[:, :, a] * dpsi[:, :, b] - psi[:, :, b] * dpsi[:, :, a]), axis=1)
            left = window[:, a]
            ok = valid[:, a] & valid[:, b] & (left < m_ext - K)
            rows.append(jnp.zeros(m_ext - K, dtype).at[jnp.where(ok, left, m_ext)].add(term, mode="drop"))
        return jnp.stack(rows), volumes

    def operator(self, nb: Neighbourhood, kernel: Kernel, width, dtype) -> PairOperator:
        beta, volumes = self.integrals(nb, kernel, width, dtype)
        K, n = nb.offsets, nb.n
        interior = volumes[K : K + n]
        volumes = extend_interior(nb, interior)
        # w_j Psi_ij = beta_ij / (2 w_i): the stored psi is beta / (2 w_a w_{a+k})
        psi = beta / (2.0 * volumes[None, : n + K] * jnp.stack([volumes[k : k + n + K] for k in range(1, K + 1)]))
        return _weighted(nb, psi, volumes)


WEIGHTS = {
    "sph": KernelGradients(),
    "fv": Voronoi(),
    "fvpm": FiniteVolumeParticles(),
}


def get_weights(name) -> object:
    """A weight family by name (``WEIGHTS``), or a family value itself."""
    if isinstance(name, (KernelGradients, Voronoi, FiniteVolumeParticles)):
        return name
    if hasattr(name, "operator") and hasattr(name, "reach") and hasattr(name, "name"):
        return name
    try:
        return WEIGHTS[name]
    except (KeyError, TypeError):
        raise JaxsphError(f"unknown weights {name!r}; choose one of: {', '.join(WEIGHTS)}") from None
