"""Second order in space: limited linear reconstruction to the pair midpoints (MUSCL type).

A first-order scheme evaluates the two-point flux of pair ``(i, j)`` on the particle states
``U_i, U_j``. :class:`Muscl` evaluates it on states reconstructed at the pair's midpoint::

    U_i,ij = U_i + sigma_i (x_j - x_i) / 2,     U_j,ij = U_j + sigma_j (x_i - x_j) / 2

with one limited slope ``sigma_i`` per particle (not per pair: the per-particle correction terms
of the schemes then telescope, and even powers of ``x_j - x_i`` cancel on the lattice, which is
what second order needs; see :mod:`jaxsph.schemes`). The reconstructed variables are the depth
``h``, the free surface ``H = h + Z`` and the velocity ``u``; the bed follows as
``Z_ij = H_ij - h_ij`` (Audusse et al. 2004, section 4). The slope of each comes from the two
one-sided differences to the nearest particles,
``D-_i = (U_i - U_{i-1}) / (x_i - x_{i-1})`` and ``D+_i = (U_{i+1} - U_i) / (x_{i+1} - x_i)``:

* :class:`Minmod`: ``minmod(a, b) = sign(a) min(|a|, |b|)`` if ``a b > 0``, else 0;
* :class:`VanAlbada`: ``a b (a + b) / (a^2 + b^2)`` if ``a b > 0``, else 0 (smooth in ``a, b``;
  van Albada, van Leer and Roberts 1982).

Both give exactly 0 where one difference is exactly 0, so a lake at rest (``H`` constant, ``u``
zero) reconstructs to itself bit for bit, wet/dry included: a wet particle beside an emerged
bank has one zero difference of ``H``, and a dry particle is a minimum of ``h``. The depth's slope
is then clipped so that the reconstruction at the farthest pair midpoint on either side stays
non-negative (``|sigma_h| r <= h_i``, ``r`` half the distance to the ``K``-th neighbour).

Ghost particles take the slopes their boundary condition implies
(:attr:`jaxsph.space.boundaries.Wall.slope_parity` etc.): a wall mirrors them (``h``, ``H`` even, so
their slopes change sign; ``u`` odd, so its slope is kept), periodic ends copy them, and open
boundaries (transmissive, inflow, outflow), whose ghost states are imposed rather than a smooth
continuation, give zero slopes: first order in the ghost layer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .._defaults import DEFAULT_LIMITER
from .._errors import JaxsphError
from .neighbours import take


def _where_positive(mask, fn, a, b):
    """``fn(a, b)`` where ``mask``, else 0, with finite derivatives on both branches."""
    safe_a = jnp.where(mask, a, 1.0)
    safe_b = jnp.where(mask, b, 1.0)
    return jnp.where(mask, fn(safe_a, safe_b), 0.0)


@dataclass(frozen=True)
class Minmod:
    """``sign(a) min(|a|, |b|)`` for differences of one sign, else 0: the most dissipative TVD
    limiter."""

    name = "minmod"

    def __call__(self, a, b):
        return _where_positive(a * b > 0, lambda a, b: jnp.where(jnp.abs(a) < jnp.abs(b), a, b), a, b)


@dataclass(frozen=True)
class VanAlbada:
    """``a b (a + b) / (a^2 + b^2)`` for differences of one sign, else 0: smooth where the data
    are, so less clipping of smooth extrema' neighbours than minmod."""

    name = "vanalbada"

    def __call__(self, a, b):
        return _where_positive(a * b > 0, lambda a, b: a * b * (a + b) / (a * a + b * b), a, b)


LIMITERS = {"minmod": Minmod(), "vanalbada": VanAlbada()}


def get_limiter(limiter):
    if isinstance(limiter, (Minmod, VanAlbada)):
        return limiter
    try:
        return LIMITERS[limiter]
    except (KeyError, TypeError):
        raise JaxsphError(f"unknown limiter {limiter!r}; choose one of: {', '.join(LIMITERS)}") from None


class Geometry(NamedTuple):
    """Host-side geometry a reconstruction needs, over the extended set (ghosts included).

    ``half``: ``(x_{a+k} - x_a) / 2`` per stencil row (the distance to the pair midpoint);
    ``gap_left``, ``gap_right``: distance to the nearest particle on each side (interior only
    matters); ``reach_left``, ``reach_right``: the largest ``half`` on each side, for the
    positivity clip; ``left_parity``/``right_parity``: ``(even, odd)`` slope factors of the ghost
    layers and ``left_source``/``right_source`` the interior particle each ghost copies."""

    half: np.ndarray
    gap_left: np.ndarray
    gap_right: np.ndarray
    reach_left: np.ndarray
    reach_right: np.ndarray
    left_parity: tuple
    right_parity: tuple
    left_source: np.ndarray
    right_source: np.ndarray


def geometry(nb, left, right) -> Geometry:
    """:class:`Geometry` of a neighbourhood with boundary conditions ``left`` and ``right``."""
    x = np.asarray(nb.x, dtype=np.float64)
    gaps = np.diff(x)
    big = np.inf
    gap_left = np.concatenate([[big], gaps])
    gap_right = np.concatenate([gaps, [big]])
    half = 0.5 * np.asarray(nb.distance, dtype=np.float64)
    m = x.size
    reach_left = np.zeros(m)
    reach_right = np.zeros(m)
    for k in range(1, nb.offsets + 1):
        row = half[k - 1]
        reach_right[: row.size] = np.maximum(reach_right[: row.size], row)
        reach_left[k : k + row.size] = np.maximum(reach_left[k : k + row.size], row[: m - k])
    return Geometry(half, gap_left, gap_right, reach_left, reach_right,
                    left.slope_parity, right.slope_parity,
                    np.asarray(nb.left_source), np.asarray(nb.right_source))


class Slopes(NamedTuple):
    """Limited slopes of ``h``, ``H`` and ``u`` over the extended set."""

    h: jnp.ndarray
    H: jnp.ndarray
    u: jnp.ndarray


class Midpoint(NamedTuple):
    """Reconstructed depth, free surface and velocity of one side of a pair at its midpoint."""

    h: jnp.ndarray
    H: jnp.ndarray
    u: jnp.ndarray


class PairStates(NamedTuple):
    """The reconstructed states at the midpoint of pair ``(a, a + k)``: ``left`` of particle
    ``a`` and ``right`` of particle ``a + k``."""

    left: object
    right: object


@dataclass(frozen=True)
class FirstOrder:
    """No reconstruction: the fluxes see the particle states (the schemes' first order)."""

    limiter = None
    order = 1
    name = "first order"

    def pair_states(self, f, geom: Geometry):
        return None


@dataclass(frozen=True)
class Muscl:
    """Limited linear reconstruction to the pair midpoints (see the module docstring)."""

    limiter: object = Minmod()
    order = 2

    @property
    def name(self) -> str:
        return f"second order ({self.limiter.name})"

    def slopes(self, f, geom: Geometry) -> Slopes:
        """Limited slopes at the interior particles, ghosts from the boundary conditions."""
        K = geom.left_source.size
        n = f.h.size - 2 * K
        gap_l = jnp.asarray(geom.gap_left[K : K + n], f.h.dtype)
        gap_r = jnp.asarray(geom.gap_right[K : K + n], f.h.dtype)

        def interior(v):
            back = (v[K : K + n] - v[K - 1 : K - 1 + n]) / gap_l
            ahead = (v[K + 1 : K + 1 + n] - v[K : K + n]) / gap_r
            return self.limiter(back, ahead)

        s_h, s_big_h, s_u = interior(f.h), interior(f.H), interior(f.u)
        h_i = f.h[K : K + n]
        reach_l = jnp.asarray(geom.reach_left[K : K + n], f.h.dtype)
        reach_r = jnp.asarray(geom.reach_right[K : K + n], f.h.dtype)
        s_h = jnp.clip(s_h, -h_i / reach_r, h_i / reach_l)

        def extend(s, parity_index):
            left = geom.left_parity[parity_index] * take(s, geom.left_source)
            right = geom.right_parity[parity_index] * take(s, geom.right_source)
            return jnp.concatenate([left, s, right])

        return Slopes(extend(s_h, 0), extend(s_big_h, 0), extend(s_u, 1))

    def pair_states(self, f, geom: Geometry):
        """Per stencil row, the :class:`PairStates` at the pair midpoints, each side a
        :class:`Midpoint` of reconstructed ``h, H, u`` (the schemes turn them into their fields:
        :func:`jaxsph.schemes._pairs.pair_fields`)."""
        s = self.slopes(f, geom)
        K = geom.left_source.size
        m = f.h.size - K
        rows = []
        for k in range(1, K + 1):
            d = jnp.asarray(geom.half[k - 1], f.h.dtype)

            def at(sign, lo):
                sl = slice(lo, lo + m)
                return Midpoint(f.h[sl] + sign * s.h[sl] * d, f.H[sl] + sign * s.H[sl] * d,
                                f.u[sl] + sign * s.u[sl] * d)

            rows.append(PairStates(at(1.0, 0), at(-1.0, k)))
        return rows


def get_reconstruction(order=1, limiter=DEFAULT_LIMITER):
    """The reconstruction of spatial order ``order`` (1 or 2) with ``limiter`` (order 2)."""
    if isinstance(order, (FirstOrder, Muscl)):
        return order
    if order in (1, "1"):
        return FirstOrder()
    if order in (2, "2"):
        return Muscl(get_limiter(limiter))
    raise JaxsphError(f"unknown order {order!r}; choose 1 (first order) or 2 (limited MUSCL reconstruction)")
