"""Water budget of a run: storage change = water added by effects - water leaving through the ends.

Every scheme's mass line is a pure pair sum, ``dh_i/dt = -sum_j 2 w_j F_ij Psi_ij + R_i``, with
antisymmetric weights, so in ``d/dt sum_i w_i h_i`` the pairs of two interior particles cancel and
only pairs reaching a ghost remain: the flux through the boundaries. :func:`water_budget`
measures that flux *independently* of the interior cancellation, by evaluating the scheme's pair
sums (:meth:`jaxsph.model.Model.scheme_tendency`: the same order, reconstruction and blocks as
the run) with a pair operator that keeps only the interior-ghost pairs
(:func:`boundary_operator`), and integrates it, and the effects' sources (rain), with the
integrator's own weights ``dt sum_s b_s (.)(U_s, t_s)``. The imbalance

    (storage(T) - storage(0)) - (sources - outflow)

is then the round-off of the conservative pair sums, not an identity.

The run is one program compiled per model, integrator and choice of step (fixed or CFL); the
number of steps, ``dt``, ``cfl`` and ``max_dt`` are its arguments.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._compile import jit
from .._errors import JaxsphError
from ..effects import check_step_cap, total_terms
from ..model import Frozen
from ..problem import check_params, check_state
from ..space.operators import PairOperator
from ..stepping import as_model_arrays, check_cfl, check_dt, check_max_dt, check_steps, step
from ..stepping.integrators import get_integrator, resolve_integrator


class WaterBudget(NamedTuple):
    """Volumes per unit width (m^2) over a run, and the relative imbalance."""

    storage_start: float
    storage_end: float
    sources: float  # added by effects (rain)
    outflow: float  # left through the boundaries (negative: entered)
    steps: int
    t: float

    @property
    def imbalance(self) -> float:
        """``(storage_end - storage_start) - (sources - outflow)``."""
        return (self.storage_end - self.storage_start) - (self.sources - self.outflow)

    @property
    def relative_imbalance(self) -> float:
        """``|imbalance|`` over the largest volume in the budget."""
        scale = max(abs(self.storage_start), abs(self.storage_end), abs(self.sources), abs(self.outflow))
        return abs(self.imbalance) / scale if scale > 0 else 0.0


def boundary_operator(op: PairOperator) -> PairOperator:
    """``op`` with every pair of two interior particles removed (weights set to zero)."""
    K, n = op.offsets, op.n
    a = np.arange(n + K)[None, :]
    k = np.arange(1, K + 1)[:, None]
    interior_pair = (a >= K) & (a + k <= K + n - 1)
    keep = jnp.asarray(~interior_pair, op.right_weighted.dtype)
    return PairOperator(op.right_weighted * keep, op.left_weighted * keep, op.volumes)


def boundary_frozen(frozen: Frozen) -> Frozen:
    """``frozen`` with its pair operator reduced to the pairs that reach a ghost
    (:func:`boundary_operator`)."""
    return frozen._replace(operator=boundary_operator(frozen.operator))


def volume_rates(model, frozen: Frozen, edges: Frozen, state, t):
    """``(source, outflow)`` volume rates (m^2/s) at ``(state, t)``: ``sum_i w_i R_i`` of the
    effects, and ``-sum_i w_i dh_i/dt`` of the scheme's pair sums over ``edges``
    (:func:`boundary_frozen` of ``frozen``)."""
    w = frozen.operator.volumes
    through_ends = model.scheme_tendency(state, edges).dh
    dh, _, _ = total_terms(model.effects, frozen.effects, t, state, model.effect_fields(frozen))
    source = jnp.zeros((), model.dtype) if dh is None else jnp.sum(w * jnp.broadcast_to(dh, w.shape))
    return source, -jnp.sum(w * through_ends)


@partial(jit, static_argnames=("model", "integrator", "fixed_dt"))
def _budget_program(model, integrator, fixed_dt, state0, params, n_steps, dt, cfl, max_dt):
    """``n_steps`` steps from ``state0`` with the volumes integrated alongside: the storage at
    the start and the end, the sources, the outflow and the final time. ``max_dt = inf`` caps
    nothing (the minimum with it is exact)."""
    frozen = model.freeze(params)
    edges = boundary_frozen(frozen)

    def body(_, carry):
        s, t, src, out = carry
        result, stages = step(model, frozen, s, t, integrator=integrator, cfl=cfl,
                              dt=dt if fixed_dt else None, max_dt=max_dt, with_stages=True)
        for b, (u, t_s, _) in zip(integrator.b, stages):
            r_src, r_out = volume_rates(model, frozen, edges, u, t_s)
            src, out = src + result.dt * b * r_src, out + result.dt * b * r_out
        return result.state, result.t, src, out

    zero = jnp.zeros((), model.dtype)
    s, t, src, out = jax.lax.fori_loop(0, n_steps, body, (state0, zero, zero, zero))
    w = frozen.operator.volumes
    return jnp.sum(w * state0.h), jnp.sum(w * s.h), src, out, t


def water_budget(problem, n_steps: int, *, integrator=None, cfl=0.9, dt=None, max_dt=None) -> WaterBudget:
    """Run ``n_steps`` steps of ``problem`` from its initial state and close its water budget
    (``integrator``: Euler at first order, SSP-RK3 at second when ``None``)."""
    model, params = problem.model, problem.params
    method = get_integrator(resolve_integrator(integrator, model.order))
    n_steps = check_steps(n_steps)
    if n_steps < 1:
        raise JaxsphError(f"number of steps must be at least 1, got {n_steps}")
    cfl = check_cfl(cfl)
    check_dt(dt)
    if max_dt is None:
        max_dt = problem.scene.max_dt
    check_max_dt(max_dt)
    check_state(problem.state0)
    check_params(params, model.n, model.scheme.datum_free)
    check_step_cap(model.effects, problem.state0.h, dt, max_dt)
    dtype = model.dtype
    state0, params = as_model_arrays(model, (problem.state0, params))
    run = _budget_program(model, method, dt is not None, state0, params, jnp.asarray(n_steps, jnp.int32),
                          jnp.asarray(0.0 if dt is None else dt, dtype), jnp.asarray(cfl, dtype),
                          jnp.asarray(np.inf if max_dt is None else max_dt, dtype))
    start, end, src, out, t = (float(v) for v in run)
    return WaterBudget(start, end, src, out, n_steps, t)
