"""Forward-only runs: ``lax.while_loop`` drivers to a final time or to a steady state.

:func:`integrate` runs in chunks of steps so that the host can show progress; chunks only split
the loop, so the result does not depend on the chunk size. It stops at the first step that sets a
fatal status flag (:mod:`jaxsph.stepping.status`) and raises one :class:`~jaxsph.JaxsphError`
naming the cause, the step and the time. :func:`track_depth` runs to a final time keeping the
smallest depth met, for stability checks; it does not raise.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._compile import jit
from .._errors import JaxsphError
from .._progress import Progress
from ..model import Model, Params, State
from . import status as st
from .integrators import get_integrator
from .rollout import initial_status
from .step import as_model_arrays, cfl_attempt, check_cfl, check_dt, check_max_dt, keep_if, step


class Tracked(NamedTuple):
    """Outcome of :func:`track_depth`: final state and time, step count, the smallest depth
    met after any step (a positivity check that does not depend on where frames are saved),
    the run's :class:`~jaxsph.stepping.status.Status` (the loop stops at a fatal flag), and the number
    of rejected attempts (:func:`cfl_attempt`)."""

    state: State
    t: jnp.ndarray
    steps: jnp.ndarray
    min_depth: jnp.ndarray
    status: st.Status
    rejected: jnp.ndarray = 0
    shrink: jnp.ndarray = 1.0


def track_depth(model: Model, state: State, params: Params, t_final, *, integrator="euler",
                cfl=0.9, max_dt=None) -> Tracked:
    """CFL-stepped run to ``t_final`` (one ``lax.while_loop``, jitted) keeping ``min_i h_i`` over
    every step; for stability studies. The last step is shortened to land on ``t_final``; steps
    whose later stages break the CFL condition are retried (:func:`cfl_attempt`). It does not
    raise when the run fails: see ``Tracked.status``."""
    check_cfl(cfl)
    check_max_dt(max_dt)
    state, params = as_model_arrays(model, (state, params))
    dtype = model.dtype
    return _track(model, get_integrator(integrator), state, params, jnp.asarray(t_final, dtype),
                  jnp.asarray(cfl, dtype), jnp.asarray(np.inf if max_dt is None else max_dt, dtype))


@partial(jit, static_argnames=("model", "method"))
def _track(model, method, state0, params, t_stop, cfl, max_dt) -> Tracked:
    """The loop of :func:`track_depth`, compiled once per model and integrator (the CFL number
    and ``max_dt``, ``inf`` for no cap, are arguments)."""
    frozen = model.freeze(params)

    def body(c: Tracked):
        a = cfl_attempt(model, frozen, c.state, c.t, c.shrink, integrator=method, cfl=cfl,
                        t_stop=t_stop, max_dt=max_dt)
        out, ok = a.out, a.accepted
        return Tracked(keep_if(ok, out.state, c.state), jnp.where(ok, out.t, c.t),
                       c.steps + ok, jnp.where(ok, jnp.minimum(c.min_depth, jnp.min(out.state.h)), c.min_depth),
                       st.merge(c.status, jnp.where(ok, out.flags, 0), c.t, c.steps + 1),
                       c.rejected + (~ok), a.shrink)

    t0 = jnp.asarray(0.0, model.dtype)
    start = Tracked(state0, t0, jnp.asarray(0), jnp.min(state0.h),
                    initial_status(model, state0, params, t0), jnp.asarray(0),
                    jnp.asarray(1.0, model.dtype))
    return jax.lax.while_loop(lambda c: (c.t < t_stop) & (c.status.flags & st.FATAL == 0), body, start)


class _Loop(NamedTuple):
    state: State
    t: jnp.ndarray
    steps: jnp.ndarray
    residual: jnp.ndarray
    status: st.Status
    rejected: jnp.ndarray  # attempts rejected by cfl_attempt
    shrink: jnp.ndarray


@partial(jit, static_argnames=("model", "integrator", "fixed_dt"))
def _advance(model, integrator, fixed_dt, params, loop, t_stop, tol, max_steps, cfl, dt, max_dt):
    """While-loop over steps until ``t_stop``, ``residual <= tol``, ``max_steps`` more steps or
    a fatal status flag. CFL steps go through :func:`cfl_attempt` (a rejected attempt is not a
    step and leaves the state as it was)."""
    frozen = model.freeze(params)
    start = loop.steps

    def cond(c: _Loop):
        healthy = (c.status.flags & st.FATAL) == 0
        return (c.t < t_stop) & (c.residual > tol) & (c.steps - start < max_steps) & healthy

    def body(c: _Loop):
        if fixed_dt:
            out = step(model, frozen, c.state, c.t, integrator=integrator, dt=dt, t_stop=t_stop)
            ok, shrink = jnp.asarray(True), c.shrink
        else:
            a = cfl_attempt(model, frozen, c.state, c.t, c.shrink, integrator=integrator, cfl=cfl,
                            t_stop=t_stop, max_dt=max_dt)
            out, ok, shrink = a.out, a.accepted, a.shrink
        return _Loop(keep_if(ok, out.state, c.state), jnp.where(ok, out.t, c.t), c.steps + ok,
                     out.residual, st.merge(c.status, jnp.where(ok, out.flags, 0), c.t, c.steps + 1),
                     c.rejected + (~ok), shrink)

    return jax.lax.while_loop(cond, body, loop)


@dataclass
class Integration:
    """Outcome of :func:`integrate`."""

    state: State
    t: float
    steps: int
    residual: float
    converged: bool | None  # None when no steady tolerance was asked for
    times: np.ndarray
    frames: list  # list of State (NumPy), one per saved time
    wall_time: float
    status: st.Status | None = None  # non-fatal flags (CFL above 1 with a fixed dt) may be set
    rejected: int = 0  # CFL attempts rejected because a later stage broke the CFL condition


def _raise_for(loop: _Loop, fixed_dt: bool) -> None:
    """One :class:`JaxsphError` for a fatal status, naming the cause, the step and the time."""
    status = loop.status
    if status.ok:
        return
    flags = int(status.first)
    where = f"in step {int(status.step)} (from t = {float(status.time):.6g})"
    if int(status.step) == 0:
        where = "in the initial data"
    if flags & st.NON_FINITE:
        cause = ("the fixed time step may be too long" if fixed_dt
                 else "the step obeyed the CFL condition, so the scheme itself broke down here")
        raise JaxsphError(f"the solution became non-finite {where}: {cause}")
    if flags & st.NEGATIVE_DEPTH:
        h_min = float(np.min(np.asarray(loop.state.h)))
        raise JaxsphError(f"the depth became negative (min h = {h_min:.3e}) {where}; lower the CFL "
                          "number" + (" or the fixed dt" if fixed_dt else ""))
    if flags & st.NO_PROGRESS:
        raise JaxsphError(f"time stopped advancing {where}: the time step is below the resolution "
                          "of t; raise the CFL number (or dt) or shorten the run")
    status.raise_if_failed("the run")


@partial(jit, static_argnames=("model",))
def _start(model: Model, state: State, params: Params) -> _Loop:
    t0 = jnp.asarray(0.0, model.dtype)
    return _Loop(state, t0, jnp.asarray(0), jnp.asarray(np.inf, model.dtype),
                 initial_status(model, state, params, t0), jnp.asarray(0), jnp.asarray(1.0, model.dtype))


def _call_advance(model, integrator, dt, params, loop, t_stop, tol, max_steps, cfl, max_dt=None):
    dtype = model.dtype
    return _advance(model, integrator, dt is not None, params, loop, jnp.asarray(t_stop, dtype),
                    jnp.asarray(tol, dtype), max_steps, jnp.asarray(cfl, dtype),
                    jnp.asarray(0.0 if dt is None else dt, dtype),
                    jnp.asarray(np.inf if max_dt is None else max_dt, dtype))


def warm_up(model: Model, state: State, params: Params, *, integrator="euler", dt=None) -> None:
    """Compile the forward loop without taking a step (so timings exclude compilation)."""
    state, params = as_model_arrays(model, (state, params))
    loop = _call_advance(model, integrator, dt, params, _start(model, state, params), 1.0, -np.inf, 0, 0.5)
    jax.block_until_ready(loop.state)


DEFAULT_MAX_STEPS = 10_000_000


def _wait(value) -> None:
    """``jax.block_until_ready(value)`` in a helper thread while this one waits on an event.

    Ctrl-C then interrupts the event's wait (plain Python), never jaxlib's own wait for the
    running program: a KeyboardInterrupt raised inside that wait left a callback behind that
    crashed the process (a segmentation fault at exit) when the program finished. On an
    interrupt the chunk is let finish, so that no program of the run is still running on XLA's
    threads, and the KeyboardInterrupt goes on to the caller."""
    finished = threading.Event()

    def block():
        try:
            jax.block_until_ready(value)
        finally:
            finished.set()

    helper = threading.Thread(target=block, name="jaxsph-wait", daemon=True)
    helper.start()
    try:
        finished.wait()
    finally:  # the helper has set the event (or is about to): let it end before going on
        helper.join()


def check_t_final(t_final, dtype) -> float:
    """A positive, finite final time that the compiled loop can represent: XLA flushes
    subnormal numbers to zero, so a time below the smallest normal float is refused."""
    t_final = float(t_final)
    if not (math.isfinite(t_final) and t_final > 0):
        raise JaxsphError(f"final time must be positive and finite, got {t_final}")
    tiny = float(np.finfo(dtype).tiny)
    if t_final < tiny:
        raise JaxsphError(f"final time {t_final:.3g} is below the smallest normal {np.dtype(dtype).name} "
                          f"({tiny:.3g}), which the compiled loop treats as 0")
    return t_final


#: a steady run is refused when even this fraction of its maximum time would take more than
#: ``max_steps`` steps (built-in steady scenes converge well within 10 % of theirs)
STEADY_FRACTION = 0.01


def _check_step_budget(steps: int, t_now: float, t_final: float, max_steps: int, steady: bool) -> None:
    """Refuse a run that will not end in ``max_steps`` steps: after ``steps`` steps to ``t_now``
    a run to ``t_final`` at the same mean step needs ``steps * t_final / t_now``. A steady run
    stops at its steady state or at ``t_final``, its maximum time, and may converge long before
    it: it is refused when even ``STEADY_FRACTION`` of ``t_final`` is out of reach. So a step far
    too short for the scene (``--cfl 1e-6``) is refused after the first chunk, not after
    ``max_steps`` steps."""
    if steps == 0 or t_now <= 0:
        return
    goal = STEADY_FRACTION * t_final if steady else t_final
    needed = steps * (goal / t_now)
    if needed > max_steps:
        what = (f"even {STEADY_FRACTION:.0%} of this steady run's maximum time (t = {goal:.6g} of "
                f"{t_final:.6g})" if steady else f"t = {t_final:.6g}")
        raise JaxsphError(f"reaching {what} would take about {needed:.2g} steps at the present mean "
                          f"step ({t_now / steps:.3g} s), more than max_steps = {max_steps}; "
                          "shorten the run, raise the step (CFL number) or raise max_steps")


def integrate(model: Model, state: State, params: Params, t_final: float, *, integrator="euler",
              cfl=0.9, dt=None, steady_tol=None, save_every=None, chunk_steps=2000,
              progress=False, label="", max_dt=None, max_steps=DEFAULT_MAX_STEPS) -> Integration:
    """Forward run to ``t_final``, or to a steady state (``steady_tol``) within ``t_final``.

    Frames are saved at ``t = k * save_every`` (the step is shortened to land on them) and at
    the end. The loop stops at the first step that sets a fatal status flag
    (:mod:`jaxsph.stepping.status`: negative depth, non-finite values, kernel out of range, no time
    progress) and raises one :class:`~jaxsph.JaxsphError` naming it, the step and the time; a
    run that would need more than ``max_steps`` steps is refused after its first chunk.

    A run stopped by Ctrl-C (``KeyboardInterrupt``) or by a :class:`~jaxsph.JaxsphError` after
    it started carries what it had done as the exception's ``integration`` attribute: the
    state after the last complete, healthy chunk of steps and the frames saved before it.
    """
    cfl = check_cfl(cfl)
    dtype = model.dtype
    t_final = check_t_final(t_final, dtype)
    check_dt(dt)
    check_max_dt(max_dt)
    get_integrator(integrator)
    model.check_width(params.kernel_width)
    max_steps = int(max_steps)
    if max_steps < 1:
        raise JaxsphError(f"max_steps must be at least 1, got {max_steps}")
    tol = -np.inf if steady_tol is None else float(steady_tol)
    stops = [t_final]
    if save_every:
        count = int(math.floor(t_final / float(save_every) + 1e-9))
        # k * save_every within round-off of t_final (3 * 0.3 = 0.8999999999999999) is t_final
        stops = [k * float(save_every) for k in range(1, count + 1)
                 if k * float(save_every) < t_final * (1 - 1e-9)]
        stops.append(t_final)
    # each stop as the compiled loop holds it (in float32 many times round down, e.g. 0.01 or
    # 0.9): the host compares the loop's time with these, not with the float64 values
    stops = sorted({float(np.asarray(t, dtype)) for t in stops})
    chunk_steps = int(chunk_steps)
    if chunk_steps < 1:
        raise JaxsphError(f"chunk_steps must be at least 1, got {chunk_steps}")
    state, params = as_model_arrays(model, (state, params))
    loop = _start(model, state, params)
    _raise_for(loop, dt is not None)
    times, frames = [0.0], [State(np.asarray(state.h), np.asarray(state.q))]
    start = time.perf_counter()
    last = loop  # the latest loop state known complete and healthy
    try:
        with Progress(t_final, label=label, enabled=progress) as bar:
            done = False
            for t_stop in stops:
                while True:
                    steps_before = int(loop.steps)
                    if steps_before >= max_steps:
                        raise JaxsphError(f"the run took max_steps = {max_steps} steps and reached only "
                                          f"t = {float(loop.t):.6g} of {t_final:.6g}; raise max_steps or "
                                          "shorten the run")
                    chunk = min(chunk_steps, max_steps - steps_before)
                    loop = _call_advance(model, integrator, dt, params, loop, t_stop, tol, chunk, cfl, max_dt)
                    _wait(loop)
                    _raise_for(loop, dt is not None)
                    t_now = float(loop.t)
                    if int(loop.steps) == steps_before and t_now < t_stop and not float(loop.residual) <= tol:
                        raise JaxsphError(f"the run stalled at t = {t_now:.6g}: the steady-state residual is "
                                          f"{float(loop.residual)} (not a number?)")
                    last = loop
                    bar.update(t_now, int(loop.steps), float(loop.residual) if steady_tol else None)
                    if float(loop.residual) <= tol:
                        done = True
                        break
                    if t_now >= t_stop:
                        break
                    _check_step_budget(int(loop.steps), t_now, t_final, max_steps, steady_tol is not None)
                times.append(t_now)
                frames.append(State(np.asarray(loop.state.h), np.asarray(loop.state.q)))
                if done:
                    break
    except (KeyboardInterrupt, JaxsphError) as stop:
        # what was done before the interruption or failure, for a caller that keeps it
        # (``jaxsph run --save-partial``): the last healthy chunk and the frames saved so far
        stop.integration = _integration(last, times, frames, time.perf_counter() - start, steady_tol, tol)
        raise
    return _integration(loop, times, frames, time.perf_counter() - start, steady_tol, tol)


def _integration(loop: _Loop, times, frames, wall: float, steady_tol, tol) -> Integration:
    """The :class:`Integration` of a loop state and the frames saved up to it."""
    res = float(loop.residual)
    return Integration(
        state=loop.state,
        t=float(loop.t),
        steps=int(loop.steps),
        residual=res,
        converged=None if steady_tol is None else bool(res <= tol),
        times=np.asarray(times),
        frames=list(frames),
        wall_time=wall,
        status=loop.status,
        rejected=int(loop.rejected),
    )
