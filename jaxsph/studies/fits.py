"""What a calibration fits, and how a candidate vector of values becomes ``(Params, State)``.

Each fitted quantity (:class:`Topography` per particle, a parametric :class:`Bump`, the
:class:`KernelWidth`, an :class:`EffectCoefficient` such as a Manning ``n`` or a rain rate, the
:class:`InitialDepth`) knows its starting value, its admissible box (``Z >= 0``, ``l`` within
the neighbourhood's capacity, ``n >= 0``), a scale that makes it of order one for the optimiser,
an optional penalty, and how it enters ``(Params, State)``. The run may start from a function of
the candidate parameters, e.g. :func:`lake_at_rest` (the lake at a given level over the
candidate bed).

:func:`make_layout` concatenates the fits' values into one vector (with their scales and
bounds); :func:`candidate` turns such a vector back into parameters and a starting state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import JaxsphError, real_number
from ..model import Params, State


def _edge_ghosts(problem, z):
    """Ghost topography of a candidate per-particle bed: the scene's bed at the ghosts, moved by
    the candidate's change at the first and last particle (the scene's own bed keeps the
    scene's ghosts exactly)."""
    z_left, z_right = (jnp.asarray(v, problem.model.dtype) for v in problem.model.ghost_topography)
    z0 = problem.params.topography
    return (z_left + (z[0] - z0[0]), z_right + (z[-1] - z0[-1]))


def _real_array(values, message: str) -> np.ndarray:
    """``values`` as a float64 array, or one :class:`JaxsphError` saying ``message`` where they
    are complex or not numbers."""
    try:
        array = np.asarray(values)
        if np.iscomplexobj(array) or not np.issubdtype(array.dtype, np.number):
            raise TypeError
        return array.astype(np.float64)
    except (TypeError, ValueError):
        raise JaxsphError(message) from None


def _per_particle(values, problem, what: str) -> np.ndarray:
    """``values`` (one number, or one per interior particle) as a float64 array of ``n`` values;
    one :class:`JaxsphError` for another length, a complex or non-numeric value or NaN."""
    n = problem.model.n
    array = _real_array(values, f"{what} must be real numbers, got {type(values).__name__}")
    if array.ndim > 1 or array.size not in (1, n):
        raise JaxsphError(f"{what} needs one value per particle ({n}), got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise JaxsphError(f"{what} contains NaN or infinite values")
    return np.broadcast_to(array, (n,)).copy()


def _three(values, what: str) -> np.ndarray:
    """``values`` as three finite real numbers (a :class:`Bump`'s height, centre, half-width)."""
    array = _real_array(values, f"{what} must be three real numbers (height, centre, half_width), "
                                f"got {values!r}")
    if array.shape != (3,):
        raise JaxsphError(f"{what} needs three numbers (height, centre, half_width), got shape "
                          f"{array.shape}")
    if not np.all(np.isfinite(array)):
        raise JaxsphError(f"{what} must be finite, got {tuple(array.tolist())}")
    return array


@dataclass(frozen=True)
class Topography:
    """The bed ``Z_i`` at every interior particle (metres), ``Z >= lower``.

    ``smoothness = lam`` adds ``lam * sum_i (Z_{i+1} - Z_i)^2 / (x_{i+1} - x_i)`` (m^2, like the
    misfits) to the loss. At open boundaries the ghosts keep the scene's bed, moved by the
    candidate's change at the first and last particle (walls and periodic ghosts copy their
    source particle anyway).
    """

    initial: object = None  # None: the problem's topography
    lower: float = 0.0
    upper: float | None = None
    smoothness: float = 0.0
    scale: float = 0.01
    name: str = "topography"

    def start(self, problem):
        real_number(self.smoothness, "Topography(smoothness)", at_least=0)
        z = problem.params.topography if self.initial is None else self.initial
        return _per_particle(z, problem, "Topography(initial)")

    def bounds(self, problem):
        if self.lower is not None and self.lower < 0 and not problem.model.scheme.datum_free:
            raise JaxsphError(f"Topography(lower={self.lower}): scheme {problem.model.scheme.name!r} "
                              "needs Z >= 0; use lower >= 0 or a datum-free scheme")
        return self.lower, self.upper

    def scales(self, problem, start):
        return self.scale

    def apply(self, values, params: Params, state: State, problem):
        z = jnp.asarray(values, problem.model.dtype)
        return params._replace(topography=z, ghost_topography=_edge_ghosts(problem, z)), state

    def penalty(self, values, problem):
        if not self.smoothness:
            return 0.0
        dx = jnp.asarray(np.diff(problem.x))
        return self.smoothness * jnp.sum(jnp.diff(values) ** 2 / dx)


def bump_profile(x, height, centre, half_width):
    """``height * max(0, 1 - ((x - centre) / half_width)^2)``: the parabolic bump of the
    ``bump-*`` scenes (``0.2 - 0.05 (x - 10)^2`` is height 0.2, centre 10, half-width 2)."""
    return height * jnp.maximum(0.0, 1.0 - ((x - centre) / half_width) ** 2)


@dataclass(frozen=True)
class Bump:
    """A parametric bed ``Z(x) = base + bump_profile(x, height, centre, half_width)``, fitted
    through its three numbers ``(height, centre, half_width)`` (metres), height and half-width
    kept positive. The ghost particles get the same formula at their positions."""

    initial: tuple = (0.1, 10.0, 1.5)
    base: float = 0.0
    scale: tuple = (0.05, 0.5, 0.5)
    name: str = "bump"

    def start(self, problem):
        return _three(self.initial, "Bump(initial)")

    def bounds(self, problem):
        return np.array([0.0, -np.inf, 1e-3 * problem.dx]), None

    def scales(self, problem, start):
        return _three(self.scale, "Bump(scale)")

    def bed(self, values, x):
        return self.base + bump_profile(jnp.asarray(x), values[0], values[1], values[2])

    def apply(self, values, params: Params, state: State, problem):
        dtype = problem.model.dtype
        z = self.bed(values, problem.x).astype(dtype)
        left, right = problem.model.ghost_positions()
        ghosts = (self.bed(values, left).astype(dtype), self.bed(values, right).astype(dtype))
        return params._replace(topography=z, ghost_topography=ghosts), state

    def penalty(self, values, problem):
        return 0.0


def width_range(problem) -> tuple[float, float]:
    """The kernel widths the problem admits: wide enough to bridge the largest gap between
    particles, and reaching no further than the neighbourhood's capacity (both with a 0.1 %
    margin; the pair reach and bridge of every weight family are proportional to ``l``). Widths
    above the problem's own need a neighbourhood built for them: ``setup(..., max_ratio=...)``."""
    model = problem.model
    w0 = float(problem.params.kernel_width)
    lo, hi = 0.0, np.inf
    reach = model.weights.reach(model.kernel, w0)
    if reach is not None and np.isfinite(model.neighbourhood.radius):
        # never below the problem's own width (a neighbourhood built without max_ratio fits it exactly)
        hi = max(0.999 * w0 * model.neighbourhood.radius / float(reach), w0)
    lo = 1.001 * bridging_width(problem)
    return lo, hi


def bridging_width(problem) -> float:
    """The bridging limit: the kernel width at which the pair weights just fail to reach across
    the largest gap between neighbouring particles (at or below it a run reports
    ``KERNEL_TOO_NARROW``; 0 for a weight family that needs no bridge). The bridge of every
    weight family is proportional to ``l``."""
    model = problem.model
    w0 = float(problem.params.kernel_width)
    bridge = model.weights.bridge(model.kernel, w0)
    return 0.0 if bridge is None else w0 * model.largest_gap()[0] / float(bridge)


@dataclass(frozen=True)
class KernelWidth:
    """The kernel width ``l`` (metres), kept within :func:`width_range` unless bounds are given."""

    initial: float | None = None
    lower: float | None = None
    upper: float | None = None
    name: str = "kernel_width"

    def start(self, problem):
        if self.initial is None:
            return np.asarray(float(problem.params.kernel_width))
        width = real_number(self.initial, "KernelWidth(initial)", above=0)
        limit = bridging_width(problem)
        if not width > limit:
            raise JaxsphError(f"KernelWidth(initial={width:.6g}) is at or below the bridging limit "
                              f"l = {limit:.6g} m (l/dx = {limit / problem.dx:.4g}), where the kernel no "
                              "longer reaches the neighbouring particle: start above it")
        return np.asarray(width)

    def bounds(self, problem):
        lo, hi = width_range(problem)
        lower = lo if self.lower is None else real_number(self.lower, "KernelWidth(lower)")
        upper = hi if self.upper is None else real_number(self.upper, "KernelWidth(upper)")
        return lower, upper

    def scales(self, problem, start):
        return problem.dx  # the mean particle spacing

    def apply(self, values, params: Params, state: State, problem):
        return params._replace(kernel_width=jnp.asarray(values, problem.model.dtype)), state

    def penalty(self, values, problem):
        return 0.0


@dataclass(frozen=True)
class EffectCoefficient:
    """The parameter of the scene's ``index``-th declared effect (a Manning ``n``, a Chezy
    ``C``, a rain rate...), kept ``>= lower`` (for a law whose coefficient must be positive,
    such as Chezy's, at least 1e-6 of its starting value). ``scale`` defaults to the starting
    value."""

    index: int = 0
    initial: float | None = None
    lower: float = 0.0
    scale: float | None = None
    name: str = "effect"

    def _declared(self, problem):
        effects = problem.params.effects
        if not 0 <= self.index < len(effects):
            raise JaxsphError(f"the scene declares {len(effects)} effect(s); there is no effect "
                              f"number {self.index} to fit")
        leaves, tree = jax.tree_util.tree_flatten(effects[self.index])
        return leaves, tree

    def start(self, problem):
        leaves, _ = self._declared(problem)
        if self.initial is not None:
            value = real_number(self.initial, "EffectCoefficient(initial)")
            return np.full(sum(np.size(v) for v in leaves), value)
        return np.concatenate([np.ravel(np.asarray(v, np.float64)) for v in leaves])

    def bounds(self, problem):
        effect = problem.model.effects[self.index] if 0 <= self.index < len(problem.model.effects) else None
        if getattr(effect, "positive", False) and self.lower <= 0:
            # e.g. Chezy: C = 0 would be infinite friction; keep C at least 1e-6 of its start
            return 1e-6 * np.abs(self.start(problem)), None
        return self.lower, None

    def scales(self, problem, start):
        if self.scale is not None:
            return self.scale
        return np.where(start != 0, np.abs(start), 1.0)

    def apply(self, values, params: Params, state: State, problem):
        values = jnp.ravel(values)
        leaves, tree = self._declared(problem)
        out, i = [], 0
        for leaf in leaves:
            size = int(np.size(leaf))
            out.append(jnp.reshape(values[i : i + size], np.shape(leaf)).astype(problem.model.dtype))
            i += size
        effects = list(params.effects)
        effects[self.index] = jax.tree_util.tree_unflatten(tree, out)
        return params._replace(effects=tuple(effects)), state

    def penalty(self, values, problem):
        return 0.0


@dataclass(frozen=True)
class InitialDepth:
    """The initial depth ``h_i(0)`` at every particle (metres, ``>= 0``), replacing the depth of
    the starting state (the discharge is kept)."""

    initial: object = None
    scale: float = 0.01
    name: str = "initial_depth"

    def start(self, problem):
        h = problem.state0.h if self.initial is None else self.initial
        return _per_particle(h, problem, "InitialDepth(initial)")

    def bounds(self, problem):
        return 0.0, None

    def scales(self, problem, start):
        return self.scale

    def apply(self, values, params: Params, state: State, problem):
        return params, state._replace(h=jnp.asarray(values, problem.model.dtype))

    def penalty(self, values, problem):
        return 0.0


@dataclass(frozen=True)
class LakeAtRest:
    """A starting state that follows the candidate bed: ``h = max(level - Z, 0)``, ``q`` given."""

    level: float
    discharge: float = 0.0

    def __call__(self, params: Params, problem) -> State:
        h = jnp.maximum(self.level - params.topography, 0.0)
        return State(h, jnp.full_like(h, self.discharge))


def lake_at_rest(level: float, discharge: float = 0.0) -> LakeAtRest:
    """A starting state that follows the candidate bed: ``h = max(level - Z, 0)``, ``q`` given
    (a :class:`LakeAtRest`; equal levels and discharges give equal values)."""
    return LakeAtRest(level, discharge)


# -- the fits' values as one vector ------------------------------------------------------------


class Layout(NamedTuple):
    """The fitted quantities' values as one vector: the fits, each one's value shape, and per
    entry the scale and the bounds."""

    fits: tuple
    shapes: tuple  # each fit's value shape (() for a scalar such as the kernel width)
    scales: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


def make_layout(problem, fits) -> tuple[Layout, np.ndarray]:
    """The fits' values concatenated into one vector: starting values, scales and bounds."""
    names = [f.name for f in fits]
    if len(set(names)) != len(names):
        raise JaxsphError(f"each fitted quantity must have its own name, got {names}")
    starts, shapes, scales, lowers, uppers = [], [], [], [], []
    for f in fits:
        value = np.asarray(f.start(problem), np.float64)
        v = np.ravel(value)
        kind = type(f).__name__
        if not np.all(np.isfinite(v)):  # each fit refuses a bad `initial`; this is the net under it
            raise JaxsphError(f"{kind} {f.name!r}: the starting value contains NaN or infinite values")
        lo, hi = f.bounds(problem)
        shapes.append(value.shape)
        starts.append(v)
        scale = np.broadcast_to(np.asarray(f.scales(problem, v), np.float64), v.shape)
        if not np.all(np.isfinite(scale) & (scale > 0)):  # the optimiser works on value / scale
            bad = scale[~(np.isfinite(scale) & (scale > 0))][0]
            raise JaxsphError(f"{kind}(scale) of {f.name!r} must be positive and finite (the fit "
                              f"works on value / scale), got {bad:g}")
        scales.append(scale)
        lowers.append(np.broadcast_to(np.asarray(-np.inf if lo is None else lo, np.float64), v.shape))
        uppers.append(np.broadcast_to(np.asarray(np.inf if hi is None else hi, np.float64), v.shape))
    start = np.concatenate(starts)
    lower, upper = np.concatenate(lowers), np.concatenate(uppers)
    if np.any(np.isnan(lower)) or np.any(np.isnan(upper)):
        i = int(np.argmax(np.isnan(lower) | np.isnan(upper)))
        owner = names[int(np.searchsorted(np.cumsum([v.size for v in starts]), i, side="right"))]
        raise JaxsphError(f"{owner}: its bounds (lower, upper) contain NaN")
    outside = (start < lower) | (start > upper)
    if np.any(outside):
        i = int(np.argmax(outside))
        owner = names[int(np.searchsorted(np.cumsum([v.size for v in starts]), i, side="right"))]
        raise JaxsphError(f"{owner}: starting value {start[i]:.6g} is outside its bounds "
                          f"[{lower[i]:.6g}, {upper[i]:.6g}]")
    layout = Layout(tuple(fits), tuple(shapes), np.concatenate(scales), lower, upper)
    return layout, start


def split_values(layout: Layout, values):
    """The concatenated vector back into one value per fit, in each fit's shape."""
    out, i = [], 0
    for shape in layout.shapes:
        size = int(np.prod(shape))
        out.append(jnp.reshape(values[i : i + size], shape))
        i += size
    return out


def candidate(problem, layout: Layout, values, initial=None):
    """``(Params, State)`` at the physical ``values`` (the fits' values concatenated)."""
    params, state = problem.params, problem.state0
    parts = split_values(layout, values)
    for f, v in zip(layout.fits, parts):
        if not isinstance(f, InitialDepth):
            params, state = f.apply(v, params, state, problem)
    if initial is not None:
        state = initial(params, problem)
    for f, v in zip(layout.fits, parts):
        if isinstance(f, InitialDepth):
            params, state = f.apply(v, params, state, problem)
    return params, state


def named_values(layout: Layout, values) -> dict:
    """The concatenated vector as ``{fit name: value}`` (host arrays in each fit's shape)."""
    return {f.name: np.asarray(v) for f, v in zip(layout.fits, split_values(layout, values))}
