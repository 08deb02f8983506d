"""Time stepping: single steps, differentiable rollouts, forward runs (DESIGN section 3).

* :func:`step` advances one step, with either a given ``dt`` or the CFL step
  ``dt = CFL / max_i sum_j 2 w_j |Psi_ij| lambda_ij``, which keeps the depth non-negative for
  first-order Euler with ``CFL <= 1``.
* :func:`rollout` is a ``lax.scan`` over a fixed number of steps: pure, jit-able and
  differentiable. Its two step choices give gradients of the loss that is evaluated: a fixed
  ``dt`` (the same for every parameter value), or the CFL step with its dependence on the
  state differentiated (``d dt/d theta = -CFL / rate_max^2 d rate_max/d theta``, through the
  particle that sets the step; a kink where two particles tie). ``checkpoint=L`` nests ``L``
  scans of about ``n_steps^(1/L)`` steps each and rematerialises all but the innermost in the
  backward pass, so reverse-mode memory grows like ``L n_steps^(1/L)`` instead of ``n_steps``
  (Griewank & Walther 2008, ch. 12; ``checkpoint=True`` is ``L = 2``).
* :func:`compiled_rollout` is :func:`rollout` as one program compiled per model and options,
  for calls outside ``jit`` (``Problem.rollout`` uses it on concrete inputs).
* :func:`integrate` is the forward-only driver: a ``lax.while_loop`` to a final time or to a
  steady state, run in chunks of steps so that the host can show progress. Chunks only split
  the loop, so the result does not depend on the chunk size.

Every loop carries a :class:`~jaxsph.status.Status` (negative depth, non-finite values, CFL
number above 1, kernel out of range, no time progress) with the time and step where it first
went wrong; ``integrate`` stops at that step and raises one :class:`~jaxsph.JaxsphError`,
``rollout`` returns it (``Rollout.status``) so that it survives ``jit``.

Steady-state residual (units 1/s), evaluated on the first-stage tendency of every step::

    residual = max_i |dh_i/dt| / h_ref + max_i |dq_i/dt| / (h_ref sqrt(g h_ref)),
    h_ref = max_i h_i

with ``dq/dt`` including any declared friction (``dq - k q``), so that a steady state with
friction is one where pair sums, sources and friction balance.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import status as st
from ._compile import jit
from ._errors import JaxsphError
from ._progress import Progress
from .effects import net_dq
from .integrators import get_integrator
from .model import Frozen, Model, Params, State


def check_cfl(cfl) -> float:
    cfl = float(cfl)
    if not (math.isfinite(cfl) and 0 < cfl <= 1):
        raise JaxsphError(f"CFL number must lie in (0, 1], got {cfl}")
    return cfl


def check_dt(dt) -> None:
    """``None`` (CFL steps) or a positive, finite fixed step in seconds."""
    if dt is not None and not (math.isfinite(float(dt)) and float(dt) > 0):
        raise JaxsphError(f"time step must be positive and finite, got {dt}")


def check_max_dt(max_dt) -> None:
    """``None`` (no cap) or a positive, finite number of seconds."""
    if max_dt is None:
        return
    value = float(max_dt)
    if not (math.isfinite(value) and value > 0):
        raise JaxsphError(f"maximum time step max_dt must be positive and finite, got {max_dt}")


def as_model_arrays(model: Model, tree):
    """Every leaf of ``tree`` (a state, parameters) as an array of the model's dtype that is not
    weakly typed. ``jit`` keys its programs on weak types too: without this, a state made by
    ``jnp.full(n, 1.0)``, or a kernel width given as a Python float, would compile a second
    program for the same problem."""
    return jax.tree_util.tree_map(lambda v: jnp.asarray(v, model.dtype), tree)


def residual(model: Model, state: State, k) -> jnp.ndarray:
    """Scaled max-norm of the tendency (see the module docstring)."""
    tiny = jnp.finfo(state.h.dtype).tiny
    h_ref = jnp.maximum(jnp.max(state.h), tiny)
    flux_ref = jnp.maximum(h_ref * jnp.sqrt(model.g * h_ref), tiny)  # no 0/0 on a dry bed
    return jnp.max(jnp.abs(k.dh)) / h_ref + jnp.max(jnp.abs(net_dq(k, state))) / flux_ref


def cfl_step(rate, cfl):
    """``CFL / max rate``; a huge but finite step where nothing moves (all dry and still)."""
    top = jnp.max(rate)
    return cfl / jnp.maximum(top, jnp.finfo(rate.dtype).tiny)


class StepOutput(NamedTuple):
    """What :func:`step` returns; ``courant = dt * max_i rate_i`` is the step's CFL number
    (at most ``cfl`` for CFL steps; worth watching when ``dt`` is given); ``flags`` are the
    :mod:`jaxsph.status` flags the step raised (0 for a healthy step)."""

    state: State
    t: jnp.ndarray
    dt: jnp.ndarray
    residual: jnp.ndarray
    courant: jnp.ndarray
    flags: jnp.ndarray
    stage_courant: jnp.ndarray  # dt * max_i rate_i at the later stages (0 for Euler)


def step_flags(new: State, t, t_new, dt, courant) -> jnp.ndarray:
    """Status flags of one step: the new state's, a non-finite ``dt``, a Courant number above 1
    (beyond the rounding of ``dt = CFL / max rate`` at ``CFL = 1``), and no time progress."""
    eps = jnp.finfo(new.h.dtype).eps
    flags = st.state_flags(new.h, new.q) | st.flag(~jnp.isfinite(dt), st.NON_FINITE)
    flags |= st.flag(courant > 1 + 16 * eps, st.CFL_ABOVE_ONE)
    return flags | st.flag(~(t_new > t), st.NO_PROGRESS)


def step(model: Model, frozen: Frozen, state: State, t, *, integrator="euler", cfl=0.9,
         dt=None, t_stop=None, max_dt=None, with_stages=False, shrink=None, differentiate_dt=False,
         axis_name=None):
    """One time step from ``(state, t)``; ``residual`` is that of the incoming state.

    With ``t_stop`` the step is shortened so as to land exactly on ``t_stop``; ``max_dt`` caps a
    CFL step (needed where the CFL rate is zero but sources act, e.g. rain on a dry bed). Every stage of
    the integrator evaluates the right-hand side at its own time, and stiff effects (friction)
    are applied semi-implicitly in each Euler sub-step (see :mod:`jaxsph.integrators`).
    ``with_stages=True`` also returns the integrator's ``(U_s, t_s, k_s)`` stages (for budgets).
    ``shrink`` multiplies a CFL step (:func:`cfl_attempt` retries a step with a shorter one).
    ``differentiate_dt=True`` lets gradients flow through the CFL step's dependence on the
    state (what :func:`rollout` does); the forward drivers leave it under ``stop_gradient``.
    ``axis_name``: a named axis (``vmap`` or ``shard_map``), or a tuple of them reduced one after
    another, over which the CFL step is the smallest member's (ensembles).
    """
    method = get_integrator(integrator)
    t = jnp.asarray(t, state.h.dtype)
    k1 = model.tendency(state, frozen, t)
    if dt is None:
        dt = cfl_step(k1.rate, cfl)
        if axis_name is not None:  # the smallest member's step (all_gather: differentiable, pmin is not)
            for name in axis_name if isinstance(axis_name, tuple) else (axis_name,):  # axis by axis
                dt = jnp.min(jax.lax.all_gather(dt, name))
        if not differentiate_dt:
            dt = jax.lax.stop_gradient(dt)
        if shrink is not None:
            dt = shrink * dt
        if max_dt is not None:
            dt = jnp.minimum(dt, max_dt)
    dt = jnp.asarray(dt, state.h.dtype)
    t_new = t + dt
    if t_stop is not None:
        last = dt >= t_stop - t
        dt = jnp.where(last, t_stop - t, dt)
        t_new = jnp.where(last, t_stop, t_new)

    def rhs(s, t_s):
        return model.tendency(s, frozen, t_s)

    new, stages = method.step(rhs, state, k1, t, dt)
    courant = jax.lax.stop_gradient(dt * jnp.max(k1.rate))
    flags = jax.lax.stop_gradient(step_flags(new, t, t_new, dt, courant))
    later = [jnp.max(k.rate) for _, _, k in stages[1:]]
    stage_courant = jax.lax.stop_gradient(dt * functools.reduce(jnp.maximum, later)) if later else jnp.zeros_like(dt)
    out = StepOutput(new, t_new, dt, residual(model, state, k1), courant, flags, stage_courant)
    return (out, stages) if with_stages else out


#: :func:`cfl_attempt` accepts a step anyway once the CFL step has been shrunk this far (the
#: status then says what went wrong), so a retry loop always ends
MIN_SHRINK = 2.0 ** -30


class Attempt(NamedTuple):
    """Outcome of :func:`cfl_attempt`: the step, whether it is accepted, and the factor on the
    CFL step for the next attempt."""

    out: StepOutput
    accepted: jnp.ndarray
    shrink: jnp.ndarray


def cfl_attempt(model: Model, frozen: Frozen, state: State, t, shrink, *, integrator="euler",
                cfl=0.9, t_stop=None, max_dt=None) -> Attempt:
    """A CFL step ``dt = shrink * CFL / max rate(U^n)`` that is accepted only if every later
    stage obeys the CFL condition too, ``dt * max_i rate_i(U_s) <= 1``.

    An SSP Runge-Kutta step is a convex combination of forward-Euler steps from its stages, so
    it keeps ``h >= 0`` when each of those Euler steps does, i.e. when ``dt`` satisfies the CFL
    condition at every stage, not only at the first (Gottlieb, Shu & Tadmor 2001). At a wet/dry
    front a stage can accelerate a film far beyond what the first stage's rate saw. A rejected
    attempt is retried from the same state with ``shrink * min(1/2, CFL / stage Courant)``;
    after an accepted one ``shrink`` grows back by 2 up to 1 (runs that never reject are
    unchanged bit for bit). Euler has no later stage and is always accepted.
    """
    out = step(model, frozen, state, t, integrator=integrator, cfl=cfl, t_stop=t_stop,
               max_dt=max_dt, shrink=shrink)
    over = out.stage_courant
    accepted = (over <= 1) | (shrink <= MIN_SHRINK)
    factor = jnp.where(jnp.isfinite(over) & (over > 0), cfl / over, 0.5)
    retry = shrink * jnp.clip(factor, 1.0 / 64.0, 0.5)
    return Attempt(out, accepted, jnp.where(accepted, jnp.minimum(1.0, 2.0 * shrink), retry))


def keep_if(accepted, new, old):
    """``new`` where ``accepted``, else ``old`` (a pytree select)."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(accepted, a, b), new, old)


class Rollout(NamedTuple):
    """Result of :func:`rollout`: final state and time, optional saved frames, the largest
    CFL number ``dt * max_i rate_i`` met on the way (above 1 a given ``dt`` was too long for
    the positivity guarantee), and the run's :class:`~jaxsph.status.Status`."""

    state: State
    t: jnp.ndarray
    history: State | None
    times: jnp.ndarray | None
    max_courant: jnp.ndarray
    status: st.Status


def initial_status(model: Model, state: State, params: Params, t0) -> st.Status:
    """The status before the first step: the input state's flags and the kernel width's."""
    flags = st.state_flags(state.h, state.q) | model.width_flags(params.kernel_width)
    return st.merge(st.clean(model.dtype), jax.lax.stop_gradient(flags), t0, 0)


def is_concrete(x) -> bool:
    """``x`` holds a value (not a tracer inside ``jit``/``grad``), so host checks can read it."""
    return not isinstance(x, jax.core.Tracer)


def check_save_steps(save_every) -> int:
    """A rollout's ``save_every``: a whole number of steps, 0 for no frames."""
    if isinstance(save_every, bool) or not float(save_every).is_integer() or int(save_every) < 0:
        raise JaxsphError(f"save_every must be a non-negative whole number of steps, got {save_every!r}")
    return int(save_every)


def check_steps(n_steps) -> int:
    """A fixed number of steps as an ``int``, refused unless it is a non-negative whole number."""
    if isinstance(n_steps, bool) or not float(n_steps).is_integer() or int(n_steps) < 0:
        raise JaxsphError(f"number of steps must be a non-negative whole number, got {n_steps!r}")
    return int(n_steps)


def check_checkpoint(checkpoint) -> int:
    """A rollout's ``checkpoint``: ``False``/``0``/``1`` (one plain scan), ``True`` (two levels)
    or a whole number of nested levels ``L >= 2``."""
    if checkpoint is True:
        return 2
    if checkpoint is False or checkpoint is None:
        return 1
    if isinstance(checkpoint, (int, np.integer)) and checkpoint >= 0:
        return max(1, int(checkpoint))
    raise JaxsphError(f"checkpoint must be True, False or a number of nested levels >= 2, got {checkpoint!r}")


def nested_scan(body, carry, n_steps: int, levels: int):
    """``n_steps`` applications of ``body`` (a ``lax.scan`` body without inputs or outputs) as
    ``levels`` nested scans whose outer levels are rematerialised (:func:`jax.checkpoint`).

    Level ``L`` runs ``n // m`` checkpointed chunks of ``m = ceil(n^((L-1)/L))`` steps, each
    chunk ``L - 1`` nested levels, then the remaining ``n mod m`` steps. The backward pass keeps
    the carries at chunk boundaries of every level and the residuals of one innermost chunk
    (about ``n^(1/L)`` steps), and recomputes each forward chunk once per level above it.
    The steps are the same as those of one plain scan, in the same order.
    """
    if levels <= 1 or n_steps <= 1:
        carry, _ = jax.lax.scan(body, carry, None, length=n_steps)
        return carry
    chunk_steps = math.ceil(n_steps ** ((levels - 1) / levels))
    chunks, remainder = divmod(n_steps, chunk_steps)

    @jax.checkpoint
    def chunk(c, _):
        return nested_scan(body, c, chunk_steps, levels - 1), None

    carry, _ = jax.lax.scan(chunk, carry, None, length=chunks)
    if remainder:
        carry = nested_scan(body, carry, remainder, levels - 1)
    return carry


def rollout(model: Model, state: State, params: Params, n_steps: int, *, integrator="euler",
            dt=None, cfl=0.9, save_every: int = 0, checkpoint=False, t0=0.0,
            max_dt=None, axis_name=None) -> Rollout:
    """``n_steps`` steps by ``lax.scan`` (pure and differentiable in ``state`` and ``params``).

    ``dt``: a fixed step, or ``None`` for the CFL step recomputed every step, whose dependence
    on the state and parameters is differentiated (so that ``jax.grad`` of a loss of the final
    state agrees with finite differences of that same loss). ``save_every = m > 0`` stores the
    state after every ``m`` steps in ``history``. ``checkpoint``: ``False`` (one scan, residuals
    of every step kept), ``True`` or a number of nested levels ``L >= 2`` (see
    :func:`nested_scan`); with ``save_every`` each saved interval is one checkpointed chunk,
    nested inside by as many of the ``L`` levels as its length calls for.
    Nothing raises inside the scan: ``Rollout.status`` records the first failure (see
    :mod:`jaxsph.status`). ``axis_name``: see :func:`step` (ensembles share one CFL step).
    """
    n_steps = check_steps(n_steps)
    save_every = check_save_steps(save_every)
    levels = check_checkpoint(checkpoint)
    if dt is not None and is_concrete(dt):
        check_dt(dt)
    t0 = jnp.asarray(t0, model.dtype)
    # The frozen parameters ride in the carry rather than being closed over: their cotangent
    # then accumulates step by step in one order, whatever the nesting, so checkpointed and
    # plain gradients agree to round-off of the same sums.
    start = (state, t0, jnp.zeros((), model.dtype), initial_status(model, state, params, t0),
             jnp.asarray(0, jnp.int32), model.freeze(params))

    def body(carry, _):
        s, t, top, status, count, frozen = carry
        out = step(model, frozen, s, t, integrator=integrator, cfl=cfl, dt=dt, max_dt=max_dt,
                   differentiate_dt=True, axis_name=axis_name)
        status = st.merge(status, out.flags, t, count + 1)
        return (out.state, out.t, jnp.maximum(top, out.courant), status, count + 1, frozen), None

    if not save_every:
        s, t, top, status, _, _ = nested_scan(body, start, n_steps, levels)
        return Rollout(s, t, None, None, top, status)

    # the saved intervals are the outermost level; inside each, as many levels as its share of
    # the run's steps calls for (a single interval, e.g. a final-state loss, keeps all of them)
    inner = levels if n_steps <= 1 else round(levels * math.log(save_every) / math.log(n_steps))
    inner = max(1, min(levels, inner))

    def chunk(carry, _):
        carry = nested_scan(body, carry, save_every, inner)
        return carry, carry[:2]

    if levels > 1:
        chunk = jax.checkpoint(chunk)
    outer, remainder = divmod(n_steps, save_every)
    carry, saved = jax.lax.scan(chunk, start, None, length=outer)
    if remainder:
        carry = nested_scan(body, carry, remainder, inner)
    s, t, top, status, _, _ = carry
    return Rollout(s, t, saved[0], saved[1], top, status)


@partial(jit, static_argnames=("model", "n_steps", "integrator", "save_every", "checkpoint",
                                   "fixed_dt"))
def _rollout_program(model, state, params, dt, cfl, t0, max_dt, *, n_steps, integrator, save_every,
                     checkpoint, fixed_dt) -> Rollout:
    """:func:`rollout` as one compiled program, keyed on the model, the step count and whether
    the step is fixed; ``dt``, ``cfl``, ``t0`` and ``max_dt`` (``inf`` for no cap: the minimum
    with it is exact) are its arguments."""
    return rollout(model, state, params, n_steps, integrator=integrator, dt=dt if fixed_dt else None,
                   cfl=cfl, save_every=save_every, checkpoint=checkpoint, t0=t0, max_dt=max_dt)


def compiled_rollout(model: Model, state: State, params: Params, n_steps: int, *, integrator="euler",
                     dt=None, cfl=0.9, save_every: int = 0, checkpoint=False, t0=0.0,
                     max_dt=None) -> Rollout:
    """:func:`rollout` on concrete inputs, compiled once per model, step count, integrator,
    ``save_every`` and ``checkpoint`` (and whether ``dt`` is given), so that a
    second call with other values of ``dt``, ``cfl``, ``t0`` or ``max_dt``, another state or
    other parameters reuses the program. Called outside ``jit``, :func:`rollout` itself would
    compile its scan again at every call (JAX caches an eager ``lax.scan`` on the traced body,
    which is new each time). Inside a trace, call :func:`rollout`."""
    n_steps = check_steps(n_steps)
    save_every = check_save_steps(save_every)
    levels = check_checkpoint(checkpoint)
    check_dt(dt)
    check_max_dt(max_dt)
    get_integrator(integrator)  # an unknown name is refused here, before any tracing
    dtype = model.dtype
    state, params = as_model_arrays(model, (state, params))
    return _rollout_program(model, state, params, jnp.asarray(0.0 if dt is None else dt, dtype),
                            jnp.asarray(cfl, dtype), jnp.asarray(t0, dtype),
                            jnp.asarray(np.inf if max_dt is None else max_dt, dtype),
                            n_steps=n_steps, integrator=integrator, save_every=save_every,
                            checkpoint=levels, fixed_dt=dt is not None)


class Tracked(NamedTuple):
    """Outcome of :func:`track_depth`: final state and time, step count, the smallest depth
    met after any step (a positivity check that does not depend on where frames are saved),
    the run's :class:`~jaxsph.status.Status` (the loop stops at a fatal flag), and the number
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


def _check_step_budget(steps: int, t_now: float, t_final: float, max_steps: int, steady: bool) -> None:
    """Refuse a run that will not end in ``max_steps`` steps: after ``steps`` steps to ``t_now``
    a run to ``t_final`` at the same mean step needs ``steps * t_final / t_now`` (a steady
    run may stop earlier, so only the steps actually taken count there)."""
    if steady or steps == 0 or t_now <= 0:
        return
    needed = steps * (t_final / t_now)
    if needed > max_steps:
        raise JaxsphError(f"reaching t = {t_final:.6g} would take about {needed:.2g} steps at the "
                          f"present mean step ({t_now / steps:.3g} s), more than max_steps = "
                          f"{max_steps}; shorten the run or raise max_steps")


def integrate(model: Model, state: State, params: Params, t_final: float, *, integrator="euler",
              cfl=0.9, dt=None, steady_tol=None, save_every=None, chunk_steps=2000,
              progress=False, label="", max_dt=None, max_steps=DEFAULT_MAX_STEPS) -> Integration:
    """Forward run to ``t_final``, or to a steady state (``steady_tol``) within ``t_final``.

    Frames are saved at ``t = k * save_every`` (the step is shortened to land on them) and at
    the end. The loop stops at the first step that sets a fatal status flag
    (:mod:`jaxsph.status`: negative depth, non-finite values, kernel out of range, no time
    progress) and raises one :class:`~jaxsph.JaxsphError` naming it, the step and the time; a
    run that would need more than ``max_steps`` steps is refused after its first chunk.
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
        stops = [k * float(save_every) for k in range(1, count + 1) if k * float(save_every) < t_final]
        stops.append(t_final)
    chunk_steps = int(chunk_steps)
    if chunk_steps < 1:
        raise JaxsphError(f"chunk_steps must be at least 1, got {chunk_steps}")
    state, params = as_model_arrays(model, (state, params))
    loop = _start(model, state, params)
    _raise_for(loop, dt is not None)
    times, frames = [0.0], [State(np.asarray(state.h), np.asarray(state.q))]
    bar = Progress(t_final, label=label, enabled=progress)
    start = time.perf_counter()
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
            _raise_for(loop, dt is not None)
            t_now = float(loop.t)
            if int(loop.steps) == steps_before and t_now < t_stop and not float(loop.residual) <= tol:
                raise JaxsphError(f"the run stalled at t = {t_now:.6g}: the steady-state residual is "
                                  f"{float(loop.residual)} (not a number?)")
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
    bar.close()
    wall = time.perf_counter() - start
    res = float(loop.residual)
    return Integration(
        state=loop.state,
        t=float(loop.t),
        steps=int(loop.steps),
        residual=res,
        converged=None if steady_tol is None else bool(res <= tol),
        times=np.asarray(times),
        frames=frames,
        wall_time=wall,
        status=loop.status,
        rejected=int(loop.rejected),
    )
