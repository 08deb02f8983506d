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

from .._errors import JaxsphError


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

    def __post_init__(self):
        domain = _check_domain(self.domain)
        x = check_positions(self.x, domain)
        w = check_weights(self.w, x.size, domain)
        check_coverage(x, domain)
        object.__setattr__(self, "domain", domain)
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "w", w)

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


def check_count(n) -> int:
    """A particle count: an integer (or an integral float) of at least 2."""
    try:
        integral = not isinstance(n, bool) and int(n) == n
    except (TypeError, ValueError, OverflowError):
        integral = False
    if not integral:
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
            f"particles must be sorted and distinct: x[{i}] = {float(x[i])!r} >= "
            f"x[{i + 1}] = {float(x[i + 1])!r}"
        )
    if x[0] <= a or x[-1] >= b:
        raise JaxsphError(f"particles must lie strictly inside the domain ({a}, {b})")
    return x


def check_weights(w, n: int, domain) -> np.ndarray:
    """Validate quadrature weights: one per particle, finite, positive, summing to ``b - a``.

    The sum is checked to ``1e-9 (b - a)``: Voronoi lengths and the lattice's ``dx`` sum to the
    length up to rounding (a few ulps times ``log2 N`` for NumPy's pairwise sum), so anything
    further off is a set of weights for another interval.
    """
    w = np.asarray(w, dtype=np.float64)
    if w.shape != (n,):
        raise JaxsphError(f"particle weights must have one value per particle ({n}), got shape {w.shape}")
    if not np.all(np.isfinite(w)):
        raise JaxsphError("particle weights contain NaN or infinity")
    if np.any(w <= 0):
        i = int(np.argmin(w))
        raise JaxsphError(f"particle weights must be positive (they are lengths), got w[{i}] = {float(w[i])!r}")
    length = domain[1] - domain[0]
    total = float(np.sum(w))
    if abs(total - length) > 1e-9 * length:
        raise JaxsphError(f"particle weights must sum to the domain length {length!r}, got {total!r}")
    return w


def check_coverage(x: np.ndarray, domain) -> None:
    """Refuse a set that leaves an end of its domain uncovered.

    The gap between an end and the nearest particle may be at most the widest of the mean
    spacing ``(b - a) / N`` and the gaps between particles: the lattice leaves ``dx / 2``, a
    jittered set less than ``dx``; a wider gap means the particles were placed for a smaller
    interval (the ghosts mirrored there would then lie far from the boundary).
    """
    a, b = domain
    allowed = max((b - a) / x.size, float(np.max(np.diff(x))))
    for side, gap in (("left", x[0] - a), ("right", b - x[-1])):
        if gap > allowed:
            raise JaxsphError(
                f"particles leave the {side} end of the domain ({a!r}, {b!r}) uncovered: a gap "
                f"of {gap:.6g} to x = {float(x[0] if side == 'left' else x[-1])!r}, more than the "
                f"largest spacing {allowed:.6g}"
            )


def check_seed(seed) -> int:
    """A seed for ``numpy.random.default_rng``: a non-negative integer."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise JaxsphError(f"seed must be a non-negative integer, got {seed!r}")
    return int(seed)


def lattice(n: int, domain=(0.0, 1.0)) -> ParticleSet:
    """Uniform lattice of ``n`` cell-centred particles with weights ``dx``."""
    n = check_count(n)
    a, b = _check_domain(domain)
    dx = (b - a) / n
    x = a + (np.arange(n) + 0.5) * dx
    return ParticleSet(x=x, w=np.full(n, dx), domain=(a, b), spacing=dx)


def jittered(n: int, domain=(0.0, 1.0), jitter: float = 0.4, seed: int = 0) -> ParticleSet:
    """Lattice particles moved by uniform jitter in ``[-jitter, jitter] * dx``.

    ``jitter`` must lie in ``[0, 0.5)`` so that the particles stay sorted, distinct and inside
    the domain. ``jitter = 0`` returns the lattice itself.
    """
    n = check_count(n)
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
    seed = check_seed(seed)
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
