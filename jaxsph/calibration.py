"""Calibration: fit parameters of a problem to observations by gradient descent (optax).

A calibration is three lists of values and a rollout:

* **what is fitted** (:class:`Topography` per particle, a parametric :class:`Bump`, the
  :class:`KernelWidth`, an :class:`EffectCoefficient` such as a Manning ``n`` or a rain rate,
  the :class:`InitialDepth`). Each knows its starting value, its admissible box (``Z >= 0``,
  ``l`` within the neighbourhood's capacity, ``n >= 0``), a scale that makes it of order one
  for the optimiser, an optional penalty, and how it enters ``(Params, State)``;
* **what is observed** (:class:`FinalState` -- also the way to fit a steady state, after a run
  long enough to settle --, :class:`Snapshots` at given times, :class:`Gauges`: time series at
  given positions), each a mean-square misfit in the observed quantity's units squared;
* **how the run starts**: the problem's initial state, or a function of the candidate
  parameters (e.g. :func:`lake_at_rest`: the lake at a given level over the candidate bed).

The loss ``J = sum_o weight_o mean((pred_o - obs_o)^2) + sum_f penalty_f`` is evaluated by a
fixed-step rollout (:func:`jaxsph.solver.rollout` with ``dt`` fixed: the step does not change
with the parameters, so the gradient is that of the loss evaluated, and every observation time
is a whole number of steps) and minimised by an optax optimiser on the scaled values
``v = value / scale``; after every update the values are projected back into their boxes.
:func:`calibrate` returns the fitted parameters with a history (loss, gradient norm, values)
per iteration.

:func:`ensemble` is the batched forward run: ``jax.vmap`` of one fixed-step rollout over a
batch of candidate values (the ghost topography follows each member's bed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ._compile import jit
from ._errors import JaxsphError
from ._progress import Progress
from .model import Params, State
from .solver import check_checkpoint, check_dt, rollout

#: the longest rollout a calibration builds (a guard against a tiny ``dt``)
MAX_STEPS = 10**6

# -- what is fitted ----------------------------------------------------------------------------


def _edge_ghosts(problem, z):
    """Ghost topography of a candidate per-particle bed: the scene's bed at the ghosts, moved by
    the candidate's change at the first and last particle (the scene's own bed keeps the
    scene's ghosts exactly)."""
    z_left, z_right = (jnp.asarray(v, problem.model.dtype) for v in problem.model.ghost_topography)
    z0 = problem.params.topography
    return (z_left + (z[0] - z0[0]), z_right + (z[-1] - z0[-1]))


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
        z = problem.params.topography if self.initial is None else self.initial
        return np.broadcast_to(np.asarray(z, np.float64), (problem.model.n,)).copy()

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
        return np.asarray(self.initial, np.float64)

    def bounds(self, problem):
        return np.array([0.0, -np.inf, 1e-3 * problem.dx]), None

    def scales(self, problem, start):
        return np.asarray(self.scale, np.float64)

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
    bridge = model.weights.bridge(model.kernel, w0)
    if bridge is not None:
        lo = 1.001 * w0 * model.largest_gap()[0] / float(bridge)
    return lo, hi


@dataclass(frozen=True)
class KernelWidth:
    """The kernel width ``l`` (metres), kept within :func:`width_range` unless bounds are given."""

    initial: float | None = None
    lower: float | None = None
    upper: float | None = None
    name: str = "kernel_width"

    def start(self, problem):
        return np.asarray(float(problem.params.kernel_width) if self.initial is None else self.initial)

    def bounds(self, problem):
        lo, hi = width_range(problem)
        return (lo if self.lower is None else self.lower), (hi if self.upper is None else self.upper)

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
            return np.full(sum(np.size(v) for v in leaves), float(self.initial))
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
        return np.broadcast_to(np.asarray(h, np.float64), (problem.model.n,)).copy()

    def bounds(self, problem):
        return 0.0, None

    def scales(self, problem, start):
        return self.scale

    def apply(self, values, params: Params, state: State, problem):
        return params, state._replace(h=jnp.asarray(values, problem.model.dtype))

    def penalty(self, values, problem):
        return 0.0


def lake_at_rest(level: float, discharge: float = 0.0) -> Callable:
    """A starting state that follows the candidate bed: ``h = max(level - Z, 0)``, ``q`` given."""

    def initial(params: Params, problem) -> State:
        h = jnp.maximum(level - params.topography, 0.0)
        return State(h, jnp.full_like(h, discharge))

    return initial


# -- what is observed --------------------------------------------------------------------------

QUANTITIES = ("H", "h", "q")


def _quantity(name):
    if name not in QUANTITIES:
        raise JaxsphError(f"unknown observed quantity {name!r}; choose one of: {', '.join(QUANTITIES)}")
    return name


def _pick(quantity, h, q, z):
    return {"H": lambda: h + z, "h": lambda: h, "q": lambda: q}[quantity]()


@dataclass(frozen=True)
class FinalState:
    """The state at ``time`` (the end of the run unless later observations go on):
    ``values[i]`` of ``quantity`` ("H" the free
    surface, "h" the depth, "q" the discharge) at every particle. With a run long enough to
    settle it is the way to fit a steady state."""

    time: float
    values: object
    quantity: str = "H"
    weight: float = 1.0

    @property
    def times(self):
        return np.array([float(self.time)])

    def expected_shape(self, problem, n_times):
        return (problem.model.n,)

    def predict(self, frames, problem, z):
        h, q = frames[0]
        return _pick(_quantity(self.quantity), h, q, z)

    @property
    def observed(self):
        return jnp.asarray(self.values)


@dataclass(frozen=True)
class Snapshots:
    """States at several ``times``: ``values[t, i]`` of ``quantity`` at every particle."""

    times: object
    values: object
    quantity: str = "H"
    weight: float = 1.0

    def expected_shape(self, problem, n_times):
        return (n_times, problem.model.n)

    def predict(self, frames, problem, z):
        return jnp.stack([_pick(_quantity(self.quantity), h, q, z) for h, q in frames])

    @property
    def observed(self):
        return jnp.asarray(self.values)


def gauge_matrix(x_particles, positions) -> np.ndarray:
    """The linear interpolation from particle values to ``positions`` (rows: gauges)."""
    x = np.asarray(x_particles, np.float64)
    positions = np.atleast_1d(np.asarray(positions, np.float64))
    if np.any(positions < x[0]) or np.any(positions > x[-1]):
        raise JaxsphError(f"gauge positions must lie between the first and last particle "
                          f"({x[0]:.6g} to {x[-1]:.6g}), got {positions}")
    j = np.clip(np.searchsorted(x, positions) - 1, 0, len(x) - 2)
    theta = (positions - x[j]) / (x[j + 1] - x[j])
    m = np.zeros((len(positions), len(x)))
    m[np.arange(len(positions)), j] = 1 - theta
    m[np.arange(len(positions)), j + 1] = theta
    return m


@dataclass(frozen=True)
class Gauges:
    """Time series at fixed ``positions`` (linear interpolation between particles): ``values[t, g]``
    of ``quantity`` at ``times[t]`` and ``positions[g]``."""

    positions: object
    times: object
    values: object
    quantity: str = "H"
    weight: float = 1.0

    def expected_shape(self, problem, n_times):
        return (n_times, np.size(self.positions))

    def predict(self, frames, problem, z):
        m = jnp.asarray(gauge_matrix(problem.x, self.positions))
        return jnp.stack([m @ _pick(_quantity(self.quantity), h, q, z) for h, q in frames])

    @property
    def observed(self):
        return jnp.asarray(self.values)


# -- the run -----------------------------------------------------------------------------------


class Iteration(NamedTuple):
    """One optimiser iteration: the loss and gradient norm (of the scaled values) at the values
    it started from."""

    loss: float
    grad_norm: float
    values: dict


@dataclass
class Calibration:
    """What :func:`calibrate` returns: the fitted values (by name), the problem's parameters and
    starting state at those values, and the history of every iteration."""

    values: dict
    params: Params
    state0: State
    history: list
    loss: float
    dt: float
    n_steps: int
    start_loss: float
    loss_fn: Callable = field(repr=False)

    @property
    def losses(self) -> np.ndarray:
        return np.array([it.loss for it in self.history] + [self.loss])


def _observation_steps(observations, dt):
    """The step index of every observation time (they must be whole numbers of steps)."""
    steps = []
    for obs in observations:
        times = np.atleast_1d(np.asarray(obs.times, np.float64))
        if np.any(times <= 0) or not np.all(np.isfinite(times)):
            raise JaxsphError(f"observation times must be positive and finite, got {times}")
        k = np.rint(times / dt)
        if np.any(np.abs(k * dt - times) > 1e-9 * np.maximum(times, dt)):
            raise JaxsphError(f"observation times {times} are not whole numbers of the step dt = "
                              f"{dt:.6g} s; pass a dt that divides them")
        steps.append(k.astype(int))
    return steps


def _check_times(observations) -> np.ndarray:
    """All observation times, each positive and finite."""
    times = np.concatenate([np.atleast_1d(np.asarray(o.times, np.float64)) for o in observations])
    if np.any(~np.isfinite(times)) or np.any(times <= 0):
        raise JaxsphError(f"observation times must be positive and finite, got {times}")
    return times


def fixed_step(problem, observations, cfl: float, initial_state: State, params: Params) -> float:
    """The largest step below ``cfl / max rate`` of the starting state (and the scene's
    ``max_dt``) that divides every observation time: ``dt = T_c / ceil(T_c / dt_cfl)`` with
    ``T_c`` the spacing of the observation times (their greatest common step on a 1e-9 s grid,
    which must be at least 1e-6 of the last time)."""
    times = _check_times(observations)
    ticks = np.rint(times * 1e9).astype(np.int64)
    common = int(np.gcd.reduce(ticks)) * 1e-9
    if common < 1e-6 * times.max() or np.any(np.abs(ticks * 1e-9 - times) > 1e-12 * times):
        raise JaxsphError(f"observation times {np.unique(times)} have no common spacing on a 1e-9 s "
                          "grid that a step could divide; round them or pass dt")
    rate = float(np.max(problem.tendency(initial_state, params).rate))
    dt_cfl = cfl / rate if rate > 0 else np.inf
    if problem.scene.max_dt is not None:
        dt_cfl = min(dt_cfl, float(problem.scene.max_dt))
    if not np.isfinite(dt_cfl):
        raise JaxsphError("the starting state does not move (CFL rate 0) and the scene sets no "
                          "max_dt, so no step follows from the CFL condition: pass dt")
    return common / math.ceil(common / dt_cfl)


class _Layout(NamedTuple):
    fits: tuple
    shapes: tuple  # each fit's value shape (() for a scalar such as the kernel width)
    scales: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


def _layout(problem, fits) -> tuple[_Layout, np.ndarray]:
    """The fits' values concatenated into one vector: starting values, scales and bounds."""
    names = [f.name for f in fits]
    if len(set(names)) != len(names):
        raise JaxsphError(f"each fitted quantity must have its own name, got {names}")
    starts, shapes, scales, lowers, uppers = [], [], [], [], []
    for f in fits:
        value = np.asarray(f.start(problem), np.float64)
        v = np.ravel(value)
        lo, hi = f.bounds(problem)
        shapes.append(value.shape)
        starts.append(v)
        scales.append(np.broadcast_to(np.asarray(f.scales(problem, v), np.float64), v.shape))
        lowers.append(np.broadcast_to(np.asarray(-np.inf if lo is None else lo, np.float64), v.shape))
        uppers.append(np.broadcast_to(np.asarray(np.inf if hi is None else hi, np.float64), v.shape))
    start = np.concatenate(starts)
    lower, upper = np.concatenate(lowers), np.concatenate(uppers)
    outside = (start < lower) | (start > upper)
    if np.any(outside):
        i = int(np.argmax(outside))
        owner = names[int(np.searchsorted(np.cumsum([v.size for v in starts]), i, side="right"))]
        raise JaxsphError(f"{owner}: starting value {start[i]:.6g} is outside its bounds "
                          f"[{lower[i]:.6g}, {upper[i]:.6g}]")
    layout = _Layout(tuple(fits), tuple(shapes), np.concatenate(scales), lower, upper)
    return layout, start


def _split(layout: _Layout, values):
    """The concatenated vector back into one value per fit, in each fit's shape."""
    out, i = [], 0
    for shape in layout.shapes:
        size = int(np.prod(shape))
        out.append(jnp.reshape(values[i : i + size], shape))
        i += size
    return out


def candidate(problem, layout: _Layout, values, initial=None):
    """``(Params, State)`` at the physical ``values`` (the fits' values concatenated)."""
    params, state = problem.params, problem.state0
    parts = _split(layout, values)
    for f, v in zip(layout.fits, parts):
        if not isinstance(f, InitialDepth):
            params, state = f.apply(v, params, state, problem)
    if initial is not None:
        state = initial(params, problem)
    for f, v in zip(layout.fits, parts):
        if isinstance(f, InitialDepth):
            params, state = f.apply(v, params, state, problem)
    return params, state


def make_loss(problem, fits, observations, *, dt: float, initial=None, integrator="euler",
              checkpoint=True):
    """The loss ``J(values)`` of :func:`calibrate` (physical values concatenated), its layout and
    starting values, and the number of steps; pure and differentiable."""
    if not observations:
        raise JaxsphError("calibrate needs at least one observation")
    if dt is None:
        raise JaxsphError("make_loss needs a fixed time step dt (see fixed_step)")
    check_dt(dt)
    layout, start = _layout(problem, fits)
    steps = _observation_steps(observations, dt)
    if max(int(k.max()) for k in steps) > MAX_STEPS:
        raise JaxsphError(f"the observations need more than {MAX_STEPS} steps of dt = {dt:.6g} s; "
                          "pass a longer dt")
    wanted = sorted({int(k) for ks in steps for k in ks})
    n_steps = wanted[-1]
    stride = int(np.gcd.reduce(np.array(wanted)))
    checkpoint = check_checkpoint(checkpoint)
    for obs, ks in zip(observations, steps):
        expected = obs.expected_shape(problem, len(ks))
        if tuple(np.shape(obs.values)) != expected:
            raise JaxsphError(f"{type(obs).__name__} values have shape {np.shape(obs.values)}, "
                              f"expected {expected}")
        if not np.all(np.isfinite(np.asarray(obs.values, np.float64))):
            raise JaxsphError(f"{type(obs).__name__} values contain NaN or infinite values")

    def loss(values):
        params, state = candidate(problem, layout, values, initial)
        out = rollout(problem.model, state, params, n_steps, integrator=integrator, dt=dt,
                      save_every=stride, checkpoint=checkpoint, max_dt=problem.scene.max_dt)
        hist_h, hist_q = out.history
        z = params.topography
        total = 0.0
        for obs, ks in zip(observations, steps):
            frames = [(hist_h[k // stride - 1], hist_q[k // stride - 1]) for k in ks]
            predicted = obs.predict(frames, problem, z)
            misfit = predicted - jnp.reshape(obs.observed, jnp.shape(predicted))
            total = total + obs.weight * jnp.mean(misfit ** 2)
        for f, v in zip(layout.fits, _split(layout, values)):
            total = total + f.penalty(v, problem)
        return total

    return loss, layout, start, n_steps


def calibrate(problem, fit: Sequence, observations: Sequence, *, iterations: int = 100,
              optimizer=None, learning_rate: float = 0.05, dt: float | None = None, cfl: float = 0.5,
              initial: Callable | None = None, integrator: str = "euler", checkpoint=True,
              tol: float = 0.0, progress: bool = True) -> Calibration:
    """Fit ``fit`` (a list of :class:`Topography`, :class:`Bump`, :class:`KernelWidth`,
    :class:`EffectCoefficient`, :class:`InitialDepth`) to ``observations`` (:class:`FinalState`,
    :class:`Snapshots`, :class:`Gauges`) by ``iterations`` optax updates.

    ``optimizer``: any optax gradient transformation (default ``optax.adam(learning_rate)``),
    acting on the values divided by their scales; the values are clipped into their bounds
    after each update. ``dt``: the fixed step (default :func:`fixed_step` at ``cfl`` from the
    starting candidate; observation times must be whole numbers of it). ``initial``: a function
    ``(params, problem) -> State`` giving the start from the candidate parameters (e.g.
    ``lake_at_rest(2.0)``), default the problem's initial state. Stops early once the loss is
    at most ``tol``. ``integrator`` and ``checkpoint`` go to the rollout (``checkpoint``: nested
    levels, see :func:`jaxsph.solver.nested_scan`; each observation interval is one
    checkpointed chunk). The status of each rollout is not raised inside the optimisation; a
    non-finite loss or gradient stops it with a :class:`~jaxsph.JaxsphError`.
    """
    if isinstance(iterations, bool) or int(iterations) != iterations or iterations < 0:
        raise JaxsphError(f"iterations must be a non-negative whole number, got {iterations!r}")
    if not fit:
        raise JaxsphError("calibrate needs at least one quantity to fit")
    if not observations:
        raise JaxsphError("calibrate needs at least one observation")
    layout, start = _layout(problem, fit)
    _check_times(observations)
    if dt is None:
        params0, state0 = candidate(problem, layout, jnp.asarray(start), initial)
        dt = fixed_step(problem, observations, cfl, state0, params0)
    loss, layout, start, n_steps = make_loss(problem, fit, observations, dt=dt, initial=initial,
                                             integrator=integrator, checkpoint=checkpoint)
    scales = jnp.asarray(layout.scales)
    lower, upper = jnp.asarray(layout.lower / layout.scales), jnp.asarray(layout.upper / layout.scales)

    def scaled_loss(v):
        return loss(v * scales)

    import optax  # imported here: importing jaxsph stays light for the command line

    value_and_grad = jit(jax.value_and_grad(scaled_loss))
    optimizer = optax.adam(learning_rate) if optimizer is None else optimizer
    v = jnp.asarray(start) / scales
    opt_state = optimizer.init(v)
    history = []
    bar = Progress(iterations, label="calibrate", enabled=progress, unit="iterations")
    for it in range(int(iterations)):
        value, grad = value_and_grad(v)
        value, gnorm = float(value), float(jnp.linalg.norm(grad))
        if not (math.isfinite(value) and math.isfinite(gnorm)):
            bar.close()
            raise JaxsphError(f"calibration iteration {it}: the loss or its gradient is not finite "
                              f"(loss {value}, |grad| {gnorm}); lower the step (cfl or dt) or "
                              "tighten the bounds")
        history.append(Iteration(value, gnorm, _named(layout, np.asarray(v * scales))))
        bar.update(it + 1, it + 1)
        if value <= tol:
            break
        updates, opt_state = optimizer.update(grad, opt_state, v)
        v = jnp.clip(optax.apply_updates(v, updates), lower, upper)
    bar.close()
    # the loss at the last values from the program already compiled (its gradient is dropped):
    # one more run costs less than compiling the forward loss on its own
    final = float(value_and_grad(v)[0])
    if not math.isfinite(final):
        raise JaxsphError(f"calibration: the loss after the last update is not finite ({final}); "
                          "lower the step (cfl or dt) or tighten the bounds")
    values = np.asarray(v * scales)
    params, state0 = candidate(problem, layout, jnp.asarray(values), initial)
    return Calibration(_named(layout, values), params, state0, history, final, float(dt), n_steps,
                       history[0].loss if history else final, loss)


def _named(layout: _Layout, values) -> dict:
    return {f.name: np.asarray(v) for f, v in zip(layout.fits, _split(layout, values))}


def ensemble(problem, fit: Sequence, batch, n_steps: int, *, dt: float, initial: Callable | None = None,
             integrator: str = "euler", save_every: int = 0):
    """``jax.vmap`` of one fixed-step rollout over a batch of candidate values.

    ``batch``: an array ``(members, size)`` of the fits' physical values concatenated (a member
    per row; e.g. ``[[height, centre, half_width], ...]`` for one :class:`Bump`). Every member
    runs ``n_steps`` steps of the same ``dt`` (a CFL step would differ between members) from its
    own start (``initial(params, problem)``), with its own ghost topography. Returns the batched
    :class:`~jaxsph.solver.Rollout` (leading axis: members).
    """
    layout, _ = _layout(problem, fit)
    size = sum(int(np.prod(shape)) for shape in layout.shapes)
    batch = jnp.asarray(batch, problem.model.dtype)
    batch = batch[:, None] if (size == 1 and batch.ndim == 1) else jnp.atleast_2d(batch)
    if batch.ndim != 2 or batch.shape[1] != size:
        raise JaxsphError(f"each ensemble member needs {size} values (one row per member), "
                          f"got an array of shape {batch.shape}")

    def member(values):
        params, state = candidate(problem, layout, values, initial)
        return rollout(problem.model, state, params, n_steps, integrator=integrator, dt=dt,
                       save_every=save_every, max_dt=problem.scene.max_dt)

    return jit(jax.vmap(member))(batch)
