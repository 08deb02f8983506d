"""The answer does not depend on where the user puts ``Z = 0``.

Each case runs the same scene twice: as given and with ``c`` added to its topography (the
initial state and the exact solution are the original ones). Tolerance 1e-9 m (acceptance);
what remains is the rounding of ``Z + c`` (``c = 100``: ulp 1.4e-14 m) carried through the run.
"""

import dataclasses

import numpy as np
import pytest

import jaxsph
from conftest import FULL
from jaxsph.scenes import get_scene

SHIFTS = (1.0, 5.0, 100.0)


def shifted(name, c):
    sc = get_scene(name)
    return dataclasses.replace(
        sc, name=f"{name}+{c:g}",
        topography=lambda x: np.asarray(sc.topography(x), dtype=np.float64) + c,
        initial=lambda x, Z, dtype=np.float64: sc.initial(x, sc.topography(x), dtype),
        exact=None if sc.exact is None else (lambda x, Z, t: sc.exact(x, sc.topography(x), t)),
        notes={**sc.notes, "datum_shift": sc.notes.get("datum_shift", 0.0) + c},
    )


CASES = {
    "bump-subcritical": dict(n_particles=200),  # to its steady state
    "thacker": dict(n_particles=400),  # one period
    "dam-ritter": dict(n_particles=400),
}


@pytest.mark.parametrize("name", [n if n == "dam-ritter" else pytest.param(n, marks=FULL) for n in CASES])  # the rest: --full
def test_wb_is_independent_of_the_datum(name):
    base = jaxsph.simulate(name, **CASES[name])
    for c in SHIFTS:
        r = jaxsph.simulate(shifted(name, c), **CASES[name])
        assert r.t == pytest.approx(base.t, rel=1e-12)
        assert np.max(np.abs(r.h - base.h)) <= 1e-9, c
        assert np.max(np.abs(r.q - base.q)) <= 1e-9, c


def test_negative_topography_is_accepted_by_datum_free_schemes():
    r0 = jaxsph.simulate("thacker", 200, t_final=0.5)
    r = jaxsph.simulate(shifted("thacker", -10.0), 200, t_final=0.5)
    assert np.max(np.abs(r.h - r0.h)) <= 1e-9
    with pytest.raises(jaxsph.JaxsphError, match="datum"):
        jaxsph.simulate(shifted("thacker", -10.0), 200, scheme="poster", t_final=0.5)
