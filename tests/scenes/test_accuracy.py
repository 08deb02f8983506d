"""Accuracy of scheme wb against exact solutions (first order, uniform lattice).

L1 error ``(1/L) sum_i w_i |h_i - h_exact(x_i)|`` as the issue defines it.

The convergence studies (bump-subcritical at N = 100 to 400, dam-stoker at N = 100 to 800, and
the defect of kernel-gradient weights on jittered particles at N = 100 and 200) run with
``--full``; the default run checks the transcritical cases and the exact solutions.
"""

import numpy as np
import pytest

import jaxsph
from conftest import FULL
from jaxsph.scenes import exact
from jaxsph.scenes import bump
from jaxsph.studies.demo import observed_orders


@pytest.fixture(scope="module")
def subcritical():
    rows = []
    for n in (100, 200, 400):
        r = jaxsph.simulate("bump-subcritical", n, scheme="wb")
        assert r.converged, f"N = {n} did not reach steady state (residual {r.residual:.2e})"
        rows.append({"scene": r.scene, "scheme": "wb", "n": n, "l1": r.l1_error()})
    return rows


@FULL  # a convergence study
def test_bump_subcritical_order_and_error(subcritical):
    errors = [row["l1"] for row in subcritical]
    order = observed_orders(subcritical)[("bump-subcritical", "wb")]
    assert order >= 0.8, f"observed order {order:.3f}, errors {errors}"
    assert all(np.log2(a / b) >= 0.8 for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < 2e-3


@FULL  # a convergence study
def test_dam_stoker_converges():
    errors = [jaxsph.simulate("dam-stoker", n, scheme="wb").l1_error() for n in (100, 200, 400, 800)]
    assert all(b < a for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < 2e-5, errors


@pytest.mark.parametrize("scene", ["bump-transcritical", "bump-shock"])
def test_transcritical_cases_reach_steady_state_close_to_exact(scene):
    r = jaxsph.simulate(scene, 200, scheme="wb")
    assert r.converged
    assert r.l1_error() < 5e-3


def test_exact_bump_solutions_satisfy_bernoulli_and_jump_conditions():
    g, x = 9.81, np.linspace(0, 25, 501)
    z = bump(x)
    for q, h_out in [(4.42, 2.0)]:
        h, _ = exact.bump_subcritical(x, z, q, h_out, g)
        energy = q**2 / (2 * g * h**2) + h + z
        np.testing.assert_allclose(energy, energy[-1], rtol=1e-13)
    h, _ = exact.bump_transcritical(x, z, 1.53, g, 10.0, 0.2)
    hc = exact.critical_depth(1.53, g)
    assert abs(h[200] - hc) < 1e-6 and h[0] > hc and h[-1] < hc
    xs = exact.shock_position(bump, 0.18, 0.33, g, 10.0, 0.2, 25.0)
    assert abs(xs - 11.6655) < 1e-3  # SWASHES (Delestre et al. 2013) quotes 11.6655 m
    zs = float(bump(np.array([xs]))[0])
    e_up = 1.5 * exact.critical_depth(0.18, g) + 0.2
    e_down = 0.18**2 / (2 * g * 0.33**2) + 0.33
    h1 = exact.bernoulli_depth(np.array([zs]), 0.18, e_up, g, "super")[0]
    h2 = exact.bernoulli_depth(np.array([zs]), 0.18, e_down, g, "sub")[0]
    momentum = lambda h: 0.18**2 / h + 0.5 * g * h**2  # noqa: E731
    assert abs(momentum(h1) - momentum(h2)) < 1e-10


def test_exact_dam_breaks_conserve_mass():
    # a 1 % error in the shock speed would change the mass by about 1e-3 relative
    x = np.linspace(0, 10, 2_000_001)
    for h_right in (0.001, 0.0):
        h, q = exact.dam_break(x, 6.0, 0.005, h_right, 5.0, 9.81)
        m0 = 5 * 0.005 + 5 * h_right
        assert abs(np.trapezoid(h, x) - m0) < 2e-6 * m0
        assert np.all(h >= 0)


@FULL  # four runs to steady state (the default run: S_i != 0 in tests/space by default)
def test_kernel_gradient_schemes_are_inconsistent_on_jittered_particles():
    """Documented defect (poster: "loss of consistency"): on disordered
    particles ``S_i = sum_j w_j Psi_ij`` is O(J/dx), so the pair sum of a constant flux is not
    zero. It acts like a spurious resistance: the steady bump-subcritical state of wb with
    kernel-gradient weights is far from the exact one and gets worse under refinement, while fv
    (Voronoi cells) converges (and so does wb with fvpm weights, tests/test_weights.py)."""
    wb = [jaxsph.simulate("bump-subcritical", n, jitter=0.4, seed=1, weights="sph").l1_error()
          for n in (100, 200)]
    fv = [jaxsph.simulate("bump-subcritical", n, scheme="fv", jitter=0.4, seed=1).l1_error()
          for n in (100, 200)]
    assert wb[0] > 0.1 and wb[1] > wb[0], wb
    assert fv[1] < fv[0] < 5e-3, fv
