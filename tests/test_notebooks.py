"""Execute the example notebooks top to bottom, at a small size, without Jupyter.

The code cells of each notebook run in order in one fresh namespace (as a kernel would run
them); the test then checks the values the notebook leaves behind.
"""

import json
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"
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


@pytest.mark.parametrize("name", ["quickstart.ipynb", "calibration.ipynb", "accuracy_cost.ipynb"])
def test_notebook_is_saved_clean(name):
    nb = load(name)
    kinds = {c["cell_type"] for c in nb["cells"]}
    assert kinds == {"markdown", "code"}
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            assert cell["outputs"] == [] and cell["execution_count"] is None
            # plain Python only: the test runs the cells with exec, not IPython
            assert not any(line.lstrip().startswith(("%", "!")) for line in cell["source"])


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


def test_calibration(monkeypatch):
    ns = execute("calibration.ipynb", monkeypatch)
    assert ns["ITERATIONS"] == 10
    assert ns["cfl_max"] < 1.0
    dx, true_width = ns["dx"], ns["true_width"]
    # ten Adam steps already bring the width most of the way to the truth
    assert abs(ns["fitted_width"] - true_width) < 0.3 * abs(ns["start_width"] - true_width)
    assert ns["fitted_width"] < 2.0 * dx
    assert ns["loss_history"][-1] < 0.1 * ns["loss_history"][0]
    # and the bed bump is closer to the truth in both height and centre
    fitted, true, start = (list(map(float, ns[k])) for k in ("fitted_theta", "true_theta", "start_theta"))
    for f, t, s in zip(fitted, true, start):
        assert abs(f - t) < 0.5 * abs(s - t)


def test_accuracy_cost(monkeypatch):
    ns = execute("accuracy_cost.ipynb", monkeypatch)
    assert ns["SIZES"] == (15, 30, 60)
    rows = ns["rows"]
    assert len(rows) == len(ns["SCENES"]) * len(ns["METHODS"]) * 3
    assert set(ns["cheapest"]) == set(ns["SCENES"])
    # on the smooth simple wave, second order beats first order of the same scheme at every N
    for n in ns["SIZES"]:
        err = {(r["scheme"], r["order"]): r["l1_h"] for r in rows if r["scene"] == "simple-wave" and r["n"] == n}
        assert err[("hydrostatic", 2)] < err[("hydrostatic", 1)] and err[("wb", 2)] < err[("wb", 1)]
