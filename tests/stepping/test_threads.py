"""The size of XLA's CPU thread pool: chosen per problem size; the command line sets it (``NPROC``)
for its own process before JAX starts, and leaves a running backend's pool as it is.

Each command-line test starts a fresh interpreter (JAX's start-up, a few seconds); the default
run starts the pool with two threads asked for, ``--full`` also with ``auto`` and through the
command's own arguments."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

from conftest import FULL

from jaxsph import JaxsphError
from jaxsph.schemes import wb_kernel as native
from jaxsph.schemes.blocks import AUTO_FROM
from jaxsph.schemes import WB_XLA
from jaxsph.stepping.threads import (FORWARD_ONE_THREAD_BELOW, GRADIENT_ONE_THREAD_BELOW, available_cores,
                            blocked_forward, check_threads, scheme_threads_from, threads_for)


def test_small_problems_get_one_thread_and_large_ones_every_core():
    assert threads_for(1) == threads_for(FORWARD_ONE_THREAD_BELOW - 1) == 1
    assert threads_for(FORWARD_ONE_THREAD_BELOW) == available_cores()
    assert threads_for(GRADIENT_ONE_THREAD_BELOW - 1, gradient=True) == 1
    assert threads_for(GRADIENT_ONE_THREAD_BELOW, gradient=True) == available_cores()
    assert GRADIENT_ONE_THREAD_BELOW < FORWARD_ONE_THREAD_BELOW  # a gradient has more to share out


def test_blocked_forward_runs_get_one_thread():
    """Models evaluated in blocks (jaxsph.schemes.blocks) run block-sized kernels: one thread forward,
    the usual choice for gradients."""
    big = 10 * FORWARD_ONE_THREAD_BELOW
    assert threads_for(big, blocked=True) == 1
    assert threads_for(big, gradient=True, blocked=True) == available_cores()
    assert blocked_forward(AUTO_FROM, "hydrostatic") and blocked_forward(big, "fv")
    assert not blocked_forward(AUTO_FROM - 1, "hydrostatic")
    # wb's compiled kernel (jaxsph.schemes.wb_kernel) takes the particles tile by tile: not blocked
    assert blocked_forward(big, "wb") is not native.available()
    assert not blocked_forward(big, "poster")  # never blocked
    assert not blocked_forward(big, order=2)
    assert not blocked_forward(big, block=None)
    assert not blocked_forward(big, "no-such-scheme")  # refused later, by setup


def test_a_scheme_with_heavy_kernels_gets_every_core_from_its_own_size():
    """``hydrodynamic`` (Scheme.threads_from = 10 000) runs forward on every core from 10 000
    particles on, blocked or not; gradients keep the size rule."""
    cores = available_cores()
    assert scheme_threads_from("hydrodynamic") == 10_000
    assert scheme_threads_from("hydrostatic") is None and scheme_threads_from("no-such-scheme") is None
    # wb's compiled kernel splits its particles over XLA's threads itself
    assert scheme_threads_from("wb") == (native.THREADS_FROM if native.available() else None)
    assert scheme_threads_from(WB_XLA) is None
    assert threads_for(9_999, threads_from=10_000) == 1
    assert threads_for(10_000, threads_from=10_000) == cores
    assert threads_for(10 * FORWARD_ONE_THREAD_BELOW, blocked=True, threads_from=10_000) == cores
    assert threads_for(GRADIENT_ONE_THREAD_BELOW - 1, gradient=True, threads_from=10) == 1


def test_the_command_line_chooses_threads_for_the_scheme(monkeypatch):
    """``jaxsph run --threads auto`` sizes the pool for its scheme: the ``NPROC`` it sets for its
    process (here with the backend taken as not started, and the run itself left out)."""
    from jaxsph import cli, cli_settings

    asked = []
    monkeypatch.setattr(cli_settings, "backends_started", lambda: False)
    monkeypatch.setattr(cli, "_run", lambda args: asked.append(os.environ.get("NPROC")))
    monkeypatch.setenv("NPROC", "unset")  # so that monkeypatch restores the test's own NPROC ...
    monkeypatch.delenv("NPROC")  # ... after the command line wrote it
    for scheme in ("hydrodynamic", "wb", "no-such-scheme"):  # the last is refused later, by setup
        assert cli.main(["run", "dam-stoker", "--scheme", scheme, "--particles", "20000"]) in (0, None)
    assert asked == [str(available_cores()), str(available_cores() if native.available() else 1), "1"]
    for bad in (0, -5, "10", True):
        with pytest.raises(JaxsphError, match="threads_from must be a positive number"):
            threads_for(100, threads_from=bad)


@pytest.mark.parametrize("bad", [0, -3, "two", "", 1.5, True, None])
def test_a_bad_thread_count_is_refused_by_name(bad):
    with pytest.raises(JaxsphError, match="threads must be a positive integer"):
        check_threads(bad)


def test_thread_counts_read_from_the_command_line():
    assert check_threads(3) == 3
    assert check_threads("2") == 2
    with pytest.raises(JaxsphError, match="positive particle count"):
        threads_for(0)


POOL = textwrap.dedent("""
    import os

    def pool():
        \"\"\"Threads in XLA's CPU pool (named tf_XLAEigen).\"\"\"
        names = []
        for t in os.listdir("/proc/self/task"):
            try:  # a thread may end between the listing and the read
                with open(f"/proc/self/task/{t}/comm") as comm:
                    names.append(comm.read().strip())
            except FileNotFoundError:
                pass
        return names.count("tf_XLAEigen")
""")


def _pool_threads_after(code: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter whose environment has no ``NPROC``, then print how
    many threads XLA's CPU pool has and the ``NPROC`` the process ended with."""
    tail = 'print("pool", pool()); print("NPROC", os.environ.get("NPROC"))\n'
    env = {k: v for k, v in os.environ.items() if k != "NPROC"}
    return subprocess.run([sys.executable, "-c", POOL + textwrap.dedent(code) + tail], capture_output=True,
                          text=True, timeout=120, env=env)


needs_proc = pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="reads thread names from /proc")


@needs_proc
@pytest.mark.parametrize("option, expected", [pytest.param("auto", 1, marks=FULL), ("2", 2)])
def test_the_command_line_sizes_the_pool_for_its_problem(option, expected):
    """``--threads`` is ``NPROC`` in the command's own process, set before JAX starts there, and
    given back (unset here) when ``main`` returns; the pool keeps its size."""
    done = _pool_threads_after(f"""
        from jaxsph.cli import main
        assert main(["run", "lake-immersed", "--particles", "40", "--quiet", "--threads", "{option}"]) == 0
    """)
    assert done.returncode == 0, done.stderr
    assert f"pool {expected}" in done.stdout
    assert "NPROC None" in done.stdout


@needs_proc
@FULL
def test_the_jaxsph_command_sets_nproc_for_itself_only():
    """``jaxsph run --threads 1`` as a program (its arguments from the command line) in an
    environment without ``NPROC``: the process sets ``NPROC`` for itself and XLA starts there
    with a one-thread pool; ``main`` unsets it again when it returns."""
    env = {k: v for k, v in os.environ.items() if k != "NPROC"}
    probe = POOL + textwrap.dedent("""
        import sys
        from jaxsph.cli import main
        status = main(sys.argv[1:])
        print("pool", pool(), "NPROC", os.environ.get("NPROC"), "status", status)
    """)
    done = subprocess.run([sys.executable, "-c", probe, "run", "lake-immersed", "--particles", "40", "--quiet",
                           "--threads", "1"], capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "pool 1 NPROC None status 0"


@needs_proc
def test_the_command_line_leaves_a_running_backend_alone():
    """Called from a program that has started JAX already, ``main`` changes neither the pool nor
    ``NPROC`` with ``--threads auto``, accepts the count the pool was started with, and refuses
    another in one line."""
    done = _pool_threads_after("""
        import contextlib, io, json
        import jax.numpy as jnp
        jnp.ones(3).block_until_ready()  # JAX runs, with the pool it chose itself (no NPROC)
        out = {"started": pool()}
        from jaxsph.cli import main
        run = ["run", "lake-immersed", "--particles", "40", "--quiet", "--threads"]
        out["auto"] = main(run + ["auto"])
        out["nproc_after_auto"] = os.environ.get("NPROC")
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            out["other"] = main(run + [str(out["started"] + 1)])
        out["stderr"] = err.getvalue()
        out["nproc_after_other"] = os.environ.get("NPROC")
        os.environ["NPROC"] = str(out["started"])  # as if the program had started JAX with NPROC set
        out["same"] = main(run + [str(out["started"])])
        out["pool"] = pool()
        print("result", json.dumps(out))
    """)
    assert done.returncode == 0, done.stderr
    out = json.loads(next(line for line in done.stdout.splitlines() if line.startswith("result "))[7:])
    started = out["started"]
    assert started >= 1 and out["pool"] == started
    assert (out["auto"], out["other"], out["same"]) == (0, 2, 0)
    assert out["nproc_after_auto"] is None and out["nproc_after_other"] is None
    assert out["stderr"].count("\n") == 1
    assert f"--threads {started + 1}: JAX's CPU backend already runs" in out["stderr"]


def test_the_command_line_refuses_a_bad_thread_count():
    done = subprocess.run([sys.executable, "-m", "jaxsph", "run", "lake-immersed", "--threads", "0"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert "threads must be a positive integer or 'auto', got '0'" in done.stderr
    assert "Traceback" not in done.stderr
