"""Bad input is refused up front, in one line, never with a traceback or a hang.

The CLI cases run ``jaxsph.cli.main`` in-process (fast); those that could hang, and the broken
pipe, run ``python -m jaxsph`` in a subprocess with a timeout. Python-API cases check the same
rules where they live: ``setup``, ``run``, ``check_state``, ``Scene``, ``ParticleSet``, the
boundary conditions and the ghost topography of ``make_model``.
"""

import dataclasses
import os
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph import JaxsphError
from jaxsph.api import bytes_per_particle, physical_memory
from jaxsph.cli import main
from jaxsph.space.kernels import get_kernel
from jaxsph.model import State
from jaxsph.space.particles import ParticleSet, from_positions, lattice
from jaxsph.scenes import SCENES, bump
from jaxsph.space.weights import get_weights

SMALL = ["run", "dam-stoker", "--particles", "40", "--t-final", "0.05", "--quiet"]
HANG_TIMEOUT = 90  # s: a correct run or refusal takes a few seconds (JAX import + compile)


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jaxsph: error:"), err
    return lines[0]


def fits_here(n: int) -> bool:
    """Whether ``n`` default (sph, lattice) particles fit this machine's memory."""
    return n * bytes_per_particle(get_weights("sph"), get_kernel("wendland-c2"), 1.3) <= physical_memory()


# -- CLI, in-process: refused with one line and status 2 ----------------------------------------

REFUSED = [
    (["--steady-tol", "nan"], "steady_tol"),
    (["--steady-tol", "inf"], "steady_tol"),
    (["--steady-tol", "0"], "steady_tol"),
    (["--steady-tol", "-1"], "steady_tol"),
    (["--save-every", "1e-9", "--t-final", "0.001"], "frames"),
    (["--seed", "-1", "--jitter", "0.3"], "seed"),
    (["--save-every", "nan"], "save_every"),
    (["--save-every", "1e-320"], "save_every"),
    (["--save-every", "0"], "save_every"),
    (["--save-every", "-1"], "save_every"),
    (["--plot", "x.xyz"], "'.xyz'"),
    (["--particles", "99999999999999999999"], "do not fit in memory"),
    (["--particles", "1000000000000"], "do not fit in memory"),
    (["--out", ""], "--out: empty"),
    (["--plot", ""], "--plot: empty"),
]


@pytest.mark.parametrize("extra, message", REFUSED, ids=[" ".join(a) for a, _ in REFUSED])
def test_cli_refuses_in_one_line(extra, message, capsys):
    assert main(SMALL + extra) == 2
    captured = capsys.readouterr()
    assert message in one_error_line(captured.err)
    assert captured.out == ""  # refused before the run: nothing was simulated


def test_cli_refuses_a_particle_count_beyond_memory(capsys):
    if fits_here(100_000_000):
        pytest.skip("1e8 particles fit this machine's memory")
    assert main(SMALL[:2] + ["--particles", "100000000", "--quiet"]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "100000000 particles" in line and "GiB" in line


def test_cli_out_into_an_existing_folder_names_the_file(tmp_path, capsys):
    assert main(SMALL + ["--out", str(tmp_path)]) == 0
    written = tmp_path / "dam-stoker-wb.npz"
    assert f"wrote {written}" in capsys.readouterr().out
    assert np.load(written)["h"].shape == (40,)
    assert not (tmp_path.parent / (tmp_path.name + ".npz")).exists()


def test_cli_reports_the_files_actually_written(tmp_path, capsys):
    out, plot = tmp_path / "result", tmp_path / "profile"
    assert main(SMALL + ["--out", str(out), "--plot", str(plot)]) == 0
    text = capsys.readouterr().out
    assert f"wrote {out}.npz" in text and f"wrote {plot}.png" in text
    assert (tmp_path / "profile.png").read_bytes()[:4] == b"\x89PNG"
    assert np.load(tmp_path / "result.npz")["h"].shape == (40,)


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores file permissions")
def test_cli_refuses_an_unwritable_folder_before_the_run(tmp_path, capsys):
    folder = tmp_path / "locked"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        assert main(SMALL + ["--out", str(folder / "x.npz")]) == 2
        captured = capsys.readouterr()
        assert "not writable" in one_error_line(captured.err) and captured.out == ""
    finally:
        folder.chmod(0o700)


# -- CLI, subprocess: inputs that used to hang, within a bound ----------------------------------

def run_cli(*args, timeout=HANG_TIMEOUT):
    return subprocess.run([sys.executable, "-m", "jaxsph", *args], capture_output=True, text=True,
                          timeout=timeout)


# --t-final 1e-320, --cfl 1e-320 and --t-final 1e300 are refused by the solver (its no-progress
# check and step-count estimate); --steady-tol nan by api.run
HANGS = [
    ["--steady-tol", "nan"],
    ["--t-final", "1e-320"],
    ["--cfl", "1e-320"],
    ["--t-final", "1e300"],
]


@pytest.mark.parametrize("extra", HANGS, ids=[" ".join(a) for a in HANGS])
def test_cli_hang_prone_inputs_end_in_one_line(extra):
    args = [a for a in SMALL if a not in ("--t-final", "0.05")] + extra
    proc = run_cli(*args)
    assert proc.returncode == 2, proc.stderr[-2000:]
    one_error_line(proc.stderr)


def test_a_steady_run_with_a_step_far_too_short_is_refused_after_its_first_chunk(capsys):
    """issue 33: ``--cfl 1e-6`` on a steady scene ran until the 10^7-step limit (about 8 minutes
    at N = 400) where an unsteady scene was refused after its first chunk."""
    assert main(["run", "bump-subcritical", "--particles", "60", "--cfl", "1e-6", "--quiet"]) == 2
    err = one_error_line(capsys.readouterr().err)
    assert "even 1% of this steady run's maximum time (t = 10 of 1000)" in err and "max_steps" in err


def _scene_returning(**callbacks):
    base = dict(topography=lambda x: 0.0 * x, initial=lambda x, Z, dtype: (np.ones_like(x), np.zeros_like(x)))
    base.update(callbacks)
    return jaxsph.Scene(name="odd", description="", domain=(0.0, 1.0), left=jaxsph.Wall(),
                        right=jaxsph.Wall(), kind="unsteady", t_final=0.1, **base)


@pytest.mark.parametrize("callbacks, message", [
    ({"initial": lambda x, Z, dtype: (np.array(["a"] * len(x)), np.zeros_like(x))},
     r"initial\(x, Z, dtype\)'s h must be real numbers, got <U1 values"),
    ({"initial": lambda x, Z, dtype: (np.ones_like(x), np.zeros_like(x) + 1j)},
     r"initial\(x, Z, dtype\)'s q must be real numbers, got complex128 values"),
    ({"topography": lambda x: x * 0 + 1j}, r"topography\(x\) must be real numbers, got complex128"),
    ({"initial": lambda x, Z, dtype: (np.array([None] * len(x)), np.zeros_like(x))}, "got object values"),
])
def test_scene_callbacks_must_return_real_numbers(callbacks, message):
    """issue 33: strings gave a NumPy traceback, complex values were cast to real with only
    NumPy's ComplexWarning."""
    with pytest.raises(JaxsphError, match=message):
        jaxsph.setup(_scene_returning(**callbacks), 20)


def _no_unbuffered_env():
    """The environment without PYTHONUNBUFFERED: stdout to a pipe is then block-buffered, so
    the listing is written by the final flush, where the broken pipe used to escape."""
    return {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}


def test_list_into_a_closed_pipe_is_quiet():
    proc = subprocess.Popen([sys.executable, "-m", "jaxsph", "list"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=_no_unbuffered_env())
    proc.stdout.close()  # the reader leaves before the listing is written
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=HANG_TIMEOUT) == 0 and err == ""


def test_list_piped_into_head_is_quiet():
    proc = subprocess.run(f"{sys.executable} -m jaxsph list | head -1", shell=True,
                          capture_output=True, text=True, timeout=HANG_TIMEOUT,
                          env=_no_unbuffered_env())
    assert proc.stdout.startswith("scenes:") and proc.stderr == ""


# -- Python API ---------------------------------------------------------------------------------

def test_memory_estimate_is_checked_in_setup():
    n = 10**15  # more than any machine holds at any estimate; without the check NumPy fails fast
    with pytest.raises(JaxsphError, match=f"{n} particles do not fit in memory"):
        jaxsph.setup("dam-stoker", n)


def test_memory_estimate_covers_the_measured_footprint():
    """Measured peak RSS per particle (CPU, float64): sph 420 B (ratio 1.3), 1.0 kB (ratio 3);
    fvpm 80 kB (ratio 1.3), 285 kB (ratio 2.6). The estimate is an upper one, within 1.5x."""
    kernel = get_kernel("wendland-c2")
    for family, ratio, measured in [("sph", 1.3, 420), ("sph", 3.0, 1000), ("fvpm", 1.3, 80e3),
                                    ("fvpm", 2.6, 285e3)]:
        estimate = bytes_per_particle(get_weights(family), kernel, ratio)
        assert measured <= estimate <= 1.5 * measured, (family, ratio, estimate)


@pytest.mark.parametrize("option, value", [("steady_tol", float("inf")), ("steady_tol", 0.0),
                                           ("steady_tol", float("nan")), ("save_every", 0.0),
                                           ("save_every", -1.0), ("save_every", float("nan"))])
def test_run_refuses_tolerance_and_save_interval(option, value):
    with pytest.raises(JaxsphError, match=option):
        jaxsph.simulate("dam-stoker", 40, t_final=0.05, **{option: value})


def test_setup_refuses_a_negative_seed():
    with pytest.raises(JaxsphError, match="seed must be a non-negative integer, got -1"):
        jaxsph.setup("dam-stoker", 40, jitter=0.3, seed=-1)


@pytest.mark.parametrize("changes, field", [({"g": 0.0}, "gravity g"), ({"g": -9.81}, "gravity g"),
                                            ({"kind": "transient"}, "kind"),
                                            ({"steady_tol": 0.0}, "steady_tol")])
def test_scene_refuses_nonsense_fields(changes, field):
    with pytest.raises(JaxsphError, match=field):
        dataclasses.replace(SCENES["dam-stoker"], **changes)


def test_setup_refuses_particles_for_another_domain():
    with pytest.raises(JaxsphError, match="not the scene's domain"):
        jaxsph.setup("dam-stoker", particles=lattice(40, (0.0, 5.0)))


def test_particle_set_refuses_an_uncovered_end():
    with pytest.raises(JaxsphError, match="right end of the domain .* uncovered"):
        from_positions(np.linspace(0.1, 4.9, 40), (0.0, 10.0))
    assert from_positions(np.linspace(0.1, 9.9, 40), (0.0, 10.0)).n == 40  # covered: accepted


@pytest.mark.parametrize("w, message", [(-0.25, "positive"), (0.0, "positive"),
                                        (np.nan, "NaN"), (0.5, "sum to the domain length")])
def test_particle_set_refuses_bad_weights(w, message):
    with pytest.raises(JaxsphError, match=message):
        ParticleSet(x=np.linspace(0.125, 9.875, 40), w=np.full(40, w), domain=(0.0, 10.0))


@pytest.mark.parametrize("make, message", [
    (lambda: jaxsph.Inflow(float("nan")), "inflow discharge must be finite"),
    (lambda: jaxsph.Inflow(1.0, depth=float("inf")), "inflow depth must be finite"),
    (lambda: jaxsph.Inflow(1.0, depth=0.0), "inflow depth must be positive"),
    (lambda: jaxsph.Outflow(float("nan")), "outflow depth must be finite"),
    (lambda: jaxsph.Outflow(-1.0), "outflow depth must be positive"),
])
def test_boundary_values_are_finite_and_depths_positive(make, message):
    with pytest.raises(JaxsphError, match=message):
        make()


def test_nan_ghost_topography_names_the_side():
    def topography(x):
        x = np.asarray(x, dtype=np.float64)
        return np.where(x > 25.0, np.nan, bump(x))

    scene = dataclasses.replace(SCENES["bump-subcritical"], topography=topography)
    with pytest.raises(JaxsphError, match=r"not finite at the right ghost particles, x in \[25"):
        jaxsph.setup(scene, 40, scheme="fv")  # fv: datum-free, so no sign check hides it


@pytest.mark.parametrize("make, message", [
    (lambda h, q: State(h[:10], q[:10]), r"state h must have shape \(40,\).* got shape \(10,\)"),
    (lambda h, q: State(h, q[:39]), r"state q must have shape \(40,\)"),
    (lambda h, q: State(jnp.ones(40, jnp.int32), jnp.zeros(40, jnp.int32)), "dtype float64, got int32"),
    (lambda h, q: State(h.astype(jnp.float32), q.astype(jnp.float32)), "dtype float64, got float32"),
])
def test_rollout_refuses_a_state_of_another_shape_or_dtype(make, message):
    problem = jaxsph.setup("dam-stoker", 40)
    state = make(problem.state0.h, problem.state0.q)
    with pytest.raises(JaxsphError, match=message):
        problem.rollout(1, state)
    with pytest.raises(JaxsphError, match=message):
        jaxsph.check_state(state, 40, jnp.float64)


@pytest.mark.parametrize("make, message", [
    (lambda: jaxsph.setup("dam-stoker", 40, max_ratio=float("nan")), "max_ratio must be finite"),
    (lambda: jaxsph.setup("dam-stoker", 40, max_ratio="wide"), "max_ratio must be a number"),
    (lambda: jaxsph.setup("dam-stoker", 40, ratio=float("inf")), "kernel ratio l/dx must be finite"),
    (lambda: jaxsph.setup("dam-stoker", 40).rollout(2, dt="abc"), "time step must be positive and finite"),
    (lambda: jaxsph.setup("dam-stoker", 40).rollout(2, dt=[0.1, 0.2]), "time step must be positive and finite"),
])
def test_numeric_settings_that_are_not_numbers_get_one_line(make, message):
    """issue 33: these raised NumPy's ValueError from inside jaxsph (a traceback at the CLI)."""
    with pytest.raises(JaxsphError, match=message):
        make()


def test_unsorted_particles_are_named_with_plain_numbers():
    """issue 33: the message printed ``np.float64(1e+16)``."""
    with pytest.raises(JaxsphError, match=r"x\[1\] = 1e\+16 >= x\[2\] = 3\.0$"):
        ParticleSet(x=np.array([0.5, 1e16, 3.0]), w=np.ones(3), domain=(0.0, 3.0))


@pytest.mark.parametrize("make, message", [
    (lambda p: p.rollout(10**9, dt=0.01), "more than 10000000: a compiled scan cannot be interrupted"),
    (lambda p: jaxsph.water_budget(p, 10**12), "more than 10000000"),
    (lambda p: p.rollout("abc", dt=0.01), "number of steps must be a non-negative whole number"),
])
def test_rollouts_too_long_to_interrupt_are_refused(make, message):
    """issue 33: these ran for hours and ignored Ctrl-C (one compiled scan)."""
    p = jaxsph.setup("dam-stoker", 40)
    with pytest.raises(JaxsphError, match=message):
        make(p)
