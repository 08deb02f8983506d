"""The README's gradient examples, run as written and again under ``jax.jit``.

Each ``python`` block of the README that calls ``jax.grad(loss)(argument)`` is executed as it
stands; then ``jax.jit(loss)``, and ``jax.jit(jax.grad(loss))`` are evaluated at the same argument and must equal the un-jitted loss and gradient. The
compiled program fuses differently from the op-by-op evaluation of ``jax.grad``, so the two agree
to round-off, not bit for bit: the tolerance is ``200 eps`` of each value's scale (the largest
absolute entry of the gradient, the loss itself).
"""

import re
from pathlib import Path

import jax
import jaxsph
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import FULL

README = Path(__file__).resolve().parent.parent / "README.md"
GRAD_CALL = re.compile(r"jax\.grad\((\w+)\)\((.+)\)\s*(?:#.*)?$", re.MULTILINE)


def gradient_blocks() -> list[tuple[str, str, str]]:
    """``(code, loss name, argument expression)`` of every README block with a ``jax.grad`` call."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.DOTALL)
    found = []
    for code in blocks:
        for match in GRAD_CALL.finditer(code):
            found.append((code, match.group(1), match.group(2)))
    return found


BLOCKS = gradient_blocks()
# the first example runs in the quick tier, the others (the same code path with an effect
# parameter) in the full one
CASES = [pytest.param(*b, id=f"{b[1]}-{i}", marks=() if i == 0 else FULL) for i, b in enumerate(BLOCKS)]


def test_the_readme_has_gradient_examples():
    assert len(BLOCKS) >= 2, "the README's gradient examples moved; update this test's pattern"


def close(a, b, what):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    scale = max(float(np.max(np.abs(b))), np.finfo(np.float64).tiny)
    assert np.all(np.abs(a - b) <= 200 * np.finfo(np.float64).eps * scale), (what, a, b)


@pytest.mark.parametrize("code, loss_name, argument", CASES)
def test_readme_gradient_example_under_jit(code, loss_name, argument):
    # later blocks reuse the first block's imports
    namespace = {"jaxsph": __import__("jaxsph"), "jax": jax, "jnp": jnp, "np": np}
    exec(compile(code, str(README), "exec"), namespace)
    loss = namespace[loss_name]
    x = eval(argument, namespace)
    value, grads = loss(x), jax.grad(loss)(x)
    close(jax.jit(loss)(x), value, "jit(loss)")
    jit_grads = jax.jit(jax.grad(loss))(x)
    for got, want in zip(jax.tree_util.tree_leaves(jit_grads), jax.tree_util.tree_leaves(grads)):
        close(got, want, "jit(grad(loss))")
    assert np.all(np.isfinite(jax.tree_util.tree_leaves(grads)[0]))


def test_problem_arrays_are_constants_under_every_transformation():
    """``w``, ``x``, ``dx`` and the initial state read inside ``jit``, ``vmap`` and ``lax.scan``
    are the host values; ``volumes(width)`` follows a traced width (``fvpm`` volumes depend on
    it) and equals ``w`` at the problem's own width."""
    p = jaxsph.setup("thacker", 24, jitter=0.2, seed=1)
    assert p.model.weights.name == "fvpm"
    w = p.w
    assert not w.flags.writeable

    def reads(scale):
        return scale * (jnp.sum(p.w) + jnp.sum(p.x) + p.dx + jnp.sum(p.state0.h))

    expected = reads(1.0)
    assert float(jax.jit(reads)(1.0)) == float(expected)
    assert np.all(np.asarray(jax.vmap(reads)(jnp.ones(3))) == float(expected))
    scanned = jax.lax.scan(lambda c, _: (c + reads(1.0), None), 0.0, None, length=2)[0]
    assert float(scanned) == 2 * float(expected)
    width = p.params.kernel_width
    assert np.array_equal(np.asarray(jax.jit(p.volumes)(width)), w)
    slope = jax.grad(lambda l: jnp.sum(p.volumes(l) * p.x))(width)
    assert np.isfinite(float(slope)) and float(slope) != 0.0
