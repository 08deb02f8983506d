"""Stability study: the quick sweep through the CLI writes the table, and its checks can fail.

The quick sweep runs every case of :data:`jaxsph.studies.stability.CASES` once or twice at a small size
(about a minute on 2 cores) and runs with ``--full``; the default run writes the files of a
one-case study instead. The default-size study is run by hand (README, "Stability study").
"""

import csv
import dataclasses

import numpy as np
import pytest

import jaxsph
from conftest import FULL
from jaxsph.studies import stability, stability_cases
from jaxsph.cli import main
from jaxsph.studies.stability import COLUMNS, DRY_DAM, Case, narrowest_ratio, run_case


@FULL  # every case, scheme and integrator (the default run: the one-case study below)
def test_quick_study_writes_the_table(tmp_path, capsys):
    code = main(["study", "stability", "--quick", "--out", str(tmp_path), "--quiet"])
    out = capsys.readouterr().out
    with open(tmp_path / "stability.csv", newline="") as fh:
        table = list(csv.reader(fh))
    assert tuple(table[0]) == COLUMNS == (
        "case", "scheme", "integrator", "finite", "min_h", "mass_rel_change",
        "energy_rel_change", "rest_drift", "steps", "passed")
    rows = [dict(zip(table[0], r)) for r in table[1:]]
    cases = {r["case"] for r in rows}
    assert len(cases) >= 8 and cases == {c.name for c in stability.CASES}
    # every scheme and integrator takes part in the quick sweep
    assert {r["scheme"] for r in rows} == set(jaxsph.SCHEMES)
    assert {r["integrator"] for r in rows} == set(jaxsph.INTEGRATORS)
    failed = [r for r in rows if r["passed"] != "True"]
    assert not failed and code == 0, failed  # the acceptance: the quick study exits 0
    for r in rows:
        assert int(r["steps"]) > 0
        if r["passed"] == "True":
            assert r["finite"] == "True" and float(r["min_h"]) >= 0
    assert (tmp_path / "stability.md").read_text().count("\n|") == len(rows) + 2  # header, rule, rows
    assert "runs passed" in out


def test_a_one_case_study_writes_the_table(tmp_path):
    """The study's own path (plan, runs, files) on one small case, wb and Euler: the case of
    the rest check below, so its program is compiled once in this file."""
    lake = Case("lake", "lake-emerged", 40, 40, steps=300, checks=("mass", "rest"))
    rows = stability.stability_study(quick=True, schemes=["wb"], integrators=["euler"],
                                     progress=False, cases=(lake,))
    assert [(r.case, r.scheme, r.integrator) for r in rows] == [("lake", "wb", "euler")]
    assert rows[0].passed and rows[0].rest_drift == 0.0
    csv_path, md_path = stability.write_stability(rows, tmp_path)
    with open(csv_path, newline="") as fh:
        table = list(csv.reader(fh))
    assert tuple(table[0]) == COLUMNS and len(table) == 2
    row = dict(zip(table[0], table[1]))
    assert row["case"] == "lake" and row["passed"] == "True" and int(row["steps"]) > 0
    assert md_path.read_text().count("\n|") == len(rows) + 2  # header, rule, rows


def test_a_step_far_above_the_cfl_limit_is_reported_not_raised():
    """A fixed dt 100 times the CFL step: the run blows up (non-finite or negative depth) and
    the row says so instead of raising."""
    broken = Case("broken", DRY_DAM, 20, 20, t_final=20.0, dt=0.5, checks=("mass", "energy"))
    row = run_case(broken, "wb", "euler")
    assert not row.passed
    assert row.finite is False or row.min_h < 0
    assert row.failures and ("non-finite" in row.failures[0] or "negative" in row.failures[0])
    assert row.finite is False and row.steps < 40  # stopped at the first non-finite state


def test_the_rest_check_fails_for_a_scheme_that_is_not_balanced():
    """naive made to claim the wet/dry lake, on the emerged lake: the rest check applies and the
    drift is far above 1e-13 (naive itself does not claim it, so it is not judged on it)."""
    lake = Case("lake", "lake-emerged", 40, 40, steps=300, checks=("mass", "rest"))
    assert run_case(lake, "naive", "euler").rest_drift is None
    claiming = dataclasses.replace(jaxsph.SCHEMES["naive"], name="naive-claiming", claims=("wet-dry-lake", "mass"))
    row = run_case(lake, claiming, "euler")
    assert row.finite and row.min_h >= 0 and row.scheme == "naive-claiming"
    assert row.rest_drift > 1e-6 and not row.passed
    assert any("lake drifted" in f for f in row.failures)
    # the same case with the default scheme is exact
    assert run_case(lake, "wb", "euler").rest_drift == 0.0


def test_narrowest_ratio_is_the_smallest_kernel_the_neighbourhood_builds():
    lattice = jaxsph.lattice(50, (0.0, 10.0))
    ratio = narrowest_ratio(lattice)
    assert ratio == pytest.approx(0.55, rel=1e-12)  # 1.1 dx / (2 dx)
    jaxsph.setup(DRY_DAM, 50, ratio=ratio)
    with pytest.raises(jaxsph.JaxsphError, match="shorter than the particle spacing"):
        jaxsph.setup(DRY_DAM, 50, ratio=ratio / stability_cases.NARROW_MARGIN * 0.999)
    jittered = jaxsph.jittered(50, (0.0, 10.0), jitter=0.45, seed=0)
    assert narrowest_ratio(jittered) > ratio


def test_energy_has_no_kinetic_part_on_a_dry_particle():
    w, g = np.array([1.0, 2.0]), 9.81
    h, q, Z = np.array([2.0, 0.0]), np.array([4.0, 1e-3]), np.array([0.5, 1.0])
    expected = 1.0 * (16.0 / 4.0 + g * 4.0 / 2.0 + g * 2.0 * 0.5)
    assert stability.energy(w, h, q, Z, g) == pytest.approx(expected, rel=1e-15)
    assert stability.mass(w, h) == 2.0


@pytest.mark.parametrize("argv, message", [
    (["study", "nowhere"], "unknown study 'nowhere'"),
    (["study", "stability", "--schemes", "magic"], "unknown scheme 'magic'"),
    (["study", "stability", "--integrators", "rk4"], "unknown integrator 'rk4'"),
])
def test_study_errors_are_one_line(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


@FULL  # about 25 s: the run retries its steps 114 147 times before it stops
def test_the_known_failure_still_fails_as_the_readme_says():
    """The README (and the study's output) say ``poster`` with SSP-RK3 on the dam onto the cliff
    gains energy and does not reach t = 20, and that Euler and SSP-RK2 pass: checked, so the
    claim goes stale loudly (issue 33 reported it stale; at the study's 200 particles it holds)."""
    case = next(c for c in stability.CASES if c.name == "dam-cliff")
    (scheme, integrator, _), = case.known_failures
    row = run_case(case, scheme, integrator)
    assert not row.passed and row.t < case.t_final and row.energy_rel_change > 1.0 and row.min_h >= 0
    for other in ("euler", "ssprk2"):
        assert run_case(case, scheme, other).passed


def test_known_failures_are_not_run_but_listed():
    """The default plan leaves out the baseline runs known to fail, and the summary names them
    with the reason (so a run that is not made is not silently a pass)."""
    runs = {(case.name, s, i) for case, s, i in stability.plan()}
    known = stability.known_failures()
    assert known and all((c, s, i) not in runs for c, s, i, _ in known)
    assert ("dam-cliff", "poster", "euler") in runs and ("dam-cliff", "wb", "ssprk3") in runs
    text = stability.summary([])
    assert "Not run, known to fail: dam-cliff poster ssprk3" in text
