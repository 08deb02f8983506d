"""Gradients of rollouts with respect to topography and kernel width (``jax.grad``) against
central finite differences.

Start: the bump-subcritical channel with its inflow discharge everywhere (``h = h_out - Z``,
``q = 4.42``). A start exactly at rest is avoided on purpose: there the mass flux of the
pairs ahead of the inflow wave is exactly (or almost) zero, the upwind choice of ``X_ij``
switches sides with the sign of a perturbation, and the rollout has one-sided derivatives only.

Finite differences: step 1e-7 (topography, metres) and 1e-6 (kernel width, metres); their own
error is below 1e-7 relative here, an order below the 1e-6 acceptance bound.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph

N, STEPS, DT = 100, 200, 0.01


@pytest.fixture(scope="module", params=["wb", "hydrodynamic"])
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


def test_checkpointed_rollout_gives_the_same_gradient(problem):
    p, loss, grad = problem
    start = jaxsph.State(p.state0.h, jnp.full(N, p.scene.notes["discharge"]))

    def loss_ckpt(params):
        out = p.rollout(STEPS, state=start, params=params, dt=DT, checkpoint=True)
        return jnp.sum(out.state.h ** 2)

    def loss_plain(params):
        out = p.rollout(STEPS, state=start, params=params, dt=DT)
        return jnp.sum(out.state.h ** 2)

    a = jax.jit(jax.grad(loss_ckpt))(p.params)
    b = jax.jit(jax.grad(loss_plain))(p.params)
    # Same arithmetic, but XLA may fuse and order the recomputed sums differently:
    # allow the round-off of 200 steps of accumulation (about 1e4 eps).
    np.testing.assert_allclose(np.asarray(a.topography), np.asarray(b.topography), rtol=1e-11,
                               atol=1e-11 * np.abs(np.asarray(b.topography)).max())
    np.testing.assert_allclose(float(a.kernel_width), float(b.kernel_width), rtol=1e-11)


def test_gradient_through_cfl_steps_and_dry_states_is_finite():
    """CFL-stepped rollout of the dry dam break: stop_gradient on dt, safe sqrt and q/h."""
    p = jaxsph.setup("dam-ritter", 60, max_ratio=1.5)

    def loss(params):
        return jnp.sum(p.rollout(50, params=params).state.h ** 2)

    g = jax.jit(jax.grad(loss))(p.params)
    assert np.all(np.isfinite(np.asarray(g.topography))) and np.isfinite(float(g.kernel_width))
