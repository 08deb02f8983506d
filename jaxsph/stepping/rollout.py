"""Differentiable rollouts: a ``lax.scan`` over a fixed number of steps.

:func:`rollout` is pure, jit-able and differentiable. Its two step choices give gradients of the
loss that is evaluated: a fixed ``dt`` (the same for every parameter value), or the CFL step with
its dependence on the state differentiated (``d dt/d theta = -CFL / rate_max^2 d rate_max/d theta``,
through the particle that sets the step; a kink where two particles tie). ``checkpoint=L`` nests
``L`` scans of about ``n_steps^(1/L)`` steps each and rematerialises all but the innermost in the
backward pass, so reverse-mode memory grows like ``L n_steps^(1/L)`` instead of ``n_steps``
(Griewank & Walther 2008, ch. 12; ``checkpoint=True`` is ``L = 2``).

:func:`compiled_rollout` is :func:`rollout` as one program compiled per model and options, for
calls outside ``jit`` (``Problem.rollout`` uses it on concrete inputs).

Every rollout carries a :class:`~jaxsph.stepping.status.Status` (negative depth, non-finite values,
CFL number above 1, kernel out of range, no time progress) with the time and step where it first
went wrong, and returns it (``Rollout.status``) so that it survives ``jit``.
"""

from __future__ import annotations

import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._compile import jit
from .._errors import JaxsphError
from ..model import Model, Params, State
from . import status as st
from .integrators import get_integrator
from .step import as_model_arrays, check_dt, check_max_dt, step


class Rollout(NamedTuple):
    """Result of :func:`rollout`: final state and time, optional saved frames, the largest
    CFL number ``dt * max_i rate_i`` met on the way (above 1 a given ``dt`` was too long for
    the positivity guarantee), and the run's :class:`~jaxsph.stepping.status.Status`."""

    state: State
    t: jnp.ndarray
    history: State | None
    times: jnp.ndarray | None
    max_courant: jnp.ndarray
    status: st.Status


def initial_status(model: Model, state: State, params: Params, t0) -> st.Status:
    """The status before the first step: the input state's flags and the kernel width's."""
    over, narrow = model.width_out_of_range(params.kernel_width)
    flags = (st.state_flags(state.h, state.q) | st.flag(over, st.KERNEL_OVER_CAPACITY)
             | st.flag(narrow, st.KERNEL_TOO_NARROW))
    return st.merge(st.clean(model.dtype), jax.lax.stop_gradient(flags), t0, 0)


def is_concrete(x) -> bool:
    """``x`` holds a value (not a tracer inside ``jit``/``grad``), so host checks can read it."""
    return not isinstance(x, jax.core.Tracer)


def check_save_steps(save_every) -> int:
    """A rollout's ``save_every``: a whole number of steps, 0 for no frames."""
    if isinstance(save_every, bool) or not float(save_every).is_integer() or int(save_every) < 0:
        raise JaxsphError(f"save_every must be a non-negative whole number of steps, got {save_every!r}")
    return int(save_every)


#: the most steps one rollout (one compiled ``lax.scan``) takes: a scan cannot be interrupted
#: once it runs (Ctrl-C waits for its end), so a longer one is refused rather than left to hang
MAX_ROLLOUT_STEPS = 10_000_000


def check_steps(n_steps) -> int:
    """A fixed number of steps as an ``int``, refused unless it is a whole number from 0 to
    :data:`MAX_ROLLOUT_STEPS`."""
    try:
        whole = not isinstance(n_steps, (bool, str)) and float(n_steps).is_integer()
    except (TypeError, ValueError):
        whole = False
    if not whole or int(n_steps) < 0:
        raise JaxsphError(f"number of steps must be a non-negative whole number, got {n_steps!r}")
    if int(n_steps) > MAX_ROLLOUT_STEPS:
        raise JaxsphError(f"{int(n_steps)} steps in one rollout is more than {MAX_ROLLOUT_STEPS}: a "
                          "compiled scan cannot be interrupted once it runs; run it in pieces, "
                          "each starting from the last one's state")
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
    :mod:`jaxsph.stepping.status`). ``axis_name``: see :func:`step` (ensembles share one CFL step).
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
