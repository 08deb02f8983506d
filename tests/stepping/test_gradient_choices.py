"""Gradients that mean what they say: ``jax.grad`` of a rollout loss against central
finite differences of the same loss, with both step choices (a fixed ``dt``, and the CFL step
whose dependence on the state is differentiated), with respect to topography, kernel width,
Manning ``n`` and the initial state, on a wet case and on cases with dry particles.

Directions stay off the kinks documented in the README ("Gradients"): topography directions
avoid pairs whose beds tie (``Z_L = Z_R`` up to the finite-difference step: the pair datum
``min(Z_L, Z_R)`` switches there), and initial-state directions move wet particles only.
Finite differences use steps of 1e-7 (1e-6 m for the kernel width) on a misfit to a target
near the run's end state; their own error (truncation and round-off) is then below 1e-8
relative.

The default run checks one case: the moving wet case with the CFL step (topography, kernel width
and initial state through the differentiated step; the fixed step's gradients are checked
against finite differences in test_gradients.py), and the documented kink at Thacker's centre;
``--full`` runs all three cases with both step choices (Manning ``n``, the dry banks and the dry
front: each case compiles its own loss and gradient, about 20 s).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from conftest import FULL

STEPS = 60
TOL = 1e-6


def central_difference(loss, params, state, d_params, d_state, step):
    move = lambda a, d, s: jax.tree.map(lambda u, v: u + s * step * v, a, d)  # noqa: E731
    plus = loss(move(params, d_params, 1), move(state, d_state, 1))
    minus = loss(move(params, d_params, -1), move(state, d_state, -1))
    return float(plus - minus) / (2 * step)


def zeros_like(tree):
    return jax.tree.map(jnp.zeros_like, tree)


def wet_bump():
    """bump-subcritical with its inflow discharge everywhere (moving, no dry particle); bed
    directions on the bump, where no two neighbouring beds tie."""
    p = jaxsph.setup("bump-subcritical", 50, max_ratio=1.5)
    start = jaxsph.State(p.state0.h, jnp.full(50, p.scene.notes["discharge"]))
    return p, start, np.abs(p.x - 10.0) < 1.9, 0.01


def thacker():
    """Thacker's bowl: a wet body between dry banks; the two particles either side of the
    bowl's centre have beds equal to round-off and are left out of bed directions."""
    p = jaxsph.setup("thacker", 50, max_ratio=1.5)
    return p, p.state0, np.abs(p.x - 2.0) > 0.1, 0.002


def ritter_manning():
    """Ritter's dam break onto a dry bed with Manning friction (flat bed: every pair's beds
    tie, so no bed direction)."""
    p = jaxsph.setup("dam-ritter-manning", 50, max_ratio=1.5)
    return p, p.state0, None, 0.05


CASES = {"wet-bump": wet_bump, "thacker": thacker, "ritter-manning": ritter_manning}


@pytest.fixture(scope="module",
                params=[pytest.param((c, s), marks=() if (c, s) == ("wet-bump", "cfl") else FULL)
                        for c in CASES for s in ("fixed", "cfl")],
                ids=lambda v: f"{v[0]}-{v[1]}")
def case(request):
    name, step_choice = request.param
    p, start, bed_mask, dt = CASES[name]()
    dt = dt if step_choice == "fixed" else None
    w = jnp.asarray(p.w)
    # a misfit to a target near the run's own end state keeps the loss small against its
    # derivatives, so that the finite differences' round-off stays far below the tolerance
    end = p.rollout(STEPS, state=start, dt=dt).state
    rng = np.random.default_rng(0)
    target_h = end.h + 1e-3 * jnp.asarray(rng.standard_normal(p.model.n)) * (end.h > 0)
    target_q = end.q + 1e-3 * jnp.asarray(rng.standard_normal(p.model.n)) * (end.h > 0)

    def loss(params, state):
        out = p.rollout(STEPS, state=state, params=params, dt=dt)
        return jnp.sum(w * ((out.state.h - target_h) ** 2 + (out.state.q - target_q) ** 2))

    loss = jax.jit(loss)
    grads = jax.jit(jax.grad(loss, argnums=(0, 1)))(p.params, start)
    return p, start, bed_mask, loss, grads


def check(case, d_params, d_state, step):
    p, start, _, loss, (g_params, g_state) = case
    ad = sum(float(jnp.vdot(a, b)) for a, b in zip(jax.tree.leaves(g_params), jax.tree.leaves(d_params)))
    ad += sum(float(jnp.vdot(a, b)) for a, b in zip(jax.tree.leaves(g_state), jax.tree.leaves(d_state)))
    fd = central_difference(loss, p.params, start, d_params, d_state, step)
    assert np.isfinite(ad) and np.isfinite(fd)
    assert abs(ad - fd) <= TOL * abs(fd), (ad, fd)


def test_gradients_are_finite(case):
    _, _, _, _, grads = case
    assert all(np.all(np.isfinite(np.asarray(v))) for v in jax.tree.leaves(grads))


def test_topography(case):
    p, start, bed_mask, _, _ = case
    if bed_mask is None:
        pytest.skip("flat bed: every pair sits on the datum kink")
    d = np.random.default_rng(1).standard_normal(p.model.n) * bed_mask
    check(case, zeros_like(p.params)._replace(topography=jnp.asarray(d)), zeros_like(start), 1e-7)


def test_kernel_width(case):
    p, start, _, _, _ = case
    check(case, zeros_like(p.params)._replace(kernel_width=jnp.asarray(1.0)), zeros_like(start), 1e-6)


def test_initial_state(case, request):
    p, start, _, _, _ = case
    name = request.node.callspec.id.rsplit("-", 1)[0]
    if name == "ritter-manning":
        pytest.skip("uniform initial depth: the CFL step's largest rate ties over the wet half, "
                    "and the front's thin water is not smooth at finite-difference scale")
    rng = np.random.default_rng(2)
    wet = np.asarray(start.h) > 1e-3
    d_h = rng.standard_normal(p.model.n) * wet * 0.1
    # the discharge of Thacker's body (at rest at t = 0) is left alone: moving it makes the
    # shoreline's wetting steps shift, and finite differences converge only to about 1e-6
    d_q = rng.standard_normal(p.model.n) * wet * 0.1 * (name == "wet-bump")
    check(case, zeros_like(p.params), jaxsph.State(jnp.asarray(d_h), jnp.asarray(d_q)), 1e-7)


def test_manning_coefficient(case):
    p, start, _, _, _ = case
    if not p.params.effects:
        pytest.skip("no friction declared in this scene")
    d = zeros_like(p.params)._replace(effects=jax.tree.map(jnp.ones_like, p.params.effects))
    check(case, d, zeros_like(start), 1e-7)


@FULL
def test_the_tie_of_thacker_centre_is_a_kink():
    """The documented kink: Thacker's two centre particles have equal beds, so the pair datum
    ``min(Z_L, Z_R)`` switches sides with the sign of a bed perturbation and the loss has two
    one-sided derivatives. AD returns a value between them (JAX splits a tie's derivative)."""
    p, start, _, dt = thacker()
    w = jnp.asarray(p.w)
    centre = np.flatnonzero(np.abs(p.x - 2.0) < 0.1)
    d = np.zeros(p.model.n)
    d[centre] = (1.0, 0.3)

    def loss(z):
        out = p.rollout(STEPS, state=start, params=p.params._replace(topography=z), dt=dt)
        return jnp.sum(w * (out.state.h ** 2 + out.state.q ** 2))

    loss = jax.jit(loss)
    z0, d = p.params.topography, jnp.asarray(d)
    ad = float(jnp.vdot(jax.jit(jax.grad(loss))(z0), d))
    step = 1e-7
    forward = float(loss(z0 + step * d) - loss(z0)) / step
    backward = float(loss(z0) - loss(z0 - step * d)) / step
    assert abs(forward - backward) > 1e-3 * abs(ad)
    assert min(forward, backward) < ad < max(forward, backward)
