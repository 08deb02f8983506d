"""The private JAX APIs jaxsph relies on (:mod:`jaxsph._compat`), checked so that a JAX release
that moves or changes one fails here, by the API's name, rather than somewhere deep in a run;
no other module of jaxsph reaches into ``jax._src``; and neither importing jaxsph nor running
it writes the process environment (``XLA_FLAGS``, ``NPROC``: the command line alone sets
``NPROC``, for its own process).
"""

import ast
import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsph import _compat, _compile

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "jaxsph"

TRACE_STATE = "jax._src.core.trace_state_clean"
BACKENDS = "jax._src.xla_bridge.backends_are_initialized"


def changed(api: str, what: str) -> str:
    return (f"JAX {jax.__version__} changed the private API {api}: {what}. "
            f"Update jaxsph/_compat.py (and the supported range in pyproject.toml).")


def fresh_env(**extra) -> dict:
    """The test's environment without the variables jaxsph must not need or write."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("XLA_FLAGS", "NPROC", "JAX_NUM_CPU_DEVICES", "JAX_ENABLE_X64")}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    env["JAX_PLATFORMS"] = "cpu"
    env.update(extra)
    return env


def run_python(code: str, **extra) -> subprocess.CompletedProcess:
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=fresh_env(**extra), timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    return done


@pytest.mark.parametrize("api", [TRACE_STATE, BACKENDS])
def test_the_private_apis_are_where_compat_expects_them(api):
    module, name = api.rsplit(".", 1)
    try:
        found = getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as err:
        pytest.fail(changed(api, f"it is gone ({err})"))
    assert callable(found), changed(api, "it is no longer a function")


# --- trace_state_clean -----------------------------------------------------------------------

def test_trace_state_clean_is_true_outside_every_trace():
    value = _compat.trace_state_clean()
    assert value is True, changed(TRACE_STATE, f"it gives {value!r} outside any trace")


def _inside(transform):
    """What trace_state_clean says inside ``transform``'s trace, both with the traced argument
    in reach and from a function of no arguments called there."""
    seen = []

    def f(x):
        seen.append(_compat.trace_state_clean())
        (lambda: seen.append(_compat.trace_state_clean()))()  # nothing traced in its arguments
        return jnp.sum(2.0 * x)

    transform(f)
    return seen


TRANSFORMS = {
    "jax.jit": lambda f: jax.jit(f)(1.0),
    "jax.grad": lambda f: jax.grad(f)(1.0),
    "jax.vmap": lambda f: jax.vmap(f)(jnp.ones(3)),
    "jax.jit of jax.grad": lambda f: jax.jit(jax.grad(f))(1.0),
    "lax.scan": lambda f: jax.lax.scan(lambda c, x: (c + f(x), None), 0.0, jnp.ones(2)),
}


@pytest.mark.parametrize("name", list(TRANSFORMS))
def test_trace_state_clean_is_false_inside_a_trace(name):
    seen = _inside(TRANSFORMS[name])
    assert seen and all(v is False for v in seen), changed(TRACE_STATE, f"it gives {seen} inside {name}")
    assert _compat.trace_state_clean() is True, changed(TRACE_STATE, f"it stays False after {name}")


def test_jaxsph_jit_passes_compiler_options_only_outermost():
    """:func:`jaxsph._compile.jit` decides by :func:`trace_state_clean` whether its call is the
    outermost one (JAX refuses compile options on a nested ``jit``): a function it made runs on
    its own, inside ``jax.jit``, ``jax.grad`` and ``jax.vmap``, and inside a jitted closure."""
    f = _compile.jit(lambda x, y: jnp.sin(x) * y)
    x = jnp.linspace(0.0, 1.0, 5)
    expect = np.sin(np.asarray(x)) * 3.0
    np.testing.assert_allclose(f(x, 3.0), expect, rtol=1e-15)
    np.testing.assert_allclose(jax.jit(f)(x, 3.0), expect, rtol=1e-15)
    np.testing.assert_allclose(jax.jit(lambda y: f(x, y))(3.0), expect, rtol=1e-15)  # x concrete
    np.testing.assert_allclose(jax.grad(lambda y: jnp.sum(f(x, y)))(3.0), np.sum(np.sin(np.asarray(x))),
                               rtol=1e-14)
    np.testing.assert_allclose(jax.vmap(f, in_axes=(None, 0))(x, jnp.asarray([3.0, 3.0]))[1], expect,
                               rtol=1e-15)
    assert f.lower(x, 3.0).compile() is not None  # lowering outside a trace takes the options


# --- backends_started ------------------------------------------------------------------------

BACKEND_PROBE = """
import json
import jaxsph
from jaxsph import _compat
at_import = _compat.backends_started()
import jax.numpy as jnp
jnp.zeros(1)
print(json.dumps([at_import, _compat.backends_started()]))
"""


def test_backends_started_is_false_after_import_and_true_once_an_array_exists():
    at_import, after_array = json.loads(run_python(BACKEND_PROBE).stdout.strip().splitlines()[-1])
    assert at_import is False, changed(BACKENDS, "it says a backend runs right after `import jaxsph`")
    assert after_array is True, changed(BACKENDS, "it says no backend runs after a JAX array was made")


def test_backends_started_in_this_process():
    jnp.zeros(1)
    assert _compat.backends_started() is True, changed(BACKENDS, "False once an array exists")


# --- nothing else touches jax._src -----------------------------------------------------------

def private_jax_uses(path: Path) -> list[str]:
    """Imports from ``jax._src`` (``import jax._src...``, ``from jax._src... import``,
    ``from jax import _src``) and attribute uses ``jax._src`` in one source file."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [f"line {node.lineno}: import {a.name}" for a in node.names
                      if a.name == "jax._src" or a.name.startswith("jax._src.")]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module == "jax._src" or node.module.startswith("jax._src."):
                found.append(f"line {node.lineno}: from {node.module} import ...")
            elif node.module == "jax" and any(a.name == "_src" for a in node.names):
                found.append(f"line {node.lineno}: from jax import _src")
        elif (isinstance(node, ast.Attribute) and node.attr == "_src"
              and isinstance(node.value, ast.Name) and node.value.id == "jax"):
            found.append(f"line {node.lineno}: jax._src")
    return found


def test_only_compat_uses_private_jax():
    sources = sorted(PACKAGE.rglob("*.py"))
    assert len(sources) > 20 and PACKAGE / "_compat.py" in sources
    offenders = {str(p.relative_to(ROOT)): uses for p in sources if p.name != "_compat.py"
                 for uses in [private_jax_uses(p)] if uses}
    assert offenders == {}, f"private JAX used outside jaxsph/_compat.py: {offenders}"
    assert private_jax_uses(PACKAGE / "_compat.py"), "the checker no longer sees _compat's imports"


# --- the process environment -----------------------------------------------------------------

ACCEPTANCE = """
import os, jaxsph; print(os.environ.get('XLA_FLAGS'), os.environ.get('NPROC'))
import json
after_import = dict(os.environ)
jaxsph.enable_x64(); jaxsph.simulate("dam-stoker", 50, t_final=0.5)
print(os.environ.get('XLA_FLAGS'), os.environ.get('NPROC'))
print(json.dumps([after_import, dict(os.environ)]))
"""

#: what ``import jax`` itself writes
JAX_ALONE = "import os, json; before = dict(os.environ); import jax; print(json.dumps([before, dict(os.environ)]))"


def written(before: dict, after: dict) -> set:
    return {k for k in set(before) | set(after) if before.get(k) != after.get(k)}


def test_importing_and_running_jaxsph_leaves_the_environment_alone():
    lines = run_python(ACCEPTANCE).stdout.strip().splitlines()
    assert lines[0] == "None None"  # after import jaxsph
    assert lines[1] == "None None"  # after enable_x64 and simulate
    after_import, after_run = json.loads(lines[-1])
    assert written(after_import, after_run) == set(), "jaxsph.simulate wrote the environment"
    before, after_jax = json.loads(run_python(JAX_ALONE).stdout.strip().splitlines()[-1])
    # importing jaxsph writes no variable that importing JAX alone does not write
    assert {k: after_import.get(k) for k in written(before, after_import)} == \
        {k: after_jax.get(k) for k in written(before, after_jax)}
