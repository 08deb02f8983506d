"""Execute the example notebooks top to bottom, at a small size, without Jupyter.

The code cells of each notebook run in order in one fresh namespace (as a kernel would run
them); the test then checks the values the notebook leaves behind. The executed notebooks run
with ``--full`` (their claims are checked by the tests of each part in the default run); the
default run checks that each is saved clean.
"""

import json
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import jaxsph  # noqa: E402

from conftest import FULL  # noqa: E402

NOTEBOOKS = Path(__file__).resolve().parents[2] / "notebooks"
SMALL = {"JAXSPH_NOTEBOOK_N": "60", "JAXSPH_NOTEBOOK_ITERATIONS": "10", "JAXSPH_NOTEBOOK_REPEATS": "1"}


def load(name):
    nb = json.loads((NOTEBOOKS / name).read_text(encoding="utf-8"))
    assert nb["nbformat"] == 4
    assert nb["metadata"]["kernelspec"]["name"] == "python3"
    return nb


def execute(name, monkeypatch):
    for key, value in SMALL.items():
        monkeypatch.setenv(key, value)
    namespace = {"__name__": "__main__"}
    cells = [c for c in load(name)["cells"] if c["cell_type"] == "code"]
    with warnings.catch_warnings():
        # plt.show() under Agg only warns that the figure cannot be shown
        warnings.filterwarnings("ignore", message=".*non-interactive.*", category=UserWarning)
        for i, cell in enumerate(cells):
            source = "".join(cell["source"])
            exec(compile(source, f"{name}[code cell {i}]", "exec"), namespace)
    plt.close("all")
    return namespace


@pytest.mark.parametrize("name", ["quickstart.ipynb", "calibration.ipynb", "accuracy_cost.ipynb",
                                  "new_scheme.ipynb"])
def test_notebook_is_saved_clean(name):
    nb = load(name)
    kinds = {c["cell_type"] for c in nb["cells"]}
    assert kinds == {"markdown", "code"}
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            assert cell["outputs"] == [] and cell["execution_count"] is None
            # plain Python only: the test runs the cells with exec, not IPython
            assert not any(line.lstrip().startswith(("%", "!")) for line in cell["source"])


@FULL  # 20 s of compiling; dam, lakes, bump and own scene: tests/scenes, tests/schemes by default
def test_quickstart(monkeypatch):
    ns = execute("quickstart.ipynb", monkeypatch)
    assert ns["N"] == 60
    assert ns["dam"].t == pytest.approx(6.0)
    assert 0 < ns["dam_l1"] < 5e-4
    # the lake at rest is exact for wb, and not for naive
    assert ns["lake_errors"]["wb"] == (0.0, 0.0)
    err_h, err_q = ns["lake_errors"]["naive"]
    assert err_h > 1e-6 and err_q > 1e-6
    assert ns["bump"].converged is True
    assert ns["bump_l1"] < 0.05
    # the user's own scene: friction declared in one of two otherwise equal scenes
    smooth, rough = ns["own"]["hill-dam"], ns["own"]["hill-dam-rough"]
    assert smooth.scene_spec.effects == () and len(rough.scene_spec.effects) == 1
    assert smooth.t == rough.t == 3.0
    assert not np.array_equal(smooth.h, rough.h)


@FULL  # the calibration API runs in tests/test_calibration.py
def test_calibration(monkeypatch):
    # 40 particles and 100 twin iterations keep the run short (compilation takes most of it)
    monkeypatch.setitem(SMALL, "JAXSPH_NOTEBOOK_N", "40")
    monkeypatch.setitem(SMALL, "JAXSPH_NOTEBOOK_ITERATIONS", "20")
    monkeypatch.setenv("JAXSPH_NOTEBOOK_TWIN_ITERATIONS", "100")
    ns = execute("calibration.ipynb", monkeypatch)
    assert ns["N"] == 40 and ns["ITERATIONS"] == 20 and ns["TWIN_ITERATIONS"] == 100
    # twin experiment: the bump comes back from a flat bed, the bound Z >= 0 held
    twin, z_fit, z_true = ns["twin"], ns["z_fit"], ns["z_true"]
    assert len(twin.history) == 100
    assert twin.loss <= 1e-3 * twin.start_loss
    assert abs(ns["twin_height_error"]) < 1.0  # per cent
    assert ns["twin_bed_error"] == pytest.approx(np.abs(z_fit - z_true).max())
    assert ns["twin_bed_error"] < 0.01 and z_fit.min() >= 0.0
    # kernel width: inside its bounds, closer to the exact solution than the start, and on the
    # lowest value of the landscape (the plateau l <= dx)
    low, high = ns["width_bounds"]
    fit = ns["width_fit"]
    assert low <= ns["fitted_width"] <= high <= 2.0 * ns["dam"].dx
    assert fit.loss < fit.start_loss
    assert fit.loss <= (1 + 1e-9) * ns["width_landscape"].min()
    assert ns["cfl_max"] < 1.0
    # Manning n: twenty iterations from 0.03 bring it within 10 % of the truth (0.01)
    assert abs(ns["n_fit"] - ns["n_true"]) < 0.1 * ns["n_true"]
    assert ns["n_fit_result"].loss < 0.01 * ns["n_fit_result"].start_loss
    # ensemble: one final state per member, and different beds give different runs
    h = np.asarray(ns["ens"].state.h)
    assert h.shape == (len(ns["heights"]), 40)
    assert not np.allclose(h[0], h[-1])


@FULL  # the study itself runs in tests/test_accuracy_cost.py
def test_accuracy_cost(monkeypatch):
    # every (scene, method, N) compiles its own programs; the study itself is tested on more
    # scenes in tests/test_accuracy_cost.py, so the notebook runs on the smooth simple wave only
    monkeypatch.setenv("JAXSPH_NOTEBOOK_SCENES", "simple-wave")
    ns = execute("accuracy_cost.ipynb", monkeypatch)
    assert ns["SCENES"] == ("simple-wave",)
    assert ns["SIZES"] == (15, 30, 60)
    rows = ns["rows"]
    assert len(rows) == len(ns["SCENES"]) * len(ns["METHODS"]) * 3
    assert set(ns["cheapest"]) == set(ns["SCENES"])
    # on the smooth simple wave, second order beats first order of the same scheme at every N
    for n in ns["SIZES"]:
        err = {(r["scheme"], r["order"]): r["l1_h"] for r in rows if r["scene"] == "simple-wave" and r["n"] == n}
        assert err[("hydrostatic", 2)] < err[("hydrostatic", 1)] and err[("wb", 2)] < err[("wb", 1)]


@FULL  # the study's verdicts on broken and sound schemes run in tests/studies/test_well_balance.py
def test_new_scheme(monkeypatch):
    # 200 fixed steps per lake: the mean bed's emerged lake is non-finite long before that
    monkeypatch.setenv("JAXSPH_NOTEBOOK_STEPS", "200")
    ns = execute("new_scheme.ipynb", monkeypatch)
    assert ns["STEPS"] == 200 and ns["PLAN"].lake_steps == 200 and ns["N"] == 60
    claims = {"lake-at-rest", "wet-dry-lake", "positive", "mass"}
    # the mean pair bed fails its own wet/dry claim on the emerged lake, and only its own claims
    report = ns["report"]
    assert not report.passed
    failing = {(r.scheme, r.claim, r.case) for r in report.failures}
    assert {s for s, _, _ in failing} == {"mean-bed"}
    assert ("mean-bed", "wet-dry-lake", "lake-emerged") in failing
    assert any("mean-bed fails 'wet-dry-lake'" in line and "lake-emerged" in line
               for line in report.failure_lines())
    # its wet lakes stay exact (one pair bed for both wet depths), and mass is conserved
    mine = [r for r in report.rows if r.scheme == "mean-bed" and r.claim in ("lake-at-rest", "mass")]
    assert mine and all(r.judged and r.passed for r in mine)
    # wb and hydrostatic: every claim they make judged, and kept
    for name in ("wb", "hydrostatic"):
        judged = [r for r in report.rows if r.scheme == name and r.judged]
        assert {r.claim for r in judged} == claims == set(jaxsph.SCHEMES[name].claims)
        assert all(r.passed for r in judged)
    # one step of the emerged lake: hydrostatic does not move, the mean bed moves at the dry crest
    moved, dry = ns["moved"], ns["dry"]
    assert moved["hydrostatic"].max() == 0.0
    assert moved["mean-bed"].max() > 0 and np.all(moved["mean-bed"][dry] > 0)
    # the Chen-Noelle pair bed keeps all four claims
    fixed = ns["fixed_report"]
    assert fixed.passed
    assert {r.claim for r in fixed.rows if r.judged} == claims
