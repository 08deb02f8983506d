"""The ``wb`` scheme's forward tendency as one compiled loop on the CPU (issue 11).

XLA's CPU backend runs ``wb``'s pair computation as a dozen loops, each storing an array the next
one reads (:mod:`jaxsph._stored` says why storing is the best XLA allows), and lowers its selects
and divisions to vector code that is no faster than the loop's memory traffic. The C++ kernel in
``jaxsph/native_src/wb_tendency.cc`` computes the same formulas (:func:`jaxsph.schemes._wb_sums`
without shoreline pairs: first order, HLL) tile by tile, so that each input is read once and
each output written once. It is an XLA FFI handler called with :func:`jax.ffi.ffi_call`, so it
runs inside the compiled rollout like any other operation: ``jit``, ``lax.scan``, ``vmap``
(all members in one call, :func:`_kernel`) and sharding over host devices all apply.

Where it is used: :func:`jaxsph.wb_adjoint.wb_tendency` (the ``wb`` scheme at first order with
HLL, the default), on the CPU, in float32 and float64, where no particle is a shoreline film
(``h <= FILM_DEPTH``; otherwise XLA's shoreline branch runs, chosen by a ``lax.cond`` per step).
Its derivatives are the hand-written reverse mode of :mod:`jaxsph.wb_adjoint`, which recomputes
everything from the step's inputs, so gradients are unchanged. On a GPU, and where the package
was installed without a C++ compiler, the XLA code runs (:func:`available` says which);
``schemes.WB_XLA`` runs it everywhere, for comparison.

Values agree with the XLA code to a few ``eps`` of the tendency's scale (XLA contracts some
multiply-adds into fused ones; the kernel rounds every operation as written). The lake at rest is
exact in both, since equal free surfaces give exactly zero pair terms whatever the rounding
(``tests/test_native.py``), and mass is conserved to round-off, since each pair's mass flux
enters its two particles with opposite weights (dam-stoker in ``tests/test_conservation.py``
runs through the kernel).
"""

from __future__ import annotations

import ctypes
import functools
import importlib.machinery
import importlib.util
import os
import sys
import warnings

import jax
import jax.numpy as jnp
import numpy as np

#: the FFI targets registered with XLA, by dtype
_TARGETS = {np.dtype(np.float64): "jaxsph_wb_tendency_f64", np.dtype(np.float32): "jaxsph_wb_tendency_f32"}
#: stencil rows the kernel's tiles hold (kMaxOffsets in the C++ source)
MAX_OFFSETS = 8
#: forward runs of a scheme with ``Scheme.native`` use every core from this many particles on
#: (``jaxsph.threads.scheme_threads_from``): the kernel splits its tiles over XLA's threads from
#: 3 585 particles (8 tiles) on, and two threads ran ``wb`` 1.33x, 1.19x and 1.56x faster than
#: one at N = 1e4, 1e5 and 1e6 (README "The compiled wb kernel")
THREADS_FROM = 10_000


def _library_path() -> str | None:
    """The built kernel: beside this module (an installed or editable package), else in a
    ``jaxsph`` folder of another entry of ``sys.path``. The second case is a test run from a
    checkout, where ``python -m pytest`` imports ``jaxsph`` from the source tree, which holds no
    build (nor does its ``jaxsph.egg-info`` list one), while ``pip install .`` put the kernel
    into site-packages."""
    spec = importlib.util.find_spec("jaxsph._wb_native")
    if spec is not None and spec.origin is not None:
        return spec.origin
    suffixes = importlib.machinery.EXTENSION_SUFFIXES
    for entry in sys.path:
        for suffix in suffixes:
            path = os.path.join(entry or os.curdir, "jaxsph", "_wb_native" + suffix)
            if os.path.isfile(path):
                return path
    return None


@functools.cache
def _library() -> ctypes.CDLL | None:
    path = _library_path()
    if path is None:
        return None
    try:
        return ctypes.CDLL(path)
    except OSError as error:  # a broken build: XLA's code runs, and says why once
        warnings.warn(f"jaxsph: the compiled wb kernel {path} does not load ({error}); wb runs its "
                      "XLA code", RuntimeWarning, stacklevel=2)
        return None


def available() -> bool:
    """Whether the compiled kernel was built when jaxsph was installed (a C++ compiler was found).
    Loads the library (not JAX's backend: the call changes nothing :func:`jaxsph.host_threads`
    relies on)."""
    return _library() is not None


def runs(scheme, order: int = 1, flux="hll") -> bool:
    """Whether ``scheme`` (a :class:`jaxsph.schemes.Scheme`) at this spatial ``order`` with this
    ``flux`` (a name or a function of :mod:`jaxsph.fluxes`) runs its forward pass with the kernel
    on this installation (where no particle is a film, and in float32 or float64)."""
    from .fluxes import get_flux, hll

    flux = get_flux(flux) if isinstance(flux, str) else flux
    return bool(scheme.native) and order == 1 and flux is hll and available()


@functools.cache
def _registered() -> bool:
    """Register the kernel's FFI targets with XLA, once, on first use (not on import)."""
    library = _library()
    for target in _TARGETS.values():
        jax.ffi.register_ffi_target(target, jax.ffi.pycapsule(getattr(library, target)), platform="cpu")
    return True


def applies(h, q, Z, right_weighted, left_weighted) -> bool:
    """Whether the kernel can evaluate these arrays (one member's, as a trace sees them inside
    ``vmap``): built, float32 or float64 throughout, at most :data:`MAX_OFFSETS` stencil rows,
    at least one interior particle, and the shapes of the extended set."""
    arrays = (h, q, Z, right_weighted, left_weighted)
    if not available() or np.dtype(h.dtype) not in _TARGETS or any(v.dtype != h.dtype for v in arrays):
        return False
    if right_weighted.ndim != 2 or left_weighted.shape != right_weighted.shape:
        return False
    rows, pairs = right_weighted.shape
    return (1 <= rows <= MAX_OFFSETS and pairs > rows
            and all(v.shape == (pairs + rows,) for v in (h, q, Z)))


def wb_tendency(h, q, Z, right_weighted, left_weighted, g, fallback):
    """``(dh, dq, rate)`` of ``wb`` without shoreline pairs over the extended arrays: the
    kernel on the CPU, ``fallback(h, q, Z, right_weighted, left_weighted)`` on other platforms.
    Under ``vmap`` the members go to the kernel in one call (:func:`_batched_call`)."""
    _registered()
    kernel = _kernel(float(g))
    return jax.lax.platform_dependent(h, q, Z, right_weighted, left_weighted, cpu=kernel,
                                      default=lambda *a: tuple(fallback(*a)))


def _call(g: float, members: int | None, h, q, Z, right_weighted, left_weighted):
    """The FFI call; ``members``: the size of the leading member axis of the batched arguments
    (``None``: one member). An argument without that axis is shared by every member."""
    n = right_weighted.shape[-1] - right_weighted.shape[-2]
    out = jax.ShapeDtypeStruct((n,) if members is None else (members, n), h.dtype)
    # an outer vmap over an already batched call (nested vmaps): one call per outer member
    call = jax.ffi.ffi_call(_TARGETS[np.dtype(h.dtype)], (out, out, out), vmap_method="sequential")
    return tuple(call(h, q, Z, right_weighted, left_weighted, g=np.float64(g)))


@functools.cache
def _kernel(g: float):
    """The kernel for gravity ``g``, with its batching rule (cached, so that equal programs trace
    equal functions)."""

    @jax.custom_batching.custom_vmap
    def kernel(h, q, Z, right_weighted, left_weighted):
        return _call(g, None, h, q, Z, right_weighted, left_weighted)

    @kernel.def_vmap
    def _batched_call(axis_size, in_batched, h, q, Z, right_weighted, left_weighted):
        """All members in one call: the kernel shares its (member, tile) items out over XLA's
        threads, where JAX's sequential rule would loop over members with a copy of each.
        Batched arguments come with the member axis first; the kernel reads an argument without
        it as shared by every member, except that both weight arrays must have it or neither."""
        if in_batched[3] != in_batched[4]:  # one weight array per member, the other shared
            shape = (axis_size,) + right_weighted.shape[-2:]
            right_weighted, left_weighted = (jnp.broadcast_to(w, shape) for w in (right_weighted, left_weighted))
        return _call(g, axis_size, h, q, Z, right_weighted, left_weighted), (True, True, True)

    return kernel
