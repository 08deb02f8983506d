"""Moving shorelines on Thacker's bowl with the default scheme, first and second order.

Measured (lattice, Euler, CFL 0.9, N = 400; benchmarks/shorelines.py prints the full table):
L1 after two periods 5.05e-3; 1176 steps per period (hydrostatic 1167); the largest depth more
than two spacings outside the exact wet interval after one period 3.3e-7 m (before the shoreline
rule: films of up to 1e-5 m over the whole slope, 5545 steps per period).
"""

import numpy as np
import pytest

import jaxsph
from jaxsph.scenes import get_scene
from jaxsph.stepping import track_depth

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


@pytest.fixture(scope="module")
def second_order():
    """``wb`` at second order (minmod, SSP-RK2): the amplitude loss that leaves the first-order
    water body about two spacings off the exact one after 2T is gone (benchmarks/shorelines.py
    --order 2: 1.0e-10 m beyond the shore, 1196 steps per period, N = 400)."""
    return {periods: jaxsph.simulate("thacker", 400, t_final=periods * PERIOD, order=2,
                                     integrator="ssprk2", save_every=PERIOD)
            for periods in (2, 5)}


def test_thacker_second_order_no_water_beyond_the_shore_after_two_periods(second_order):
    assert beyond_shore(second_order[2]) <= 1e-8


def test_thacker_second_order_error_and_steps(second_order, runs):
    two = second_order[2]
    assert two.l1_error() <= 1e-2
    assert two.steps / 2 <= 1.5 * runs["hydrostatic", 1].steps


def test_thacker_second_order_five_periods_positive_and_mass_exact(second_order):
    r = second_order[5]
    assert float(r.history_h.min()) >= 0.0
    masses = r.history_h @ r.w
    assert np.max(np.abs(masses - masses[0])) <= 1e-12 * masses[0]
