"""The command line: run a scene into an .npz, list, and one-line errors with no traceback."""

import subprocess
import sys

import numpy as np
import pytest

from jaxsph.cli import main
from jaxsph.schemes import wb_kernel


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "jaxsph", *args], capture_output=True, text=True,
                          timeout=300)


def test_run_writes_npz(tmp_path):
    out = tmp_path / "stoker.npz"
    proc = run_cli("run", "dam-stoker", "--particles", "120", "--out", str(out), "--quiet")
    assert proc.returncode == 0, proc.stderr
    data = np.load(out)
    assert data["x"].shape == data["h"].shape == data["q"].shape == data["Z"].shape == (120,)
    assert np.all(np.diff(data["x"]) > 0)
    assert float(data["t"]) == 6.0
    assert "L1 error" in proc.stdout


def test_run_steady_scene_with_options(tmp_path, capsys):
    out = tmp_path / "bump.npz"
    png = tmp_path / "bump.png"
    code = main(["run", "bump-transcritical", "--particles", "60", "--scheme", "fv",
                 "--integrator", "ssprk2", "--jitter", "0.2", "--cfl", "0.5", "--out", str(out),
                 "--plot", str(png), "--quiet"])
    assert code == 0
    text = capsys.readouterr().out
    assert "steady" in text and "forward tendency: XLA code (scheme fv)" in text
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert np.load(out)["h"].shape == (60,)


def test_run_with_fvpm_weights(tmp_path, capsys):
    out = tmp_path / "fvpm.npz"
    code = main(["run", "dam-stoker", "--particles", "60", "--jitter", "0.3", "--weights", "fvpm",
                 "--t-final", "1", "--out", str(out), "--quiet"])
    assert code == 0
    text = capsys.readouterr().out
    assert "weights fvpm" in text
    # the kernel path that ran, named (wb, first order, HLL, float64, at most 8 stencil rows)
    assert ("forward tendency: compiled kernel" if wb_kernel.available()
            else "forward tendency: XLA code (the compiled kernel was not built") in text
    data = np.load(out)
    assert str(data["weights"]) == "fvpm" and abs(float(np.sum(data["w"])) - 10.0) < 1e-12
    recorded = str(data["kernel_path"])  # the file records it too
    assert recorded.startswith("compiled kernel" if wb_kernel.available() else "XLA code")
    assert f"forward tendency: {recorded}\n" in text


def test_run_second_order(tmp_path, capsys):
    out = tmp_path / "wave.npz"
    code = main(["run", "simple-wave", "--particles", "60", "--order", "2", "--limiter", "vanalbada",
                 "--integrator", "ssprk3", "--out", str(out), "--quiet"])
    assert code == 0
    text = capsys.readouterr().out
    assert "order 2 (vanalbada)" in text
    assert "forward tendency: XLA code (the compiled kernel is first order only)" in text
    data = np.load(out)
    assert int(data["order"]) == 2 and str(data["limiter"]) == "vanalbada"
    assert main(["run", "dam-stoker", "--scheme", "poster", "--order", "2", "--quiet"]) == 2
    assert "has no order 2" in capsys.readouterr().err


def test_list(capsys):
    assert main(["list"]) == 0
    text = capsys.readouterr().out
    for word in ["lake-emerged", "bump-shock", "dam-ritter", "wb", "poster", "naive",
                 "hydrostatic", "fv", "fvpm", "wendland-c2", "cubic-spline", "ssprk3"]:
        assert word in text
    assert ("wb kernel:    compiled" if wb_kernel.available() else "wb kernel:    not built") in text


@pytest.mark.parametrize("args, message", [
    (["run", "nowhere"], "unknown scene"),
    (["run", "dam-stoker", "--scheme", "magic"], "unknown scheme"),
    (["run", "dam-stoker", "--kernel", "gauss"], "unknown kernel"),
    (["run", "dam-stoker", "--weights", "magic"], "unknown weights"),
    (["run", "dam-stoker", "--integrator", "rk4"], "unknown integrator"),
    (["run", "dam-stoker", "--particles", "1"], "at least 2"),
    (["run", "dam-stoker", "--particles", "many"], "invalid int"),
    (["run", "dam-stoker", "--cfl", "0"], "CFL"),
    (["run", "dam-stoker", "--cfl", "2"], "CFL"),
    (["run", "dam-stoker", "--jitter", "-0.1"], "non-negative"),
    ([], "missing command"),
    (["run", "dam-stoker", "--out", "/no/such/folder/x.npz"], "does not exist"),
])
def test_errors_are_one_line(args, message, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err and err.startswith("jaxsph: error:")


def test_error_from_console_has_no_traceback():
    proc = run_cli("run", "dam-stoker", "--cfl", "1.5")
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip() == "jaxsph: error: CFL number must lie in (0, 1], got 1.5"
