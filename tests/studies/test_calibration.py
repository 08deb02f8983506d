"""``jaxsph.calibrate`` and ``jaxsph.ensemble``: twin experiments that recover known parameters,
bounds, the initial state following the candidate bed, batched rollouts (one compiled program
per problem, fits and start), bad input. The default run fits the bump of the twin experiment;
``--full`` adds the parametric bump, Manning's n from gauges and the kernel width.
"""


import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

import jaxsph
from conftest import FULL, compile_events
from jaxsph.studies.calibration import fixed_step, gauge_matrix, make_loss


@pytest.fixture(scope="module")
def bump_twin():
    """Observations: the free surface of bump-subcritical (N = 50) every 2 s up to 10 s,
    started from the lake at rest at the outflow level over the true bump."""
    p = jaxsph.setup("bump-subcritical", 50)
    times = np.arange(2.0, 10.1, 2.0)
    start = jaxsph.lake_at_rest(2.0)
    dt = fixed_step(p, [jaxsph.Snapshots(times, 0)], 0.5, p.state0, p.params)
    z_true = np.asarray(p.params.topography)
    truth = jaxsph.ensemble(p, [jaxsph.Topography()], z_true[None], int(round(10.0 / dt)), dt=dt,
                            initial=start, save_every=int(round(2.0 / dt)))
    observed = jaxsph.Snapshots(times, np.asarray(truth.history[0][0]) + z_true)
    return p, observed, start, dt, z_true


def test_twin_experiment_recovers_the_bump_from_a_flat_bed(bump_twin):
    p, observed, start, dt, z_true = bump_twin
    fit = jaxsph.calibrate(p, [jaxsph.Topography(initial=np.zeros(p.model.n))], [observed],
                           iterations=150, dt=dt, initial=start, learning_rate=0.5, progress=False)
    z = fit.values["topography"]
    assert abs(z.max() - z_true.max()) <= 0.02 * z_true.max()
    assert np.abs(z - z_true).max() < 0.01
    assert fit.loss <= 1e-4 * fit.start_loss
    assert z.min() >= 0.0  # the bound Z >= 0 held from the flat start on
    assert len(fit.history) == 150 and all(np.isfinite(it.grad_norm) for it in fit.history)
    # the initial state followed the candidate bed: a lake at rest at 2 m over the fitted bump
    np.testing.assert_array_equal(np.asarray(fit.state0.h), np.maximum(2.0 - z, 0.0))


@FULL  # a second fit of the bump (the default run: the twin experiment above)
def test_parametric_bump_and_smoothness_penalty(bump_twin):
    p, observed, start, dt, z_true = bump_twin
    loss, layout, values, _ = make_loss(p, [jaxsph.Bump(initial=(0.2, 10.0, 2.0))], [observed], dt=dt,
                                        initial=start)
    # the true bump (height 0.2, centre 10, half-width 2) reproduces the observations
    assert float(loss(jnp.asarray(values))) <= 1e-24
    smooth, _, flat, _ = make_loss(p, [jaxsph.Topography(initial=z_true, smoothness=2.0)], [observed],
                                   dt=dt, initial=start)
    expected = 2.0 * np.sum(np.diff(z_true) ** 2 / np.diff(p.x))
    assert float(smooth(jnp.asarray(flat))) == pytest.approx(expected, rel=1e-12)


@FULL  # a second kind of fit (the default run: the twin experiment)
def test_manning_coefficient_from_gauges():
    p = jaxsph.setup("dam-stoker-manning", 60)
    times = np.arange(0.5, 6.01, 0.5)
    dt = fixed_step(p, [jaxsph.Snapshots(times, 0)], 0.5, p.state0, p.params)
    fit_n = [jaxsph.EffectCoefficient(0)]
    positions = [3.0, 5.5, 7.0]
    loss, _, _, n_steps = make_loss(p, fit_n, [jaxsph.Gauges(positions, times, np.zeros((12, 3)))], dt=dt)
    truth = jaxsph.ensemble(p, fit_n, [[0.01]], n_steps, dt=dt, save_every=int(round(0.5 / dt)))
    m = gauge_matrix(p.x, positions)
    observed = jaxsph.Gauges(positions, times, np.asarray(truth.history[0][0] + p.params.topography) @ m.T)
    # a short momentum memory (b1 = 0.5) damps Adam's overshoot on a single coefficient
    fit = jaxsph.calibrate(p, [jaxsph.EffectCoefficient(0, initial=0.03)], [observed], iterations=40,
                           dt=dt, optimizer=optax.adam(0.05, b1=0.5), progress=False)
    assert fit.values["effect"][0] == pytest.approx(0.01, rel=0.01)
    assert fit.loss <= 1e-4 * fit.start_loss


@FULL  # a third kind of fit; boxes and starts: the input checks below
def test_kernel_width_stays_admissible():
    p = jaxsph.setup("dam-stoker", 60, max_ratio=1.6)
    h_exact, _ = p.scene.exact(p.x, np.asarray(p.params.topography), 2.0)
    width = jaxsph.KernelWidth()
    low, high = width.bounds(p)
    assert low < float(p.params.kernel_width) < high <= 1.6 * p.dx
    fit = jaxsph.calibrate(p, [width], [jaxsph.FinalState(2.0, h_exact, quantity="h")], iterations=15,
                           learning_rate=0.2, progress=False)
    assert low <= float(fit.values["kernel_width"]) <= high
    assert fit.loss < fit.start_loss
    assert fit.params.kernel_width == pytest.approx(float(fit.values["kernel_width"]))


def test_ensemble_members_equal_single_rollouts_and_ghosts_follow_the_bed():
    p = jaxsph.setup("bump-subcritical", 40)
    bumps = [jaxsph.Bump(initial=(0.2, 10.0, 2.0))]
    batch = np.array([[0.1, 10.0, 2.0], [0.2, 9.5, 2.5], [0.25, 10.5, 1.0]])
    out = jaxsph.ensemble(p, bumps, batch, 50, dt=0.02, initial=jaxsph.lake_at_rest(2.0))
    assert out.state.h.shape == (3, 40)
    left, right = p.model.ghost_positions()
    for i, values in enumerate(batch):
        z = np.asarray(bumps[0].bed(jnp.asarray(values), p.x))
        ghosts = (bumps[0].bed(jnp.asarray(values), left), bumps[0].bed(jnp.asarray(values), right))
        params = p.params._replace(topography=jnp.asarray(z), ghost_topography=ghosts)
        single = p.rollout(50, state=jaxsph.State(jnp.maximum(2.0 - z, 0.0), jnp.zeros(40)),
                           params=params, dt=0.02)
        np.testing.assert_allclose(np.asarray(out.state.h[i]), np.asarray(single.state.h), rtol=0, atol=1e-13)
    assert not np.allclose(np.asarray(out.state.h[0]), np.asarray(out.state.h[1]))


def test_second_ensemble_compiles_nothing():
    """Equal fits (array fields such as a Topography's start are arguments), an equal start
    (lake_at_rest compares by value), a second setup of the same problem, other candidate values
    and another dt run the programs already compiled."""
    p = jaxsph.setup("bump-subcritical", 30)
    z = np.asarray(p.params.topography)
    first = jaxsph.ensemble(p, [jaxsph.Bump()], [[0.2, 10.0, 2.0], [0.1, 9.0, 1.5]], 20, dt=0.02,
                            initial=jaxsph.lake_at_rest(2.0))
    jaxsph.ensemble(p, [jaxsph.Topography(initial=z)], np.stack([z, 0.5 * z]), 20, dt=0.02,
                    initial=jaxsph.lake_at_rest(2.0), save_every=5)
    again = jaxsph.setup("bump-subcritical", 30)
    with compile_events() as seen:
        same = jaxsph.ensemble(again, [jaxsph.Bump()], [[0.2, 10.0, 2.0], [0.1, 9.0, 1.5]], 20, dt=0.02,
                               initial=jaxsph.lake_at_rest(2.0))
        jaxsph.ensemble(again, [jaxsph.Bump()], [[0.25, 10.5, 2.5], [0.0, 9.0, 1.0]], 20, dt=0.015,
                        initial=jaxsph.lake_at_rest(2.0))
        jaxsph.ensemble(again, [jaxsph.Topography(initial=np.zeros(30))], np.stack([0.9 * z, z]), 20,
                        dt=0.01, initial=jaxsph.lake_at_rest(2.0), save_every=5)
    assert seen == [], f"a second ensemble traced or compiled again: {seen}"
    np.testing.assert_array_equal(np.asarray(same.state.h), np.asarray(first.state.h))
    with pytest.raises(jaxsph.JaxsphError, match="fixed time step"):
        jaxsph.ensemble(p, [jaxsph.Bump()], [[0.2, 10.0, 2.0]], 20, dt=None)


@pytest.mark.parametrize("bad, message", [
    (dict(observations=[]), "at least one observation"),
    (dict(fit=[]), "at least one quantity"),
    (dict(observations=[jaxsph.FinalState(1.0, np.zeros(7))]), "shape"),
    (dict(observations=[jaxsph.FinalState(1.0, np.zeros(30), quantity="u")]), "unknown observed quantity"),
    (dict(observations=[jaxsph.FinalState(1.0, np.full(30, np.nan))]), "NaN"),
    (dict(observations=[jaxsph.FinalState(1.0, np.zeros(30))], dt=0.3), "whole numbers"),
    (dict(fit=[jaxsph.Topography(initial=-np.ones(30))]), "outside its bounds"),
    (dict(fit=[jaxsph.EffectCoefficient(0)]), "no effect number 0"),
    (dict(iterations=-1), "iterations"),
    (dict(observations=[jaxsph.FinalState(0.0, np.zeros(30))]), "positive and finite"),
    (dict(observations=[jaxsph.FinalState(1.0, np.zeros(30))], dt=0.0), "time step"),
    (dict(observations=[jaxsph.Snapshots([1 / 3, 2 / 3], np.zeros((2, 30)))]), "common spacing"),
    (dict(observations=[jaxsph.FinalState(1.0, np.zeros(30))], dt=1e-7), "more than"),
    # issue 33: each of these ran (or gave a traceback) before
    (dict(observations=[jaxsph.FinalState(1.0, np.zeros(30), weight=-1.0)]), "weight must be at least 0"),
    (dict(observations=[jaxsph.FinalState(1.0, np.zeros(30), weight=np.nan)]), "weight must be finite"),
    (dict(learning_rate=np.inf), "learning_rate must be finite"),
    (dict(learning_rate=-0.1), "learning_rate must be positive"),
    (dict(tol=np.nan), "tol .* must be finite"),
    (dict(fit=[jaxsph.Topography(smoothness=-1.0)]), "smoothness.* must be at least 0"),
    (dict(fit=[jaxsph.Topography(initial=np.zeros(7))]), r"one value per particle \(30\)"),
    (dict(fit=[jaxsph.Topography(initial=np.zeros(30) + 1j)]), "must be real numbers"),
    (dict(fit=[jaxsph.InitialDepth(initial="deep")]), "must be real numbers"),
    (dict(observations=[jaxsph.Snapshots([], np.zeros((0, 30)))]), "observes no times"),
    (dict(observations=[jaxsph.FinalState(1.0, np.zeros(30))], dt="abc"), "time step must be"),
])
def test_bad_calibration_input_is_refused(bad, message):
    p = jaxsph.setup("dam-stoker", 30)
    options = dict(fit=[jaxsph.Topography()], observations=[jaxsph.FinalState(1.0, np.zeros(30))],
                   iterations=1, progress=False)
    options.update(bad)
    with pytest.raises(jaxsph.JaxsphError, match=message):
        jaxsph.calibrate(p, options.pop("fit"), options.pop("observations"), **options)


def test_gauges_outside_the_particles_are_refused():
    with pytest.raises(jaxsph.JaxsphError, match="gauge positions"):
        gauge_matrix(np.linspace(0.5, 9.5, 10), [0.1])


@FULL  # checkpointed rollouts: tests/stepping/test_gradients.py in the default run
def test_checkpointed_loss_with_saved_frames_equals_the_plain_one(bump_twin):
    """Observation intervals are the outer checkpoint level (a final-state loss keeps every
    level inside its one interval): the same steps in the same order as a plain scan."""
    p, observed, start, dt, z_true = bump_twin
    final = jaxsph.FinalState(10.0, observed.values[-1])
    for observations in ([observed], [final]):
        values = jnp.asarray(z_true * 0.9)
        results = []
        for checkpoint in (False, True, 3):
            loss, _, _, _ = make_loss(p, [jaxsph.Topography()], observations, dt=dt, initial=start,
                                      checkpoint=checkpoint)
            results.append(jax.jit(jax.value_and_grad(loss))(values))
        (v0, g0), *others = results
        for v, g in others:
            assert float(v) == float(v0)
            assert np.max(np.abs(np.asarray(g - g0))) <= 1e-12 * np.max(np.abs(np.asarray(g0)))


def test_still_start_needs_a_step_and_kernel_width_starts_inside_its_box():
    p = jaxsph.setup("dam-stoker", 30)
    still = jaxsph.State(jnp.ones(30), jnp.zeros(30))
    # still water still carries waves (rate > 0); only a dry, still bed gives no CFL step
    assert fixed_step(p, [jaxsph.FinalState(1.0, 0)], 0.5, still, p.params) > 0
    dry = jaxsph.State(jnp.zeros(30), jnp.zeros(30))
    with pytest.raises(jaxsph.JaxsphError, match="pass dt"):
        fixed_step(p, [jaxsph.FinalState(1.0, 0)], 0.5, dry, p.params)
    # without max_ratio the neighbourhood fits the problem's width exactly: the box still holds it
    low, high = jaxsph.KernelWidth().bounds(p)
    assert low < float(p.params.kernel_width) <= high


def test_ghost_topography_of_the_wrong_shape_is_refused():
    p = jaxsph.setup("bump-subcritical", 30)
    k = p.model.neighbourhood.offsets
    bad = p.params._replace(ghost_topography=(jnp.zeros(k + 1), jnp.zeros(k + 1)))
    with pytest.raises(jaxsph.JaxsphError, match="ghost_topography"):
        p.rollout(2, params=bad, dt=0.01)


def test_boxes_follow_the_physics():
    chezy = jaxsph.Scene("chezy-dam", "dam break with Chezy friction", (0.0, 10.0),
                         topography=lambda x: 0 * x,
                         initial=lambda x, z, dtype: (np.where(x < 5, 0.005, 0.001), 0 * x),
                         left=jaxsph.Wall(), right=jaxsph.Wall(), kind="unsteady", t_final=1.0,
                         effects=(jaxsph.Chezy(40.0),))
    p = jaxsph.setup(chezy, 30)
    low, _ = jaxsph.EffectCoefficient(0).bounds(p)
    assert np.all(np.asarray(low) > 0)  # C = 0 would be infinite friction
    with pytest.raises(jaxsph.JaxsphError, match="needs Z >= 0"):
        jaxsph.Topography(lower=-1.0).bounds(jaxsph.setup("dam-stoker", 30, scheme="poster"))
    assert jaxsph.Topography(lower=-1.0).bounds(p) == (-1.0, None)  # wb is datum-free
