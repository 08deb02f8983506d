"""Mass conservation with walls, and depth positivity on wet/dry problems.

The scheme sums are antisymmetric pair by pair and wall ghosts are exact mirror images, so the
total mass ``sum_i w_i h_i`` changes only by round-off. Tolerance: ``1e-12`` relative
(acceptance), far above the accumulated round-off of a few thousand steps.
"""

import numpy as np
import pytest

import jaxsph
from jaxsph.schemes import SCHEMES


def mass(result):
    return float(np.sum(result.w * result.h))


@pytest.mark.parametrize("scheme", list(SCHEMES))
@pytest.mark.parametrize("scene", ["dam-stoker", "dam-ritter"])
@pytest.mark.parametrize("jitter", [0.0, 0.3])
def test_mass_conserved_with_walls(scheme, scene, jitter):
    p = jaxsph.setup(scene, 200, scheme=scheme, jitter=jitter, seed=4)
    m0 = float(np.sum(p.w * np.asarray(p.state0.h)))
    # long enough for the waves to reflect off both walls several times
    r = jaxsph.run(p, t_final=100.0)
    assert r.steps > 500
    assert abs(mass(r) - m0) <= 1e-12 * m0


@pytest.mark.parametrize("scheme", list(SCHEMES))
@pytest.mark.parametrize("scene", ["dam-ritter", "lake-emerged"])
@pytest.mark.parametrize("jitter", [0.0, 0.4])
def test_depth_stays_non_negative_and_finite(scheme, scene, jitter):
    r = jaxsph.simulate(scene, 150, scheme=scheme, jitter=jitter, seed=5, t_final=10.0)
    assert np.all(np.isfinite(r.h)) and np.all(np.isfinite(r.q))
    assert r.h.min() >= 0.0


@pytest.mark.parametrize("integrator", ["ssprk2", "ssprk3"])
def test_ritter_positive_with_runge_kutta(integrator):
    r = jaxsph.simulate("dam-ritter", 200, integrator=integrator, jitter=0.4)
    assert np.all(np.isfinite(r.h)) and r.h.min() >= 0.0
    # ahead of the exact front x0 + 2 c t only a numerical precursor film remains
    front = 5.0 + 2 * np.sqrt(9.81 * 0.005) * 6.0
    assert np.max(r.h[r.x > front + 0.5]) < 1e-6 * 0.005
