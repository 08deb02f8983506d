"""The size of XLA's CPU thread pool: chosen per problem size, set before JAX starts, refused after."""

import os
import subprocess
import sys
import textwrap

import pytest

from jaxsph import JaxsphError, native
from jaxsph.blocks import AUTO_FROM
from jaxsph.schemes import WB_XLA
from jaxsph.threads import (FORWARD_ONE_THREAD_BELOW, GRADIENT_ONE_THREAD_BELOW, available_cores,
                            blocked_forward, check_threads, scheme_threads_from, threads_for)


def test_small_problems_get_one_thread_and_large_ones_every_core():
    assert threads_for(1) == threads_for(FORWARD_ONE_THREAD_BELOW - 1) == 1
    assert threads_for(FORWARD_ONE_THREAD_BELOW) == available_cores()
    assert threads_for(GRADIENT_ONE_THREAD_BELOW - 1, gradient=True) == 1
    assert threads_for(GRADIENT_ONE_THREAD_BELOW, gradient=True) == available_cores()
    assert GRADIENT_ONE_THREAD_BELOW < FORWARD_ONE_THREAD_BELOW  # a gradient has more to share out


def test_blocked_forward_runs_get_one_thread():
    """Models evaluated in blocks (jaxsph.blocks) run block-sized kernels: one thread forward,
    the usual choice for gradients."""
    big = 10 * FORWARD_ONE_THREAD_BELOW
    assert threads_for(big, blocked=True) == 1
    assert threads_for(big, gradient=True, blocked=True) == available_cores()
    assert blocked_forward(AUTO_FROM, "hydrostatic") and blocked_forward(big, "fv")
    assert not blocked_forward(AUTO_FROM - 1, "hydrostatic")
    # wb's compiled kernel (jaxsph.native) takes the particles tile by tile: not blocked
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
    """``jaxsph run --threads auto`` sizes the pool for its scheme (the run itself left out)."""
    from jaxsph import cli, threads

    asked = []
    monkeypatch.setattr(threads, "backend_started", lambda: False)
    monkeypatch.setattr(threads, "host_threads", asked.append)
    monkeypatch.setattr(cli, "_run", lambda args: None)
    for scheme in ("hydrodynamic", "wb", "no-such-scheme"):  # the last is refused later, by setup
        assert cli.main(["run", "dam-stoker", "--scheme", scheme, "--particles", "20000"]) in (0, None)
    assert asked == [available_cores(), available_cores() if native.available() else 1, 1]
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


def _pool_threads_after(code: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter, then print how many threads XLA's CPU pool has
    (its threads are named ``tf_XLAEigen``)."""
    tail = textwrap.dedent("""
        import os
        names = [open(f"/proc/self/task/{t}/comm").read().strip() for t in os.listdir("/proc/self/task")]
        print("pool", names.count("tf_XLAEigen"))
    """)
    env = {k: v for k, v in os.environ.items() if k != "NPROC"}
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code) + tail], capture_output=True,
                          text=True, timeout=120, env=env)


needs_proc = pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="reads thread names from /proc")


@needs_proc
@pytest.mark.parametrize("count", [1, 2])
def test_host_threads_sizes_the_pool_xla_starts_with(count):
    done = _pool_threads_after(f"""
        import jaxsph, jax, jax.numpy as jnp
        jaxsph.host_threads({count})
        jax.block_until_ready(jax.jit(lambda x: 2 * x)(jnp.ones(8)))
        jaxsph.host_threads({count})  # the same count again: fine
        try:
            jaxsph.host_threads({count + 1})
        except jaxsph.JaxsphError as err:
            print("refused:", err)
    """)
    assert done.returncode == 0, done.stderr
    assert f"pool {count}" in done.stdout
    assert "refused: JAX's CPU backend is already running" in done.stdout


@needs_proc
@pytest.mark.parametrize("option, expected", [("auto", 1), ("2", 2)])
def test_the_command_line_sizes_the_pool_for_its_problem(tmp_path, option, expected):
    done = _pool_threads_after(f"""
        from jaxsph.cli import main
        assert main(["run", "lake-immersed", "--particles", "40", "--quiet", "--threads", "{option}"]) == 0
    """)
    assert done.returncode == 0, done.stderr
    assert f"pool {expected}" in done.stdout


def test_the_command_line_refuses_a_bad_thread_count():
    done = subprocess.run([sys.executable, "-m", "jaxsph", "run", "lake-immersed", "--threads", "0"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert "threads must be a positive integer or 'auto', got '0'" in done.stderr
    assert "Traceback" not in done.stderr
