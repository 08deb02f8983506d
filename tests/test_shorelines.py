"""Moving shorelines on Thacker's bowl with the default scheme (issue 6).

Measured (lattice, Euler, CFL 0.9, N = 400; benchmarks/shorelines.py prints the full table):
L1 after two periods 5.05e-3; 1176 steps per period (hydrostatic 1167); the largest depth more
than two spacings outside the exact wet interval after one period 3.3e-7 m (before the shoreline
rule: films of up to 1e-5 m over the whole slope, 5545 steps per period).
"""

import numpy as np
import pytest

import jaxsph
from jaxsph.scenes import get_scene
from jaxsph.solver import track_depth

PERIOD = get_scene("thacker").notes["period"]


def beyond_shore(result) -> float:
    h_exact, _ = result.exact()
    wet = result.x[h_exact > 0]
    dx = 4.0 / result.n
    outside = (result.x < wet.min() - 2 * dx) | (result.x > wet.max() + 2 * dx)
    return float(result.h[outside].max())


@pytest.fixture(scope="module")
def runs():
    return {(scheme, periods): jaxsph.simulate("thacker", 400, scheme=scheme, t_final=periods * PERIOD)
            for scheme in ("wb", "hydrostatic") for periods in (1, 2)}


def test_thacker_error_after_two_periods(runs):
    assert runs["wb", 2].l1_error() <= 1e-2


def test_thacker_films_do_not_set_the_time_step(runs):
    assert runs["wb", 1].steps <= 1.5 * runs["hydrostatic", 1].steps


def test_thacker_no_films_beyond_the_shore_after_one_period(runs):
    assert beyond_shore(runs["wb", 1]) <= 1e-6


def test_thacker_five_periods_positive_and_mass_exact():
    r = jaxsph.simulate("thacker", 400, t_final=5 * PERIOD, save_every=PERIOD)
    p = jaxsph.setup("thacker", 400)
    # the smallest depth after every step (the frames of a run are all checked by integrate)
    assert float(track_depth(p.model, p.state0, p.params, 5 * PERIOD).min_depth) >= 0.0
    masses = r.history_h @ r.w
    assert np.max(np.abs(masses - masses[0])) <= 1e-12 * masses[0]
