"""The command line: run a scene into an .npz, list, and one-line errors with no traceback;
``--help``, ``--version`` and ``list`` without JAX's backend; the per-user compilation cache."""

import json
import os
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

import jaxsph
from jaxsph._cache import cache_dir, use_compilation_cache
from jaxsph.cli import main
from jaxsph.schemes import wb_kernel
from conftest import FULL

#: variables that choose a compilation cache folder, left out of the subprocesses' environment
CACHE_VARIABLES = ("JAXSPH_CACHE_DIR", "XDG_CACHE_HOME", "JAX_COMPILATION_CACHE_DIR",
                   "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS")


@pytest.fixture(autouse=True)
def no_user_cache(monkeypatch):
    """``main`` called in this process writes no cache folder of the user's (where the test
    session has chosen no cache folder of its own, ``main`` would open the per-user one)."""
    monkeypatch.setenv("JAXSPH_CACHE_DIR", "off")


def cli_env(**variables):
    env = {k: v for k, v in os.environ.items() if k not in CACHE_VARIABLES}
    env.setdefault("JAXSPH_CACHE_DIR", "off")
    env.update(variables)
    return {k: v for k, v in env.items() if v is not None}


def run_cli(*args, **variables):
    return subprocess.run([sys.executable, "-m", "jaxsph", *args], capture_output=True, text=True,
                          timeout=300, env=cli_env(**variables))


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


@FULL  # --weights is read like the other options; fvpm runs are tested in tests/space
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


def test_order_2_gets_ssprk3_and_euler_at_order_2_warns(capsys):
    """issue 33: ``--order 2`` without ``--integrator`` ran explicit Euler (first order in time);
    it now runs SSP-RK3 and says so; an explicit Euler at order 2 runs and warns."""
    args = ["run", "simple-wave", "--particles", "40", "--order", "2", "--t-final", "0.2", "--quiet"]
    assert main(args) == 0
    assert "integrator ssprk3 (the default at this order)" in capsys.readouterr().out
    with pytest.warns(jaxsph.JaxsphWarning, match="first order in time"):
        assert main(args + ["--integrator", "euler"]) == 0
    text = capsys.readouterr().out
    assert "integrator euler," in text and "default" not in text.split("integrator euler")[1][:12]
    assert main(["run", "simple-wave", "--particles", "40", "--t-final", "0.2", "--quiet"]) == 0
    assert "integrator euler (the default at this order)" in capsys.readouterr().out  # order 1
    p = jaxsph.setup("simple-wave", 40, order=2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the defaults warn about nothing
        assert jaxsph.run(p, t_final=0.2).integrator == "ssprk3"
        assert jaxsph.run(jaxsph.setup("simple-wave", 40), t_final=0.2).integrator == "euler"
    with pytest.warns(jaxsph.JaxsphWarning):
        p.rollout(2, dt=0.01, integrator="euler")


@FULL  # three second-order runs to the steady state (N up to 400)
def test_order_2_from_the_command_line_converges_at_second_order(capsys):
    """issue 33's acceptance: ``jaxsph run bump-subcritical --order 2 --particles N`` (no
    integrator given) for N = 100, 200, 400: observed order of the L1 error at least 1.8 (it was
    0.81 and 0.55 with the Euler default)."""
    errors = []
    for n in (100, 200, 400):
        assert main(["run", "bump-subcritical", "--order", "2", "--particles", str(n), "--quiet"]) == 0
        text = capsys.readouterr().out
        errors.append(float(re.search(r"L1 error of h against the exact solution: (\S+)", text).group(1)))
    orders = np.log2(np.asarray(errors[:-1]) / np.asarray(errors[1:]))
    assert np.all(orders >= 1.8), (errors, orders)


def test_an_error_mid_run_starts_on_its_own_line(capsys):
    """issue 33: a mid-run error was printed on the progress bar's line."""
    assert main(["run", "dam-stoker", "--particles", "40", "--max-steps", "5"]) == 2
    err = capsys.readouterr().err
    bar, message = err.rsplit("jaxsph: error: ", 1)
    assert "[" in bar and bar.endswith("\n") and "more than max_steps = 5" in message


def test_list(capsys):
    assert main(["list"]) == 0
    text = capsys.readouterr().out
    for word in ["lake-emerged", "bump-shock", "dam-ritter", "wb", "poster", "naive",
                 "hydrostatic", "fv", "fvpm", "wendland-c2", "cubic-spline", "ssprk3"]:
        assert word in text
    assert ("wb kernel:    compiled" if wb_kernel.available() else "wb kernel:    not used (") in text
    assert "[weights sph; claims lake-at-rest, wet-dry-lake, positive, mass]" in text  # wb's line
    assert "[weights sph; claims positive, mass]" in text  # naive's and poster's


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


#: ``main(argv)`` in a fresh interpreter: its status and output, whether JAX was imported and
#: whether its backend started, and JAX's compilation-cache events
PROBE = r'''
import collections, contextlib, io, json, os, sys
events = collections.Counter()
if os.environ.get("PROBE_EVENTS"):
    import jax.monitoring
    jax.monitoring.register_event_listener(lambda name, **kw: events.update([name]))
    jax.monitoring.register_event_duration_secs_listener(lambda name, secs, **kw: events.update([name]))
from jaxsph.cli import main
out = io.StringIO()
with contextlib.redirect_stdout(out):
    status = main(sys.argv[1:])
report = {"status": status, "stdout": out.getvalue(), "jax_imported": "jax" in sys.modules,
          "events": {k: v for k, v in events.items() if "compil" in k}}
if report["jax_imported"]:
    from jaxsph._compat import backends_started
    report["backend_started"] = backends_started()
print("report", json.dumps(report))
'''


def probe(*args, **variables):
    done = subprocess.run([sys.executable, "-c", PROBE, *args], capture_output=True, text=True,
                          timeout=300, env=cli_env(**variables))
    assert done.returncode == 0, done.stderr
    line = next(x for x in done.stdout.splitlines() if x.startswith("report "))
    return json.loads(line[len("report "):]), done.stderr


@pytest.mark.parametrize("args", [["--help"], ["--version"], ["run", "--help"]])
def test_help_and_version_import_no_jax(args):
    report, _ = probe(*args)
    assert report["status"] == 0 and report["jax_imported"] is False
    assert "usage: jaxsph" in report["stdout"] or report["stdout"] == f"jaxsph {jaxsph.__version__}\n"


def test_version():
    proc = run_cli("--version")
    assert proc.returncode == 0 and proc.stdout == f"jaxsph {jaxsph.__version__}\n" == "jaxsph 0.1.0\n"


def test_list_starts_no_backend_and_is_kept(tmp_path):
    """The first ``list`` builds its text from the registries (JAX imported, no backend
    started); the next reads it back from the cache folder without importing JAX; ``off``
    builds it each time."""
    first, _ = probe("list", JAXSPH_CACHE_DIR=str(tmp_path))
    second, _ = probe("list", JAXSPH_CACHE_DIR=str(tmp_path))
    unkept, _ = probe("list")
    assert first["status"] == second["status"] == unkept["status"] == 0
    assert first["jax_imported"] is True and first["backend_started"] is False
    assert second["jax_imported"] is False
    assert unkept["jax_imported"] is True and unkept["backend_started"] is False
    assert first["stdout"] == second["stdout"] == unkept["stdout"] and "dam-stoker" in first["stdout"]
    assert len(list(tmp_path.glob("list-*.txt"))) == 1


def test_cache_folder_from_the_environment(tmp_path):
    home = Path.home()
    assert cache_dir({}) == home / ".cache" / "jaxsph"
    assert cache_dir({"XDG_CACHE_HOME": str(tmp_path)}) == tmp_path / "jaxsph"
    assert cache_dir({"XDG_CACHE_HOME": "relative/path"}) == home / ".cache" / "jaxsph"  # XDG: ignored
    assert cache_dir({"XDG_CACHE_HOME": str(tmp_path), "JAXSPH_CACHE_DIR": str(tmp_path / "mine")}) == tmp_path / "mine"
    assert cache_dir({"XDG_CACHE_HOME": str(tmp_path), "JAXSPH_CACHE_DIR": "off"}) is None
    assert cache_dir({"JAXSPH_CACHE_DIR": "OFF"}) is None


def test_a_repeated_run_loads_its_programs_from_the_cache(tmp_path):
    """``$XDG_CACHE_HOME/jaxsph``: the first run compiles and writes the folder (and says that it
    compiles), the second loads every program from it (the wb kernel's custom call included:
    the run takes the compiled kernel), and ``JAXSPH_CACHE_DIR=off`` compiles again."""
    run = ["run", "dam-stoker", "--particles", "40"]
    first, err = probe(*run, XDG_CACHE_HOME=str(tmp_path), JAXSPH_CACHE_DIR=None, PROBE_EVENTS="1")
    assert first["status"] == 0 and "compiling the step program" in err
    entries = sorted(p.name for p in (tmp_path / "jaxsph").glob("*-cache"))
    assert any(name.startswith("jit__advance") for name in entries), entries
    assert first["events"].get("/jax/compilation_cache/cache_hits", 0) == 0
    second, err = probe(*run, "--quiet", XDG_CACHE_HOME=str(tmp_path), JAXSPH_CACHE_DIR=None, PROBE_EVENTS="1")
    assert second["status"] == 0 and "compiling" not in err
    hits = second["events"].get("/jax/compilation_cache/cache_hits", 0)
    assert hits >= 1 and hits == second["events"].get("/jax/compilation_cache/compile_requests_use_cache")
    assert "cache_misses" not in json.dumps(second["events"])
    assert second["stdout"].split("steps,")[0] == first["stdout"].split("steps,")[0]
    if wb_kernel.available():
        assert "forward tendency: compiled kernel" in second["stdout"]
    off, _ = probe(*run, "--quiet", XDG_CACHE_HOME=str(tmp_path / "elsewhere"), PROBE_EVENTS="1")
    assert off["status"] == 0 and not (tmp_path / "elsewhere").exists()
    assert off["events"].get("/jax/compilation_cache/cache_hits", 0) == 0


def test_an_unwritable_cache_folder_warns_and_runs(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    proc = run_cli("run", "dam-stoker", "--particles", "40", "--quiet", JAXSPH_CACHE_DIR=str(blocker / "cache"))
    assert proc.returncode == 0, proc.stderr
    warnings = [line for line in proc.stderr.splitlines() if "warning" in line]
    assert len(warnings) == 1 and warnings[0].startswith("jaxsph: warning: compilation cache off")
    assert "dam-stoker: scheme wb" in proc.stdout
    assert use_compilation_cache(blocker / "cache") is None  # the same, called from a program


def test_an_interrupted_write_keeps_the_previous_file(tmp_path, monkeypatch):
    """issue 33: ``np.savez`` wrote the target directly, so a kill during the write left a
    truncated file. ``Result.save_npz`` writes a temporary file beside it and renames it: an
    interruption midway leaves the previous result, loadable, and no temporary file."""
    from jaxsph.result import Result

    r = jaxsph.simulate("dam-stoker", 40, t_final=0.1)
    target = tmp_path / "out.npz"
    r.save_npz(target)
    before = np.load(target)["h"].copy()
    written = np.savez

    def half_then_interrupt(file, **arrays):
        written(file, **arrays)
        file.seek(file.tell() // 2)
        file.truncate()
        raise KeyboardInterrupt

    monkeypatch.setattr(np, "savez", half_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        r.save_npz(target)
    monkeypatch.undo()
    assert np.array_equal(np.load(target)["h"], before)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.npz"]
    r.save_npz(tmp_path / "plain")  # .npz appended, as np.savez does
    assert (tmp_path / "plain.npz").is_file() and isinstance(r, Result)


def _interrupt_when_running(args, past_t: float):
    """Start ``python -m jaxsph ARGS`` (with its progress bar), send SIGINT once the bar shows the
    run past ``t = past_t`` (not after a fixed sleep: on a loaded machine start-up and compiling
    can take longer than any sleep), and return ``(returncode, stderr)``. Either wait is bounded,
    so a hang fails the test instead of stalling it."""
    import re
    import signal
    import threading
    import time

    # the command with Python's own Ctrl-C handler: a test run started in the background of a
    # non-interactive shell inherits SIGINT ignored, and Python then installs no handler (such a
    # run went on to its end: exit 0 after SIGINT). Set in the child's code, not in a
    # preexec_fn, which would fork this multithreaded process.
    start = ("import signal; signal.signal(signal.SIGINT, signal.default_int_handler); "
             "from jaxsph.cli import console; console()")
    proc = subprocess.Popen([sys.executable, "-c", start, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=cli_env())
    seen, running = [], threading.Event()

    def read():  # the bar redraws its line with "\r": read it as it comes
        for chunk in iter(lambda: proc.stderr.read(1), ""):
            seen.append(chunk)
            if chunk == ")":
                times = re.findall(r"t = ([0-9.e+-]+) /", "".join(seen[-200:]))
                if times and float(times[-1]) > past_t:
                    running.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    deadline = time.monotonic() + 300
    while not running.is_set() and proc.poll() is None and time.monotonic() < deadline:
        running.wait(0.1)
    assert running.is_set(), (proc.poll(), "".join(seen)[-2000:])
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=120)
    finally:
        proc.kill()
    reader.join(timeout=10)
    return proc.returncode, "".join(seen)


def test_sigint_during_a_long_run_leaves_the_previous_output(tmp_path):
    """issue 33's acceptance: SIGINT during a long ``--save-every`` run ends with one line and
    exit status 130, and leaves the output file as it was (complete and loadable)."""
    out = tmp_path / "run.npz"
    first = run_cli("run", "dam-stoker", "--particles", "60", "--t-final", "0.5", "--out", str(out), "--quiet")
    assert first.returncode == 0, first.stderr
    before = np.load(out)["h"].copy()
    code, stderr = _interrupt_when_running(["run", "dam-stoker", "--particles", "4000", "--t-final", "1e4",
                                            "--save-every", "1", "--max-steps", "100000000", "--out", str(out)],
                                           past_t=0.0)
    assert code == 130, stderr
    assert stderr.strip().splitlines()[-1] == "jaxsph: interrupted"
    assert "Traceback" not in stderr
    assert np.array_equal(np.load(out)["h"], before)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.npz"]


def test_save_partial_keeps_an_interrupted_run(tmp_path):
    """issue 33: with ``--save-partial``, SIGINT during a long ``--save-every`` run writes what the
    run had done: a loadable file marked ``complete = False`` whose frames and time agree."""
    out = tmp_path / "part.npz"
    code, stderr = _interrupt_when_running(["run", "dam-stoker", "--particles", "2000", "--t-final", "1e4",
                                            "--save-every", "0.5", "--max-steps", "100000000", "--out", str(out),
                                            "--save-partial"], past_t=1.0)
    assert code == 130, stderr
    lines = stderr.strip().splitlines()
    assert lines[-1] == "jaxsph: interrupted" and "wrote the run's part up to t = " in lines[-2], stderr
    assert "Traceback" not in stderr
    saved = np.load(out)
    assert not bool(saved["complete"])
    times = saved["times"]
    assert 0 < float(saved["t"]) < 1e4 and len(times) >= 3 and times[-1] <= float(saved["t"])
    assert np.allclose(times, 0.5 * np.arange(len(times)), rtol=0, atol=1e-12)
    assert saved["history_h"].shape == (len(times), 2000) and np.all(np.isfinite(saved["h"]))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["part.npz"]


def test_save_partial_needs_out_and_a_failed_run_keeps_its_part(tmp_path, capsys):
    """``--save-partial`` without ``--out`` is refused before the run; a run that fails mid-way
    (here refused after its first chunk of steps: too many steps to go) writes its part."""
    assert main(["run", "dam-stoker", "--particles", "40", "--save-partial", "--quiet"]) == 2
    assert "--save-partial writes to --out" in capsys.readouterr().err
    out = tmp_path / "failed.npz"
    assert main(["run", "dam-stoker", "--particles", "40", "--save-partial", "--quiet", "--out", str(out),
                 "--save-every", "0.001", "--t-final", "1", "--max-steps", "40"]) == 2
    err = capsys.readouterr().err
    assert "wrote the run's part up to t = " in err and "jaxsph: error:" in err.splitlines()[-1]
    saved = np.load(out)
    assert not bool(saved["complete"]) and float(saved["t"]) < 1.0
    assert np.all(saved["h"] >= 0) and np.all(np.isfinite(saved["h"]))


def test_demo_refuses_a_file_as_its_folder_and_a_size_that_does_not_fit(tmp_path, capsys):
    """issue 33: ``demo --out`` onto a file failed with ``[Errno 17]`` and exit 1; ``--particles
    1000000000`` left an empty folder behind."""
    taken = tmp_path / "taken"
    taken.write_text("mine")
    assert main(["demo", "--out", str(taken), "--quiet"]) == 2
    assert "exists and is not one" in capsys.readouterr().err
    assert taken.read_text() == "mine"
    huge = tmp_path / "huge"
    assert main(["demo", "--out", str(huge), "--particles", "1000000000", "--quiet"]) == 2
    assert "memory" in capsys.readouterr().err
    assert not huge.exists()


def test_main_called_from_a_program_gives_its_settings_back(tmp_path):
    """issue 33: ``jaxsph.cli.main()`` called from a program left ``NPROC=1`` in its environment
    and JAX's x64 mode on."""
    probe = (
        "import os, jax\n"
        "from jaxsph.cli import main\n"
        "code = main(['run', 'dam-stoker', '--particles', '40', '--t-final', '0.1', '--quiet'])\n"
        "print(code, os.environ.get('NPROC'), jax.config.jax_enable_x64, jax.config.jax_compilation_cache_dir)\n")
    env = cli_env(JAXSPH_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("NPROC", None)
    env.pop("JAX_ENABLE_X64", None)
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[-4:] == ["0", "None", "False", "None"], done.stdout
