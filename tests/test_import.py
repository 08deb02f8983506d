"""Importing jaxsph has no side effects: JAX's global x64 switch is left as it was, nothing is
solved at import time (bump-shock's jump position is computed on first use), and a float64
problem requested while x64 is off is refused instead of silently running in float32.

These run in a fresh interpreter, since the test session itself has x64 switched on.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

PROBE = r'''
import json, sys
import jax

calls = []

def profile(frame, event, arg):
    if event == "call" and frame.f_code.co_name == "shock_position":
        calls.append(frame.f_code.co_filename)

sys.setprofile(profile)
import jaxsph
sys.setprofile(None)
from jaxsph._compat import backends_started
out = {"x64_after_import": bool(jax.config.read("jax_enable_x64")),
       "backend_started_at_import": backends_started(),
       "shock_solver_calls_at_import": len(calls)}

def refusal(fn):
    try:
        fn()
    except jaxsph.JaxsphError as err:
        return str(err)
    return None

out["setup_float64"] = refusal(lambda: jaxsph.setup("dam-stoker", 20))
out["make_model_float64"] = refusal(lambda: jaxsph.make_model(
    jaxsph.lattice(20, (0.0, 1.0)), "wb", jaxsph.Wall(), jaxsph.Wall(), max_width=0.1))
p32 = jaxsph.setup("dam-stoker", 20, dtype="float32")
out["float32_dtype"] = str(p32.rollout(3).state.h.dtype)
jaxsph.enable_x64()
out["float64_dtype_after_enable"] = str(jaxsph.setup("dam-stoker", 20).rollout(3).state.h.dtype)
jax.config.update("jax_enable_x64", False)
import contextlib, io
import jaxsph.cli
with contextlib.redirect_stdout(io.StringIO()):
    out["cli_status"] = jaxsph.cli.main(["list"])
out["x64_after_cli"] = bool(jax.config.read("jax_enable_x64"))
sys.setprofile(profile)
x_shock = jaxsph.scenes.shock_position()
sys.setprofile(None)
out["shock_position"] = x_shock
out["shock_solver_calls_after_use"] = len(calls)
print(json.dumps(out))
'''


@pytest.fixture(scope="module")
def probe():
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_ENABLE_X64", "JAXSPH_NO_X64")}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    env["JAX_PLATFORMS"] = "cpu"
    done = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=env,
                          timeout=300, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_import_leaves_x64_off(probe):
    assert probe["x64_after_import"] is False


def test_import_starts_no_jax_backend(probe):
    """So that ``jaxsph.host_devices(n)`` can still ask for n CPU devices after the import."""
    assert probe["backend_started_at_import"] is False


def test_import_does_not_solve_for_the_shock(probe):
    assert probe["shock_solver_calls_at_import"] == 0
    assert probe["shock_solver_calls_after_use"] >= 1
    assert 11.6 < probe["shock_position"] < 11.7  # README: the jump at x = 11.666


@pytest.mark.parametrize("entry", ["setup_float64", "make_model_float64"])
def test_float64_without_x64_is_refused_in_one_line(probe, entry):
    message = probe[entry]
    assert message is not None, "a float64 request with x64 off ran (it would run in float32)"
    assert "\n" not in message
    assert "enable_x64" in message and 'dtype="float32"' in message


def test_float32_works_without_x64_and_float64_after_enable(probe):
    assert probe["float32_dtype"] == "float32"
    assert probe["float64_dtype_after_enable"] == "float64"


def test_the_command_line_gives_x64_back_to_its_caller(probe):
    """The command switches x64 on while it runs (its float64 runs need it) and puts back the
    caller's setting when ``main`` returns (issue 33: it left it on)."""
    assert probe["cli_status"] == 0 and probe["x64_after_cli"] is False
