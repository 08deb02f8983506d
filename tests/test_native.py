"""The compiled kernel of :mod:`jaxsph.native` against ``wb``'s XLA code (``schemes.WB_XLA``).

Values: to a few ``eps`` of each output's scale (XLA contracts some multiply-adds, the kernel
rounds every operation as written; 3 eps was the largest difference seen), float64 and float32.
Exactness: a lake at rest on disordered particles gives exactly zero ``dh`` and ``dq`` from the
kernel itself. The scheme falls back to XLA's code where films exist (bit for bit equal runs),
batches the members of a ``vmap`` into one call (each bit for bit its own call), and its gradients are those of the XLA
path to round-off (the reverse pass is the same code).

``JAXSPH_REQUIRE_NATIVE=1`` (set by ``.ci/run``): a missing kernel fails these tests instead of
skipping them, so that CI notices a build that fell back to XLA's code."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph import native, wb_adjoint
from jaxsph.schemes import WB_XLA

REQUIRED = os.environ.get("JAXSPH_REQUIRE_NATIVE") == "1"
pytestmark = pytest.mark.skipif(not (native.available() or REQUIRED),
                                reason="jaxsph was installed without its compiled kernel (no C++ compiler)")
#: tolerance in units of eps times the largest entry of an output
TOLERANCE = 16


def test_the_kernel_was_built():
    assert native.available(), "jaxsph._wb_native is missing: pip install . found no C++ compiler"


def moving_state(problem, seed):
    """A wet, moving state: the scene's depth times 0.9-1.1 and a random discharge."""
    rng = np.random.default_rng(seed)
    n = problem.model.n
    h = np.asarray(problem.state0.h) * (0.9 + 0.2 * rng.random(n))
    q = 0.3 * rng.standard_normal(n)
    dtype = problem.model.dtype
    return jaxsph.State(jnp.asarray(h, dtype), jnp.asarray(q, dtype))


def kernel_inputs(problem, state):
    model = problem.model
    frozen = model.freeze(problem.params)
    h, q = model.extend(state)
    op = frozen.operator
    return h, q, frozen.topography, op.right_weighted, op.left_weighted


def both(args, g):
    """``(dh, dq, rate)`` of the kernel itself and of the XLA code, each compiled."""
    xla = jax.jit(lambda *a: wb_adjoint._xla_forward(*a, g))
    kernel = jax.jit(lambda *a: native.wb_tendency(*a, g, fallback=lambda *b: wb_adjoint._xla_forward(*b, g)))
    return [np.asarray(v) for v in kernel(*args)], [np.asarray(v) for v in xla(*args)]


CASES = {
    "stoker-jittered": dict(scene="dam-stoker", n_particles=2000, jitter=0.3, seed=1),
    "bump-wide-kernel": dict(scene="bump-transcritical", n_particles=700, ratio=2.5),  # 5 rows
    "bump-widest-kernel": dict(scene="bump-subcritical", n_particles=300, ratio=4.0),  # 8 rows
    "bump-jittered": dict(scene="bump-subcritical", n_particles=1500, jitter=0.4, seed=3),
    # 40 tiles of 512: shared out over XLA's threads wherever the pool has two or more
    "stoker-threaded": dict(scene="dam-stoker", n_particles=20_000, jitter=0.2, seed=6),
    "three-particles": dict(scene="dam-stoker", n_particles=3),  # one partial tile, more ghosts than particles
}


@pytest.mark.parametrize("dtype", ["float64", "float32"])
@pytest.mark.parametrize("case", CASES)
def test_kernel_agrees_with_xla(case, dtype):
    p = jaxsph.setup(**CASES[case], dtype=dtype)
    args = kernel_inputs(p, moving_state(p, seed=5))
    assert native.applies(*args)
    got, want = both(args, p.model.g)
    eps = np.finfo(dtype).eps
    for name, a, b in zip(("dh", "dq", "rate"), got, want):
        assert a.dtype == b.dtype == np.dtype(dtype)
        scale = np.max(np.abs(b))
        assert scale > 0
        assert np.max(np.abs(a - b)) <= TOLERANCE * eps * scale, (name, np.max(np.abs(a - b)) / (eps * scale))


@pytest.mark.parametrize("jitter", [0.0, 0.45])
def test_kernel_keeps_a_lake_at_rest_exactly(jitter):
    """Wet lake over a bump on (dis)ordered particles: dh and dq exactly 0 from the kernel."""
    p = jaxsph.setup("lake-immersed", 400, jitter=jitter, seed=2)
    got, _ = both(kernel_inputs(p, p.state0), p.model.g)
    assert np.all(got[0] == 0.0) and np.all(got[1] == 0.0)
    assert np.all(got[2] > 0)


def test_more_rows_than_the_kernel_holds_run_xla_code():
    """Nine stencil rows (kernel width 4.5 dx): the kernel does not apply, wb runs XLA's code."""
    p = jaxsph.setup("bump-subcritical", 300, ratio=4.5)
    args = kernel_inputs(p, moving_state(p, seed=1))
    assert args[3].shape[0] == native.MAX_OFFSETS + 1 and not native.applies(*args)
    xla = jaxsph.setup("bump-subcritical", 300, ratio=4.5, scheme=WB_XLA)
    state = moving_state(p, seed=1)
    for a, b in zip(p.tendency(state)[:3], xla.tendency(state)[:3]):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_the_scheme_calls_the_kernel():
    p = jaxsph.setup("dam-stoker", 200)
    assert "jaxsph_wb_tendency_f64" in str(jax.make_jaxpr(lambda s: p.tendency(s).dh)(p.state0))
    xla = jaxsph.setup("dam-stoker", 200, scheme=WB_XLA)
    assert "jaxsph_wb_tendency" not in str(jax.make_jaxpr(lambda s: xla.tendency(s).dh)(xla.state0))


def test_films_take_the_xla_code_bit_for_bit():
    """Thacker's bowl has dry banks (films) at every step: the same run as WB_XLA's, bit for bit."""
    runs = [jaxsph.setup("thacker", 120, scheme=s).rollout(100, cfl=0.5).state for s in ("wb", WB_XLA)]
    for a, b in zip(*runs):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_vmap_batches_members_into_one_call():
    """vmap over states, over weights too, and nested: each member as its own call, bit for bit."""
    p = jaxsph.setup("dam-stoker", 1500, jitter=0.2, seed=4)
    g = p.model.g
    xla = lambda *a: wb_adjoint._xla_forward(*a, g)  # noqa: E731 (the GPU branch, traced only)
    h, q, Z, rw, lw = (np.stack(v) for v in zip(*(kernel_inputs(p, moving_state(p, seed)) for seed in range(4))))
    rw, lw = rw * np.linspace(0.8, 1.1, 4)[:, None, None], lw * np.linspace(0.8, 1.1, 4)[:, None, None]
    one = jax.jit(lambda *a: native.wb_tendency(*a, g, fallback=xla))
    want = [[np.asarray(v) for v in one(h[i], q[i], Z[i], rw[i], lw[i])] for i in range(4)]
    batched = jax.jit(jax.vmap(lambda *a: native.wb_tendency(*a, g, fallback=xla)))
    shared_z = jax.jit(jax.vmap(lambda h, q, rw, lw: native.wb_tendency(h, q, Z[0], rw, lw, g, fallback=xla)))
    nested = jax.jit(jax.vmap(jax.vmap(lambda *a: native.wb_tendency(*a, g, fallback=xla))))
    pairs = [(i // 2, i % 2) for i in range(4)]
    as_pairs = [v.reshape((2, 2) + v.shape[1:]) for v in (h, q, Z, rw, lw)]
    for member in range(4):
        got_nested = [np.asarray(v[pairs[member]]) for v in nested(*as_pairs)]
        for got in ([np.asarray(v[member]) for v in batched(h, q, Z, rw, lw)], got_nested):
            for a, b in zip(got, want[member]):
                np.testing.assert_array_equal(a, b)
    for a, b in zip(shared_z(h, q, rw, lw), one(h[0], q[0], Z[0], rw[0], lw[0])):
        np.testing.assert_array_equal(np.asarray(a)[0], np.asarray(b))


def test_vmap_calls_the_kernel_per_member():
    p = jaxsph.setup("dam-stoker", 600, jitter=0.2, seed=4)
    states = [moving_state(p, seed) for seed in range(3)]
    inputs = [kernel_inputs(p, s) for s in states]
    g = p.model.g
    xla = lambda *a: wb_adjoint._xla_forward(*a, g)  # noqa: E731 (the GPU branch, traced only)
    call = jax.jit(lambda *a: native.wb_tendency(*a, g, fallback=xla))
    batched = jax.jit(jax.vmap(lambda h, q: native.wb_tendency(h, q, *inputs[0][2:], g, fallback=xla)))
    stacked = batched(jnp.stack([i[0] for i in inputs]), jnp.stack([i[1] for i in inputs]))
    for member, args in enumerate(inputs):
        for a, b in zip(call(*args), stacked):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b[member]))


def test_gradient_matches_the_xla_path():
    """d(loss)/d(topography) through 200 steps: the kernel's forward run and XLA's agree to 1e-9
    relative (the reverse pass is the same code; the states differ by round-off)."""
    grads = []
    for scheme in ("wb", WB_XLA):
        p = jaxsph.setup("bump-subcritical", 150, scheme=scheme)

        def loss(topography, p=p):
            params = p.params._replace(topography=topography)
            return jnp.sum(p.rollout(200, p.state0, params, dt=2e-3, check=False).state.h ** 2)

        grads.append(np.asarray(jax.jit(jax.grad(loss))(p.params.topography)))
    assert np.all(np.isfinite(grads[0]))
    np.testing.assert_allclose(grads[0], grads[1], rtol=0, atol=1e-9 * np.max(np.abs(grads[1])))


def test_the_kernel_source_uses_the_schemes_depths():
    """The C++ source hard-codes DRY_DEPTH; it must be the scheme's, and below FILM_DEPTH (the
    kernel runs only where every depth exceeds FILM_DEPTH)."""
    from pathlib import Path

    from jaxsph.schemes import DRY_DEPTH, FILM_DEPTH

    source = Path(native.__file__).with_name("native_src") / "wb_tendency.cc"
    assert f"const T dry = T({DRY_DEPTH!r});" in source.read_text()
    assert DRY_DEPTH < FILM_DEPTH


def test_a_run_switches_to_the_kernel_when_its_films_fill_in():
    """A lake with one dry particle: the first steps take XLA's shoreline branch, the rest the
    kernel once the hole has filled. The run agrees with WB_XLA's to round-off, and differs from
    it in the last bits (so the kernel did run: XLA forms fused multiply-adds, the kernel not)."""
    runs = []
    for scheme in ("wb", WB_XLA):
        p = jaxsph.setup("lake-immersed", 200, scheme=scheme)
        h = np.asarray(p.state0.h).copy()
        h[100] = 0.0
        start = jaxsph.State(jnp.asarray(h), p.state0.q)
        runs.append(p.rollout(300, start, cfl=0.5).state)
    from jaxsph.schemes import FILM_DEPTH

    assert np.min(np.asarray(runs[0].h)) > FILM_DEPTH  # filled: the later steps ran the kernel
    for a, b in zip(*runs):
        a, b = np.asarray(a), np.asarray(b)
        scale = np.max(np.abs(b))
        assert np.max(np.abs(a - b)) <= 1e-12 * scale
    assert any(np.any(np.asarray(a) != np.asarray(b)) for a, b in zip(*runs))


def test_a_gpu_program_holds_no_kernel_call():
    """lax.platform_dependent: lowered for CUDA (no GPU needed to lower), the program is XLA's
    code; lowered for the CPU it calls the kernel."""
    p = jaxsph.setup("dam-stoker", 200)
    traced = jax.jit(lambda s: p.tendency(s).dh).trace(p.state0)
    assert "jaxsph_wb_tendency" in traced.lower(lowering_platforms=("cpu",)).as_text()
    assert "jaxsph_wb_tendency" not in traced.lower(lowering_platforms=("cuda",)).as_text()
