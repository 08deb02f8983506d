"""Mass conservation with walls, and depth positivity on wet/dry problems (the smallest depth
over every step, which ``integrate`` does not check).

The scheme sums are antisymmetric pair by pair and wall ghosts are exact mirror images, so the
total mass ``sum_i w_i h_i`` changes only by round-off. Tolerance: ``1e-12`` relative
(acceptance), far above the accumulated round-off of a few thousand steps.
"""

import numpy as np
import pytest

import jaxsph
from conftest import FULL, full_cases, share_model
from jaxsph.schemes import SCHEMES
from jaxsph.stepping import track_depth


def mass(result):
    return float(np.sum(result.w * result.h))


@pytest.mark.parametrize("scheme", list(SCHEMES))
@pytest.mark.parametrize("jitter", [pytest.param(0.0, marks=FULL), 0.3])  # the lattice: --full
def test_mass_conserved_with_walls(scheme, jitter):
    """Both dam breaks on one particle set share a model, so one compiled driver."""
    problems = share_model({scene: jaxsph.setup(scene, 200, scheme=scheme, jitter=jitter, seed=4)
                            for scene in ("dam-stoker", "dam-ritter")})
    for scene, p in problems.items():
        m0 = float(np.sum(p.w * np.asarray(p.state0.h)))
        # long enough for the waves to reflect off both walls several times
        r = jaxsph.run(p, t_final=100.0)
        assert r.steps > 500, scene
        assert abs(mass(r) - m0) <= 1e-12 * m0, scene


DEPTH_CASES = [(s, scene, j) for s in SCHEMES for scene in ("dam-ritter", "lake-emerged") for j in (0.0, 0.4)]
#: every scheme on jittered particles, the scenes taken in turn (the rest: --full)
DEPTH_DEFAULT = [(s, ("dam-ritter", "lake-emerged")[i % 2], 0.4) for i, s in enumerate(SCHEMES)
                 if s not in ("naive", "hydrostatic", "hydrodynamic")]  # their dams: test_positivity.py, test_hydrodynamic.py


@pytest.mark.parametrize("scheme, scene, jitter", full_cases(DEPTH_CASES, DEPTH_DEFAULT))
def test_depth_stays_non_negative_and_finite(scheme, scene, jitter):
    """``min h`` over every step (``track_depth``), not only where ``integrate`` already
    refuses a negative depth (at the end of its chunks). In the quick tier wb, poster and fv on
    jittered particles (the harder case), the scenes taken in turn (naive's, hydrostatic's and
    hydrodynamic's dams are in test_positivity.py and test_hydrodynamic.py); the other schemes,
    both scenes and the lattice with ``--full``."""
    p = jaxsph.setup(scene, 150, scheme=scheme, jitter=jitter, seed=5)
    s, t, steps, h_min = track_depth(p.model, p.state0, p.params, 10.0)[:4]
    assert float(t) == 10.0 and int(steps) > 10
    assert np.all(np.isfinite(np.asarray(s.h))) and np.all(np.isfinite(np.asarray(s.q)))
    assert float(h_min) >= 0.0


@pytest.mark.parametrize("integrator", ["ssprk2", pytest.param("ssprk3", marks=FULL)])  # SSP-RK3: --full
def test_ritter_positive_with_runge_kutta(integrator):
    p = jaxsph.setup("dam-ritter", 200, jitter=0.4)
    s, t, steps, h_min = track_depth(p.model, p.state0, p.params, p.scene.t_final, integrator=integrator)[:4]
    h = np.asarray(s.h)
    assert np.all(np.isfinite(h)) and float(h_min) >= 0.0
    # ahead of the exact front x0 + 2 c t only a numerical precursor film remains
    front = 5.0 + 2 * np.sqrt(9.81 * 0.005) * 6.0
    assert np.max(h[p.x > front + 0.5]) < 1e-6 * 0.005
