"""The fusion boundary of ``jaxsph._stored`` changes only where XLA stores arrays: values to
round-off (XLA's CPU backend contracts a multiply and an add into one fused multiply-add inside
a kernel, so a stored product can differ in its last bit), derivatives, ``vmap``, NaN; and
``drop_round_off`` is differentiated as the identity. Exactness where the mathematics says exact
(lakes at rest) is tested with the schemes, boundary included."""

import importlib

import jax
import jax.numpy as jnp
import numpy as np

import jaxsph
from conftest import FULL
from jaxsph import schemes
from jaxsph._stored import anywhere, stored_then
from jaxsph.stepping.integrators import ROUND_OFF, drop_round_off

wb_module = importlib.import_module("jaxsph.schemes.wb")

jaxsph.enable_x64()


EPS = np.finfo(np.float64).eps


def close(a, b, ulps=4):
    """Equal to ``ulps * eps`` of the largest finite magnitude; NaN and infinities in the same
    places."""
    a, b = np.asarray(a), np.asarray(b)
    finite = np.isfinite(b)
    assert np.array_equal(np.isfinite(a), finite) and np.array_equal(a[~finite], b[~finite], equal_nan=True)
    scale = np.max(np.abs(b[finite]))
    assert np.max(np.abs(a[finite] - b[finite])) <= ulps * EPS * scale


def shifted_sum(terms):
    """A pair sum's shape: each term read at ``a`` and at ``a + 1``."""
    a, b = terms
    return jnp.pad(a * b, (0, 1)) - jnp.pad(a - b, (1, 0))


def pair_terms(x):
    return jnp.sqrt(x[:-1]) * x[1:], x[:-1] / (1.0 + x[1:]) - x[1:]


def through_boundary(x):
    return stored_then(shifted_sum, pair_terms(x), x)


def direct(x):
    return shifted_sum(pair_terms(x))


X = jnp.linspace(0.1, 2.0, 17)


def test_values_are_those_of_the_function_jitted_or_not():
    close(jax.jit(through_boundary)(X), jax.jit(direct)(X))
    close(through_boundary(X), direct(X))


def test_the_function_is_taken_for_nan_and_infinite_probes():
    """The predicate is true for every value: a NaN or an infinity in the probe's first entry
    still gives the function's values, not the never-taken zeros."""
    for bad in (jnp.nan, jnp.inf, -jnp.inf):
        x = X.at[0].set(bad)
        got = np.asarray(jax.jit(through_boundary)(x))
        close(got, jax.jit(direct)(x))
        assert np.any(got != 0.0)


def test_derivatives_are_those_of_the_function():
    cotangent = jnp.cos(jnp.arange(X.shape[0]))
    rev = jax.jit(jax.grad(lambda x: jnp.sum(cotangent * through_boundary(x))))(X)
    rev_direct = jax.jit(jax.grad(lambda x: jnp.sum(cotangent * direct(x))))(X)
    close(rev, rev_direct, ulps=8)
    tangent = jnp.sin(jnp.arange(X.shape[0]) + 1.0)
    fwd = jax.jvp(through_boundary, (X,), (tangent,))[1]
    fwd_direct = jax.jvp(direct, (X,), (tangent,))[1]
    close(fwd, fwd_direct, ulps=8)


def test_vmap_gives_each_member_its_own_values():
    batch = jnp.stack([X, 2.0 * X, X.at[3].set(jnp.nan)])
    got = jax.jit(jax.vmap(through_boundary))(batch)
    for member, b in zip(got, batch):
        close(member, jax.jit(direct)(b))


def test_drop_round_off_is_differentiated_as_the_identity():
    """Values: round-off negatives go to 0, larger negatives and non-negatives stay. Derivative:
    the tangent passes unchanged everywhere, dropped entries included."""
    h_old = jnp.array([1.0, 0.5, 0.0, 0.2])
    floor = ROUND_OFF * np.finfo(float).eps * 1.0
    h_new = jnp.array([0.9, -0.5 * floor, -10 * floor, 0.0])
    value, tangent = jax.jvp(lambda v: drop_round_off(v, h_old), (h_new,), (jnp.array([1.0, 2.0, 3.0, 4.0]),))
    assert np.array_equal(np.asarray(value), [0.9, 0.0, -10 * floor, 0.0])
    assert np.array_equal(np.asarray(tangent), [1.0, 2.0, 3.0, 4.0])
    g = jax.grad(lambda v: jnp.sum(jnp.arange(1.0, 5.0) * drop_round_off(v, h_old)))(h_new)
    assert np.array_equal(np.asarray(g), [1.0, 2.0, 3.0, 4.0])


def tendencies_as_is_and_patched(monkeypatch, p, state, name, replacement):
    """``p``'s jitted tendency at ``state``, then again with ``<name>`` replaced where the ``wb``
    scheme's module reads it."""
    as_is = jax.jit(p.tendency)(state)
    monkeypatch.setattr(wb_module, name, replacement)
    patched = jax.jit(lambda s: p.tendency(s))(state)
    monkeypatch.undo()
    return as_is[:3], patched[:3]


@FULL  # the README's claim: test_wb_without_films_equals_its_shoreline_branch
def test_wb_tendencies_are_those_without_the_boundary(monkeypatch):
    """``wb`` on a moving jittered bump and on Thacker's bowl with dry banks, with and without
    the boundary (jitted both ways): dh, dq and the rate agree to 16 eps of their largest
    magnitude (measured: bitwise on the bump, 4.6 eps in three entries of Thacker's dq)."""
    cases = []
    p = jaxsph.setup("bump-subcritical", 80, jitter=0.3, seed=4)
    cases.append((p, jaxsph.State(p.state0.h, jnp.full(80, p.scene.notes["discharge"]))))
    p = jaxsph.setup("thacker", 90)
    cases.append((p, p.rollout(40).state))
    for p, state in cases:
        with_boundary, without = tendencies_as_is_and_patched(
            monkeypatch, p, state, "stored_then", lambda fn, operands, probe: fn(operands))
        for a, b in zip(with_boundary, without):
            close(a, b, ulps=16)


def test_wb_without_films_equals_its_shoreline_branch(monkeypatch):
    """Where no particle is a film, ``wb`` takes the branch without shoreline pairs; forced onto
    the shoreline branch it gives the same tendencies to 16 eps of their largest magnitude
    (measured: bitwise at first order, 0.2 eps in dh at second order; the branches are compiled
    apart, so XLA may contract other multiply-adds), on a moving jittered bump, Stoker's dam
    break and a moving second-order bump."""
    cases = [("bump-subcritical", 80, dict(jitter=0.3, seed=1)), ("dam-stoker", 80, {}),
             ("bump-transcritical", 60, dict(order=2))]
    for scene, n, options in cases:
        p = jaxsph.setup(scene, n, **options)
        discharge = p.scene.notes.get("discharge", 0.0)
        state = jaxsph.State(p.state0.h, p.state0.q + discharge * jnp.linspace(0.5, 1.0, n))
        assert float(jnp.min(state.h)) > schemes.FILM_DEPTH
        without_shorelines, shoreline_branch = tendencies_as_is_and_patched(
            monkeypatch, p, state, "anywhere", lambda mask: jnp.asarray(True) | jnp.any(mask))
        for a, b in zip(without_shorelines, shoreline_branch):
            close(a, b, ulps=16)


def test_anywhere_is_one_answer_for_a_batch():
    """Under vmap the predicate is one boolean for all members (any member's true entry), so a
    conditional on it stays a conditional instead of a select of both branches."""
    masks = jnp.array([[False, False], [False, True]])
    assert bool(anywhere(masks[1])) and not bool(anywhere(masks[0]))

    def branch(mask, x):
        return jax.lax.cond(anywhere(mask), lambda v: v + 1.0, lambda v: v - 1.0, x)

    batched = jax.vmap(branch)
    assert np.array_equal(np.asarray(batched(masks, jnp.zeros(2))), [1.0, 1.0])
    assert np.array_equal(np.asarray(batched(masks[:1], jnp.zeros(1))), [-1.0])
    program = str(jax.make_jaxpr(batched)(masks, jnp.zeros(2)))
    assert "cond" in program and "select_n" not in program
