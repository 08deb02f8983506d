"""Cache blocking (:mod:`jaxsph.schemes.blocks`): the pair sums evaluated block by block give
the values of one evaluation over the whole set to round-off, lakes at rest stay exactly at
rest, and rollouts, gradients and ensembles agree. ``poster`` is refused (its exact flat lakes
need one evaluation over the whole set).

Why round-off and not bit for bit: a particle's value can be computed in the vectorised part
of one of XLA's loops over the whole set and in the scalar remainder of the loop over its block
(or the other way round), and the two may contract a multiply and an add differently. Measured
on the cases below: most outputs are bitwise equal; the largest difference was 2.8e-17 in ``dh``
(wb, simple-wave, one particle) and 8.9e-16 in ``dq`` (naive, Thacker), both below
``eps * max|output|``. The tolerance is 4 eps times the largest value of each output.

Every set here has 150 interior particles in blocks of 64, so that the last block (starting at
86) overlaps the one before it."""

from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from conftest import FULL
from jaxsph import JaxsphError, State
from jaxsph.schemes.blocks import AUTO_FROM, DEFAULT_BLOCK, Blocks, check_block
from jaxsph.schemes import wb_kernel as native
from jaxsph.schemes import WB_XLA, get_scheme

N, BLOCK = 150, 64
EPS = float(np.finfo(np.float64).eps)


def blocked_and_whole(problem):
    """The problem's model evaluated in blocks of :data:`BLOCK`, and over the whole set."""
    return replace(problem.model, blocks=Blocks(BLOCK)), replace(problem.model, blocks=None)


def moved_state(problem):
    """The initial state with a discharge, so that every wet pair has a flux."""
    x = jnp.asarray(problem.model.particles.x, problem.model.dtype)
    h = problem.state0.h
    return State(h, problem.state0.q + 0.3 * h * jnp.sin(x / x[-1] * 7.0))


def tendencies(problem):
    """``(dh, dq, rate)`` at the initial and the moved state: blocked, and over the whole set."""
    out = []
    for model in blocked_and_whole(problem):
        frozen = model.freeze(problem.params)
        both = jax.jit(lambda a, b, m=model, f=frozen: (m.tendency(a, f)[:3], m.tendency(b, f)[:3]))
        out.append(both(problem.state0, moved_state(problem)))
    return out


def assert_round_off(blocked, whole, factor=4):
    for name, b, w in zip(("dh", "dq", "rate"), blocked, whole):
        scale = float(jnp.max(jnp.abs(w)))
        np.testing.assert_allclose(b, w, rtol=0, atol=factor * EPS * scale, err_msg=name)


CASES = [
    # quick tier: wb on the periodic wave (its walls, shorelines and jitter: the lakes, the rollout
    # and the gradient below); wb on Thacker's bowl and the jittered bump with --full
    pytest.param("wb", "thacker", 0.0, marks=FULL), pytest.param("wb", "bump-subcritical", 0.3, marks=FULL),
    ("wb", "simple-wave", 0.0),
    ("fv", "thacker", 0.3), ("hydrostatic", "macdonald-trans", 0.3),
    ("naive", "thacker", 0.3),  # hydrodynamic: its whole suite passed with blocks forced (README)
]


@pytest.mark.parametrize("scheme,scene,jitter", CASES)
def test_blocked_tendency_is_the_whole_sets_to_round_off(scheme, scene, jitter):
    """Walls, periodic, inflow, outflow and transmissive ends; wet/dry shorelines; lattices and
    jittered particles (fvpm weights); every scheme that allows blocks."""
    p = jaxsph.setup(scene, N, scheme=scheme, jitter=jitter, seed=4)
    (rest_b, moved_b), (rest_w, moved_w) = tendencies(p)
    assert_round_off(rest_b, rest_w)
    assert_round_off(moved_b, moved_w)


@pytest.mark.full  # 12 s of compilation in CI; the dtype does not change where blocks cut
def test_blocked_tendency_in_float32():
    """float32: the same agreement, in units of float32's eps."""
    p = jaxsph.setup("thacker", N, scheme="wb", jitter=0.3, seed=4, dtype="float32")
    (rest_b, moved_b), (rest_w, moved_w) = tendencies(p)
    for blocked, whole in ((rest_b, rest_w), (moved_b, moved_w)):
        for b, w in zip(blocked, whole):
            assert b.dtype == jnp.float32
            scale = float(jnp.max(jnp.abs(w)))
            np.testing.assert_allclose(b, w, rtol=0, atol=4 * float(np.finfo(np.float32).eps) * scale)


@pytest.mark.parametrize("scene,jitter", [("lake-emerged", 0.4), pytest.param("lake-step", 0.3, marks=FULL)])
def test_blocked_lake_at_rest_is_exact(scene, jitter):
    """wb keeps lakes at rest exactly in blocks too: equal free surfaces give exact zeros in
    every pair, whichever loop computes them."""
    p = jaxsph.setup(scene, N, scheme="wb", jitter=jitter, seed=2)
    model = blocked_and_whole(p)[0]
    dh, dq, _ = jax.jit(lambda s: model.tendency(s, model.freeze(p.params))[:3])(p.state0)
    assert float(jnp.max(jnp.abs(dh))) == 0.0 and float(jnp.max(jnp.abs(dq))) == 0.0


@FULL  # the blocked tendency, gradient and vmap stay in the quick tier
def test_blocked_rollout_agrees_with_the_whole_sets():
    """20 Euler steps with the CFL step on Thacker's bowl (jittered): the same states and times
    to round-off (8 eps times the largest value). Euler only: a blocked SSP-RK3 rollout took 30 s
    to compile in CI, and the blocks sit in the tendency, which every integrator calls alike."""
    p = jaxsph.setup("thacker", N, scheme="wb", jitter=0.3, seed=4)
    b, w = (replace(p, model=m).rollout(20) for m in blocked_and_whole(p))
    for x, y in ((b.state.h, w.state.h), (b.state.q, w.state.q), (b.t, w.t)):
        np.testing.assert_allclose(x, y, rtol=0, atol=8 * EPS * float(jnp.max(jnp.abs(y))))


def test_blocked_gradient_agrees_with_the_whole_sets():
    """Gradient of a wb tendency's square with respect to topography and kernel width (the
    hand-written reverse mode, block by block): the blocks' cotangents reach the particles of
    overlapping windows in another order, so the two agree to round-off (16 eps times the
    largest entry)."""
    p = jaxsph.setup("bump-subcritical", N, scheme="wb", seed=4)
    state = moved_state(p)

    def gradient(model):
        def loss(params):
            k = model.tendency(state, model.freeze(params))
            return jnp.sum(k.dh ** 2 + k.dq ** 2 + k.rate)
        return jax.jit(jax.grad(loss))(p.params)

    b, w = (gradient(m) for m in blocked_and_whole(p))
    for name in ("topography", "kernel_width"):
        gb, gw = getattr(b, name), getattr(w, name)
        assert np.all(np.isfinite(np.asarray(gb)))
        np.testing.assert_allclose(gb, gw, rtol=0, atol=16 * EPS * float(jnp.max(jnp.abs(gw))), err_msg=name)


def test_blocked_members_agree_with_the_whole_sets():
    """Under ``vmap`` (3 members, as an ensemble runs them) blocks give the whole set's
    tendencies to round-off."""
    p = jaxsph.setup("dam-ritter", N, scheme="wb")
    h = p.state0.h[None] * jnp.asarray([0.8, 1.0, 1.3])[:, None]
    states = State(h, 0.1 * h)
    b, w = (jax.jit(jax.vmap(lambda s, m=m: m.tendency(s, m.freeze(p.params))[:3]))(states)
            for m in blocked_and_whole(p))
    for i in range(3):
        assert_round_off([v[i] for v in b], [v[i] for v in w])


WB, POSTER, HYDROSTATIC = get_scheme("wb"), get_scheme("poster"), get_scheme("hydrostatic")


def test_auto_blocks_large_first_order_sets_only():
    assert check_block("auto", 16 * DEFAULT_BLOCK, 1, HYDROSTATIC) == Blocks(DEFAULT_BLOCK)  # 16 blocks exactly
    assert check_block("auto", 300_000, 1, HYDROSTATIC) == Blocks(15_790)  # 19 blocks, 10 particles overlap
    assert check_block("auto", 10**6, 1, HYDROSTATIC) == Blocks(16_130)  # 62 blocks
    assert check_block("auto", AUTO_FROM - 1, 1, HYDROSTATIC) is None
    assert check_block("auto", 10 * AUTO_FROM, 2, HYDROSTATIC) is None
    assert check_block("auto", 10 * AUTO_FROM, 1, POSTER) is None
    assert check_block(None, 10 * AUTO_FROM, 1, HYDROSTATIC) is None
    assert check_block(500, 1000, 1, HYDROSTATIC) == Blocks(500)
    assert check_block("auto", 10 * AUTO_FROM, 1, HYDROSTATIC, on_cpu=False) is None  # a CPU-cache measure
    # wb's forward pass is the compiled kernel, which takes the particles tile by tile itself
    assert check_block("auto", 10**6, 1, WB) == (None if native.available() else Blocks(16_130))
    assert check_block("auto", 10**6, 1, WB_XLA) == Blocks(16_130)
    assert check_block(500, 1000, 1, WB) == Blocks(500)  # asked for, it is still blocked
    own = jaxsph.schemes.Scheme("mine", WB.tendency, WB.weights, "a scheme of one's own")
    assert own.blocks is False  # opt-in: a scheme of one's own is evaluated whole
    assert check_block("auto", 10 * AUTO_FROM, 1, own) is None
    with pytest.raises(JaxsphError, match="positive number of particles"):
        Blocks(0)


@pytest.mark.parametrize("block,n,order,scheme,message", [
    (2000, 1000, 1, WB, "larger than the particle set"),
    (0, 1000, 1, WB, "positive number"),
    ("big", 1000, 1, WB, "positive number"),
    (True, 1000, 1, WB, "positive number"),
    (100, 1000, 2, WB, "only first-order"),
    (100, 1000, 1, POSTER, "not evaluated in blocks"),
])
def test_bad_block_is_refused(block, n, order, scheme, message):
    with pytest.raises(JaxsphError, match=message):
        check_block(block, n, order, scheme)


def test_setup_and_cli_take_the_block():
    p = jaxsph.setup("dam-stoker", N, block=BLOCK)
    assert p.model.blocks == Blocks(BLOCK)
    assert jaxsph.setup("dam-stoker", N).model.blocks is None
    with pytest.raises(JaxsphError, match="larger than the particle set"):
        jaxsph.setup("dam-stoker", N, block=N + 1)
    with pytest.raises(JaxsphError, match="not evaluated in blocks"):
        jaxsph.setup("dam-stoker", N, scheme="poster", block=BLOCK)
    # blocks given to a model directly are checked the same way
    with pytest.raises(JaxsphError, match="larger than the particle set"):
        replace(p.model, blocks=Blocks(N + 1))
    poster = jaxsph.setup("dam-stoker", N, scheme="poster").model
    with pytest.raises(JaxsphError, match="not evaluated in blocks"):
        replace(poster, blocks=Blocks(BLOCK))
    second = jaxsph.setup("dam-stoker", N, order=2).model
    with pytest.raises(JaxsphError, match="only first-order"):
        replace(second, blocks=Blocks(BLOCK))
    for bad in (BLOCK, "auto"):
        with pytest.raises(JaxsphError, match="must be a jaxsph.schemes.blocks.Blocks or None"):
            replace(p.model, blocks=bad)
    from jaxsph.cli import _block

    assert (_block("auto"), _block("none"), _block("4096")) == ("auto", None, 4096)
    for bad in ("-3", "0", "\u00b2", "1e5"):
        with pytest.raises(JaxsphError, match="--block"):
            _block(bad)
