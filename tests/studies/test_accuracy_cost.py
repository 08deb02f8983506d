"""The accuracy-cost study (``jaxsph study accuracy-cost``): its files, their columns, and that
the errors it measures fall under refinement.

The quick study (two scenes, two schemes, two orders, two sizes) runs with ``--full``; the
default run writes the files of a one-method study through the same command."""

import csv

import pytest

import jaxsph
from conftest import FULL
from jaxsph import cli
from jaxsph.studies.accuracy_cost import COLUMNS, Method, plan


def test_a_one_method_study_writes_runs_orders_and_figure(tmp_path, capsys):
    """naive, first order, dam-stoker at N = 50 and 100: the files, their columns, and the error
    falling with N."""
    out = tmp_path / "ac"
    assert cli.main(["study", "accuracy-cost", "--quick", "--out", str(out), "--quiet", "--repeats", "2",
                     "--scenes", "dam-stoker", "--schemes", "naive", "--orders", "1",
                     "--sizes", "50,100"]) == 0
    printed = capsys.readouterr().out
    assert "Observed orders" in printed and "(L1 error of h, warm wall time)" in printed
    with open(out / "runs.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == COLUMNS
    assert sorted((r["scene"], r["scheme"], r["order"], r["n"]) for r in rows) == [
        ("dam-stoker", "naive", "1", "100"), ("dam-stoker", "naive", "1", "50")]
    for r in rows:
        for key in ("l1_h", "linf_h", "l1_q", "linf_q", "compile_s", "wall_s", "updates_per_s"):
            assert float(r[key]) > 0, (key, r)
        assert float(r["wall_min_s"]) <= float(r["wall_s"]) <= float(r["wall_max_s"])
        assert int(r["steps"]) > 0 and int(r["repeats"]) == 2
        assert float(r["cost_vs_naive"]) == 1.0
    coarse, fine = sorted(rows, key=lambda r: int(r["n"]))
    assert float(fine["l1_h"]) < float(coarse["l1_h"])
    table = (out / "orders.md").read_text()
    assert table.count("| dam-stoker |") == 1 and "observed order" in table
    assert (out / "work-precision.png").stat().st_size > 10_000


@FULL  # two scenes x two schemes x two orders x two sizes (the default run: one method above)
def test_quick_study_writes_runs_orders_and_figure(tmp_path, capsys):
    out = tmp_path / "ac"
    assert cli.main(["study", "accuracy-cost", "--quick", "--out", str(out), "--quiet", "--repeats", "2"]) == 0
    printed = capsys.readouterr().out
    assert "Observed orders" in printed and "(L1 error of h, warm wall time)" in printed
    with open(out / "runs.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == COLUMNS
    swept = {(r["scene"], r["scheme"], r["order"], r["n"]) for r in rows}
    for scene in ("dam-stoker", "simple-wave"):
        for scheme in ("naive", "hydrostatic"):
            for order in ("1", "2"):
                for n in ("50", "100"):
                    assert (scene, scheme, order, n) in swept
    for r in rows:
        for key in ("l1_h", "linf_h", "l1_q", "linf_q", "compile_s", "wall_s", "updates_per_s"):
            assert float(r[key]) > 0, (key, r)
        assert float(r["wall_min_s"]) <= float(r["wall_s"]) <= float(r["wall_max_s"])
        assert int(r["steps"]) > 0 and int(r["repeats"]) == 2
        if r["scheme"] == "naive":
            assert float(r["cost_vs_naive"]) == 1.0
    # first order converges: the error falls with N for every first-order method
    first = [r for r in rows if r["order"] == "1"]
    for r in first:
        if r["n"] == "50":
            finer = next(f for f in first if (f["scene"], f["method"], f["n"]) == (r["scene"], r["method"], "100"))
            assert float(finer["l1_h"]) < float(r["l1_h"]), (r["scene"], r["method"])
    table = (out / "orders.md").read_text()
    assert table.count("| dam-stoker |") == 4 and "observed order" in table
    assert (out / "work-precision.png").stat().st_size > 10_000


def test_plan_refuses_bad_choices():
    with pytest.raises(jaxsph.JaxsphError, match="no exact solution"):
        plan(scenes=("dam-stoker-manning",))
    with pytest.raises(jaxsph.JaxsphError, match="has no order 2"):
        plan(methods=(Method("poster", 2, "ssprk3"),))
    with pytest.raises(jaxsph.JaxsphError, match="at least 10"):
        plan(sizes=(5,))
    assert cli.main(["study", "accuracy-cost", "--sizes", "a,b"]) == 2
    assert cli.main(["study", "stability", "--sizes", "50"]) == 2


@pytest.mark.parametrize("option, value, message", [("--ratios", "nan", "kernel ratio l/dx must be finite"),
                                                    ("--jitters", "0.7", "jitter must be below 0.5")])
def test_bad_ratios_and_jitters_are_refused_before_the_first_run(capsys, option, value, message):
    """issue 33: these were refused only once the progress bar had started (at the run)."""
    assert cli.main(["study", "accuracy-cost", "--quick", option, value]) == 2
    err = capsys.readouterr().err
    assert err.startswith("jaxsph: error: ") and message in err and "[" not in err
