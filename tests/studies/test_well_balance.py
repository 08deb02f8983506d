"""The well-balancedness study: every scheme judged by its own claims, on equal terms.

The quick tier runs small plans through the Python interface (a broken scheme must fail there,
a sound one must pass); the full tier runs the command line's ``--quick`` study of the issue's
acceptance and the default study of every built-in scheme.
"""

from __future__ import annotations

import csv
import textwrap

import numpy as np
import pytest

import jaxsph
from conftest import FULL
from jaxsph.cli import main
from jaxsph.cli_studies import _particles_file
from jaxsph.studies import well_balance as wbs
from jaxsph.studies.well_balance import Plan, well_balance_study
from jaxsph.studies.well_balance_runs import SHIFTS

#: a hydrostatic reconstruction whose pair bed is the mean of the two beds, claiming what
#: hydrostatic claims: wet lakes stay exact (both depths are H - Z* with one Z*), but on a dry
#: bank the dry particle's h* = max(0, H - Z*) is not 0, so the emerged lake moves
BROKEN = textwrap.dedent('''
    import jax.numpy as jnp
    from jaxsph.schemes import Scheme, pairwise, reconstruction_terms
    from jaxsph.space.weights import KernelGradients

    def mean_bed_pair(L, R, g, flux, midpoints=None):
        z_pair = 0.5 * (L.Z + R.Z)
        return reconstruction_terms(L, R, jnp.maximum(0.0, L.H - z_pair),
                                    jnp.maximum(0.0, R.H - z_pair), g, flux)

    mean_bed = Scheme("mean-bed", pairwise(mean_bed_pair), KernelGradients(),
                      "hydrostatic reconstruction on the mean pair bed (broken)",
                      claims=("lake-at-rest", "wet-dry-lake", "positive", "mass"))
''')

#: lakes only, on the lattice, float64, Euler, 300 steps
LAKES_ONLY = Plan(lake_sets=("lattice",), lake_steps=300, lake_runs=(("float64", "euler", 1),),
                  closed=False, keep_sets=(), steady_scenes=(), unsteady_scenes=(), cost_sizes=())


def _broken(tmp_path):
    path = tmp_path / "broken.py"
    path.write_text(BROKEN)
    return f"{path}:mean_bed"


def test_a_broken_copy_of_hydrostatic_fails_its_own_claim(tmp_path):
    report = well_balance_study(["hydrostatic", _broken(tmp_path)], plan=LAKES_ONLY, progress=False)
    failing = {(r.scheme, r.claim, r.case) for r in report.failures}
    assert not report.passed
    assert {s for s, _, _ in failing} == {"mean-bed"}
    assert ("mean-bed", "wet-dry-lake", "lake-emerged") in failing
    # the wet lakes stay exact under the mean bed too: only the dry bank breaks it
    assert all(claim == "wet-dry-lake" for _, claim, _ in failing)
    assert any("mean-bed fails 'wet-dry-lake'" in line and "lake-emerged" in line
               for line in report.failure_lines())


def test_lakes_are_exact_for_the_schemes_that_claim_it_and_not_for_naive():
    report = well_balance_study(["wb", "naive"], plan=LAKES_ONLY, progress=False)
    assert report.passed
    lake = [r for r in report.rows if r.property.startswith("lake")]
    assert len(lake) == 2 * 3 * len(SHIFTS) * 2  # schemes x lakes x datums x (surface, discharge)
    wb = [r for r in lake if r.scheme == "wb"]
    assert all(r.judged and r.passed and r.value == 0.0 for r in wb)
    naive = [r for r in lake if r.scheme == "naive"]
    assert not any(r.judged for r in naive)
    assert min(r.eps_scale for r in naive if r.property == "lake surface") > 1e6
    table = wbs.summary_table(report)
    assert "| lake at rest, wet (immersed, step) | exact (pass) |" in table
    assert "(not claimed)" in table


def test_claims_decide_what_is_judged(tmp_path):
    """The same broken scheme claiming nothing is measured, not judged: the study passes."""
    path = tmp_path / "honest.py"
    path.write_text(BROKEN.replace('claims=("lake-at-rest", "wet-dry-lake", "positive", "mass")', "claims=()"))
    report = well_balance_study([f"{path}:mean_bed"], plan=LAKES_ONLY, progress=False)
    assert report.passed and not any(r.judged for r in report.rows)
    emerged = [r.value for r in report.rows if r.case == "lake-emerged"]
    assert not all(v == 0.0 for v in emerged)  # moved, or blew up (NaN): not at rest


def test_a_scheme_that_raises_is_a_failed_run_not_a_crash(tmp_path):
    path = tmp_path / "raises.py"
    path.write_text(textwrap.dedent('''
        from jaxsph.schemes import Scheme
        from jaxsph.space.weights import KernelGradients

        def tendency(fields, operator, g, flux, pairs=None):
            raise ValueError("oops in my tendency")

        mine = Scheme("mine", tendency, KernelGradients(), "raises")
    '''))
    plan = Plan(lake_sets=("lattice",), lake_steps=10, lake_runs=(("float64", "euler", 1),), closed=False,
                keep_sets=(), steady_scenes=(), unsteady_scenes=(), cost_sizes=(100,), cost_steps=2)
    report = well_balance_study([f"{path}:mine", "naive"], plan=plan, progress=False)
    assert not report.passed
    assert report.failure_lines() == ["mine could not run lake lattice float64 euler 1: refused: "
                                      "scheme 'mine': tendency() failed: ValueError: oops in my tendency"]
    cost = [r for r in report.rows if r.property == "cost" and r.scheme == "mine"]
    assert len(cost) == 1 and cost[0].detail.startswith("not timed:") and not cost[0].judged


def test_lakes_also_run_on_your_own_particles(tmp_path):
    particles = jaxsph.jittered(40, (0.0, 25.0), 0.2, seed=3)
    report = well_balance_study(["hydrostatic"], plan=LAKES_ONLY, particles=particles, progress=False)
    mine = [r for r in report.rows if r.particles == "user"]
    assert len(mine) == 3 * len(SHIFTS) * 2 and all(r.n == 40 for r in mine)
    assert report.passed and all(r.judged and r.value == 0.0 for r in mine)
    # the command line reads the same positions from a text file
    path = tmp_path / "x.txt"
    path.write_text("\n".join(repr(float(v)) for v in particles.x))
    assert np.array_equal(_particles_file(str(path)).x, particles.x)


def test_the_study_refuses_a_bad_selection(tmp_path):
    with pytest.raises(jaxsph.JaxsphError, match="no schemes given"):
        well_balance_study("", plan=LAKES_ONLY, progress=False)
    with pytest.raises(jaxsph.JaxsphError, match="given twice: wb"):
        well_balance_study("wb,wb", plan=LAKES_ONLY, progress=False)
    with pytest.raises(jaxsph.JaxsphError, match="unknown scheme"):
        well_balance_study("nope", plan=LAKES_ONLY, progress=False)


def test_cli_refuses_options_of_other_studies(capsys):
    assert main(["study", "well-balance", "--sizes", "10"]) == 2
    assert "--sizes does not apply to the well-balance study" in capsys.readouterr().err
    assert main(["study", "stability", "--particles", "x.npy"]) == 2
    assert "--particles applies to the well-balance study only" in capsys.readouterr().err


def test_cli_particles_file_is_checked(tmp_path, capsys):
    bad = tmp_path / "x.txt"
    bad.write_text("3\n2\n30\n")
    assert main(["study", "well-balance", "--particles", str(bad), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--particles" in err


@FULL
def test_cli_quick_study_of_the_acceptance(tmp_path, capsys):
    """``jaxsph study well-balance --quick --schemes wb,hydrostatic,naive`` exits 0, writes the
    report, the runs and the figures; naive is not balanced and claims nothing, wb and
    hydrostatic are exact where they claim it."""
    out = tmp_path / "wb"
    code = main(["study", "well-balance", "--quick", "--schemes", "wb,hydrostatic,naive",
                 "--out", str(out), "--quiet"])
    text = capsys.readouterr().out
    assert code == 0, text
    for name in ("report.md", "runs.csv", "lake-deviation.png", "convergence.png", "profiles.png"):
        assert (out / name).stat().st_size > 0
    report = (out / "report.md").read_text()
    assert f"- command: `jaxsph study well-balance --quick --schemes wb,hydrostatic,naive --out {out} --quiet`" in report
    lines = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
             for line in report.splitlines() if line.startswith("| ") and "---" not in line}
    assert lines["property"] == ["wb", "hydrostatic", "naive"]
    for label in ("lake at rest, wet (immersed, step)", "lake at rest, wet/dry (emerged)"):
        wb, hydrostatic, naive = lines[label]
        assert wb == hydrostatic == "exact (pass)"
        assert naive.endswith("eps (not claimed)") and not naive.startswith("exact")
    rows = list(csv.DictReader(open(out / "runs.csv")))
    assert {r["scheme"] for r in rows} == {"wb", "hydrostatic", "naive"}
    assert any(r["property"] == "cost" for r in rows)
    judged = {(r["scheme"], r["claim"]) for r in rows if r["judged"] == "True"}
    for name in ("wb", "hydrostatic", "naive"):  # every claim measured, and only those
        assert {claim for s, claim in judged if s == name} == set(jaxsph.SCHEMES[name].claims), name


@FULL
def test_cli_study_exits_1_on_a_broken_scheme(tmp_path, capsys):
    code = main(["study", "well-balance", "--quick", "--schemes", f"hydrostatic,{_broken(tmp_path)}",
                 "--quiet"])
    text = capsys.readouterr().out
    assert code == 1
    assert "mean-bed fails 'wet-dry-lake'" in text and "lake-emerged" in text


@FULL
def test_the_other_built_in_schemes_hold_their_claims_in_the_quick_study():
    """poster, hydrodynamic and fv (wb, hydrostatic, naive: the command-line test above); the
    default study of all six is run by hand, its table in docs/well-balance.md."""
    names = ("poster", "hydrodynamic", "fv")
    report = well_balance_study(names, quick=True, progress=False)
    assert report.passed, "\n".join(report.failure_lines())
    judged = {(r.scheme, r.claim) for r in report.rows if r.judged}
    for name in names:
        assert {claim for s, claim in judged if s == name} == set(jaxsph.SCHEMES[name].claims), name
