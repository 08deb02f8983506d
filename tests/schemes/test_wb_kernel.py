"""The compiled kernel of :mod:`jaxsph.schemes.wb_kernel` against ``wb``'s XLA code (``schemes.WB_XLA``).

Values: to a few ``eps`` of each output's scale (XLA contracts some multiply-adds, the kernel
rounds every operation as written; 3 eps was the largest difference seen), float64 and float32.
Exactness: a lake at rest on disordered particles gives exactly zero ``dh`` and ``dq`` from the
kernel itself. The scheme falls back to XLA's code where films exist (bit for bit equal runs),
batches the members of a ``vmap`` into one call (each bit for bit its own call), and its gradients are those of the XLA
path to round-off (the reverse pass is the same code).

``JAXSPH_REQUIRE_NATIVE=1`` (set by ``.ci/run``): a missing kernel fails these tests instead of
skipping them, so that CI notices a build that fell back to XLA's code. Where the kernel runs is
decided by :func:`jaxsph.schemes.wb_kernel.kernel_path` alone: its reasons are checked here too.
The property test over random states is ``tests/schemes/test_wb_implementations.py``.

Quick tier: one case of each claim (values on the threaded tiles in float64 and on a partial tile in
float32, the lake on the lattice, vmap over states, the model's path for wb and wb-xla); ``--full``
adds the other layouts, widths and dtypes, the jittered lake, nine rows, the nested vmap and the
model's path for float32, order 2 and Rusanov."""

import hashlib
import os
import re
import warnings
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from conftest import FULL, full_cases
from jaxsph.schemes import wb_kernel as native
from jaxsph.schemes import wb
from jaxsph.schemes import WB_AUTODIFF, WB_XLA
from jaxsph.schemes.wb import WB

REQUIRED = os.environ.get("JAXSPH_REQUIRE_NATIVE") == "1"
pytestmark = pytest.mark.skipif(not (native.available() or REQUIRED),
                                reason=f"the compiled kernel cannot run: {native.unavailable_reason()}")
#: tolerance in units of eps times the largest entry of an output
TOLERANCE = 16


def test_the_kernel_was_built():
    assert native.available(), f"jaxsph._wb_native cannot run: {native.unavailable_reason()}"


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


def kernel_runs_on(args):
    """Whether ``wb`` runs the kernel on these arrays (:func:`native.kernel_path`, as
    :func:`jaxsph.schemes.wb.wb` asks it), and whether they have the shapes the kernel takes:
    ``h, q, Z`` of ``n + 2K`` entries, both weight arrays ``(K, n + K)``, ``n >= 1``."""
    h, q, Z, rw, lw = args
    path = native.kernel_path(WB, 1, "hll", [v.dtype for v in args], rw.shape[0])
    rows, pairs = rw.shape
    shapes = (rw.ndim == 2 and lw.shape == rw.shape and pairs > rows
              and all(v.shape == (pairs + rows,) for v in (h, q, Z)))
    return path.compiled and shapes


def both(args, g):
    """``(dh, dq, rate)`` of the kernel itself and of the XLA code, each compiled."""
    xla = jax.jit(partial(wb._xla_forward, g))
    kernel = jax.jit(lambda *a: native.wb_tendency(*a, g, fallback=partial(wb._xla_forward, g)))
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


#: quick tier: the threaded tiles in float64 and the partial tile in float32 (the other cases: --full)
@pytest.mark.parametrize("case, dtype", full_cases(
    [(c, d) for c in CASES for d in ("float64", "float32")],
    [("stoker-threaded", "float64"), ("three-particles", "float32")]))
def test_kernel_agrees_with_xla(case, dtype):
    p = jaxsph.setup(**CASES[case], dtype=dtype)
    args = kernel_inputs(p, moving_state(p, seed=5))
    assert kernel_runs_on(args)
    got, want = both(args, p.model.g)
    eps = np.finfo(dtype).eps
    for name, a, b in zip(("dh", "dq", "rate"), got, want):
        assert a.dtype == b.dtype == np.dtype(dtype)
        scale = np.max(np.abs(b))
        assert scale > 0
        assert np.max(np.abs(a - b)) <= TOLERANCE * eps * scale, (name, np.max(np.abs(a - b)) / (eps * scale))


@pytest.mark.parametrize("jitter", [0.0, pytest.param(0.45, marks=FULL)])  # jittered: --full
def test_kernel_keeps_a_lake_at_rest_exactly(jitter):
    """Wet lake over a bump on (dis)ordered particles: dh and dq exactly 0 from the kernel."""
    p = jaxsph.setup("lake-immersed", 400, jitter=jitter, seed=2)
    got, _ = both(kernel_inputs(p, p.state0), p.model.g)
    assert np.all(got[0] == 0.0) and np.all(got[1] == 0.0)
    assert np.all(got[2] > 0)


@FULL  # the 9-row reason alone: test_kernel_path_reasons
def test_more_rows_than_the_kernel_holds_run_xla_code():
    """Nine stencil rows (kernel width 4.5 dx): the kernel does not apply, wb runs XLA's code."""
    p = jaxsph.setup("bump-subcritical", 300, ratio=4.5)
    args = kernel_inputs(p, moving_state(p, seed=1))
    assert args[3].shape[0] == native.MAX_OFFSETS + 1 and not kernel_runs_on(args)
    assert not p.model.kernel_path.compiled and "9 stencil rows" in p.model.kernel_path.reason
    assert "jaxsph_wb_tendency" not in str(jax.make_jaxpr(lambda s: p.tendency(s).dh)(p.state0))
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


@FULL  # vmap over states alone: test_vmap_calls_the_kernel_per_member
def test_vmap_batches_members_into_one_call():
    """vmap over states, over weights too, and nested: each member as its own call, bit for bit."""
    p = jaxsph.setup("dam-stoker", 1500, jitter=0.2, seed=4)
    g = p.model.g
    xla = partial(wb._xla_forward, g)  # the GPU branch, traced only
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
    xla = partial(wb._xla_forward, g)  # the GPU branch, traced only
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


def test_the_kernel_gets_the_schemes_depths():
    """The C++ source holds no dry depth of its own: it takes ``dry`` (and ``g``) as attributes of
    the call, and the call passes the scheme's DRY_DEPTH, which is below FILM_DEPTH (the kernel
    runs only where every depth exceeds FILM_DEPTH)."""
    from jaxsph.schemes import DRY_DEPTH, FILM_DEPTH

    source = (Path(native.__file__).with_name("wb_tendency.cc")).read_text()
    code = re.sub(r"//[^\n]*", "", source)  # the comments may name the depth
    assert '.Attr<double>("dry")' in code and '.Attr<double>("g")' in code
    literals = {float(v) for v in re.findall(r"\d+(?:\.\d*)?[eE][-+]?\d+", code)}
    assert not literals & {DRY_DEPTH, FILM_DEPTH}, literals
    assert repr(DRY_DEPTH) not in code and repr(FILM_DEPTH) not in code
    p = jaxsph.setup("dam-stoker", 50)
    g = p.model.g
    lowered = jax.jit(lambda *a: native.wb_tendency(*a, g, partial(wb._xla_forward, g))).lower(
        *kernel_inputs(p, p.state0)).as_text()
    attributes = dict(re.findall(r"\b(dry|g) = ([-+0-9.e]+) : f64", lowered))
    assert float(attributes["dry"]) == DRY_DEPTH and float(attributes["g"]) == g, attributes
    assert DRY_DEPTH < FILM_DEPTH


@pytest.mark.parametrize("scheme, order, flux, dtypes, offsets, compiled, reason", [
    (WB, 1, "hll", ["float64"] * 5, 2, True, "compiled kernel"),
    (WB, 1, "hll", ["float32"] * 5, native.MAX_OFFSETS, True, "compiled kernel"),
    (WB, 1, wb.hll, (), None, True, "compiled kernel"),  # dtypes and rows not known yet: taken as fitting
    (True, 1, "hll", ["float64"], 1, True, "compiled kernel"),  # the flag itself
    (WB_XLA, 1, "hll", ["float64"], 2, False, "XLA code (scheme wb-xla)"),
    (WB_AUTODIFF, 1, "hll", ["float64"], 2, False, "XLA code (scheme wb-autodiff)"),
    (False, 1, "hll", ["float64"], 2, False, "XLA code"),
    (WB, 2, "hll", ["float64"], 2, False, "first order only"),
    (WB, 1, "rusanov", ["float64"], 2, False, "HLL flux only"),
    (WB, 1, "hll", ["float64", "float64", "float32", "float64", "float64"], 2, False, "mixed dtypes"),
    (WB, 1, "hll", ["float16"] * 5, 2, False, "no float16 version"),
    (WB, 1, "hll", ["float64"], native.MAX_OFFSETS + 1, False, "9 stencil rows"),
    (WB, 1, "hll", ["float64"], 0, False, "0 stencil rows"),
])
def test_kernel_path_reasons(scheme, order, flux, dtypes, offsets, compiled, reason):
    """The one decision of where the forward tendency runs, and the reason it gives. Where every
    condition holds, it runs the kernel exactly where the kernel was built."""
    path = native.kernel_path(scheme, order, flux, dtypes, offsets)
    assert isinstance(path, native.KernelPath)
    if compiled:
        assert path == (True, "compiled kernel (XLA code on steps with shoreline films)")
    else:
        assert not path.compiled and reason in path.reason and path.reason.startswith("XLA code"), path
    assert native.kernel_path(WB, 1, "hll", ["float64"] * 5, 2).compiled == native.available()


@pytest.mark.parametrize("options, reason", [
    (dict(), None), pytest.param(dict(dtype="float32"), None, marks=FULL),
    (dict(scheme=WB_XLA), "scheme wb-xla"), pytest.param(dict(order=2), "first order only", marks=FULL),
    pytest.param(dict(flux="rusanov"), "HLL flux only", marks=FULL)])  # quick: the kernel and wb-xla
def test_the_models_kernel_path(options, reason):
    """A problem's model names its path: the kernel for wb at first order with HLL in float64 and
    float32, XLA's code for wb-xla, order 2 and Rusanov; only the kernel path calls the kernel."""
    if reason is None:
        p = jaxsph.setup("dam-stoker", 60, **options)
        assert p.model.kernel_path.compiled
        # the Result of a run names the path that ran
        assert jaxsph.run(p, t_final=0.2).kernel_path == p.model.kernel_path.reason
        assert p.model.kernel_path.reason.startswith("compiled kernel")
    else:
        p = jaxsph.setup("dam-stoker", 60, **options)
        assert not p.model.kernel_path.compiled and reason in p.model.kernel_path.reason
        assert jaxsph.run(p, t_final=0.2).kernel_path == p.model.kernel_path.reason
        assert "jaxsph_wb_tendency" not in str(jax.make_jaxpr(lambda s, p=p: p.tendency(s).dh)(p.state0))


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


@pytest.fixture
def reload_kernel(monkeypatch):
    """``monkeypatch``, with the kernel loaded afresh (:func:`native._load` is cached per process)
    before the test and again, as installed, after it."""
    native._load.cache_clear()
    yield monkeypatch
    native._load.cache_clear()


def stale_warnings(record):
    return [w for w in record if issubclass(w.category, jaxsph.JaxsphWarning)]


def test_a_kernel_built_from_the_packages_source_runs_without_a_warning(reload_kernel):
    """The build's hash (setup.py's) is the hash of wb_tendency.cc beside wb_kernel.py."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", jaxsph.JaxsphWarning)
        assert native.available() and native.unavailable_reason() is None
        assert native.kernel_path(WB).compiled
    built = native.built_sha256(native._library())
    assert built is not None and built == native.source_sha256() and len(built) == 64
    assert native.source_sha256() == hashlib.sha256(Path(native.SOURCE).read_bytes()).hexdigest()


def test_without_its_source_the_build_is_trusted(reload_kernel, tmp_path):
    """An installed package that ships no wb_tendency.cc: the kernel runs, no warning."""
    reload_kernel.setattr(native, "SOURCE", str(tmp_path / "wb_tendency.cc"))
    assert native.source_sha256() is None
    with warnings.catch_warnings():
        warnings.simplefilter("error", jaxsph.JaxsphWarning)
        assert native.available() and native.kernel_path(WB).compiled


@pytest.mark.parametrize("stale", ["edited source", "build without a hash"])
def test_a_stale_kernel_is_not_run(reload_kernel, tmp_path, stale):
    """Issue 33: wb_tendency.cc edited (the pressure term x 1000) without a reinstall, or a kernel
    built before builds carried their source's hash. One JaxsphWarning naming the fix, however
    often the kernel is asked for; the kernel counts as unavailable, and a run is XLA's code's."""
    if stale == "edited source":
        edited = tmp_path / "wb_tendency.cc"
        source = Path(native.SOURCE).read_text()
        assert "const T dp = half_g * (p_r - p_l) * (p_r + p_l);" in source
        edited.write_text(source.replace("const T dp = half_g *", "const T dp = T(1000) * half_g *"))
        reload_kernel.setattr(native, "SOURCE", str(edited))
    else:
        reload_kernel.setattr(native, "built_sha256", lambda library: None)
    jaxsph.enable_x64()
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        assert not native.available()
        path = native.kernel_path(WB, 1, "hll", ["float64"] * 5, 2)
        result = jaxsph.simulate("dam-stoker", 50)
        assert not native.available()
    (warning,) = stale_warnings(record)
    message = str(warning.message)
    assert "stale" in message and "XLA code" in message
    assert "pip install -e ." in message and "pip install ." in message
    assert path == (False, "XLA code (the compiled kernel is stale: reinstall jaxsph "
                           "(pip install -e . or pip install .))")
    assert result.kernel_path == path.reason
    p = jaxsph.setup("dam-stoker", 50)
    assert "jaxsph_wb_tendency" not in str(jax.make_jaxpr(lambda s: p.tendency(s).dh)(p.state0))
    want = jaxsph.simulate("dam-stoker", 50, scheme=WB_XLA)
    assert result.steps == want.steps > 0 and result.t == want.t
    np.testing.assert_array_equal(result.h, want.h)
    np.testing.assert_array_equal(result.q, want.q)
    with pytest.raises(RuntimeError, match="stale"):  # registering it (uncached) refuses, naming why
        native._registered.__wrapped__()
