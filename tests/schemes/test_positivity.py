"""Positivity of every scheme and integrator at wet/dry fronts over topography: by
default each scheme with one of the two multi-stage integrators, with ``--full`` with both.

SSP-RK2/RK3 are convex combinations of Euler steps taken with the step chosen at the first
stage, so they keep ``h >= 0`` only if every stage obeys the CFL condition under that step. At a
wet/dry front one stage can accelerate a film far beyond what the first stage's rate saw
(``poster`` on ``lake-emerged``: Courant ~11 in the second stage), so before the drivers retried
such steps (:func:`jaxsph.stepping.cfl_attempt`) ``poster`` with ``ssprk3`` on ``lake-emerged``
went negative at t = 13.8 and non-finite at t = 14.9 (N = 200), and on the beach and the
square-wave bottom below as well.
"""

import numpy as np
import pytest

import jaxsph
from conftest import FULL, share_model
from jaxsph.stepping import track_depth

SCHEMES = ["wb", "poster", "naive", "hydrostatic", "fv", "hydrodynamic"]
INTEGRATORS = ["euler", "ssprk2", "ssprk3"]
N = 100
T_FINAL = 2.0


def _dam(name, topography, level, x_dam):
    """Still water at free surface ``level`` left of ``x_dam``, dry beyond; walls at both ends."""
    def initial(x, Z, dtype=np.float64):
        h = np.where(np.asarray(x) < x_dam, np.maximum(level - np.asarray(Z, np.float64), 0.0), 0.0)
        return h.astype(dtype), np.zeros_like(h, dtype=dtype)

    return jaxsph.Scene(name, name, (0.0, 10.0), topography, initial, jaxsph.Wall(), jaxsph.Wall(),
                        "unsteady", T_FINAL)


def beach(x):
    """A 1:2 beach rising from x = 5."""
    return np.maximum(0.0, (np.asarray(x, np.float64) - 5.0) / 2.0)


def cliff(x):
    """A plateau 1 m high left of x = 5 (the dam sits on it and falls over the edge)."""
    return np.where(np.asarray(x, np.float64) < 5.0, 1.0, 0.0)


def square_wave(x):
    """Blocks 0.2 m high, ~1.6 m long."""
    return np.where(np.sin(2.0 * np.asarray(x, np.float64)) > 0, 0.2, 0.0)


SCENES = {
    "beach": _dam("dam-beach", beach, 0.5, 5.0),
    "cliff": _dam("dam-cliff", cliff, 1.5, 3.0),
    "square": _dam("dam-square", square_wave, 0.15, 3.0),
}


#: none open: poster + ssprk3 on the beach and the square-wave bottom used to go negative (N = 100,
#: t = 2: -3.9e-5, and -1.4e-3 at t = 0.045) in steps whose later stages broke the CFL
#: condition; the drivers now retry those (jaxsph.stepping.cfl_attempt)
OPEN: set = set()


def tracked(scene, scheme, integrator, cfl, t_final=T_FINAL, n=N):
    p = jaxsph.setup(scene, n, scheme=scheme)
    return track_depth(p.model, p.state0, p.params, t_final, integrator=integrator, cfl=cfl)


def depth_report(out):
    """``(min h over every step, final t, whether the final state is finite)`` of a tracked run."""
    finite = bool(np.all(np.isfinite(np.asarray(out.state.h))) and np.all(np.isfinite(np.asarray(out.state.q))))
    return float(out.min_depth), float(out.t), finite


def min_depth(scene, scheme, integrator, cfl, t_final=T_FINAL, n=N):
    return depth_report(tracked(scene, scheme, integrator, cfl, t_final, n))


#: the dams run by test_dam_over_topography_stays_positive (walls on one particle set: one model)
DAMS = ("beach", "square")


#: the default run's integrator per scheme (each multi-stage integrator for three schemes, SSP-RK3
#: for poster, whose failures it showed); the other one runs with ``--full``
DEFAULT_INTEGRATOR = {"wb": "ssprk3", "poster": "ssprk3", "naive": "ssprk2", "hydrostatic": "ssprk2",
                      "fv": "ssprk3", "hydrodynamic": "ssprk2"}


def _cases():
    """Every scheme with the multi-stage integrators (Euler's positivity is covered for every
    scheme by tests/test_conservation.py and tests/test_properties.py), each on the beach and the
    square-wave bottom (the cliff runs for every scheme x integrator in ``jaxsph study
    stability``; CI time)."""
    for scheme in SCHEMES:
        for integrator in ("ssprk2", "ssprk3"):
            marks = ([pytest.mark.xfail(strict=True, reason="poster + ssprk3 at fronts over topography: open")]
                     if any((scene, scheme, integrator) in OPEN for scene in DAMS) else [])
            if DEFAULT_INTEGRATOR[scheme] != integrator:
                marks.append(FULL)
            yield pytest.param(scheme, integrator, marks=marks)


@pytest.mark.parametrize("scheme, integrator", list(_cases()))
def test_dam_over_topography_stays_positive(scheme, integrator):
    dams = share_model({scene: jaxsph.setup(SCENES[scene], N, scheme=scheme) for scene in DAMS})
    for scene, p in dams.items():
        h_min, t, finite = depth_report(track_depth(p.model, p.state0, p.params, T_FINAL,
                                                    integrator=integrator, cfl=0.9))
        assert finite and t == T_FINAL, scene
        assert h_min >= 0.0, (scene, h_min)


@pytest.mark.parametrize("integrator", ["ssprk3"])
@pytest.mark.parametrize("scene", [s if s == "cliff" else pytest.param(s, marks=FULL) for s in SCENES])
def test_wb_small_cfl_stays_positive(scene, integrator):
    h_min, t, finite = min_depth(SCENES[scene], "wb", integrator, 0.05, t_final=0.5)
    assert finite and t == 0.5
    assert h_min >= 0.0


@pytest.mark.parametrize("integrator", ["ssprk2", pytest.param("ssprk3", marks=FULL)])
def test_poster_emerged_lake_drifts_but_stays_positive(integrator):
    """Poster is not balanced at the emerged crest (a slow drift, see test_poster.py), but the
    multi-stage integrators must not blow up."""
    out = tracked("lake-emerged", "poster", integrator, 0.9, t_final=50.0, n=200)
    assert np.all(np.isfinite(np.asarray(out.state.h))) and float(out.t) == 50.0
    assert float(out.min_depth) >= 0.0
