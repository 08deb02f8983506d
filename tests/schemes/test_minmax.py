"""Select-based ``minimum``/``maximum`` (``jaxsph._minmax``) and jaxsph's ``jit`` (``jaxsph._compile``).

The selects must give the numbers ``jnp.minimum``/``jnp.maximum`` give and JAX's derivative of
them (half to each argument on a tie), since the schemes' gradients are tested against JAX's own
rules; and a function compiled with jaxsph's options must still work inside another ``jit``,
``grad`` or ``vmap`` (JAX refuses compile options on a nested ``jit``)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph._compile import COMPILER_OPTIONS, jit
from jaxsph._minmax import maximum, minimum
from conftest import FULL

jaxsph.enable_x64()

PAIRS = [(minimum, jnp.minimum), (maximum, jnp.maximum)]


def samples():
    """Random values with ties, zeros, infinities and equal pairs mixed in."""
    rng = np.random.default_rng(3)
    a = rng.standard_normal(200)
    b = rng.standard_normal(200)
    b[::5] = a[::5]  # ties
    a[1::7] = 0.0
    b[2::9] = np.inf
    a[3::11] = -np.inf
    return jnp.asarray(a), jnp.asarray(b)


@pytest.mark.parametrize("ours, theirs", PAIRS)
def test_values_are_those_of_jnp(ours, theirs):
    a, b = samples()
    assert np.array_equal(np.asarray(ours(a, b)), np.asarray(theirs(a, b)))
    assert np.array_equal(np.asarray(ours(a, 0.0)), np.asarray(theirs(a, 0.0)))


@pytest.mark.parametrize("ours, theirs", PAIRS)
def test_derivatives_are_those_of_jnp_ties_included(ours, theirs):
    a, b = samples()
    finite = jnp.isfinite(a) & jnp.isfinite(b)
    a, b = a[finite], b[finite]
    weights = jnp.arange(1.0, a.shape[0] + 1.0)

    def loss(fn):
        return lambda x, y: jnp.sum(weights * fn(x, y) ** 2)

    got = jax.grad(loss(ours), argnums=(0, 1))(a, b)
    want = jax.grad(loss(theirs), argnums=(0, 1))(a, b)
    for g, w in zip(got, want):
        assert np.array_equal(np.asarray(g), np.asarray(w))
    assert np.any(np.asarray(a == b))  # the ties were exercised
    tangent = jax.jvp(lambda x: ours(x, 0.0), (jnp.array([-1.0, 0.0, 1.0]),), (jnp.ones(3),))[1]
    assert np.array_equal(np.asarray(tangent), np.asarray(
        jax.jvp(lambda x: theirs(x, 0.0), (jnp.array([-1.0, 0.0, 1.0]),), (jnp.ones(3),))[1]))


@pytest.mark.parametrize("ours", [minimum, maximum])
def test_a_nan_in_the_first_argument_is_returned(ours):
    out = ours(jnp.array([np.nan, 1.0]), jnp.array([0.0, 2.0]))
    assert np.isnan(out[0]) and np.isfinite(out[1])


def test_jaxsph_jit_works_at_top_level_and_nested():
    @jit
    def f(x):
        return jnp.sin(x) * x

    x = jnp.linspace(0.0, 1.0, 7)
    top = f(x)
    assert np.array_equal(np.asarray(jax.jit(f)(x)), np.asarray(top))
    assert np.allclose(np.asarray(jax.vmap(f)(x[:, None]))[:, 0], np.asarray(top), rtol=0, atol=1e-15)
    grad = jax.grad(lambda y: jnp.sum(f(y)))(x)
    assert np.allclose(np.asarray(grad), np.asarray(jnp.cos(x) * x + jnp.sin(x)), rtol=0, atol=1e-15)
    assert COMPILER_OPTIONS == jaxsph.COMPILER_OPTIONS


def test_jaxsph_jit_inside_grad_with_a_traced_closure():
    """A jitted closure over a traced value, called with concrete arguments under ``grad``
    (what ``jaxsph.ensemble`` does), must trace inline instead of asking for compile options."""
    def loss(scale):
        @jit
        def f(x):
            return jnp.sum(jnp.sin(x) * scale)

        return f(jnp.linspace(0.0, 1.0, 5))

    assert np.isclose(float(jax.grad(loss)(2.0)), float(jnp.sum(jnp.sin(jnp.linspace(0.0, 1.0, 5)))),
                      rtol=0, atol=1e-15)


@FULL
def test_calibration_ensemble_is_differentiable_in_its_step():
    p = jaxsph.setup("bump-subcritical", 30)
    batch = np.array([[0.1, 10.0, 1.5], [0.12, 10.0, 1.5]])
    grad = jax.grad(lambda dt: jaxsph.ensemble(p, [jaxsph.Bump()], batch, 3, dt=dt).state.q.sum())(1e-3)
    assert np.isfinite(float(grad))
