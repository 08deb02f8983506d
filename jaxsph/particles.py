"""Fixed (Eulerian) particle sets on an interval ``[a, b]``.

Particles never move: the scheme is an SPH *space* discretisation with a fixed neighbourhood.
A set is the sorted positions ``x_1 < ... < x_N`` of the interior particles and their
weights ``w_i > 0`` (quadrature lengths, ``sum_i w_i = b - a``).

* :func:`lattice` puts particle ``i`` at the centre of the ``i``-th of ``N`` equal cells,
  ``x_i = a + (i - 1/2) dx``, ``dx = (b - a) / N``, with ``w_i = dx``.
* :func:`jittered` moves each lattice particle by an independent uniform draw in
  ``[-J, J] * dx`` (seeded), and weights the result by Voronoi lengths.

All construction happens once, on the host, in NumPy float64.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._errors import JaxsphError


@dataclass(frozen=True, eq=False)
class ParticleSet:
    """Interior particles of a 1D domain.

    Attributes:
        x: positions, strictly increasing, inside ``(a, b)``.
        w: quadrature weights (lengths), positive, summing to ``b - a``.
        domain: ``(a, b)``.
        spacing: ``dx`` when the set is the uniform lattice, ``None`` otherwise. On the lattice
            pair distances are taken as exact multiples ``k * dx`` so that the discrete
            kernel-gradient sums are exactly antisymmetric in floating point.
        jitter: the jitter fraction the set was drawn with (0 for the lattice).
    """

    x: np.ndarray
    w: np.ndarray
    domain: tuple[float, float]
    spacing: float | None = None
    jitter: float = 0.0

    @property
    def n(self) -> int:
        return int(self.x.size)

    @property
    def length(self) -> float:
        return float(self.domain[1] - self.domain[0])

    @property
    def mean_spacing(self) -> float:
        """``(b - a) / N``: the ``dx`` in ``l = ratio * dx``."""
        return self.length / self.n


def _check_count(n: int) -> int:
    if isinstance(n, bool) or int(n) != n:
        raise JaxsphError(f"number of particles must be an integer, got {n!r}")
    n = int(n)
    if n < 2:
        raise JaxsphError(f"number of particles must be at least 2, got {n}")
    return n


def _check_domain(domain) -> tuple[float, float]:
    a, b = (float(v) for v in domain)
    if not (np.isfinite(a) and np.isfinite(b) and b > a):
        raise JaxsphError(f"domain must be a finite interval (a, b) with a < b, got {domain!r}")
    return a, b


def voronoi_weights(x: np.ndarray, domain: tuple[float, float]) -> np.ndarray:
    """Voronoi lengths of sorted points in ``[a, b]``.

    Cell ``i`` runs from the midpoint with its left neighbour to the midpoint with its right
    neighbour; the first cell starts at ``a`` and the last ends at ``b``.
    """
    a, b = domain
    mid = 0.5 * (x[1:] + x[:-1])
    edges = np.concatenate([[a], mid, [b]])
    return np.diff(edges)


def check_positions(x, domain) -> np.ndarray:
    """Validate user-given positions: finite, strictly increasing, inside the domain."""
    x = np.asarray(x, dtype=np.float64)
    a, b = _check_domain(domain)
    if x.ndim != 1 or x.size < 2:
        raise JaxsphError("particle positions must be a 1D array of at least 2 values")
    if not np.all(np.isfinite(x)):
        raise JaxsphError("particle positions contain NaN or infinity")
    steps = np.diff(x)
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0))
        raise JaxsphError(
            f"particles must be sorted and distinct: x[{i}] = {x[i]!r} >= x[{i + 1}] = {x[i + 1]!r}"
        )
    if x[0] <= a or x[-1] >= b:
        raise JaxsphError(f"particles must lie strictly inside the domain ({a}, {b})")
    return x


def lattice(n: int, domain=(0.0, 1.0)) -> ParticleSet:
    """Uniform lattice of ``n`` cell-centred particles with weights ``dx``."""
    n = _check_count(n)
    a, b = _check_domain(domain)
    dx = (b - a) / n
    x = a + (np.arange(n) + 0.5) * dx
    return ParticleSet(x=x, w=np.full(n, dx), domain=(a, b), spacing=dx)


def jittered(n: int, domain=(0.0, 1.0), jitter: float = 0.4, seed: int = 0) -> ParticleSet:
    """Lattice particles moved by uniform jitter in ``[-jitter, jitter] * dx``.

    ``jitter`` must lie in ``[0, 0.5)`` so that the particles stay sorted, distinct and inside
    the domain. ``jitter = 0`` returns the lattice itself.
    """
    n = _check_count(n)
    a, b = _check_domain(domain)
    jitter = float(jitter)
    if not np.isfinite(jitter) or jitter < 0:
        raise JaxsphError(f"jitter must be non-negative, got {jitter}")
    if jitter >= 0.5:
        raise JaxsphError(
            f"jitter must be below 0.5 (a fraction of the spacing) so particles stay sorted, got {jitter}"
        )
    if jitter == 0:
        return lattice(n, (a, b))
    dx = (b - a) / n
    rng = np.random.default_rng(seed)
    x = a + (np.arange(n) + 0.5 + rng.uniform(-jitter, jitter, size=n)) * dx
    x = check_positions(x, (a, b))
    return ParticleSet(x=x, w=voronoi_weights(x, (a, b)), domain=(a, b), jitter=jitter)


def from_positions(x, domain) -> ParticleSet:
    """An arbitrary sorted particle set, weighted by Voronoi lengths."""
    domain = _check_domain(domain)
    x = check_positions(x, domain)
    return ParticleSet(x=x, w=voronoi_weights(x, domain), domain=domain)
