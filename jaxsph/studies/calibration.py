"""Calibration: fit parameters of a problem to observations by gradient descent (optax).

A calibration is what is fitted (:mod:`jaxsph.studies.fits`: a bed, a bump, the kernel width,
an effect's coefficient, the initial depth; each with its box, scale and penalty), what is
observed (:mod:`jaxsph.studies.observations`: final states, snapshots, gauges), how the run
starts (the problem's initial state, or a function of the candidate parameters such as
:func:`~jaxsph.studies.fits.lake_at_rest`), and a rollout.

The loss ``J = sum_o weight_o mean((pred_o - obs_o)^2) + sum_f penalty_f`` is evaluated by a
fixed-step rollout (:func:`jaxsph.stepping.rollout` with ``dt`` fixed: the step does not change
with the parameters, so the gradient is that of the loss evaluated, and every observation time
is a whole number of steps) and minimised by an optax optimiser on the scaled values
``v = value / scale``; after every update the values are projected back into their boxes.
:func:`calibrate` returns the fitted parameters with a history (loss, gradient norm, values)
per iteration.

:func:`ensemble` is the batched forward run: every member's ``(Params, State)`` from its row of
candidate values (the ghost topography follows each member's bed), then
:func:`jaxsph.stepping.ensemble_rollout` with a fixed step. Both parts are programs compiled
once per model, fits, start and run options; the candidate values, the problem's state and
parameters, ``dt`` and the fits' array fields are their arguments.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass, field
from functools import partial
from typing import Callable, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .._compile import jit
from .._errors import JaxsphError, JaxsphWarning, real_number
from .._progress import Progress
from .._static import ByIdentity, is_hashable, static, unwrap
from ..model import Model, Params, State
from ..problem import Problem
from ..scenes import Scene
from ..stepping import (as_model_arrays, check_checkpoint, check_dt, ensemble_rollout, is_concrete,
                        rollout)
from ..stepping.integrators import resolve_integrator
from ..stepping.status import CFL_ABOVE_ONE, KERNEL_OVER_CAPACITY, KERNEL_TOO_NARROW
from ..stepping.step import check_cfl
from .fits import (Bump, EffectCoefficient, InitialDepth, KernelWidth, LakeAtRest, Layout, Topography,
                   bridging_width, bump_profile, candidate, lake_at_rest, make_layout, named_values,
                   split_values, width_range)
from .observations import (QUANTITIES, FinalState, Gauges, Snapshots, check_observations, check_times,
                           gauge_matrix, observation_steps)

__all__ = ["MAX_STEPS", "QUANTITIES", "Bump", "Calibration", "EffectCoefficient", "FinalState", "Gauges",
           "InitialDepth", "Iteration", "KernelWidth", "LakeAtRest", "Snapshots", "Topography",
           "bump_profile", "calibrate", "candidate", "ensemble", "fixed_step", "gauge_matrix",
           "lake_at_rest", "make_loss", "width_range"]

#: the longest rollout a calibration builds (a guard against a tiny ``dt``)
MAX_STEPS = 10**6


# -- the run ----------------------------------------------------------------------------------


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


def fixed_step(problem, observations, cfl: float, initial_state: State, params: Params) -> float:
    """The largest step below ``cfl / max rate`` of the starting state (and the scene's
    ``max_dt``) that divides every observation time: ``dt = T_c / ceil(T_c / dt_cfl)`` with
    ``T_c`` the spacing of the observation times (their greatest common step on a 1e-9 s grid,
    which must be at least 1e-6 of the last time)."""
    times = check_times(observations)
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


def make_loss(problem, fits, observations, *, dt: float, initial=None, integrator=None,
              checkpoint=True):
    """The loss ``J(values)`` of :func:`calibrate` (physical values concatenated), its layout and
    starting values, and the number of steps; pure and differentiable. ``integrator``: the
    model order's default when ``None`` (Euler at first order, SSP-RK3 at second)."""
    loss_and_health, layout, start, n_steps = _loss_and_health(
        problem, fits, observations, dt=dt, initial=initial, integrator=integrator,
        checkpoint=checkpoint)

    def loss(values):
        return loss_and_health(values)[0]

    return loss, layout, start, n_steps


def _loss_and_health(problem, fits, observations, *, dt, initial, integrator, checkpoint):
    """:func:`make_loss` with the rollout's health next to the loss: ``values -> (J, (status,
    max_courant))`` (the :class:`~jaxsph.stepping.status.Status` and largest CFL number of the
    run), so that :func:`calibrate` can name what went wrong."""
    integrator = resolve_integrator(integrator, problem.model.order)
    if not observations:
        raise JaxsphError("calibrate needs at least one observation")
    if dt is None:
        raise JaxsphError("make_loss needs a fixed time step dt (see fixed_step)")
    check_dt(dt)
    layout, start = make_layout(problem, fits)
    steps = observation_steps(observations, dt)
    if max(int(k.max()) for k in steps) > MAX_STEPS:
        raise JaxsphError(f"the observations need more than {MAX_STEPS} steps of dt = {dt:.6g} s; "
                          "pass a longer dt")
    wanted = sorted({int(k) for ks in steps for k in ks})
    n_steps = wanted[-1]
    stride = int(np.gcd.reduce(np.array(wanted)))
    checkpoint = check_checkpoint(checkpoint)
    check_observations(problem, observations, steps)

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
        for f, v in zip(layout.fits, split_values(layout, values)):
            total = total + f.penalty(v, problem)
        return total, (out.status, out.max_courant)

    return loss, layout, start, n_steps


def calibrate(problem, fit: Sequence, observations: Sequence, *, iterations: int = 100,
              optimizer=None, learning_rate: float = 0.05, dt: float | None = None, cfl: float = 0.5,
              initial: Callable | None = None, integrator: str | None = None, checkpoint=True,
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
    at most ``tol``. ``integrator`` (default: Euler at first order, SSP-RK3 at second) and
    ``checkpoint`` go to the rollout (``checkpoint``: nested
    levels, see :func:`jaxsph.stepping.nested_scan`; each observation interval is one
    checkpointed chunk).

    Bad input is refused before anything compiles (each fit's start, scale and box; each
    observation's times, gauge positions, weight and values; a ``cfl`` above 1), and a given
    ``dt`` above the CFL limit of the starting candidate (``dt * max rate > 1``) is refused
    with the largest admissible step. Each rollout's status is read after every iteration: a
    kernel width the fit moved below the bridging limit (or past the neighbourhood's capacity)
    stops it with a :class:`~jaxsph.JaxsphError` saying so, a CFL number above 1 warns once
    (:class:`~jaxsph.JaxsphWarning`), and a non-finite loss or gradient stops it, naming the
    run's failure where the status has one.
    """
    if isinstance(iterations, bool) or int(iterations) != iterations or iterations < 0:
        raise JaxsphError(f"iterations must be a non-negative whole number, got {iterations!r}")
    if not fit:
        raise JaxsphError("calibrate needs at least one quantity to fit")
    if not observations:
        raise JaxsphError("calibrate needs at least one observation")
    if optimizer is None:  # the default optax.adam(learning_rate)
        real_number(learning_rate, "learning_rate", above=0)
    real_number(tol, "tol (the loss at which the fit stops)", at_least=0)
    # every input check before anything compiles: the fits (starts, scales, boxes), then the
    # observations (times, positions, weights, values)
    layout, start = make_layout(problem, fit)
    check_times(observations)
    check_observations(problem, observations)
    if dt is None:
        check_cfl(real_number(cfl, "cfl"))  # a CFL number above 1: a step above the CFL limit
    params0, state0 = candidate(problem, layout, jnp.asarray(start), initial)
    given = dt is not None
    if not given:
        dt = fixed_step(problem, observations, cfl, state0, params0)
    loss_and_health, layout, start, n_steps = _loss_and_health(
        problem, fit, observations, dt=dt, initial=initial, integrator=integrator,
        checkpoint=checkpoint)
    if given:  # (the CFL step is below the limit)
        _check_cfl_limit(problem, observations, float(dt), state0, params0)
    scales = jnp.asarray(layout.scales)
    lower, upper = jnp.asarray(layout.lower / layout.scales), jnp.asarray(layout.upper / layout.scales)

    def scaled_loss(v):
        return loss_and_health(v * scales)

    def loss(values):
        return loss_and_health(values)[0]

    import optax  # imported here: importing jaxsph stays light for the command line

    value_and_grad = jit(jax.value_and_grad(scaled_loss, has_aux=True))
    optimizer = optax.adam(learning_rate) if optimizer is None else optimizer
    v = jnp.asarray(start) / scales
    opt_state = optimizer.init(v)
    history = []
    health = _Health(problem, layout, float(dt))
    with Progress(iterations, label="calibrate", enabled=progress, unit="iterations") as bar:
        for it in range(int(iterations)):
            (value, run), grad = value_and_grad(v)
            value, gnorm = float(value), float(jnp.linalg.norm(grad))
            health.check(f"calibration iteration {it}", run, np.asarray(v * scales), value, gnorm)
            history.append(Iteration(value, gnorm, named_values(layout, np.asarray(v * scales))))
            bar.update(it + 1, it + 1)
            if value <= tol:
                break
            updates, opt_state = optimizer.update(grad, opt_state, v)
            v = jnp.clip(optax.apply_updates(v, updates), lower, upper)
    # the loss at the last values from the program already compiled (its gradient is dropped):
    # one more run costs less than compiling the forward loss on its own
    (final, run), _ = value_and_grad(v)
    final = float(final)
    health.check("calibration: after the last update", run, np.asarray(v * scales), final)
    values = np.asarray(v * scales)
    params, state0 = candidate(problem, layout, jnp.asarray(values), initial)
    return Calibration(named_values(layout, values), params, state0, history, final, float(dt), n_steps,
                       history[0].loss if history else final, loss)


def _check_cfl_limit(problem, observations, dt: float, state0: State, params0: Params) -> None:
    """Refuse a fixed ``dt`` above the CFL limit of the starting candidate, ``dt * max rate >
    1`` (beyond rounding): the rollout's status would only note it (``CFL_ABOVE_ONE`` is not
    fatal) and the fit would run on a step without the positivity guarantee."""
    rate = float(np.max(problem.tendency(state0, params0).rate))
    courant = dt * rate
    if not courant > 1 + 16 * float(np.finfo(problem.model.dtype).eps):
        return
    try:  # the largest admissible step that also divides the observation times
        dividing = f" ({fixed_step(problem, observations, 1.0, state0, params0):.6g} s divides the " \
                   "observation times)"
    except JaxsphError:
        dividing = ""
    raise JaxsphError(f"the fixed step dt = {dt:.6g} s is above the CFL limit of the starting state "
                      f"(CFL number dt * max rate = {courant:.4g} > 1): the largest admissible dt is "
                      f"{1.0 / rate:.6g} s{dividing}; pass a shorter dt or leave dt out (a CFL step)")


class _Health:
    """What :func:`calibrate` checks after each run of the loss: a kernel width the fit walked out
    of the model's range (an error naming it), a CFL number above 1 (a warning, once), and a
    loss or gradient that is not finite (an error naming the run's failure where it has one)."""

    def __init__(self, problem, layout: Layout, dt: float):
        self.problem, self.layout, self.dt = problem, layout, dt
        self.warned = False

    def _width(self, values) -> str:
        """`` l = ...`` of a fitted kernel width at ``values`` (empty if the width is not fitted)."""
        widths = [float(v) for f, v in zip(self.layout.fits, split_values(self.layout, values))
                  if isinstance(f, KernelWidth)]
        return f" l = {widths[0]:.6g} m" if widths else ""

    def check(self, where: str, run, values, loss: float, gnorm: float = 0.0) -> None:
        status, top = run
        flags = int(status.flags)
        if flags & KERNEL_TOO_NARROW:
            limit = bridging_width(self.problem)
            raise JaxsphError(f"{where}: the fit moved the kernel width{self._width(values)} to or "
                              f"below the bridging limit l = {limit:.6g} m (l/dx = "
                              f"{limit / self.problem.dx:.4g}), where the kernel no longer reaches "
                              "the neighbouring particle: keep KernelWidth(lower) above it (the "
                              "default box does)")
        if flags & KERNEL_OVER_CAPACITY:
            raise JaxsphError(f"{where}: the fit moved the kernel width{self._width(values)} past "
                              "the neighbourhood's capacity: lower KernelWidth(upper) (the default "
                              "box stays inside) or rebuild the problem with a larger max_ratio")
        if flags & CFL_ABOVE_ONE and not self.warned:
            self.warned = True
            top = float(top)
            warnings.warn(f"{where}: the fixed step dt = {self.dt:.6g} s is above the CFL limit at "
                          f"these values (CFL number up to {top:.4g}; steps up to "
                          f"{self.dt / top:.6g} s are admissible), so the depth may turn negative; "
                          "pass a shorter dt or tighten the bounds", JaxsphWarning, stacklevel=3)
        if math.isfinite(loss) and math.isfinite(gnorm):
            return
        what = f"the loss or its gradient is not finite (loss {loss}, |grad| {gnorm})"
        if not status.ok:
            raise JaxsphError(f"{where}: {what}: the run failed: {status.describe()}")
        raise JaxsphError(f"{where}: {what}; lower the step (cfl or dt) or tighten the bounds")


def ensemble(problem, fit: Sequence, batch, n_steps: int, *, dt: float, initial: Callable | None = None,
             integrator: str | None = None, save_every: int = 0):
    """One fixed-step rollout per row of a batch of candidate values, all members in one program
    (``integrator``: the model order's default when ``None``).

    ``batch``: an array ``(members, size)`` of the fits' physical values concatenated (a member
    per row; e.g. ``[[height, centre, half_width], ...]`` for one :class:`Bump`). Every member
    runs ``n_steps`` steps of the same ``dt`` (a CFL step would differ between members) from its
    own start (``initial(params, problem)``), with its own ghost topography. Returns the batched
    :class:`~jaxsph.stepping.Rollout` (leading axis: members).
    """
    if dt is None:
        raise JaxsphError("ensemble needs a fixed time step dt (see fixed_step)")
    if is_concrete(dt):  # a traced dt (jax.grad with respect to the step) is checked by its caller
        check_dt(dt)
    layout, _ = make_layout(problem, fit)
    size = sum(int(np.prod(shape)) for shape in layout.shapes)
    model = problem.model
    batch = jnp.asarray(batch, model.dtype)
    batch = batch[:, None] if (size == 1 and batch.ndim == 1) else jnp.atleast_2d(batch)
    if batch.ndim != 2 or batch.shape[1] != size:
        raise JaxsphError(f"each ensemble member needs {size} values (one row per member), "
                          f"got an array of shape {batch.shape}")
    keys, arrays = zip(*(_static_fit(f) for f in layout.fits))
    state0, params = as_model_arrays(model, (problem.state0, problem.params))
    params, states = _candidates(_ProblemKey(model, static(problem.scene), problem.ratio), keys,
                                 layout.shapes, static(initial), arrays, state0, params, batch)
    integrator = resolve_integrator(integrator, model.order)
    return ensemble_rollout(model, states, params, n_steps, integrator=integrator, dt=dt,
                            save_every=save_every, max_dt=problem.scene.max_dt)


# -- compiled programs keyed on values ---------------------------------------------------------


def _static_fit(fit):
    """``(key, arrays)``: a fit as a static argument and the arrays it holds. In a dataclass fit,
    each field holding numbers that are not hashable (an array, a list) moves to ``arrays``
    (passed traced) and is ``None`` in the key; the other fields stay in the key."""
    arrays = {}
    if dataclasses.is_dataclass(fit) and not isinstance(fit, type):
        for f in dataclasses.fields(fit):
            value = getattr(fit, f.name)
            if not f.init or is_hashable(value):
                continue
            try:
                numbers = np.asarray(value)
            except (TypeError, ValueError):
                continue
            if numbers.dtype.kind in "biuf":
                arrays[f.name] = numbers
        if arrays:
            fit = dataclasses.replace(fit, **dict.fromkeys(arrays))
    return static(fit), arrays


def _traced_fit(key, arrays):
    """The fit of :func:`_static_fit` with its arrays (traced) back in place."""
    fit = unwrap(key)
    return dataclasses.replace(fit, **arrays) if arrays else fit


class _ProblemKey(NamedTuple):
    """What of a problem is static in a compiled program: its model, scene and kernel ratio (the
    initial state and the parameters are arguments)."""

    model: Model
    scene: Scene | ByIdentity
    ratio: float

    def with_arrays(self, state0: State, params: Params) -> Problem:
        return Problem(unwrap(self.scene), self.model, state0, params, self.ratio)


@partial(jit, static_argnames=("problem", "fits", "shapes", "initial"))
def _candidates(problem, fits, shapes, initial, arrays, state0, params, batch):
    """:func:`candidate` of every row of ``batch`` (``vmap``): the members' ``(Params, State)``,
    every leaf with the member axis first."""
    full = problem.with_arrays(state0, params)
    layout = Layout(tuple(_traced_fit(k, a) for k, a in zip(fits, arrays)), shapes, None, None, None)
    start = unwrap(initial)
    return jax.vmap(lambda values: candidate(full, layout, values, start))(batch)
