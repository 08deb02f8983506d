"""Lake at rest: scheme wb keeps ``u = 0, H = H0`` exactly on any particle
set, wet or dry; the naive baseline does not (so these tests can fail).

Tolerances: the acceptance bound is 1e-13 for ``max |H - H0|`` (wet particles) and ``max |q|``;
scheme wb is in fact exact, so the state is also compared bit for bit with the initial one
(whose free surface equals H0 exactly in floating point, see ``scenes.exact_rest_depth``).
"""

import numpy as np
import pytest

import jaxsph
from conftest import FULL, LAKES, full_cases, run_lakes, run_steps, share_model

STEPS = 10_000
N = 100


def shared_lakes(n, **options):
    """The lakes on one particle set, sharing one model and so one compiled program
    (:func:`conftest.share_model`)."""
    return share_model({scene: jaxsph.setup(scene, n, **options) for scene in LAKES})


def lake_errors(problem, h, q):
    level = problem.scene.notes["level"]
    z = np.asarray(problem.params.topography)
    wet = np.asarray(problem.state0.h) > 0
    return np.max(np.abs(h + z - level)[wet]), np.max(np.abs(q)), wet


def assert_exactly_at_rest(problem, h, q):
    """Nothing moved at all: depth bit for bit as at the start, discharge exactly zero."""
    np.testing.assert_array_equal(h, np.asarray(problem.state0.h))
    np.testing.assert_array_equal(q, 0.0)


def test_initial_lake_is_exactly_at_rest():
    for scene in LAKES:
        p = jaxsph.setup(scene, N, jitter=0.4, seed=3)
        h, z = np.asarray(p.state0.h), np.asarray(p.params.topography)
        level = p.scene.notes["level"]
        wet = h > 0
        assert np.all(h[wet] + z[wet] == level)
        assert np.all(z[~wet] >= level)


@pytest.mark.parametrize("jitter", [pytest.param(0.0, marks=FULL), 0.4])  # the lattice: --full
@pytest.mark.parametrize("weights", ["sph", "fvpm"])
def test_wb_lake_at_rest_is_exact(jitter, weights):
    problems = shared_lakes(N, scheme="wb", jitter=jitter, seed=1, weights=weights)
    for scene, (h, q) in run_lakes(problems, STEPS).items():
        p = problems[scene]
        assert p.model.weights.name == weights
        dH, dq, wet = lake_errors(p, h, q)
        assert dH <= 1e-13 and dq <= 1e-13, scene
        assert_exactly_at_rest(p, h, q)
        assert np.all(h[~wet] == 0.0)
        if scene == "lake-emerged":
            assert (~wet).sum() > 0


@pytest.mark.parametrize("jitter", [0.0, pytest.param(0.4, marks=FULL)])
def test_naive_lake_at_rest_is_not_balanced(jitter):
    problems = shared_lakes(N, scheme="naive", jitter=jitter, seed=1)
    for scene, (h, q) in run_lakes(problems, STEPS).items():
        dH, dq, _ = lake_errors(problems[scene], h, q)
        assert max(dH, dq) > 1e-4, scene


@pytest.mark.parametrize("scheme", ["hydrostatic", "fv"])
@pytest.mark.parametrize("jitter", [pytest.param(0.0, marks=FULL), 0.4])  # the lattice: --full
def test_hydrostatic_baselines_are_exact_too(scheme, jitter):
    p = jaxsph.setup("lake-emerged", N, scheme=scheme, jitter=jitter, seed=2)
    h, q, _ = run_steps(p, 2000)
    assert_exactly_at_rest(p, h, q)


@pytest.mark.parametrize("integrator, kernel", full_cases(
    [(i, k) for i in ("ssprk2", "ssprk3") for k in ("wendland-c4", "cubic-spline")],
    [("ssprk2", "wendland-c4")]))  # one RK method and one other kernel; the rest: --full
def test_wb_exact_with_runge_kutta_and_other_kernels(integrator, kernel):
    p = jaxsph.setup("lake-emerged", N, scheme="wb", jitter=0.4, kernel=kernel, ratio=1.7)
    h, q, _ = run_steps(p, 500, integrator=integrator)
    assert_exactly_at_rest(p, h, q)


def test_wb_exact_with_rusanov_and_without_m1_correction():
    p = jaxsph.setup("lake-step", N, scheme="wb", jitter=0.3, flux="rusanov", correction="none")
    h, q, _ = run_steps(p, 2000)
    assert_exactly_at_rest(p, h, q)


def test_wb_exact_in_float32():
    p = jaxsph.setup("lake-emerged", N, scheme="wb", jitter=0.4, dtype="float32")
    h, q, _ = run_steps(p, 2000)
    assert h.dtype == np.float32
    assert_exactly_at_rest(p, h, q)
