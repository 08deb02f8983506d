"""One property test: ``wb``'s three implementations of its first-order HLL tendency are equal.

The implementations (see :mod:`jaxsph.schemes.wb`):

1. XLA's code, :func:`jaxsph.schemes.wb._xla_forward` (the reference; ``jax.vjp`` of it is the
   reference reverse pass);
2. the compiled C++ kernel, :func:`jaxsph.schemes.wb_kernel.wb_tendency` (and
   :func:`jaxsph.schemes.wb._kernel_forward`, which runs it where no particle is a film);
3. the hand-written reverse pass, :func:`jaxsph.schemes.wb_adjoint.with_adjoint`, around the XLA
   forward and around the kernel forward.

Hypothesis draws the inputs as values into fixed shapes: ``K = 1..8`` stencil rows (all the
kernel holds) on :data:`N` interior particles, float64 and float32, the stored pair weights of a
lattice or a 30 %-jittered particle set (``jaxsph.setup``; ``K = 1`` exists on the lattice
only), and extended arrays ``h, q, Z`` (particles and ghosts) of one of three kinds:

* ``wet``: every depth above ``FILM_DEPTH`` (thin layers down to 2e-6 m included), so that the
  kernel runs;
* ``shore``: wet depths, films ``0 < h <= FILM_DEPTH`` (below ``DRY_DEPTH`` too) and dry
  particles ``h = 0`` mixed;
* ``rest``: a wet lake at rest, ``H = h + Z`` the same number at every particle, ``q = 0``;

with velocities ``u`` in [-4, 4] m/s or 0 (``q = h u``: sub- and supercritical, moving or still)
and beds flat or in [-1, 2] m. Hypothesis' arrays repeat values often, so that equal
neighbours (ties of every minimum, maximum and upwind choice) occur in most examples.

Checks, per example (``eps`` of the example's dtype):

(a) forward values: the kernel against XLA's code on states without films (where the kernel
    runs); ``_kernel_forward`` (through ``with_adjoint``) and the hand pass's forward against
    XLA's code, and XLA's code at ``K`` rows against the 8-row reference below, on every state.
    Each output agrees to ``FORWARD_TOLERANCE = 8`` eps times its physical scale: with ``W``
    the largest sum of ``|weights|`` at a particle (about ``1/dx``), ``Hp = max H - min Z``
    (bounds every pair-frame depth ``H'``) and ``S = max |u| + sqrt(g max h)`` (bounds every
    wave speed), ``F_dh = 2 W Hp S``, ``F_dq = 2 W (Hp S^2 + g Hp^2)`` and ``F_rate = 2 W S``.
    The largest entry of an output is no scale: on a uniform moving state ``dq`` is a
    round-off residue of large pair terms. (Largest seen in 800 random examples: 2.0.)
(b) reverse pass: the cotangents of all five inputs (``h, q, Z`` and both weight arrays) from
    ``with_adjoint`` around XLA's forward and around ``_kernel_forward``, for random output
    cotangents ``b`` in [-1, 1], against ``jax.vjp`` of ``_xla_forward``, entry by entry to
    ``ADJOINT_TOLERANCE = 4`` eps times a physical scale: ``E / W`` for the weights, with
    ``E = sum_o max|b_o| F_o`` (a weight's cotangent is a pair term times ``b``), and
    ``E (1 + 1/S) (1/Hp + D_i)`` for ``h_i``, ``q_i``, ``Z_i``, where ``D_i`` is the largest
    ``max(1/d, sqrt(g/d)/S)`` over the positive depths ``d`` (``h``, ``H'`` and the
    hydrostatic ``h*`` of every pair) of the particles within ``K`` of ``i``: the chain rule
    divides by them (``u = q/h``, ``X' = h/H'``, ``c = sqrt(g h)``), and the hand pass adds
    up terms of size ``E/S`` before it does (the two halves of a tied wave speed, e.g.: on a
    uniform state at rest with ``h = 1/256`` the hand pass's ``dL/dq`` is 331 ulps off JAX's,
    which is correctly rounded, 176 eps of the largest entry). Where a scale is 0 the
    cotangents must be equal. (Largest seen in 800 random examples: 0.9.)
(c) lake at rest: ``dh`` and ``dq`` exactly 0 from XLA's code, the kernel and both
    ``with_adjoint`` forwards.

The reference reverse pass is ``jax.vjp`` of ``_xla_forward`` on the same problem written with 8
stencil rows: rows ``K + 1 .. 8`` of zero weight and ``8 - K`` more ends (copies of the last
ones) on either side, which changes the sums by exact zeros only; its cotangents at the ``K``-row
inputs are the reference's. Compiling JAX's reverse pass of the XLA code takes about a minute for
8 rows (lowering it about 10 s), so there is one such program per dtype, not eight. XLA's code
at ``K`` rows itself is compiled for every ``K`` (the kernel and the hand pass are checked
against it, and it against the 8-row reference). Every program is compiled once
(:func:`program`; hypothesis varies values only, and an explicit example per ``(K, dtype)``
runs every shape). That is the ``--full`` tier; the quick tier draws float64 examples with
``K = 1..3`` rows against a 4-row reference (:data:`QUICK_ROWS`), the same checks on fewer shapes. They are not written to JAX's persistent cache (see
:func:`no_persistent_cache_write`), so every run compiles them: about 5 to 6 min on 2 cores,
nearly all of it lowering and compiling the 18 programs.

``JAXSPH_REQUIRE_NATIVE=1``: a missing kernel fails this test (as in
``tests/schemes/test_wb_kernel.py``); otherwise its kernel parts are left out (with a warning)
and the rest runs.
"""

from __future__ import annotations

import contextlib
import functools
import os
import warnings
from functools import partial

import jax
import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import jaxsph
from jaxsph.schemes import DRY_DEPTH, FILM_DEPTH, wb, wb_adjoint
from jaxsph.schemes import wb_kernel as native

REQUIRED = os.environ.get("JAXSPH_REQUIRE_NATIVE") == "1"

#: interior particles of every shape (one partial tile of the kernel)
N = 24
#: gravity of jaxsph.setup's problems
G = 9.81
#: rows of the reference program (all the kernel holds)
K_REF = native.MAX_OFFSETS
#: kernel widths (ratio to dx) that give K stencil rows on the lattice and on a 30 %-jittered set
LATTICE_RATIOS = {1: 0.6, 2: 1.3, 3: 1.6, 4: 2.0, 5: 2.5, 6: 3.0, 7: 3.5, 8: 4.0}
JITTERED_RATIOS = {2: 0.6, 3: 0.75, 4: 1.0, 5: 1.25, 6: 1.5, 7: 1.8, 8: 2.0}
DTYPES = (np.float64, np.float32)
KINDS = ("wet", "shore", "rest")
#: forward values: differences up to this many eps times the output's physical scale
FORWARD_TOLERANCE = 8
#: reverse pass: differences up to this many eps times the entry's physical scale
ADJOINT_TOLERANCE = 4
#: generated examples (after the explicit ones); an example costs milliseconds once compiled
EXAMPLES = 300
#: the quick tier (without ``--full``): float64, K = 1..3 rows, a 4-row reference (whose reverse
#: pass compiles in seconds, where the 8-row one takes about a minute per dtype)
QUICK_ROWS, QUICK_REF, QUICK_DTYPES = (1, 2, 3), 4, (np.float64,)


@functools.cache
def weights(K: int, layout: str):
    """The stored pair weights ``(right_weighted, left_weighted)`` of a problem of ``N``
    particles with ``K`` stencil rows (float64 NumPy arrays)."""
    if layout == "lattice":
        p = jaxsph.setup("dam-stoker", N, ratio=LATTICE_RATIOS[K])
    else:
        p = jaxsph.setup("dam-stoker", N, ratio=JITTERED_RATIOS[K], jitter=0.3, seed=1)
    op = p.model.freeze(p.params).operator
    assert op.offsets == K and op.n == N and p.model.g == G
    return np.asarray(op.right_weighted), np.asarray(op.left_weighted)


def _xla_parts(args, bars):
    """XLA's forward, and the hand pass around it (forward and cotangents)."""
    xla = partial(wb._xla_forward, G)
    hand, pullback = jax.vjp(lambda *a: wb_adjoint.with_adjoint(*a, G, xla), *args)
    return xla(*args), hand, pullback(tuple(bars))


def _all_parts(args, bars):
    """:func:`_xla_parts`, the kernel itself, and the hand pass around ``_kernel_forward``."""
    xla = partial(wb._xla_forward, G)
    kernel = native.wb_tendency(*args, G, xla)
    hand, pullback = jax.vjp(lambda *a: wb_adjoint.with_adjoint(*a, G, partial(wb._kernel_forward, G)), *args)
    return _xla_parts(args, bars) + (kernel, hand, pullback(tuple(bars)))


def _reference(args, bars):
    """``jax.vjp`` of XLA's code: the values and the cotangents of all five inputs."""
    values, pullback = jax.vjp(partial(wb._xla_forward, G), *args)
    return values, pullback(tuple(bars))


@functools.cache
def program(parts: str, K: int, dtype):
    """The compiled program of ``parts`` (``"xla"``: :func:`_xla_parts`, ``"all"``:
    :func:`_all_parts`, ``"reference"``: :func:`_reference`) for ``K`` rows and ``dtype``: each
    compiled once, and the kernel's call checked in the program that should hold it."""
    fn = {"xla": _xla_parts, "all": _all_parts, "reference": _reference}[parts]
    L, m = N + 2 * K, N + K
    shapes = tuple(jax.ShapeDtypeStruct(s, dtype) for s in ((L,), (L,), (L,), (K, m), (K, m)))
    lowered = jax.jit(fn).lower(shapes, (jax.ShapeDtypeStruct((N,), dtype),) * 3)
    calls = "jaxsph_wb_tendency" in lowered.as_text()
    assert calls == (parts == "all"), (parts, K, dtype)
    with no_persistent_cache_write():
        return lowered.compile()


@contextlib.contextmanager
def no_persistent_cache_write():
    """Compile without writing JAX's persistent cache (reads are unchanged): JAX writes an entry
    only for programs that took at least ``jax_persistent_cache_min_compile_time_secs`` to
    compile. In one of two cold runs of ``.ci/run`` on 2 cores (2026-12-22) an xdist worker died
    with a segmentation fault inside that write (``executable.serialize()`` in
    ``compilation_cache.put_executable_and_time``) for one of this test's programs, the largest
    the suite compiles; so they are compiled afresh in every run."""
    option = "jax_persistent_cache_min_compile_time_secs"
    before = getattr(jax.config, option)
    jax.config.update(option, float("inf"))
    try:
        yield
    finally:
        jax.config.update(option, before)


def as_reference_rows(h, q, Z, rw, lw, k_ref=K_REF):
    """The same problem with ``k_ref`` rows: ``k_ref - K`` more ends (copies) on each side, the
    extra pairs and rows of zero weight."""
    K, m = rw.shape
    s = k_ref - K
    ends = [np.pad(v, s, mode="edge") for v in (h, q, Z)]
    wide = []
    for w in (rw, lw):
        padded = np.zeros((k_ref, m + s), w.dtype)
        padded[:K, s : s + m] = w
        wide.append(padded)
    return (*ends, *wide)


def from_reference_rows(cotangents, K, k_ref=K_REF):
    """The reference's cotangents at the ``K``-row inputs (:func:`as_reference_rows`)."""
    s, m = k_ref - K, N + K
    h, q, Z, rw, lw = (np.asarray(v) for v in cotangents)
    return h[s : s + N + 2 * K], q[s : s + N + 2 * K], Z[s : s + N + 2 * K], rw[:K, s : s + m], lw[:K, s : s + m]


def physical_scales(h, q, Z, rw, lw):
    """``(W, Hp, S)`` and the scales of ``dh``, ``dq`` and the rate (the module docstring), in
    float64."""
    h, q, Z = (np.asarray(v, np.float64) for v in (h, q, Z))
    K = rw.shape[0]
    absolute = np.abs(np.asarray(rw, np.float64)), np.abs(np.asarray(lw, np.float64))
    W = np.max(sum(absolute[0][k - 1, K : K + N] + absolute[1][k - 1, K - k : K - k + N]
                   for k in range(1, K + 1)))
    Hp = max(np.max(h + Z) - np.min(Z), FILM_DEPTH)
    u = np.where(h > DRY_DEPTH, q / np.where(h > DRY_DEPTH, h, 1.0), 0.0)
    S = max(np.max(np.abs(u)) + np.sqrt(G * np.max(h)), np.sqrt(G * FILM_DEPTH))
    return (W, Hp, S), (2 * W * Hp * S, 2 * W * (Hp * S * S + G * Hp * Hp), 2 * W * S)


def cotangent_scales(args, bars):
    """The scales of the cotangents of ``(h, q, Z)`` (per entry) and of the weights (one
    number), float64 (the module docstring)."""
    h, q, Z = (np.asarray(v, np.float64) for v in args[:3])
    K = args[3].shape[0]
    (W, Hp, S), outputs = physical_scales(*args)
    E = sum(np.max(np.abs(np.asarray(b, np.float64))) * F for b, F in zip(bars, outputs))
    H = h + Z
    depths = [h]  # every depth a particle's derivatives divide by: h, and H' and h* of its pairs
    for k in range(1, K + 1):
        left, right = slice(0, h.size - k), slice(k, h.size)
        low, high = np.minimum(Z[left], Z[right]), np.maximum(Z[left], Z[right])
        for side in (left, right):
            for datum in (low, high):
                d = np.zeros_like(h)
                d[side] = H[side] - datum
                depths.append(d)
    depths = np.stack(depths)
    positive = depths > 0
    d = np.where(positive, depths, 1.0)
    inverse = np.max(np.where(positive, np.maximum(1.0 / d, np.sqrt(G / d) / S), 0.0), axis=0)
    window = np.max([np.roll(np.pad(inverse, K), shift)[K : K + h.size] for shift in range(-K, K + 1)], axis=0)
    state = E * (1.0 + 1.0 / S) * (1.0 / Hp + window)
    return (state, state, state, E / W if W > 0 else 0.0, E / W if W > 0 else 0.0)


#: the largest error seen per check, in units of its tolerance's eps x scale (for calibration)
LARGEST = {}


def _record(what, name, dtype, ratio):
    key = (what, name, np.dtype(dtype).name)
    LARGEST[key] = max(LARGEST.get(key, 0.0), float(ratio))


def assert_forward_close(got, want, scales, eps, what):
    for name, a, b, scale in zip(("dh", "dq", "rate"), got, want, scales):
        dtype = a.dtype
        a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
        assert np.all(np.isfinite(a)), (what, name)
        error = np.max(np.abs(a - b))
        ratio = error / (eps * scale) if scale else (0.0 if error == 0 else np.inf)
        _record(what, name, dtype, ratio)
        assert ratio <= FORWARD_TOLERANCE, (
            what, name, f"max |difference| = {error:.3g} = {ratio:.3g} eps x scale {scale:.3g}",
            f"at particle {int(np.argmax(np.abs(a - b)))}")


def assert_cotangents_close(got, want, scales, eps, what):
    for name, a, b, scale in zip(("h", "q", "Z", "right_weighted", "left_weighted"), got, want, scales):
        dtype = a.dtype
        a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
        assert a.shape == b.shape, (what, name)
        assert np.all(np.isfinite(a)), (what, name)
        error = np.abs(a - b)
        bound = eps * np.broadcast_to(scale, a.shape)
        ratios = np.where(bound > 0, error / np.where(bound > 0, bound, 1.0), np.where(error == 0, 0.0, np.inf))
        worst = np.unravel_index(np.argmax(ratios), a.shape)
        _record(what, name, dtype, ratios[worst])
        assert ratios[worst] <= ADJOINT_TOLERANCE, (
            what, name, f"|difference| = {error[worst]:.3g} = {ratios[worst]:.3g} eps x scale "
                        f"{np.broadcast_to(scale, a.shape)[worst]:.3g} at entry {worst}: got {a[worst]!r}, "
                        f"want {b[worst]!r}")


def _floats(lo, hi, dtype):
    """Floats of ``dtype`` in ``[lo, hi]`` (the bounds rounded inwards to ``dtype``)."""
    lo_, hi_ = np.asarray(lo, dtype), np.asarray(hi, dtype)
    lo_ = lo_ if lo_ >= lo else np.nextafter(lo_, dtype(np.inf))
    hi_ = hi_ if hi_ <= hi else np.nextafter(hi_, dtype(-np.inf))
    return st.floats(float(lo_), float(hi_), width=np.finfo(dtype).bits, allow_nan=False,
                     allow_infinity=False)


def explicit_problem(K: int, dtype):
    """A smooth moving wet state for ``K`` rows (an explicit example: every shape is run)."""
    x = np.linspace(0.0, 1.0, N + 2 * K)
    h = (1.0 + 0.5 * np.sin(7 * x)).astype(dtype)
    q = (h * 0.8 * np.cos(5 * x)).astype(dtype)
    Z = (0.3 * np.sin(3 * x) ** 2).astype(dtype)
    layout = "jittered" if K % 2 == 0 else "lattice"
    rw, lw = (w.astype(dtype) for w in weights(K, layout))
    rng = np.random.default_rng(K)
    bars = tuple(rng.uniform(-1, 1, N).astype(dtype) for _ in range(3))
    return K, layout, np.dtype(dtype), "wet", (h, q, Z, rw, lw), bars


@st.composite
def problems(draw, rows=tuple(range(1, K_REF + 1)), dtypes=DTYPES):
    """``(K, layout, dtype, kind, (h, q, Z, rw, lw), bars)`` as the module docstring says, with
    ``K`` in ``rows`` and ``dtype`` in ``dtypes``."""
    K = draw(st.sampled_from(rows))
    layout = draw(st.sampled_from(("lattice", "jittered") if K > 1 else ("lattice",)))
    dtype = draw(st.sampled_from(dtypes))
    kind = draw(st.sampled_from(KINDS))
    L = N + 2 * K
    wet = _floats(1e-3, 3.0, dtype) | _floats(2e-6, 1e-3, dtype)
    if kind == "rest":
        level = draw(_floats(0.5, 3.0, dtype))
        # beds in [level/2, level (1 - 1e-3)]: h = H - Z is exact (Sterbenz), and so is h + Z = H
        beds = _floats(level / 2, level * (1 - 1e-3), dtype)
        Z = draw(hnp.arrays(dtype, L, elements=beds))
        h = (dtype(level) - Z).astype(dtype)
        q = np.zeros(L, dtype)
    else:
        if kind == "wet":
            depth = wet
        else:
            depth = wet | _floats(1e-12, FILM_DEPTH, dtype) | st.just(0.0)
        h = draw(hnp.arrays(dtype, L, elements=depth))
        u = draw(hnp.arrays(dtype, L, elements=st.just(0.0) | _floats(-4.0, 4.0, dtype)))
        q = (h * u).astype(dtype)
        flat = draw(st.booleans())
        Z = np.zeros(L, dtype) if flat else draw(hnp.arrays(dtype, L, elements=_floats(-1.0, 2.0, dtype)))
    rw, lw = (w.astype(dtype) for w in weights(K, layout))
    bars = tuple(draw(hnp.arrays(dtype, N, elements=_floats(-1.0, 1.0, dtype))) for _ in range(3))
    return K, layout, np.dtype(dtype), kind, (h, q, Z, rw, lw), bars


def test_the_three_implementations_agree(request):
    full = request.config.getoption("--full")
    rows = tuple(range(1, K_REF + 1)) if full else QUICK_ROWS
    k_ref = K_REF if full else QUICK_REF
    dtypes = DTYPES if full else QUICK_DTYPES
    kernel = native.available()
    if REQUIRED:
        assert kernel, "jaxsph.schemes._wb_native is missing: pip install . found no C++ compiler"
    if not kernel:
        warnings.warn("jaxsph was installed without its compiled kernel: the kernel's parts of "
                      "test_the_three_implementations_agree are left out", stacklevel=1)
    seen = set()

    @settings(derandomize=True, database=None, max_examples=EXAMPLES, deadline=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                     HealthCheck.large_base_example])
    @given(problems(rows, dtypes))
    def check(problem):
        K, layout, dtype, kind, args, bars = problem
        eps = float(np.finfo(dtype).eps)
        h = args[0]
        film = bool(np.any(h <= dtype.type(FILM_DEPTH)))
        if kind == "rest":
            assert np.all(h + args[2] == (h + args[2])[0]) and not film and not np.any(args[1])
        seen.add((K, dtype, kind, layout, film))
        scales = physical_scales(*args)[1]
        bar_scales = cotangent_scales(args, bars)

        reference, reference_bars = program("reference", k_ref, dtype)(as_reference_rows(*args, k_ref), bars)
        reference_bars = from_reference_rows(reference_bars, K, k_ref)
        parts = program("all" if kernel else "xla", K, dtype)(args, bars)
        xla, hand, hand_bars = parts[:3]
        for values in (xla, hand, reference):
            assert all(v.dtype == dtype for v in values)

        # (a) forward values
        assert_forward_close(xla, reference, scales, eps, f"XLA code at {K} rows vs {k_ref} rows")
        assert_forward_close(hand, xla, scales, eps, "with_adjoint(XLA) forward vs XLA code")
        # (b) reverse pass
        assert_cotangents_close(hand_bars, reference_bars, bar_scales, eps, "with_adjoint(XLA) vs jax.vjp(XLA)")
        # (c) lake at rest
        if kind == "rest":
            for name, values in (("XLA code", xla), ("with_adjoint(XLA)", hand)):
                assert np.all(np.asarray(values[0]) == 0) and np.all(np.asarray(values[1]) == 0), name
        if not kernel:
            return
        own, through_hand, through_hand_bars = parts[3:]
        # (a) the kernel itself where it runs (no films), _kernel_forward everywhere
        if not film:
            assert_forward_close(own, xla, scales, eps, "kernel vs XLA code")
        assert_forward_close(through_hand, xla, scales, eps, "with_adjoint(_kernel_forward) forward vs XLA code")
        # (b)
        assert_cotangents_close(through_hand_bars, reference_bars, bar_scales, eps, "with_adjoint(kernel) vs jax.vjp(XLA)")
        # (c)
        if kind == "rest":
            for name, values in (("kernel", own), ("with_adjoint(_kernel_forward)", through_hand)):
                assert np.all(np.asarray(values[0]) == 0) and np.all(np.asarray(values[1]) == 0), name

    for K in rows:  # every shape and dtype at least once
        for dtype in dtypes:
            check = example(explicit_problem(K, dtype))(check)
    check()
    # every kind of state was drawn (derandomized: the same examples every run)
    assert {kind for _, _, kind, _, _ in seen} == set(KINDS)
    assert {layout for *_, layout, _ in seen} == {"lattice", "jittered"}
    assert {film for *_, film in seen} == {True, False}
