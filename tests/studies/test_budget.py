"""``jaxsph.water_budget``: the boundary flux is the scheme's own pair sums (same order,
reconstruction and blocks as the run), so the budget closes to round-off; the run is one
program per model, integrator and step choice.

Tolerance: the relative imbalance (in units of the largest volume of the budget) is at most
500 eps (about 1.1e-13): round-off of the conservative pair sums over a few hundred steps."""


import pytest

import jaxsph
from conftest import EPS, FULL, compile_events



@pytest.mark.parametrize("options", [dict(order=2), pytest.param(dict(order=1, block=20), marks=FULL)],
                         ids=["order2", "order1-blocks"])  # blocks: --full
def test_budget_closes_through_open_boundaries(options):
    """bump-subcritical fills from its inflow towards the steady state: water crosses both
    ends, and the pair sums that carry it are those of the run (at order 2 on the
    reconstructed midpoint states)."""
    p = jaxsph.setup("bump-subcritical", 60, **options)
    assert p.model.order == options["order"]
    assert (p.model.blocks is not None) == ("block" in options)
    budget = jaxsph.water_budget(p, 300, integrator="ssprk2")
    assert abs(budget.outflow) > 0.1 * budget.storage_start  # the boundaries carry water
    assert budget.sources == 0.0
    assert budget.relative_imbalance <= 500 * EPS


def test_second_budget_compiles_nothing():
    """Another number of steps, CFL number, step cap or fixed step, and a second setup of the
    same problem, run the programs already compiled."""
    p = jaxsph.setup("bump-subcritical", 60, order=2)
    first = jaxsph.water_budget(p, 300, integrator="ssprk2")
    jaxsph.water_budget(p, 20, integrator="ssprk2", dt=0.01)
    again = jaxsph.setup("bump-subcritical", 60, order=2)
    with compile_events() as seen:
        same = jaxsph.water_budget(again, 300, integrator="ssprk2")
        jaxsph.water_budget(again, 35, integrator="ssprk2", cfl=0.5)
        jaxsph.water_budget(again, 12, integrator="ssprk2", max_dt=1e-3)
        fixed = jaxsph.water_budget(again, 25, integrator="ssprk2", dt=0.02)
    assert seen == [], f"a second budget traced or compiled again: {seen}"
    assert same == first
    assert fixed.t == pytest.approx(0.5, rel=100 * EPS) and fixed.relative_imbalance <= 500 * EPS
