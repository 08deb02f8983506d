"""Ensembles: one compiled run over many members, equal to the members' own runs.

The finite-difference check of the gradient through the shared CFL step runs with ``--full``
(by default the gradient through it is checked against the 1-device gradient, on two host
devices)."""

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph import JaxsphError, State
from jaxsph.stepping import ensembles
from jaxsph import stepping as solver
from conftest import FULL, compile_events

STEPS = 40



@pytest.fixture(scope="module")
def problem():
    return jaxsph.setup("dam-ritter", 64, jitter=0.2, seed=5)


def member_states(problem, scales):
    h = problem.state0.h[None] * jnp.asarray(scales)[:, None]
    return State(h, jnp.zeros_like(h))


@FULL  # the shared CFL step and the 2-device split are checked in the quick tier
def test_fixed_step_members_equal_their_own_rollouts(problem):
    states = member_states(problem, [0.8, 1.0, 1.3])
    out = problem.ensemble(STEPS, states, dt=1e-3)
    for i in range(3):
        own = problem.rollout(STEPS, State(states.h[i], states.q[i]), dt=1e-3)
        np.testing.assert_allclose(out.state.h[i], own.state.h, rtol=0, atol=4 * np.finfo(float).eps * 1.3)
        np.testing.assert_allclose(out.state.q[i], own.state.q, rtol=0, atol=4 * np.finfo(float).eps * 1.3)
        assert float(out.t[i]) == pytest.approx(STEPS * 1e-3, rel=1e-14)


def test_shared_cfl_step_is_the_smallest_members_step(problem):
    """With dt=None all members take the step of the fastest one: the deepest member's."""
    states = member_states(problem, [0.5, 2.0])
    one = problem.ensemble(1, states)
    deep = solver.step(problem.model, problem.model.freeze(problem.params),
                       State(states.h[1], states.q[1]), 0.0, cfl=0.9)
    shallow = solver.step(problem.model, problem.model.freeze(problem.params),
                          State(states.h[0], states.q[0]), 0.0, cfl=0.9)
    assert float(deep.dt) < float(shallow.dt)
    # (jitted against eager: the CFL rate's sums may round differently, by an ulp)
    np.testing.assert_allclose(np.asarray(one.t), [float(deep.dt)] * 2, rtol=4 * np.finfo(float).eps, atol=0)
    # and the members then agree with their own runs taking that same step
    out = problem.ensemble(STEPS, states)
    assert np.all(np.asarray(out.t) == np.asarray(out.t)[0])
    assert np.all(np.asarray(out.max_courant) <= 0.9 * (1 + 1e-12))
    assert float(out.max_courant[1]) == pytest.approx(0.9, rel=1e-12)  # the deep member sets it


@FULL
def test_members_may_differ_in_parameters(problem):
    """Stacked parameters (one bed per member) against single rollouts with each."""
    beds = [problem.params.topography, problem.params.topography + 0.01 * jnp.sin(jnp.asarray(problem.x))]
    params = ensembles.stack([problem.params._replace(topography=z) for z in beds])
    out = problem.ensemble(STEPS, params=params, dt=1e-3)
    for i, z in enumerate(beds):
        own = problem.rollout(STEPS, params=problem.params._replace(topography=z), dt=1e-3)
        np.testing.assert_allclose(out.state.h[i], own.state.h, rtol=0, atol=4 * np.finfo(float).eps)


def test_an_ensemble_of_one_shape_compiles_once(problem):
    states = member_states(problem, [0.9, 1.1])
    problem.ensemble(5, states)
    again = jaxsph.setup("dam-ritter", 64, jitter=0.2, seed=5)
    other = member_states(again, [1.0, 1.2])
    with compile_events() as seen:
        again.ensemble(5, other)
    assert ensembles._run.__name__ == "_run"
    assert not {"_run", "jit(_run)"} & {name for _, name in seen}, f"the second ensemble compiled again: {seen}"
    assert seen == [], f"the second ensemble traced or compiled: {seen}"


@pytest.mark.parametrize("make, message", [
    (lambda p: (p.state0, p.params), "needs a member axis"),
    (lambda p: (State(p.state0.h[None].repeat(2, 0), p.state0.q[None]), p.params), "shape"),
    (lambda p: (member_states(p, [1.0, -1.0]), p.params), "ensemble member 1"),
    (lambda p: (member_states(p, [1.0, 1.0]),
                ensembles.stack([p.params] * 3)), "disagree in number"),
])
def test_bad_ensembles_are_refused_with_a_clear_message(problem, make, message):
    states, params = make(problem)
    with pytest.raises(JaxsphError, match=message):
        problem.ensemble(3, states, params)


def test_a_failing_member_is_named(problem):
    states = member_states(problem, [1.0, 1.0])
    with pytest.raises(JaxsphError, match="ensemble member"):
        problem.ensemble(30, states, dt=1.0)  # far above the CFL limit: negative depths


SHARDED = textwrap.dedent("""
    import os
    import jaxsph
    jaxsph.host_devices(2)  # JAX's own setting jax_num_cpu_devices: nothing in the environment
    assert "XLA_FLAGS" not in os.environ and "NPROC" not in os.environ
    import jax, jax.numpy as jnp, numpy as np
    jaxsph.enable_x64()
    assert len(jax.devices()) == 2
    p = jaxsph.setup("dam-ritter", 64)  # the lattice: what is split is the same on any particles
    h = p.state0.h[None] * jnp.asarray([0.5, 0.8, 1.0, 2.0])[:, None]
    states = jaxsph.State(h, jnp.zeros_like(h))
    split = p.ensemble(30, states)
    whole = p.ensemble(30, states, devices=jax.devices()[:1])
    assert len(split.state.h.sharding.device_set) == 2
    assert np.array_equal(np.asarray(split.state.h), np.asarray(whole.state.h))
    assert np.array_equal(np.asarray(split.t), np.asarray(whole.t))

    def loss(h, devices):  # through the shared CFL step: a minimum over the members of both devices
        out = p.ensemble(30, jaxsph.State(h, jnp.zeros_like(h)), devices=devices)
        return jnp.sum(out.state.h ** 2)

    g_split = jax.grad(loss)(h, jax.devices())
    g_whole = jax.grad(loss)(h, jax.devices()[:1])
    assert np.all(np.isfinite(np.asarray(g_split)))
    assert np.max(np.abs(g_split - g_whole)) <= 64 * np.finfo(float).eps * np.max(np.abs(g_whole))
    print("ok")
""")


def test_members_split_over_host_devices_give_the_same_result():
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "NPROC", "JAX_NUM_CPU_DEVICES")}
    done = subprocess.run([sys.executable, "-c", SHARDED], capture_output=True, text=True, env=env,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip().endswith("ok")


def test_host_devices_refuses_a_running_backend_with_another_count():
    jnp.zeros(1)  # the backend is running in the test process
    have = len(jax.devices("cpu"))
    jaxsph.host_devices(have)  # same count: fine
    with pytest.raises(JaxsphError, match="already runs"):
        jaxsph.host_devices(have + 1)


@FULL
def test_gradients_flow_through_the_shared_cfl_step():
    """The shared step is a differentiable minimum: the ensemble's gradient matches central
    differences of its loss (a moving bump, bed directions on the bump where beds do not tie)."""
    p = jaxsph.setup("bump-subcritical", 50, max_ratio=1.5)
    q0 = p.scene.notes["discharge"]
    h = p.state0.h[None] * jnp.asarray([1.0, 1.05])[:, None]
    states = State(h, jnp.full(h.shape, q0))

    def loss(z):
        out = p.ensemble(20, states, params=p.params._replace(topography=z), check=False)
        return jnp.sum(out.state.h ** 2 + out.state.q ** 2)

    z0 = p.params.topography
    g = jax.grad(loss)(z0)
    d = jnp.asarray(np.random.default_rng(2).standard_normal(p.model.n) * (np.abs(p.x - 10.0) < 1.9))
    step = 1e-7
    fd = (float(loss(z0 + step * d)) - float(loss(z0 - step * d))) / (2 * step)
    assert abs(float(jnp.vdot(g, d)) - fd) <= 1e-6 * abs(fd)


@pytest.mark.parametrize("call, message", [
    (lambda p: p.ensemble(3, member_states(p, [1.0, 1.1]), checkpoint=2), "not checkpoint"),
    (lambda p: p.ensemble(3, member_states(p, [1.0, 1.1]),
                          params=p.params._replace(kernel_width=jnp.stack([p.params.kernel_width] * 2))),
     "kernel width alone"),
])
def test_more_bad_ensembles_are_refused(problem, call, message):
    with pytest.raises(JaxsphError, match=message):
        call(problem)


def test_states_given_as_lists_are_taken():
    p = jaxsph.setup("dam-ritter", 20)
    h = [list(np.asarray(p.state0.h)), list(np.asarray(p.state0.h) * 1.1)]
    out = p.ensemble(3, State(h, [[0.0] * 20] * 2), dt=1e-3)
    assert out.state.h.shape == (2, 20)


def test_a_custom_method_with_list_tableaux_is_hashable():
    rk = jaxsph.ExplicitRK("mid", a=[[0.5]], b=[0.0, 1.0], c=[0.0, 0.5])
    hash(rk)
    p = jaxsph.setup("dam-ritter", 20)
    solver.track_depth(p.model, p.state0, p.params, 0.01, integrator=rk)
