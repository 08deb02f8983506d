"""Scheme ``hydrodynamic``: moving steady states preserved to round-off.

Tolerances, in units of the problem: depths are O(1) m and discharges O(1)-O(10) m^2/s, so the
acceptance bound 1e-12 is about 5e3 eps of either; L1 errors (m^2) of 1e-10 allow the steady
tolerance 1e-12 times the domain (25 m) and the relaxation constant. The larger cases (N = 200,
400, jittered N = 200, the comparison tables) are in ``benchmarks/steady_states.py``.

Quick tier: the exact start on 30 % jitter (subcritical), the fv weights, float32, the supercritical
and transcritical runs, Ritter's dam and the lakes on the lattice; ``--full`` adds the lattice and
supercritical exact starts, Rusanov, SSP-RK3, the cubic spline, the larger runs, bump-shock, Stoker's
dam and the jittered lakes.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph.scenes import exact
from jaxsph.stepping import track_depth
from jaxsph.schemes.hydrodynamic import CRITICAL_BAND, CRITICAL_RAMP, _hydrodynamic_pair, has_steady_root, steady_candidates, steady_depth_change
from jaxsph.schemes import fields
from conftest import EPS, FULL, full_cases, run_steps
from test_lake_at_rest import shared_lakes

G = 9.81


def exact_state(problem):
    x = problem.x
    h, q = problem.scene.exact(x, problem.scene.topography(x), 0.0)
    return h, q


# --- the steady-state reconstruction on its own ------------------------------------------------

@pytest.mark.parametrize("branch, q, h", [("sub", 4.42, 2.0), ("super", 25.0567, 2.0),
                                          ("sub", 1.53, 0.9), ("super", 0.18, 0.05)])
def test_steady_depth_change_follows_bernoulli(branch, q, h):
    """``h + d`` at bed ``dz`` above matches the bisection root of Bernoulli's relation."""
    dz = np.array([0.0, 1e-3, 0.02, 0.08])
    energy = q * q / (2 * G * h * h) + h
    reference = exact.bernoulli_depth(dz, q, energy, G, branch)
    ok = np.asarray(has_steady_root(jnp.full(4, h), jnp.full(4, q * q), jnp.asarray(dz), G))
    d, update = steady_depth_change(jnp.full(4, h), jnp.full(4, q * q), jnp.asarray(dz), G)
    assert ok.all()
    np.testing.assert_allclose(h + np.asarray(d), reference, rtol=0, atol=8 * EPS * h)
    assert float(d[0]) == 0.0  # the higher particle of a pair keeps its depth bit for bit
    assert np.all(np.asarray(update) <= 1e-9 * h)


def test_steady_root_exists_only_above_the_critical_energy():
    q, h = 1.53, 0.9
    energy = q * q / (2 * G * h * h) + h
    critical = exact.critical_depth(q, G)
    dz_max = energy - 1.5 * critical  # E - Z* = 3/2 h_c
    dz = jnp.asarray([0.99 * dz_max, 1.01 * dz_max])
    assert np.asarray(has_steady_root(jnp.full(2, h), jnp.full(2, q * q), dz, G)).tolist() == [True, False]


def test_steady_depth_change_derivative_is_the_implicit_one():
    """``dd/d(dz) = -g / r'(d)`` at the root (implicit function theorem), and matches central
    differences."""
    h, q2, dz = 2.0, 4.42**2, 0.05
    grad = float(jax.grad(lambda z: steady_depth_change(jnp.asarray(h), jnp.asarray(q2), z, G)[0])(dz))
    d = float(steady_depth_change(jnp.asarray(h), jnp.asarray(q2), jnp.asarray(dz), G)[0])
    assert grad == pytest.approx(-G / (G - q2 / (h + d) ** 3), rel=1e-12)
    step = 1e-6
    fd = (float(steady_depth_change(jnp.asarray(h), jnp.asarray(q2), jnp.asarray(dz + step), G)[0])
          - float(steady_depth_change(jnp.asarray(h), jnp.asarray(q2), jnp.asarray(dz - step), G)[0])) / (2 * step)
    assert grad == pytest.approx(fd, rel=1e-8)


@pytest.mark.parametrize("q, deeper", [(5.0, True), (0.5, False)])
def test_cfl_speed_grows_where_the_reconstruction_deepens_the_water(q, deeper):
    """Positivity: on the supercritical branch a rising bed deepens the reconstructed state
    (``h* > h``), and the pair's CFL speed is multiplied by ``h*/h``; subcritically ``h* < h``
    and the factor is 1."""
    h, dz = 0.5, 0.01
    f = fields(jnp.full(2, h), jnp.full(2, q), jnp.asarray([0.0, dz]), G)
    c = steady_candidates(f, G)
    left, right = (type(f)(*(v[i:i + 1] for v in f)) for i in (0, 1))
    cl, cr = (type(c)(*(v[i:i + 1] for v in c)) for i in (0, 1))
    _, _, _, growth, theta = _hydrodynamic_pair(left, right, cl, cr, G)
    d = float(steady_depth_change(jnp.asarray(h), jnp.asarray(q * q), jnp.asarray(dz), G)[0])
    assert float(theta[0]) == 1.0 and (d > 0) == deeper
    assert float(growth[0]) == pytest.approx(max(1.0, (h + d) / h), rel=1e-14)


# --- moving steady states ----------------------------------------------------------------------

@pytest.mark.parametrize("scene", ["bump-subcritical", pytest.param("bump-supercritical", marks=FULL)])
@pytest.mark.parametrize("jitter", [pytest.param(0.0, marks=FULL), 0.3])  # the lattice and supercritical: --full
def test_exact_steady_state_is_preserved(scene, jitter):
    """Started from the exact solution at the particles, 10 000 steps stay within 1e-12
    (lattice with kernel gradients; 30 % jitter with the default, zeroth-moment-consistent fvpm
    weights); ``hydrostatic`` leaves it by more than 1e-4 within 500 steps (so the test can fail)."""
    for scheme, steps in (("hydrodynamic", 10_000), ("hydrostatic", 500)):
        p = jaxsph.setup(scene, 100, scheme=scheme, jitter=jitter, seed=2)
        assert p.model.weights.name == ("sph" if jitter == 0 else "fvpm")
        h, q = exact_state(p)
        start = jaxsph.State(jnp.asarray(h), jnp.asarray(q))
        final = jax.jit(lambda s, prm: p.rollout(steps, s, prm))(start, p.params).state
        dh = np.max(np.abs(np.asarray(final.h) - h))
        dq = np.max(np.abs(np.asarray(final.q) - q))
        if scheme == "hydrodynamic":
            assert dh <= 1e-12 and dq <= 1e-12, (dh, dq)
        else:
            assert dh > 1e-4


@pytest.mark.parametrize("options", [pytest.param(dict(flux="rusanov"), marks=FULL),
                                     pytest.param(dict(integrator="ssprk3"), marks=FULL),
                                     pytest.param(dict(kernel="cubic-spline"), marks=FULL),
                                     dict(jitter=0.3, weights="fv")])  # the fv weights; the rest: --full
def test_exact_steady_state_with_other_fluxes_integrators_kernels_weights(options):
    options = dict(options)
    integrator = options.pop("integrator", "euler")
    p = jaxsph.setup("bump-subcritical", 100, scheme="hydrodynamic", seed=2, **options)
    h, q = exact_state(p)
    final = p.rollout(2000, state=jaxsph.State(jnp.asarray(h), jnp.asarray(q)), integrator=integrator).state
    assert np.max(np.abs(np.asarray(final.h) - h)) <= 1e-12
    assert np.max(np.abs(np.asarray(final.q) - q)) <= 1e-12


def test_float32_keeps_the_steady_state_to_its_round_off():
    p = jaxsph.setup("bump-subcritical", 100, scheme="hydrodynamic", dtype="float32")
    h, q = exact_state(p)
    start = jaxsph.State(jnp.asarray(h, jnp.float32), jnp.asarray(q, jnp.float32))
    final = p.rollout(2000, state=start).state
    eps32 = float(np.finfo(np.float32).eps)
    assert np.max(np.abs(np.asarray(final.h, np.float64) - h)) <= 8 * eps32 * np.max(h)
    assert np.max(np.abs(np.asarray(final.q, np.float64) - q)) <= 8 * eps32 * np.max(q)


def test_kernel_gradients_on_jittered_particles_do_not_keep_it():
    """The mass line leaves ``-2 q S_i``: with ``sph`` weights off the lattice (``S_i != 0``)
    the moving steady state is lost, which is why the default there is ``fvpm``."""
    p = jaxsph.setup("bump-subcritical", 100, scheme="hydrodynamic", jitter=0.3, seed=2, weights="sph")
    h, q = exact_state(p)
    final = p.rollout(500, state=jaxsph.State(jnp.asarray(h), jnp.asarray(q))).state
    assert np.max(np.abs(np.asarray(final.h) - h)) > 1e-3


@pytest.mark.parametrize("n, jitter", full_cases([(50, 0.0), (100, 0.0), (100, 0.3)], [(50, 0.0)]))
def test_subcritical_steady_state_reached_from_the_lake_at_rest(n, jitter):
    r = jaxsph.simulate("bump-subcritical", n, scheme="hydrodynamic", jitter=jitter, seed=1,
                        steady_tol=1e-12)
    assert r.residual <= 1e-12 and r.t < r.scene_spec.t_final
    assert r.l1_error() <= 1e-10


def test_supercritical_scene_is_supercritical_and_reached():
    p = jaxsph.setup("bump-supercritical", 100, scheme="hydrodynamic")
    h, q = exact_state(p)
    assert np.all(q * q > G * h**3)  # Fr > 1 everywhere
    energy = q * q / (2 * G * h * h) + h + np.asarray(p.params.topography)
    np.testing.assert_allclose(energy, energy[0], rtol=0, atol=64 * EPS * energy[0])
    r = jaxsph.run(p, steady_tol=1e-12)
    assert r.residual <= 1e-12 and r.l1_error() <= 1e-10


@pytest.mark.parametrize("scene", ["bump-transcritical", pytest.param("bump-shock", marks=FULL)])
def test_transcritical_cases_converge_at_least_as_well_as_hydrostatic(scene):
    hydro = jaxsph.simulate(scene, 100, scheme="hydrodynamic")
    static = jaxsph.simulate(scene, 100, scheme="hydrostatic")
    for r in (hydro, static):
        assert r.residual <= r.scene_spec.steady_tol and r.t < r.scene_spec.t_final
    assert hydro.l1_error() <= 1.2 * static.l1_error()


def test_rule_switches_to_hydrostatic_only_near_the_critical_point():
    """At the transcritical steady state every pair of a particle within the band around the
    crest (``|Fr^2 - 1| <= CRITICAL_BAND``) falls back to the hydrostatic reconstruction; far
    from it every pair is hydrodynamic."""
    r = jaxsph.simulate("bump-transcritical", 100, scheme="hydrodynamic")
    p = jaxsph.setup("bump-transcritical", 100, scheme="hydrodynamic")
    share = p.share(jaxsph.State(jnp.asarray(r.h), jnp.asarray(r.q)))
    np.testing.assert_array_equal(share, r.share)
    froude2 = r.q**2 / (G * r.h**3)
    band = np.abs(froude2 - 1) <= CRITICAL_BAND
    assert band.sum() >= 2 and np.all(share[band] == 0.0)
    far = (np.abs(froude2 - 1) > CRITICAL_BAND + CRITICAL_RAMP) & (np.abs(r.x - 10) > 3)
    assert far.sum() > 40 and np.all(share[far] == 1)


@FULL
@pytest.mark.parametrize("scene", ["dam-stoker", "dam-ritter"])
def test_dam_breaks_as_accurate_as_hydrostatic(scene):
    hydro = jaxsph.simulate(scene, 200, scheme="hydrodynamic")
    static = jaxsph.simulate(scene, 200, scheme="hydrostatic")
    assert hydro.l1_error() <= 1.2 * static.l1_error()
    p = jaxsph.setup(scene, 200, scheme="hydrodynamic")
    # the smallest depth after every step (run/integrate already refuse a negative final one)
    assert float(track_depth(p.model, p.state0, p.params, p.scene.t_final).min_depth) >= 0.0
    m0 = float(np.sum(hydro.w * np.asarray(jaxsph.setup(scene, 200).state0.h)))
    assert abs(float(np.sum(hydro.w * hydro.h)) - m0) <= 1e-12 * m0


@pytest.mark.parametrize("jitter", [0.0, pytest.param(0.4, marks=FULL)])  # jittered: --full
def test_lake_at_rest_is_exact(jitter):
    """The three lakes on one particle set: one model, so one compiled rollout
    (:func:`conftest.share_model`)."""
    for scene, p in shared_lakes(100, scheme="hydrodynamic", jitter=jitter, seed=1).items():
        h, q, _ = run_steps(p, 10_000)
        np.testing.assert_array_equal(h, np.asarray(p.state0.h), err_msg=scene)
        np.testing.assert_array_equal(q, 0.0, err_msg=scene)
