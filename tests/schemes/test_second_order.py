"""Second order in space (:mod:`jaxsph.space.reconstruction`): observed orders against exact solutions,
no new oscillations at shocks, lakes at rest still exact, ghost slopes by boundary parity.

Orders are least-squares slopes of ``log L1(h)`` between two particle counts on the lattice; the
bounds are the acceptance bounds of the issue (1.7 on bump-subcritical, 1.5 on the smooth
unsteady simple wave). Lakes at rest are compared bit for bit with the initial state.

Quick tier: one scheme per study (fv on the bump and at the jump, wb with van Albada on the simple
wave and with minmod at the dam break) and the lakes of each scheme, limiter and layout once;
``--full`` runs the other schemes and limiters.
"""

import numpy as np
import pytest

import jaxsph
from conftest import FULL, full_cases
from test_lake_at_rest import assert_exactly_at_rest, lake_errors, run_lakes, shared_lakes


def total_variation(h):
    return float(np.sum(np.abs(np.diff(h))))


def order(scene, scheme, limiter, sizes, integrator="ssprk3", t_final=None):
    errors = [jaxsph.simulate(scene, n, scheme=scheme, order=2, limiter=limiter, integrator=integrator,
                              t_final=t_final).l1_error() for n in sizes]
    return float(np.log(errors[0] / errors[1]) / np.log(sizes[1] / sizes[0])), errors


@pytest.mark.parametrize("scheme, limiter, sizes", [pytest.param("hydrostatic", "vanalbada", (100, 200), marks=FULL),
                                                    ("fv", "minmod", (100, 200)),
                                                    pytest.param("wb", "minmod", (100, 200), marks=FULL)])  # fv; the rest: --full
def test_second_order_on_the_subcritical_bump(scheme, limiter, sizes):
    """To t = 250 s, past the time the steady state is reached (about 215 s at N = 200 and 400;
    with minmod the residual of some runs then stalls above the scene's tolerance instead of
    reaching it). N = 100 -> 200 here for time (observed on 2026-12-20: hydrostatic/van Albada
    2.19, fv/minmod 1.97); N = 200 -> 400 is in the accuracy-cost study."""
    observed, errors = order("bump-subcritical", scheme, limiter, sizes, t_final=250.0)
    first = jaxsph.simulate("bump-subcritical", sizes[1], scheme=scheme).l1_error()
    assert observed >= 1.7, (observed, errors)
    assert errors[1] < first / 5  # and far more accurate than first order at the same N


@FULL  # second order on the quick tier: the subcritical bump (fv)
@pytest.mark.parametrize("scheme, limiter", [("wb", "vanalbada"), ("hydrostatic", "minmod")])
def test_second_order_on_the_smooth_simple_wave(scheme, limiter):
    observed, errors = order("simple-wave", scheme, limiter, (100, 200), integrator="ssprk3")
    assert observed >= 1.5, (observed, errors)


def test_simple_wave_reference_solves_the_equations():
    """The characteristic solution satisfies both equations to the finite-difference truncation
    error: residuals fall by about 4 when the difference steps halve."""
    from jaxsph.scenes.exact import simple_wave

    def residual(dx):
        x = np.arange(0.0, 10.0, dx)
        dt = dx / 10
        h, q = simple_wave(x, 2.0, 0.05, 10.0, 1.0, 9.81)
        hp, qp = simple_wave(x, 2.0 + dt, 0.05, 10.0, 1.0, 9.81)
        hm, qm = simple_wave(x, 2.0 - dt, 0.05, 10.0, 1.0, 9.81)
        ddx = lambda f: (np.roll(f, -1) - np.roll(f, 1)) / (2 * dx)  # noqa: E731
        mass = (hp - hm) / (2 * dt) + ddx(q)
        momentum = (qp - qm) / (2 * dt) + ddx(q * q / h + 9.81 * h * h / 2)
        return max(np.abs(mass).max(), np.abs(momentum).max())

    coarse, fine = residual(0.02), residual(0.01)
    assert fine < coarse / 3.5 and fine < 1e-4


@pytest.mark.parametrize("scheme, limiter", full_cases(
    [(s, lim) for s in ("wb", "hydrostatic", "fv") for lim in ("minmod", "vanalbada")],
    [("wb", "minmod")]))  # fv at the hydraulic jump, van Albada in the simple wave; the rest: --full
def test_no_new_oscillations_in_the_dam_break(scheme, limiter):
    first = jaxsph.simulate("dam-stoker", 200, scheme=scheme, integrator="ssprk2")
    second = jaxsph.simulate("dam-stoker", 200, scheme=scheme, integrator="ssprk2", order=2, limiter=limiter)
    assert total_variation(second.h) <= total_variation(first.h) + 1e-12
    assert second.l1_error() < first.l1_error()


def turning_points(h, tol):
    """Indices where ``h`` turns (local extrema), counting only rises and falls larger than
    ``tol`` (a zigzag filter: wiggles below ``tol`` are ignored)."""
    turns, direction, hi, lo, hi_i, lo_i = [], 0, h[0], h[0], 0, 0
    for i, v in enumerate(h):
        if v > hi:
            hi, hi_i = v, i
        if v < lo:
            lo, lo_i = v, i
        if direction >= 0 and hi - v > tol:
            if direction > 0:
                turns.append(hi_i)
            direction, lo, lo_i = -1, v, i
        elif direction <= 0 and v - lo > tol:
            if direction < 0:
                turns.append(lo_i)
            direction, hi, hi_i = 1, v, i
    return turns


def test_turning_points_filter():
    h = np.array([3.0, 2.0, 1.0, 1.0 + 1e-10, 1.0, 2.0, 1.5])
    assert turning_points(h, 1e-9) == [2, 5]
    assert turning_points(h, 1e-11) == [2, 3, 4, 5]


@pytest.mark.parametrize("scheme", [pytest.param("hydrostatic", marks=FULL), "fv"])
def test_no_overshoot_at_the_hydraulic_jump(scheme):
    """bump-shock with minmod: downstream of the jump the depth never exceeds the outflow depth
    (an overshoot there is the oscillation a limiter must prevent) and the error is lower than
    at first order. The total variation does exceed first order's (by 2.6e-3 for hydrostatic at
    N = 200): the pre-jump minimum is deeper, closer to the exact one. With nearest-neighbour
    pairs (fv) the profile has no more turning points than at first order; the kernel stencils
    keep a small odd-even wiggle upstream of the bed's kink at x = 8 (README, "Second order").
    van Albada does overshoot here (by 3e-4 to 1.1e-3 m) and never settles."""
    r = jaxsph.simulate("bump-shock", 200, scheme=scheme, integrator="ssprk2", order=2, limiter="minmod")
    first = jaxsph.simulate("bump-shock", 200, scheme=scheme, integrator="ssprk2")
    jump = int(np.argmax(np.diff(r.h)))
    assert np.max(r.h[jump + 1 :]) <= r.scene_spec.notes["outflow_depth"] + 1e-12
    assert r.l1_error() < first.l1_error()
    if scheme == "fv":
        assert len(turning_points(r.h, 1e-9)) <= len(turning_points(first.h, 1e-9))


LAKE_CASES = [(s, lim, j) for s in ("wb", "hydrostatic", "fv") for lim in ("minmod", "vanalbada")
              for j in (0.0, 0.4)]
#: each scheme, limiter and layout at least once (the rest: --full)
LAKE_DEFAULT = [("wb", "minmod", 0.4), ("hydrostatic", "vanalbada", 0.4), ("fv", "minmod", 0.0)]


@pytest.mark.parametrize("scheme, limiter, jitter", full_cases(LAKE_CASES, LAKE_DEFAULT))
def test_lake_at_rest_exact_at_second_order(scheme, limiter, jitter):
    problems = shared_lakes(80, scheme=scheme, jitter=jitter, seed=2, order=2, limiter=limiter)
    for scene, (h, q) in run_lakes(problems, 500, integrator="ssprk3").items():
        p = problems[scene]
        dH, dq, wet = lake_errors(p, h, q)
        assert dH == 0.0 and dq == 0.0, (scene, dH, dq)
        assert_exactly_at_rest(p, h, q)
        if scene == "lake-emerged":
            assert (~wet).sum() > 0


def test_ghost_slopes_follow_the_boundary_parity():
    """Wall ghosts carry the mirrored slopes (h, H even: sign flips; u odd: kept), periodic ghosts
    copies, open boundaries zero."""
    for scene, even, odd in [("dam-stoker", -1.0, 1.0), ("simple-wave", 1.0, 1.0), ("bump-subcritical", 0.0, 0.0)]:
        p = jaxsph.setup(scene, 40, order=2, scheme="hydrostatic")
        model = p.model
        state = jaxsph.State(p.state0.h + 0.01 * np.sin(np.asarray(model.particles.x)) + 0.02,
                             p.state0.q + 0.03 * np.cos(np.asarray(model.particles.x)))
        f = model.fields(state, model.freeze(p.params))
        s = model.reconstruction.slopes(f, model.geometry)
        K = model.neighbourhood.offsets
        nb = model.neighbourhood
        for field, factor in ((s.h, even), (s.H, even), (s.u, odd)):
            field = np.asarray(field)
            inner = field[K : K + model.n]
            np.testing.assert_array_equal(field[:K], factor * inner[nb.left_source])
            np.testing.assert_array_equal(field[K + model.n :], factor * inner[nb.right_source])
            assert np.any(inner != 0)


def test_order_two_refused_where_it_does_not_exist():
    for scheme in ("poster", "hydrodynamic"):
        with pytest.raises(jaxsph.JaxsphError, match="has no order 2"):
            jaxsph.setup("dam-stoker", 20, scheme=scheme, order=2)
    with pytest.raises(jaxsph.JaxsphError, match="unknown order 3"):
        jaxsph.setup("dam-stoker", 20, order=3)
    with pytest.raises(jaxsph.JaxsphError, match="unknown limiter 'superbee'"):
        jaxsph.setup("dam-stoker", 20, order=2, limiter="superbee")


def test_first_order_unchanged_by_the_reconstruction_plumbing():
    """order=1 is the first-order scheme: no pair states are built."""
    p = jaxsph.setup("dam-stoker", 40)
    assert p.model.order == 1 and p.model.reconstruction.pair_states(None, None) is None
