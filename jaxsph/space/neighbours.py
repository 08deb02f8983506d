"""Fixed particle neighbourhoods as offset stencils.

Sorted particles in 1D have contiguous neighbourhoods: every pair within the support radius
is ``(a, a + k)`` for an offset ``1 <= k <= K``. The neighbourhood is therefore stored as ``K``
rows of pair data, row ``k`` holding the pairs ``(a, a + k)``. Each pair's flux is computed
once and each particle collects its contributions by slicing the rows, as the left partner of
``(p, p + k)`` and as the right partner of ``(p - k, p)``: no gather and no scatter, on the
lattice and on jittered sets alike.

Particle indexing over the *extended* set (``K`` ghosts, ``N`` interior, ``K`` ghosts):
interior particle ``p`` is extended index ``K + p``; row ``k`` holds the ``N + K`` pairs
``(a, a + k)``, ``a = 0 .. N + K - 1``, which include every pair touching an interior particle.

The offset capacity ``K`` is fixed once, on the host, for the largest support radius that will
be used; :func:`check_capacity` refuses a kernel that reaches further.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._errors import JaxsphError
from .boundaries import Periodic, check_pair
from .particles import ParticleSet


@dataclass(frozen=True, eq=False)
class Neighbourhood:
    """Ghost layout and offset-stencil pair geometry (host NumPy arrays).

    Attributes:
        n: number of interior particles ``N``.
        offsets: ``K``, the number of stencil rows, also the ghost count per side.
        radius: the support radius the stencil was built for (its capacity).
        x: extended positions, shape ``(N + 2K,)``.
        w: extended weights (a ghost carries its source's weight), shape ``(N + 2K,)``.
        distance: ``distance[k - 1, a] = x[a + k] - x[a]``, shape ``(K, N + K)``; on the
            lattice exactly ``k * dx``.
        left_source, right_source: interior index each ghost mirrors or copies.
    """

    n: int
    offsets: int
    radius: float
    x: np.ndarray
    w: np.ndarray
    distance: np.ndarray
    left_source: np.ndarray
    right_source: np.ndarray

    @property
    def left_ghost_x(self) -> np.ndarray:
        return self.x[: self.offsets]

    @property
    def right_ghost_x(self) -> np.ndarray:
        return self.x[self.offsets + self.n :]


def _ghost_candidates(particles: ParticleSet, left, right, count: int):
    """Ghost positions and sources, nearest first, ``count`` on each side."""
    x, (a, b), n = particles.x, particles.domain, particles.n
    m = np.arange(count)
    if isinstance(left, Periodic):
        src_l = (n - 1 - m) % n
        x_l = x[src_l] - (b - a) * (1 + m // n)
        src_r = m % n
        x_r = x[src_r] + (b - a) * (1 + m // n)
    else:
        if count > n:
            raise JaxsphError(
                f"too few particles ({n}) for the kernel support: the mirror ghost layer "
                f"needs {count} per side; use more particles or a smaller kernel width"
            )
        src_l = m
        x_l = 2 * a - x[src_l]
        src_r = n - 1 - m
        x_r = 2 * b - x[src_r]
    return x_l, src_l, x_r, src_r


def _max_offset(x_ext: np.ndarray, first: int, n: int, radius: float) -> int:
    """Largest index offset between an interior particle and a neighbour closer than radius."""
    xi = x_ext[first : first + n]
    above = np.searchsorted(x_ext, xi + radius, side="left") - 1 - np.arange(first, first + n)
    below = np.arange(first, first + n) - np.searchsorted(x_ext, xi - radius, side="right")
    return int(max(above.max(), below.max()))


def build(particles: ParticleSet, left, right, radius: float | None = None,
          offsets: int | None = None) -> Neighbourhood:
    """Build the ghost layout and the offset stencil.

    Give either ``radius`` (the largest kernel support ``kappa * l_max`` that will be used;
    ``K`` is then the largest offset of a pair closer than it) or ``offsets`` (a fixed ``K``,
    e.g. 1 for nearest-neighbour finite volumes).
    """
    check_pair(left, right)
    n = particles.n
    if offsets is None:
        if not (radius is not None and np.isfinite(radius) and radius > 0):
            raise JaxsphError(f"support radius must be positive and finite, got {radius}")
        # Generous candidate layer, then trim to the offset capacity actually needed.
        guess = int(np.ceil(radius / np.min(np.diff(particles.x)))) + 2
        if not isinstance(left, Periodic):
            guess = min(guess, n)
        x_l, _, x_r, _ = _ghost_candidates(particles, left, right, guess)
        x_ext = np.concatenate([x_l[::-1], particles.x, x_r])
        k = _max_offset(x_ext, guess, n, radius)
        if k >= guess and not isinstance(left, Periodic):
            raise JaxsphError(
                f"too few particles ({n}) for the kernel support radius {radius:.4g}: the "
                "neighbourhood reaches past the mirrored ghost layer"
            )
        if k < 1:
            raise JaxsphError(
                f"kernel support radius {radius:.4g} is shorter than the particle spacing: "
                "no particle has a neighbour; increase the kernel width"
            )
        offsets = k
    else:
        radius = float("nan")
    offsets = int(offsets)
    x_l, src_l, x_r, src_r = _ghost_candidates(particles, left, right, offsets)
    x_ext = np.concatenate([x_l[::-1], particles.x, x_r])
    w_ext = np.concatenate([particles.w[src_l][::-1], particles.w, particles.w[src_r]])
    a = np.arange(n + offsets)
    if particles.spacing is not None:
        distance = np.stack([np.full(n + offsets, k * particles.spacing) for k in range(1, offsets + 1)])
    else:
        distance = np.stack([x_ext[a + k] - x_ext[a] for k in range(1, offsets + 1)])
    if np.any(distance <= 0):
        raise JaxsphError("particles (with their ghosts) must be sorted and distinct")
    return Neighbourhood(
        n=n,
        offsets=offsets,
        radius=float(radius),
        x=x_ext,
        w=w_ext,
        distance=distance,
        left_source=src_l[::-1].copy(),
        right_source=src_r.copy(),
    )


def check_capacity(neighbourhood: Neighbourhood, support: float) -> None:
    """Refuse a kernel support wider than the neighbourhood was built for."""
    cap = neighbourhood.radius
    if np.isnan(cap):
        return
    if not np.isfinite(support) or support <= 0:
        raise JaxsphError(f"kernel support must be positive and finite, got {support}")
    # 1e-6: room for a width that went through float32 (l = ratio * dx rounded), far below any
    # real overflow (the next stencil row is a whole particle spacing away)
    if support > cap * (1 + 1e-6):
        raise JaxsphError(
            f"kernel support {support:.6g} is wider than the neighbourhood capacity {cap:.6g}; "
            "rebuild the problem with a larger max_ratio (or max kernel width)"
        )


def take(values, index: np.ndarray):
    """``values[index]`` for a fixed NumPy ``index`` (the ghosts' source particles): a slice, or
    a reversed slice for a mirror, where the indices run in steps of +1 or -1, else a gather.
    A slice and its transpose (a pad) fuse with their neighbours; a gather's transpose is a
    scatter-add, a kernel of its own in every backward step."""
    index = np.asarray(index)
    steps = set(np.diff(index).tolist())
    runs = index.size > 0 and steps in (set(), {1}, {-1})
    if runs and 0 <= index.min() and index.max() < values.shape[0]:
        run = values[int(index.min()) : int(index.max()) + 1]
        return run[::-1] if steps == {-1} else run
    return values[index]
