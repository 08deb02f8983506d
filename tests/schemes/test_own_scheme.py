"""A scheme of one's own (issue 34, first part): a :class:`jaxsph.schemes.Scheme` in a user's file
runs through ``jaxsph run --scheme FILE.py:NAME``, ``setup(scheme=...)`` and both studies, is
labelled by its name, claims first order only unless it says more, and reports errors in its
code in one line.

The scheme here is ``hydrostatic``'s tendency under another name, so its values must equal
``hydrostatic``'s bit for bit (the same operations in the same order).
"""

import dataclasses
import re

import numpy as np
import pytest

import jaxsph
from jaxsph.cli import main
from jaxsph.studies import stability
from jaxsph.studies.accuracy_cost import Method

OWN = '''
import jaxsph
from jaxsph.schemes import Scheme
from jaxsph.schemes.hydrostatic import HYDROSTATIC

mine = Scheme("mine", HYDROSTATIC.tendency, HYDROSTATIC.weights, "hydrostatic under another name")


def _raises(fields, operator, g, flux, pairs=None):
    return 1 / 0


def _returns_a_number(fields, operator, g, flux, pairs=None):
    return 1.0


broken = Scheme("broken", _raises, HYDROSTATIC.weights, "raises while traced")
odd = Scheme("odd", _returns_a_number, HYDROSTATIC.weights, "returns no Tendency")
'''


@pytest.fixture
def own_file(tmp_path):
    path = tmp_path / "own.py"
    path.write_text(OWN)
    return path


def test_a_scheme_from_a_file_runs_through_the_command_line(own_file, tmp_path, capsys):
    """The acceptance of ``jaxsph run --scheme file.py:NAME``: the run, its summary and the file
    named after the scheme, with hydrostatic's values bit for bit."""
    out = tmp_path / "out"
    out.mkdir()
    assert main(["run", "dam-stoker", "--particles", "40", "--t-final", "0.5", "--scheme", f"{own_file}:mine",
                 "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("dam-stoker: scheme mine,")
    saved = np.load(out / "dam-stoker-mine.npz")
    reference = jaxsph.simulate("dam-stoker", 40, scheme="hydrostatic", t_final=0.5)
    np.testing.assert_array_equal(saved["h"], reference.h)
    np.testing.assert_array_equal(saved["q"], reference.q)
    assert str(saved["scheme"]) == "mine"


def test_a_users_scheme_claims_first_order_only_unless_it_says_more(own_file):
    mine = jaxsph.get_scheme(f"{own_file}:mine")
    assert mine.orders == (1,) and mine.blocks is False
    with pytest.raises(jaxsph.JaxsphError, match="mine.*order 2"):
        jaxsph.setup("dam-stoker", 40, scheme=mine, order=2)
    assert jaxsph.schemes.SCHEMES["wb"].orders == (1, 2)  # the built-ins that have it declare it


@pytest.mark.parametrize("name, message", [
    ("broken", r"scheme 'broken': tendency\(\) failed: ZeroDivisionError: division by zero"),
    ("odd", r"scheme 'odd': tendency\(\) must return a jaxsph.schemes.Tendency\(dh, dq, rate\), got float"),
    ("missing", r"own.py defines no 'missing' \(schemes there: HYDROSTATIC, mine, broken, odd\)"),
])
def test_errors_in_a_users_scheme_are_one_line(own_file, name, message, capsys):
    assert main(["run", "dam-stoker", "--particles", "40", "--t-final", "0.1", "--scheme", f"{own_file}:{name}",
                 "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert err.startswith("jaxsph: error: ")
    assert re.search(message, err), err


def test_the_studies_label_a_users_scheme_by_its_name_and_run_it(own_file):
    """``accuracy_cost_study`` labelled its rows with the whole ``Scheme(...)`` repr, and
    ``stability_study(schemes=[it])`` ran 0 cases."""
    mine = jaxsph.get_scheme(f"{own_file}:mine")
    method = Method(f"{own_file}:mine")
    assert method.label == "mine o1 euler" and method.scheme_name == "mine"
    assert Method(mine, 2).label == "mine o2 minmod ssprk3"
    runs = stability.plan(quick=True, schemes=[mine])
    assert len(runs) >= 5 and all(scheme is mine for _, scheme, _ in runs)
    case, scheme, integrator = next(r for r in runs if r[0].name == "lake-emerged-100k")
    row = stability.run_case(case, scheme, integrator)
    # it claims nothing, so it is not judged on the lake
    assert row.scheme == "mine" and row.passed and row.rest_drift is None and row.mass_rel_change is None
    claimed = dataclasses.replace(mine, name="mine-claims", claims=("wet-dry-lake", "mass"))
    row = stability.run_case(case, claimed, integrator)
    assert row.passed and row.rest_drift == 0 and row.mass_rel_change == 0
    full = stability.plan(quick=False, schemes=[mine, "wb"], integrators="euler")
    assert {getattr(s, "name", s) for _, s, _ in full} == {"mine", "wb"}
    with pytest.raises(jaxsph.JaxsphError, match="leaves no run"):
        stability.plan(schemes=["fv"], cases=[c for c in stability.CASES if c.schemes != stability.CASES[0].schemes])


def test_run_help_names_every_choice(capsys):
    """The CLI help lists the choices of every option that has them (it is written without
    importing JAX, so this test keeps it in step with the registries)."""
    from jaxsph.space.reconstruction import LIMITERS

    assert main(["run", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for registry in (jaxsph.SCHEMES, jaxsph.KERNELS, jaxsph.FLUXES, jaxsph.INTEGRATORS, LIMITERS,
                     jaxsph.WEIGHTS):
        for name in registry:
            assert name in text, name
    for option in ("--kernel", "--flux", "--dtype", "--seed", "--cfl", "--steady-tol", "--particles"):
        assert f"{option} " in text and text.split(f"{option} ", 1)[1].split()[1] != "--", option


def _readme_block(first_line: str) -> str:
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    return next(b.split("\n", 1)[1] for b in readme.split("```python")[1:]
                if b.split("\n", 1)[1].startswith(first_line)).split("```")[0]


def test_the_readmes_pairwise_scheme_runs_from_a_file(tmp_path, capsys):
    """The README's "Your own scheme" example, saved as written, runs through ``jaxsph run
    --scheme my_schemes.py:chen_noelle`` and keeps the jittered emerged lake at rest bit for bit,
    as it says; the other built-in lakes stay exact too."""
    path = tmp_path / "my_schemes.py"
    path.write_text(_readme_block("# my_schemes.py"))
    out = tmp_path / "lake.npz"
    assert main(["run", "lake-emerged", "--scheme", f"{path}:chen_noelle", "--jitter", "0.4", "--particles", "40",
                 "--t-final", "1", "--out", str(out), "--quiet"]) == 0
    assert "scheme chen-noelle" in capsys.readouterr().out
    saved = np.load(out)
    start = jaxsph.setup("lake-emerged", 40, jitter=0.4, scheme="hydrostatic")
    np.testing.assert_array_equal(saved["h"], np.asarray(start.state0.h))
    assert np.all(saved["q"] == 0)
    for scene in ("lake-immersed", "lake-step"):
        p = jaxsph.setup(scene, 40, scheme=f"{path}:chen_noelle", jitter=0.45, seed=3)
        r = p.rollout(200)
        np.testing.assert_array_equal(np.asarray(r.state.h), np.asarray(p.state0.h))
        assert np.all(np.asarray(r.state.q) == 0)


def test_claims_are_names_and_the_built_in_ones_match_the_readme_table():
    """A claim outside ``CLAIMS`` is refused; each built-in scheme claims the lakes exactly where
    the README's table says "exact" on jittered particles and on the wet/dry lake."""
    from pathlib import Path

    with pytest.raises(jaxsph.JaxsphError, match=r"unknown claims \['balanced'\]"):
        jaxsph.schemes.Scheme("x", None, None, "", claims=("balanced",))
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    lines = readme.split("| scheme | lake at rest, lattice", 1)[1].split("\n\n", 1)[0].splitlines()[2:]
    table = {}
    for line in lines:  # scheme | lattice | jittered | wet/dry | mass | notes
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        table[cells[0].split("`")[1]] = cells
    assert set(table) == set(jaxsph.SCHEMES)
    for name, cells in table.items():
        claims = jaxsph.SCHEMES[name].claims
        assert ("lake-at-rest" in claims) == cells[2].startswith("exact"), name
        assert ("wet-dry-lake" in claims) == cells[3].startswith("exact"), name
        assert ("mass" in claims) == (cells[4] == "conservative"), name
        assert "positive" in claims
    assert {n for n, s in jaxsph.SCHEMES.items() if "moving-steady" in s.claims} == {"hydrodynamic"}
