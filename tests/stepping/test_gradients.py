"""Gradients of rollouts with respect to topography and kernel width (``jax.grad``) against
central finite differences.

Start: the bump-subcritical channel with its inflow discharge everywhere (``h = h_out - Z``,
``q = 4.42``). A start exactly at rest is avoided on purpose: there the mass flux of the
pairs ahead of the inflow wave is exactly (or almost) zero, the upwind choice of ``X_ij``
switches sides with the sign of a perturbation, and the rollout has one-sided derivatives only.

Finite differences: step 1e-7 (topography, metres) and 1e-6 (kernel width, metres); their own
error is below 1e-7 relative here, an order below the 1e-6 acceptance bound.

The default run checks ``wb`` (the fixed step; checkpointed: the CFL step, 2 levels) and the
dry dam break; ``--full`` adds ``hydrodynamic`` (its gradient programs take about 20 s to
compile) and the checkpointed fixed step (2 and 3 levels).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from conftest import FULL, require_full
from jaxsph.model import Frozen

N, STEPS, DT = 100, 200, 0.01


@pytest.fixture(scope="module", params=["wb", pytest.param("hydrodynamic", marks=FULL)])
def problem(request):
    """``hydrodynamic``: every pair of this start is fully hydrodynamic (``Fr^2 <= 0.34``), so the
    derivatives run through the Newton reconstruction (implicit-function step)."""
    p = jaxsph.setup("bump-subcritical", N, max_ratio=1.5, scheme=request.param)
    h_exact, q_exact = p.scene.exact(p.x, np.asarray(p.params.topography), 0.0)
    start = jaxsph.State(p.state0.h, jnp.full(N, p.scene.notes["discharge"]))
    w = jnp.asarray(p.w)
    if request.param == "hydrodynamic":
        assert np.all(p.share(start) == 1.0)

    def loss(params):
        out = p.rollout(STEPS, state=start, params=params, dt=DT)
        return jnp.sum(w * ((out.state.h - h_exact) ** 2 + (out.state.q - q_exact) ** 2))

    return p, jax.jit(loss), jax.jit(jax.grad(loss))


def central_difference(loss, params, direction, step):
    plus = jax.tree.map(lambda a, d: a + step * d, params, direction)
    minus = jax.tree.map(lambda a, d: a - step * d, params, direction)
    return (loss(plus) - loss(minus)) / (2 * step)


def test_gradient_wrt_kernel_width(problem):
    p, loss, grad = problem
    g = grad(p.params)
    assert np.isfinite(float(g.kernel_width))
    direction = jaxsph.Params(jnp.zeros(N), jnp.asarray(1.0))
    fd = float(central_difference(loss, p.params, direction, 1e-6))
    assert abs(fd - float(g.kernel_width)) <= 1e-6 * abs(fd)


def test_gradient_wrt_topography(problem):
    p, loss, grad = problem
    g = np.asarray(grad(p.params).topography)
    assert np.all(np.isfinite(g))
    fd = np.array([
        float(central_difference(loss, p.params,
                                 jaxsph.Params(jnp.zeros(N).at[i].set(1.0), jnp.asarray(0.0)), 1e-7))
        for i in range(N)
    ])
    assert np.linalg.norm(fd - g) <= 1e-6 * np.linalg.norm(fd)


@pytest.mark.parametrize("dt", [pytest.param(DT, marks=FULL), None], ids=["fixed", "cfl"])
def test_checkpointed_rollout_gives_the_same_values_and_gradients(problem, dt, request):
    """Nested checkpointing (2 levels; 3 too for wb with a fixed step, which runs with ``--full``
    as does hydrodynamic; the default run checks wb with the CFL step) recomputes the same steps in the same order: the
    loss is bitwise equal, the topography gradient equal to 1e-12 of its largest entry and the
    kernel-width gradient to 1e-12 of the sum of the magnitudes of its contributions (a sum over
    every pair weight of every step, with cancellation: for this case about 1e5 times larger
    than the result)."""
    p, _, _ = problem
    model = p.model
    levels = (True, 3) if (model.scheme.name, dt) == ("wb", DT) else (True,)
    if model.scheme.name == "hydrodynamic" and dt is None:
        pytest.skip("hydrodynamic: fixed step only (its programs take long to compile)")
    if model.scheme.name == "hydrodynamic":  # checkpointing is the solver's, the same for every scheme
        require_full(request, "checkpointing the hydrodynamic rollout (wb checks it in the default run)")
    start = jaxsph.State(p.state0.h, jnp.full(N, p.scene.notes["discharge"]))

    def loss(params, checkpoint):
        out = p.rollout(STEPS + 3, state=start, params=params, dt=dt, checkpoint=checkpoint)
        return jnp.sum(out.state.h ** 2)

    def plain_loss(op, params):
        """The plain rollout's loss as a function of the pair operator too (frozen by hand), so
        that one gradient gives both the topography gradient and the width's contributions."""
        def freeze(q):
            return Frozen(op, model.extended_topography(q.topography), model.effect_parameters(q))
        object.__setattr__(model, "freeze", freeze)
        try:
            return loss(params, False)
        finally:
            object.__delattr__(model, "freeze")

    op = model.operator(p.params.kernel_width)
    value, (d_op, d_params) = jax.jit(jax.value_and_grad(plain_loss, argnums=(0, 1)))(op, p.params)
    d_w = jax.jvp(model.operator, (p.params.kernel_width,), (jnp.asarray(1.0),))[1]
    contributions = [u * v for u, v in zip(d_op, d_w)]
    width_grad = sum(float(jnp.sum(c)) for c in contributions)
    scale = sum(float(jnp.sum(jnp.abs(c))) for c in contributions)
    b = np.asarray(d_params.topography)
    for checkpoint in levels:
        nested = jax.jit(jax.value_and_grad(lambda q: loss(q, checkpoint)))(p.params)
        assert float(nested[0]) == float(value)
        a = np.asarray(nested[1].topography)
        assert np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(b))
        assert abs(float(nested[1].kernel_width) - width_grad) <= 1e-12 * scale


def test_gradient_through_cfl_steps_and_dry_states_is_finite():
    """CFL-stepped rollout of the dry dam break: stop_gradient on dt, safe sqrt and q/h."""
    p = jaxsph.setup("dam-ritter", 60, max_ratio=1.5)

    def loss(params):
        return jnp.sum(p.rollout(50, params=params).state.h ** 2)

    g = jax.jit(jax.grad(loss))(p.params)
    assert np.all(np.isfinite(np.asarray(g.topography))) and np.isfinite(float(g.kernel_width))
