"""The run's status carried through the compiled loops.

Each test here failed on the code before the status existed: narrow kernels ran with zero pair
weights, negative or NaN steps were accepted by ``rollout``, a CFL number or final time below
the smallest normal float hung or stalled, and under ``jit`` a negative depth came back
silently.
"""

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph.stepping import status as st
from conftest import FULL


@pytest.fixture(scope="module")
def stoker():
    return jaxsph.setup("dam-stoker", 80, max_ratio=2.0)


# -- item 2: a kernel that does not reach the neighbouring particle --------------------------

@pytest.mark.parametrize("kwargs", [dict(ratio=0.5), dict(ratio=0.5, correction="none"),
                                    dict(jitter=0.4, ratio=0.55, weights="sph"),
                                    dict(jitter=0.4, ratio=0.4, weights="fvpm")])
def test_a_kernel_that_misses_the_neighbours_is_refused(kwargs):
    with pytest.raises(jaxsph.JaxsphError, match=r"does not reach the neighbouring particles.*"
                                                 r"width l = .*dx = .*gap"):
        jaxsph.setup("dam-stoker", 200, **kwargs)


def test_the_narrowest_admissible_kernel_runs_and_moves_water():
    """Just above the bound the pair weights connect every particle: water moves everywhere."""
    p = jaxsph.setup("dam-stoker", 100, ratio=0.51)
    r = jaxsph.run(p, t_final=2.0)
    assert r.status.ok and np.all(np.isfinite(r.h)) and r.h.min() >= 0
    assert np.abs(r.q).max() > 1e-5


@FULL  # the narrow kernel is flagged on the host in the quick tier
def test_a_narrow_kernel_under_jit_and_grad_is_flagged(stoker):
    narrow = stoker.params.kernel_width * 0.3

    def final(width):
        return stoker.rollout(5, params=stoker.params._replace(kernel_width=width))

    status = jax.jit(lambda w: final(w).status)(narrow)
    assert int(status.flags) & st.KERNEL_TOO_NARROW and int(status.step) == 0
    with pytest.raises(jaxsph.JaxsphError, match="kernel too narrow"):
        status.raise_if_failed()
    # an eager gradient raises with the cause; under jit the status comes back with the gradient
    with pytest.raises(jaxsph.JaxsphError, match=r"kernel too narrow \(in the input; later also"):
        jax.grad(lambda w: jnp.sum(final(w).state.h))(narrow)
    def loss_and_flags(w):
        out = final(w)  # one rollout in the program, not two
        return jnp.sum(out.state.h), out.status.flags

    grad, flags = jax.jit(jax.grad(loss_and_flags, has_aux=True))(narrow)
    assert int(flags) & st.KERNEL_TOO_NARROW
    assert int(jax.jit(lambda w: final(w).status.flags)(stoker.params.kernel_width)) == 0


# -- item 3: rollout's time step ---------------------------------------------------------------

@pytest.mark.parametrize("dt", [-0.05, 0.0, float("nan"), float("inf")])
def test_rollout_refuses_a_bad_fixed_step(stoker, dt):
    with pytest.raises(jaxsph.JaxsphError, match="time step must be positive and finite"):
        stoker.rollout(3, dt=dt)


def test_a_traced_bad_step_is_flagged(stoker):
    flags = jax.jit(lambda d: stoker.rollout(3, dt=d).status.flags)
    assert int(flags(-0.05)) & st.NO_PROGRESS
    assert int(flags(jnp.nan)) & st.NON_FINITE
    assert int(flags(1e-3)) == 0


@pytest.mark.parametrize("save_every", [-2, 2.5, True])
def test_rollout_refuses_a_bad_save_interval(stoker, save_every):
    with pytest.raises(jaxsph.JaxsphError, match="save_every"):
        stoker.rollout(4, save_every=save_every)


# -- item 7: checks that used to be skipped under jit --------------------------------------------

def test_a_negative_depth_under_jit_comes_back_flagged(stoker):
    bad = jaxsph.State(stoker.state0.h.at[3].set(-1.0), stoker.state0.q)
    out = jax.jit(lambda s: stoker.rollout(3, state=s))(bad)
    assert int(out.status.flags) & st.NEGATIVE_DEPTH
    assert int(out.status.step) == 0 and float(out.status.time) == 0.0
    with pytest.raises(jaxsph.JaxsphError, match="negative depth"):
        out.status.raise_if_failed()


def test_a_concrete_rollout_that_fails_raises_once_naming_the_step(stoker):
    k = stoker.tendency()
    dt = 50.0 / float(np.max(np.asarray(k.rate)))
    with pytest.raises(jaxsph.JaxsphError, match=r"rollout failed: [^(]*(negative depth|non-finite value)[^(]* \(in step \d+, from t = "):
        stoker.rollout(20, dt=dt)
    out = stoker.rollout(20, dt=dt, check=False)
    assert not out.status.ok and int(out.status.flags) & st.CFL_ABOVE_ONE


def test_the_forward_run_stops_at_the_failing_step():
    """The driver stops at the first bad step and names it (it used to run on to the end of
    a chunk and report "between t = 0 and t = nan"); the steps before it were healthy."""
    p = jaxsph.setup("dam-stoker", 60)
    dt = 2.0 / float(np.max(np.asarray(p.tendency().rate)))  # Courant 2: not fatal by itself
    with pytest.raises(jaxsph.JaxsphError, match=r"depth became negative \(min h = -[0-9.e-]+\) "
                                                 r"in step (\d+) \(from t = ") as err:
        jaxsph.run(p, dt=dt, t_final=500.0)
    failing = int(str(err.value).split("in step ")[1].split(" ")[0])
    before = p.rollout(failing - 1, dt=dt, check=False)
    assert before.status.ok and float(jnp.min(before.state.h)) >= 0
    status = p.rollout(failing, dt=dt, check=False).status
    assert int(status.first) & st.NEGATIVE_DEPTH and int(status.step) == failing


def test_status_of_a_healthy_run_and_a_long_fixed_step():
    p = jaxsph.setup("lake-immersed", 60)
    r = jaxsph.run(p, t_final=1.0)
    assert r.status.ok and int(r.status.flags) == 0 and r.status.describe() == "ok"
    k = p.tendency()
    dt = 1.5 / float(np.max(np.asarray(k.rate)))
    r = jaxsph.run(p, t_final=10 * dt, dt=dt)  # a lake at rest survives it exactly
    assert r.status.ok and r.status.causes() == ["CFL number above 1"]
    assert np.all(r.q == 0)


# -- item 4: hangs ---------------------------------------------------------------------------------

def _api(code: str):
    return subprocess.run([sys.executable, "-c", "import jaxsph\njaxsph.enable_x64()\n" + code], capture_output=True,
                          text=True, timeout=120)


HANG_PRONE = [
    ("cfl=1e-320, t_final=0.1", "time stopped advancing in step 1"),
    ("cfl=1e-300, t_final=0.1", "would take about"),
    ("t_final=1e-320", "below the smallest normal float64"),
    ("t_final=1e300", "would take about"),
]


def test_runs_that_used_to_hang_end_with_one_error():
    """All four in one fresh interpreter with a timeout (a hang fails the test, not CI)."""
    calls = "\n".join(f"""
try:
    jaxsph.simulate("dam-stoker", 40, {options})
    print("ran")
except jaxsph.JaxsphError as err:
    print(err)""" for options, _ in HANG_PRONE)
    proc = _api(calls)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == len(HANG_PRONE), proc.stdout
    for (options, message), line in zip(HANG_PRONE, lines):
        assert message in line, (options, line)


def test_max_steps_caps_a_run():
    p = jaxsph.setup("dam-stoker", 200)  # 61 steps to t = 6
    for chunk in (7, 100):  # refused by the estimate after a chunk, or by the cap itself
        with pytest.raises(jaxsph.JaxsphError, match="max_steps = 30"):
            jaxsph.stepping.integrate(p.model, p.state0, p.params, 6.0, max_steps=30, chunk_steps=chunk)
    out = jaxsph.stepping.integrate(p.model, p.state0, p.params, 6.0, max_steps=61)
    assert out.t == 6.0 and out.steps == 61
