"""One time step: the CFL step, the step itself with its status flags, and retried attempts.

* :func:`step` advances one step, with either a given ``dt`` or the CFL step
  ``dt = CFL / max_i sum_j 2 w_j |Psi_ij| lambda_ij``, which keeps the depth non-negative for
  first-order Euler with ``CFL <= 1``; every stage of the integrator evaluates the right-hand side
  at its own time.
* :func:`cfl_attempt` accepts a CFL step only if every later stage obeys the CFL condition too.

Steady-state residual (units 1/s), evaluated on the first-stage tendency of every step::

    residual = max_i |dh_i/dt| / h_ref + max_i |dq_i/dt| / (h_ref sqrt(g h_ref)),
    h_ref = max_i h_i

with ``dq/dt`` including any declared friction (``dq - k q``), so that a steady state with
friction is one where pair sums, sources and friction balance.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._errors import JaxsphError
from ..effects import net_dq
from ..model import Frozen, Model, State
from . import status as st
from .integrators import get_integrator


def check_cfl(cfl) -> float:
    cfl = float(cfl)
    if not (math.isfinite(cfl) and 0 < cfl <= 1):
        raise JaxsphError(f"CFL number must lie in (0, 1], got {cfl}")
    return cfl


def check_dt(dt) -> None:
    """``None`` (CFL steps) or a positive, finite fixed step in seconds."""
    if dt is None:
        return
    if isinstance(dt, (str, bytes, bool)) or jnp.ndim(dt) != 0:
        raise JaxsphError(f"time step must be positive and finite (a number of seconds), got {dt!r}")
    if not (math.isfinite(float(dt)) and float(dt) > 0):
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
    :mod:`jaxsph.stepping.status` flags the step raised (0 for a healthy step)."""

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
    are applied semi-implicitly in each Euler sub-step (see :mod:`jaxsph.stepping.integrators`).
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
