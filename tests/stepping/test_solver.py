"""Time stepping, forward runs and input checking.

With ``--full`` only: chunking on a jittered dam break (the steady stop's chunking runs by
default), ``vmap`` of a whole rollout (the ensembles, a ``vmap`` of rollouts, are checked against
single rollouts by default in test_ensembles.py) and the largest CFL number of a rollout (checked
by default there too, and a fixed step above the limit in test_status.py)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from conftest import EPS, FULL
from jaxsph.stepping import integrate


@FULL
def test_chunking_does_not_change_results():
    p = jaxsph.setup("dam-ritter", 80, jitter=0.2)
    a = integrate(p.model, p.state0, p.params, 6.0, chunk_steps=7)
    b = integrate(p.model, p.state0, p.params, 6.0, chunk_steps=100_000)
    assert a.steps == b.steps and a.t == b.t == 6.0
    np.testing.assert_array_equal(np.asarray(a.state.h), np.asarray(b.state.h))
    np.testing.assert_array_equal(np.asarray(a.state.q), np.asarray(b.state.q))


def test_steady_stop_does_not_depend_on_chunking():
    p = jaxsph.setup("bump-transcritical", 60)
    a = integrate(p.model, p.state0, p.params, 500.0, steady_tol=1e-6, chunk_steps=13)
    b = integrate(p.model, p.state0, p.params, 500.0, steady_tol=1e-6, chunk_steps=5000)
    assert a.converged and b.converged and a.steps == b.steps
    np.testing.assert_array_equal(np.asarray(a.state.h), np.asarray(b.state.h))


def test_forward_run_matches_scan_rollout():
    p = jaxsph.setup("dam-stoker", 80)
    r = jaxsph.run(p, t_final=6.0)
    out = p.rollout(r.steps - 1)  # the last forward step is shortened to land on t = 6
    assert float(out.t) < 6.0
    last = jaxsph.step(p.model, p.model.freeze(p.params), out.state, out.t, t_stop=6.0)
    assert float(last[1]) == 6.0
    np.testing.assert_allclose(np.asarray(last[0].h), r.h, rtol=1e-14, atol=0)


def test_saved_frames_and_history():
    r = jaxsph.simulate("dam-stoker", 60, save_every=1.5)
    np.testing.assert_allclose(r.times, [0, 1.5, 3.0, 4.5, 6.0])
    assert r.history_h.shape == (5, 60)
    np.testing.assert_array_equal(r.history_h[-1], r.h)
    roll = jaxsph.setup("dam-stoker", 60).rollout(40, save_every=10)
    assert roll.history.h.shape == (4, 60) and roll.times.shape == (4,)


def test_steady_scene_reports_convergence_and_max_time():
    r = jaxsph.simulate("bump-subcritical", 60)
    assert r.converged and r.residual <= jaxsph.get_scene("bump-subcritical").steady_tol
    short = jaxsph.simulate("bump-subcritical", 60, t_final=5.0)
    assert short.converged is None and short.t == 5.0
    capped = jaxsph.simulate("bump-subcritical", 60, steady_tol=1e-30, t_final=20.0)
    assert capped.converged is False and capped.t == 20.0


def test_float32_runs():
    """A float32 problem computes in float32: its arrays are float32, and its answer differs from
    the float64 one by float32 round-off, far beyond float64 round-off (were the dtype ignored,
    the two runs would agree bit for bit). Measured: max |h32 - h64| = 6.5e-10 m = 0.13
    float32 ulps of h_max = 5e-3 m, i.e. 1e6 float64 ulps."""
    r = jaxsph.simulate("dam-stoker", 100, dtype="float32")
    r64 = jaxsph.simulate("dam-stoker", 100)
    assert abs(r.l1_error() - r64.l1_error()) < 1e-7
    p = jaxsph.setup("dam-stoker", 100, dtype="float32")
    assert p.state0.h.dtype == jnp.float32 and p.params.topography.dtype == jnp.float32
    out = integrate(p.model, p.state0, p.params, 6.0)
    assert out.state.h.dtype == jnp.float32 and out.state.q.dtype == jnp.float32
    np.testing.assert_array_equal(np.asarray(out.state.h, np.float64), r.h)
    h_max = float(np.max(r64.h))
    difference = float(np.max(np.abs(r.h - r64.h)))
    assert 1e3 * EPS * h_max < difference <= 1e3 * float(np.finfo(np.float32).eps) * h_max


def test_a_problem_passed_as_a_scene_gets_a_short_message():
    problem = jaxsph.setup("dam-stoker", 40)
    with pytest.raises(jaxsph.JaxsphError, match="not a Problem") as refused:
        jaxsph.simulate(problem)
    assert "jaxsph.run(problem)" in str(refused.value) and len(str(refused.value)) < 400


@pytest.mark.parametrize("kwargs, message", [
    (dict(scene="nowhere"), "unknown scene"),
    (dict(scene=3), "not a int"),
    (dict(scheme="magic"), "unknown scheme"),
    (dict(kernel="gauss"), "unknown kernel"),
    (dict(integrator="rk4"), "unknown integrator"),
    (dict(flux="roe"), "unknown flux"),
    (dict(cfl=0.0), "CFL"),
    (dict(cfl=1.5), "CFL"),
    (dict(cfl=float("nan")), "CFL"),
    (dict(jitter=-0.2), "non-negative"),
    (dict(n_particles=1), "at least 2"),
    (dict(ratio=-1.0), "positive"),
    (dict(t_final=-1.0), "positive"),
    (dict(dtype="float16"), "dtype"),
    (dict(correction="magic"), "correction"),
])
def test_bad_input_is_refused(kwargs, message):
    args = dict(scene="dam-stoker", n_particles=40)
    args.update(kwargs)
    with pytest.raises(jaxsph.JaxsphError, match=message):
        jaxsph.simulate(**args)


def test_bad_states_and_params_are_refused():
    p = jaxsph.setup("dam-stoker", 40)
    bad_h = jaxsph.State(p.state0.h.at[3].set(-1e-3), p.state0.q)
    with pytest.raises(jaxsph.JaxsphError, match="negative depth"):
        p.rollout(3, state=bad_h)
    nan_q = jaxsph.State(p.state0.h, p.state0.q.at[0].set(jnp.nan))
    with pytest.raises(jaxsph.JaxsphError, match="NaN"):
        p.rollout(3, state=nan_q)
    with pytest.raises(jaxsph.JaxsphError, match="non-negative"):
        poster = jaxsph.setup("dam-stoker", 40, scheme="poster")
        poster.rollout(3, params=poster.params._replace(topography=poster.params.topography - 1.0))
    p.rollout(3, params=p.params._replace(topography=p.params.topography - 1.0))  # datum-free wb
    with pytest.raises(jaxsph.JaxsphError, match="one value per particle"):
        p.rollout(3, params=p.params._replace(topography=jnp.zeros(7)))


def test_blow_up_is_reported_not_returned():
    """A fixed step far beyond the CFL limit: a clear error, not a silent NaN."""
    p = jaxsph.setup("dam-stoker", 60)
    with pytest.raises(jaxsph.JaxsphError, match="non-finite|negative"):
        jaxsph.run(p, dt=5.0, t_final=500.0)


@FULL
def test_rollout_is_vmappable_over_topography():
    """``jax.vmap`` of a whole fixed-step rollout over a batch of topographies: each member
    equals its own single rollout to round-off (bit for bit, measured); the lake stays at rest
    and the halved bump, no longer in balance with the depth, moves."""
    p = jaxsph.setup("lake-immersed", 40)
    zs = jnp.stack([p.params.topography, p.params.topography * 0.5])
    dt = 0.9 / float(np.max(np.asarray(p.tendency().rate)))

    def final(z):
        return p.rollout(50, params=p.params._replace(topography=z), dt=dt).state

    batch = jax.jit(jax.vmap(final))(zs)
    h_scale = float(np.max(np.asarray(p.state0.h)))
    q_scale = h_scale * np.sqrt(9.81 * h_scale)
    for i, z in enumerate(zs):
        single = jax.jit(final)(z)
        assert np.max(np.abs(np.asarray(batch.h[i]) - np.asarray(single.h))) <= 16 * EPS * h_scale
        assert np.max(np.abs(np.asarray(batch.q[i]) - np.asarray(single.q))) <= 16 * EPS * q_scale
    np.testing.assert_array_equal(np.asarray(batch.q[0]), 0.0)
    np.testing.assert_array_equal(np.asarray(batch.h[0]), np.asarray(p.state0.h))
    assert np.max(np.abs(np.asarray(batch.q[1]))) > 1e-3 * q_scale


@FULL
def test_rollout_reports_the_largest_cfl_number():
    p = jaxsph.setup("dam-stoker", 80)
    assert float(p.rollout(50, cfl=0.7).max_courant) <= 0.7 * (1 + 1e-12)
    k = p.tendency()
    dt = 2.0 / float(np.max(np.asarray(k.rate)))
    assert float(p.rollout(3, dt=dt).max_courant) >= 2.0 * (1 - 1e-12)


def test_integrate_refuses_empty_chunks_and_bad_steps():
    p = jaxsph.setup("dam-stoker", 40)
    with pytest.raises(jaxsph.JaxsphError, match="chunk_steps"):
        integrate(p.model, p.state0, p.params, 1.0, chunk_steps=0)
    with pytest.raises(jaxsph.JaxsphError, match="time step"):
        integrate(p.model, p.state0, p.params, 1.0, dt=-0.1)


@pytest.mark.parametrize("t_final, save_every", [(0.01, None), (0.9, 0.3)])
def test_float32_runs_reach_stop_times_that_round_down(t_final, save_every):
    """issue 33: float32(0.01) and float32(0.9) are below the float64 values, so the host saw
    the loop stop short of them and reported a stall; it now compares with the stop times as
    the loop holds them."""
    r = jaxsph.simulate("dam-stoker", 40, dtype="float32", t_final=t_final, save_every=save_every)
    assert r.t == float(np.float32(t_final))
    if save_every:
        assert np.array_equal(r.times, np.asarray([0.0, 0.3, 0.6, 0.9], np.float32).astype(np.float64))
