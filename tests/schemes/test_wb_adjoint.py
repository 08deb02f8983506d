"""The hand-written reverse mode of ``wb`` (first order, HLL) against ``jax.vjp`` of the plain
scheme: the same cotangents, to round-off, on wet, moving, dry, tied and resting states.

Quick tier: the cases on 60 particles and 5 stencil rows, which share their programs; Thacker's bowl
(another size, so other programs) with ``--full``."""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph.schemes import wb as wb_module
from jaxsph.schemes import wb_adjoint
from jaxsph.schemes.fluxes import hll
from jaxsph.space.operators import PairOperator
from conftest import FULL
from jaxsph.schemes import FILM_DEPTH, fields
from jaxsph.schemes.wb import wb

EPS = np.finfo(np.float64).eps


def plain(h, q, Z, rw, lw, g):
    op = PairOperator(rw, lw, jnp.zeros(0))
    k = wb(fields(h, q, Z, g), op, g, hll, custom_adjoint=False)
    return k.dh, k.dq, k.rate


def hand(h, q, Z, rw, lw, g):
    """The hand-written reverse pass around the XLA code's forward pass."""
    return wb_adjoint.with_adjoint(h, q, Z, rw, lw, g, partial(wb_module._xla_forward, g))


@partial(jax.jit, static_argnums=(0, 3))
def cotangents(tendency, args, bars, g):
    """The cotangents of ``args`` that the vector-Jacobian product of ``tendency`` gives for
    ``bars``, as one compiled program (eagerly, every call would compile the scheme's
    branches again)."""
    return jax.vjp(lambda *a: tendency(*a, g), *args)[1](bars)


def moving_bump():
    p = jaxsph.setup("bump-subcritical", 60, jitter=0.3, seed=2)
    return p, jaxsph.State(p.state0.h, jnp.full(60, p.scene.notes["discharge"], dtype=jnp.float64))


def thacker_later():
    """Thacker's bowl after some steps: moving water, dry banks, films and the tied centre beds."""
    p = jaxsph.setup("thacker", 60)
    return p, p.rollout(150, cfl=0.5).state


def ritter_front():
    """Ritter's front running onto a dry flat bed (every pair's beds tie)."""
    p = jaxsph.setup("dam-ritter", 60, jitter=0.2, seed=1)
    return p, p.rollout(20, cfl=0.5).state


def emerged_lake():
    """At rest with dry particles: every mass flux is exactly 0 (the upwind choice ties)."""
    p = jaxsph.setup("lake-emerged", 60, jitter=0.3, seed=4)
    return p, p.state0


def wide_kernel():
    """Kernel width 2.5 dx on the lattice: five stencil rows, where the default width has two."""
    p = jaxsph.setup("bump-transcritical", 60, ratio=2.5)
    assert p.model.neighbourhood.offsets == 5
    return p, jaxsph.State(p.state0.h, jnp.full(60, p.scene.notes["discharge"], dtype=jnp.float64))


# Every case but Thacker's has 60 particles and 5 stencil rows, so that JAX's reverse mode of the
# plain scheme (about 20 s to compile) is compiled twice for the five cases, not five times. The
# states are float64 arrays that are not weakly typed (jnp.full of a Python float is), for the same
# reason: a weak type is another compiled program.
CASES = {"moving-bump": moving_bump, "thacker": thacker_later, "ritter-front": ritter_front,
         "emerged-lake": emerged_lake, "wide-kernel": wide_kernel}


# full tier: the quick tier checks the hand pass against jax.vjp in the property test
# (tests/schemes/test_wb_implementations.py); these cases pay the plain reverse mode's compile
@FULL
@pytest.mark.parametrize("name", list(CASES))
def test_hand_written_cotangents_equal_jax_vjp(name):
    p, state = CASES[name]()
    model = p.model
    frozen = model.freeze(p.params)
    h, q = model.extend(state)
    args = (h, q, frozen.topography, frozen.operator.right_weighted, frozen.operator.left_weighted)
    g = model.g
    out_plain = jax.jit(plain, static_argnums=5)(*args, g)
    out_hand = jax.jit(hand, static_argnums=5)(*args, g)
    # the forward pass is the scheme's XLA code, bit for bit, compiled the same way (the compiled
    # kernel of jaxsph.schemes.wb_kernel agrees to round-off: tests/schemes/test_wb_kernel.py)
    for a, b in zip(out_plain, out_hand):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    rng = np.random.default_rng(7)
    bars = tuple(jnp.asarray(rng.standard_normal(v.shape)) for v in out_plain)
    want_all = cotangents(plain, args, bars, g)
    got_all = cotangents(hand, args, bars, g)
    for want, got, label in zip(want_all, got_all, ("h", "q", "Z", "w_R", "w_L")):
        want, got = np.asarray(want), np.asarray(got)
        assert np.all(np.isfinite(got)), label
        scale = np.max(np.abs(want))
        assert np.max(np.abs(got - want)) <= 1e3 * EPS * scale, (label, np.max(np.abs(got - want)), scale)


def test_the_scheme_uses_it_where_it_applies():
    """wb at first order with HLL goes through the custom rule (and its values are the same)."""
    p = jaxsph.setup("dam-stoker", 30)
    jaxpr = jax.make_jaxpr(lambda s: p.tendency(s).dh)(p.state0)
    assert "custom_vjp_call" in str(jaxpr)
    second = jaxsph.setup("dam-stoker", 30, order=2)
    assert "custom_vjp_call" not in str(jax.make_jaxpr(lambda s: second.tendency(s).dh)(second.state0))
    rusanov = jaxsph.setup("dam-stoker", 30, flux="rusanov")
    assert "custom_vjp_call" not in str(jax.make_jaxpr(lambda s: rusanov.tendency(s).dh)(rusanov.state0))


def test_forward_mode_through_wb_with_jax_rules():
    """A custom_vjp has no forward mode: WB_AUTODIFF gives it back, with the same values, and
    its directional derivative equals the reverse pass of the default scheme."""
    from jaxsph.schemes import WB_AUTODIFF

    plain_p = jaxsph.setup("bump-subcritical", 40, scheme=WB_AUTODIFF)
    hand_p = jaxsph.setup("bump-subcritical", 40)
    start = jaxsph.State(hand_p.state0.h, jnp.full(40, hand_p.scene.notes["discharge"]))
    direction = jnp.asarray(np.random.default_rng(3).standard_normal(40))

    def final_mass(problem):
        def loss(z):
            out = problem.rollout(20, state=start, params=problem.params._replace(topography=z), dt=0.02)
            return jnp.sum(jnp.asarray(problem.w) * out.state.h ** 2)
        return loss

    z0 = hand_p.params.topography
    value, forward = jax.jvp(final_mass(plain_p), (z0,), (direction,))
    assert float(value) == float(final_mass(hand_p)(z0))
    reverse = float(jnp.vdot(jax.grad(final_mass(hand_p))(z0), direction))
    assert abs(float(forward) - reverse) <= 1e-12 * abs(reverse)
    with pytest.raises(TypeError, match="forward-mode"):
        jax.jvp(final_mass(hand_p), (z0,), (direction,))


@FULL
def test_batched_members_each_get_their_own_cotangents():
    """Under ``vmap`` a wet member and one with dry banks share one branch of the backward pass
    (the shoreline one, since one member needs it): each gets the cotangents of its own state,
    as the wholly wet member gets them alone on the branch without shorelines."""
    p, dry = thacker_later()
    wet = jaxsph.State(dry.h + 1.0, dry.q)
    model, g = p.model, p.model.g
    frozen = model.freeze(p.params)
    weights = (frozen.operator.right_weighted, frozen.operator.left_weighted)
    rng = np.random.default_rng(11)
    member_bars = tuple(jnp.asarray(rng.standard_normal((2, n))) for n in (60, 60, 60))

    def cotangents_of(fn, h, q, bars):
        return cotangents(fn, (h, q, frozen.topography) + weights, bars, g)[:2]

    extended = [model.extend(s) for s in (wet, dry)]
    hs, qs = (jnp.stack([e[i] for e in extended]) for i in (0, 1))
    batched = jax.jit(jax.vmap(partial(cotangents_of, hand)))(hs, qs, member_bars)
    assert not bool(jnp.any(extended[0][0] <= FILM_DEPTH)) and bool(jnp.any(extended[1][0] <= FILM_DEPTH))
    for member in range(2):
        bars = tuple(c[member] for c in member_bars)
        alone = cotangents_of(hand, hs[member], qs[member], bars)
        want = cotangents_of(plain, hs[member], qs[member], bars)
        for got_b, got_a, w in zip(batched, alone, want):
            scale = float(jnp.max(jnp.abs(w)))
            assert float(jnp.max(jnp.abs(got_b[member] - w))) <= 1e3 * EPS * scale
            assert float(jnp.max(jnp.abs(got_a - w))) <= 1e3 * EPS * scale
