"""The ``wb`` scheme's forward tendency as one compiled loop on the CPU (an XLA FFI handler).

XLA's CPU backend runs ``wb``'s pair computation as a dozen loops, each storing an array the next
one reads (:mod:`jaxsph._stored` says why storing is the best XLA allows). The C++ kernel in
``jaxsph/schemes/wb_tendency.cc`` computes the same formulas (:func:`jaxsph.schemes.wb._wb_sums`
without shoreline pairs: first order, HLL) tile by tile, so that each input is read once and each
output written once. It is called with :func:`jax.ffi.ffi_call`, so it runs inside the compiled
rollout like any other operation: ``jit``, ``lax.scan``, ``vmap`` (all members in one call) and
sharding over host devices all apply. Its constants (gravity, :data:`~jaxsph.schemes._pairs.DRY_DEPTH`)
come from Python as attributes of the call.

Where it runs is decided in one place, :func:`kernel_path`: for a scheme that allows it
(:attr:`~jaxsph.schemes.Scheme.native`, i.e. ``wb``), at first order with HLL, in float32 or
float64, with at most :data:`MAX_OFFSETS` stencil rows, where the package was built with a C++
compiler and the build is not stale (:func:`available`, below). Within such a run, a step where
some particle is a shoreline film (``h <= FILM_DEPTH``) runs XLA's shoreline code (a ``lax.cond``
per step), and a platform other than the CPU runs XLA's code (``lax.platform_dependent``).
Derivatives are the hand-written reverse pass of :mod:`jaxsph.schemes.wb_adjoint`, which
recomputes everything from the step's inputs, so gradients do not depend on the path.

Values agree with the XLA code to a few ``eps`` of the tendency's scale (XLA contracts some
multiply-adds into fused ones; the kernel rounds every operation as written). The lake at rest is
exact in both, since equal free surfaces give exactly zero pair terms whatever the rounding, and
mass is conserved to round-off, since each pair's mass flux enters its two particles with opposite
weights (``tests/schemes/test_wb_kernel.py``; dam-stoker in ``tests/schemes/test_conservation.py``
runs through the kernel).

A stale build is not run: ``setup.py`` bakes the SHA-256 of the ``wb_tendency.cc`` it compiled into
the kernel (:func:`built_sha256`), and where the package's own ``wb_tendency.cc`` (:data:`SOURCE`,
beside this module: a checkout or an editable install) exists and hashes otherwise
(:func:`source_sha256`), the source was edited after the build (or the kernel predates the hash):
``wb`` runs its XLA code, :func:`available` is false, :func:`kernel_path` says so, and one
:class:`~jaxsph.JaxsphWarning` per process names the fix (reinstall: ``pip install -e .`` or
``pip install .``). Where no source is beside this module (an installed package that ships none),
the build is trusted. The check runs where the kernel is first needed, not on import.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import importlib.machinery
import importlib.util
import os
import sys
import warnings

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import JaxsphWarning
from ._pairs import DRY_DEPTH
from .fluxes import get_flux, hll

#: the FFI targets registered with XLA, by dtype
_TARGETS = {np.dtype(np.float64): "jaxsph_wb_tendency_f64", np.dtype(np.float32): "jaxsph_wb_tendency_f32"}
#: stencil rows the kernel's tiles hold (kMaxOffsets in the C++ source)
MAX_OFFSETS = 8
#: forward runs on the kernel use every core from this many particles on
#: (:func:`jaxsph.stepping.threads.scheme_threads_from`): the kernel splits its tiles over XLA's
#: threads from 8 tiles (3 585 particles) on; measured: ``docs/lab-notes.md``
THREADS_FROM = 10_000
#: the kernel's C++ source as the package holds it, beside this module (absent from an installed
#: package that ships no source): the kernel must have been built from this file
SOURCE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "wb_tendency.cc")
#: the symbol of the built kernel that returns the SHA-256 of the source it was built from
_HASH_SYMBOL = "jaxsph_wb_source_sha256"


def _library_path() -> str | None:
    """The built kernel: beside this module (an installed or editable package), else in a
    ``jaxsph/schemes`` folder of another entry of ``sys.path``. The second case is a test run from a
    checkout, where ``python -m pytest`` imports ``jaxsph`` from the source tree, which holds no
    build (nor does its ``jaxsph.egg-info`` list one), while ``pip install .`` put the kernel
    into site-packages."""
    spec = importlib.util.find_spec("jaxsph.schemes._wb_native")
    if spec is not None and spec.origin is not None:
        return spec.origin
    suffixes = importlib.machinery.EXTENSION_SUFFIXES
    for entry in sys.path:
        for suffix in suffixes:
            path = os.path.join(entry or os.curdir, "jaxsph", "schemes", "_wb_native" + suffix)
            if os.path.isfile(path):
                return path
    return None


def source_sha256(path: str | None = None) -> str | None:
    """The SHA-256 (hex) of the bytes of the kernel's source ``path`` (default :data:`SOURCE`), as
    ``setup.py`` hashes it for the build; ``None`` where there is no such file."""
    try:
        with open(SOURCE if path is None else path, "rb") as file:
            return hashlib.sha256(file.read()).hexdigest()
    except FileNotFoundError:
        return None


def built_sha256(library: ctypes.CDLL) -> str | None:
    """The SHA-256 of the source the loaded kernel ``library`` was built from (baked in by
    ``setup.py``); ``None`` for a build without it (one older than the check, or built by hand)."""
    try:
        function = getattr(library, _HASH_SYMBOL)
    except AttributeError:
        return None
    function.restype, function.argtypes = ctypes.c_char_p, []
    value = function()
    return value.decode("ascii") if value else None


def stale_message(path: str, built: str | None, source: str | None) -> str | None:
    """The warning for a kernel at ``path`` built from the source of hash ``built`` where the
    package's source hashes ``source`` (``None``: no source, the build is trusted); ``None``
    where the kernel is not stale."""
    if source is None or built == source:
        return None
    what = ("carries no hash of its source (built before jaxsph checked)" if built is None
            else f"was built from another {os.path.basename(SOURCE)} (sha256 {built[:12]}, the "
                 f"source now is {source[:12]})")
    return (f"jaxsph: the compiled wb kernel {path} {what}: it is stale, so wb runs its XLA code "
            "instead. Rebuild it by reinstalling jaxsph: pip install -e . (editable) or pip install .")


class _Loaded(NamedTuple):
    """The kernel's library, or ``None`` and the reason (a :func:`kernel_path` reason's tail)."""

    library: ctypes.CDLL | None
    reason: str | None


@functools.cache
def _load() -> _Loaded:
    """Load the kernel once per process, and check that it was built from :data:`SOURCE`
    (:func:`stale_message`): a stale or broken build gives ``None`` and warns once."""
    path = _library_path()
    if path is None:
        return _Loaded(None, "the compiled kernel was not built: no C++ compiler at install")
    try:
        library = ctypes.CDLL(path)
    except OSError as error:  # a broken build: XLA's code runs, and says why once
        warnings.warn(f"jaxsph: the compiled wb kernel {path} does not load ({error}); wb runs its "
                      "XLA code", RuntimeWarning, stacklevel=3)
        return _Loaded(None, "the compiled kernel does not load")
    message = stale_message(path, built_sha256(library), source_sha256())
    if message is not None:
        warnings.warn(message, JaxsphWarning, stacklevel=3)
        return _Loaded(None, "the compiled kernel is stale: reinstall jaxsph (pip install -e . or pip install .)")
    return _Loaded(library, None)


def _library() -> ctypes.CDLL | None:
    """The loaded kernel, ``None`` where it is missing, broken or stale (:func:`_load`)."""
    return _load().library


def available() -> bool:
    """Whether the compiled kernel can run: it was built when jaxsph was installed (a C++ compiler
    was found), it loads, and it was built from the package's ``wb_tendency.cc`` where the package
    holds that file (else it is stale: one :class:`~jaxsph.JaxsphWarning`, see the module
    docstring). Loads the library (not JAX's backend)."""
    return _library() is not None


def unavailable_reason() -> str | None:
    """Why the compiled kernel cannot run (not built, does not load, stale), in a few words;
    ``None`` where it can (:func:`available`)."""
    return _load().reason


class KernelPath(NamedTuple):
    """Whether ``wb``'s forward tendency runs the compiled kernel (``compiled``), and why
    (``reason``, one line for the run's summary)."""

    compiled: bool
    reason: str


def kernel_path(scheme, order=1, flux="hll", dtypes=(), offsets=None) -> KernelPath:
    """The one decision of where the forward tendency runs (see the module docstring).

    ``scheme``: a :class:`~jaxsph.schemes.Scheme` (its ``native`` says whether it may use the
    kernel; its name goes into the reason) or that flag itself; ``flux``: a name or a function of
    :mod:`jaxsph.schemes.fluxes`; ``dtypes`` (of the kernel's inputs) and ``offsets`` (the stencil
    rows), where known (empty or ``None``: not known yet, taken as fitting)."""
    allowed = getattr(scheme, "native", scheme)
    flux = get_flux(flux) if isinstance(flux, str) else flux
    if not allowed:
        name = getattr(scheme, "name", None)
        return KernelPath(False, "XLA code" + (f" (scheme {name})" if name else ""))
    if order != 1:
        return KernelPath(False, "XLA code (the compiled kernel is first order only)")
    if flux is not hll:
        return KernelPath(False, "XLA code (the compiled kernel computes the HLL flux only)")
    dtypes = {np.dtype(d) for d in dtypes}
    if len(dtypes) > 1:
        return KernelPath(False, "XLA code (inputs of mixed dtypes)")
    if dtypes and not dtypes <= set(_TARGETS):
        return KernelPath(False, f"XLA code (the compiled kernel has no {dtypes.pop()} version)")
    if offsets is not None and not 1 <= offsets <= MAX_OFFSETS:
        return KernelPath(False, f"XLA code ({offsets} stencil rows; the compiled kernel holds "
                                 f"at most {MAX_OFFSETS})")
    if not available():
        return KernelPath(False, f"XLA code ({unavailable_reason()})")
    return KernelPath(True, "compiled kernel (XLA code on steps with shoreline films)")


@functools.cache
def _registered() -> bool:
    """Register the kernel's FFI targets with XLA, once, on first use (not on import); a
    ``RuntimeError`` naming the reason where the kernel cannot run (:func:`unavailable_reason`)."""
    library = _library()
    if library is None:
        raise RuntimeError(f"jaxsph: the compiled wb kernel cannot run: {unavailable_reason()}")
    for target in _TARGETS.values():
        jax.ffi.register_ffi_target(target, jax.ffi.pycapsule(getattr(library, target)), platform="cpu")
    return True


def wb_tendency(h, q, Z, right_weighted, left_weighted, g, fallback):
    """``(dh, dq, rate)`` of ``wb`` without shoreline pairs over the extended arrays: the
    kernel on the CPU, ``fallback(h, q, Z, right_weighted, left_weighted)`` on other platforms.
    Under ``vmap`` the members go to the kernel in one call (:func:`_batched_call`)."""
    _registered()
    kernel = _kernel(float(g), float(DRY_DEPTH))
    return jax.lax.platform_dependent(h, q, Z, right_weighted, left_weighted, cpu=kernel,
                                      default=lambda *a: tuple(fallback(*a)))


def _call(g: float, dry: float, members: int | None, h, q, Z, right_weighted, left_weighted):
    """The FFI call; ``members``: the size of the leading member axis of the batched arguments
    (``None``: one member). An argument without that axis is shared by every member."""
    n = right_weighted.shape[-1] - right_weighted.shape[-2]
    out = jax.ShapeDtypeStruct((n,) if members is None else (members, n), h.dtype)
    # an outer vmap over an already batched call (nested vmaps): one call per outer member
    call = jax.ffi.ffi_call(_TARGETS[np.dtype(h.dtype)], (out, out, out), vmap_method="sequential")
    return tuple(call(h, q, Z, right_weighted, left_weighted, g=np.float64(g), dry=np.float64(dry)))


@functools.cache
def _kernel(g: float, dry: float):
    """The kernel for gravity ``g`` and dry depth ``dry``, with its batching rule (cached, so that
    equal programs trace equal functions)."""

    @jax.custom_batching.custom_vmap
    def kernel(h, q, Z, right_weighted, left_weighted):
        return _call(g, dry, None, h, q, Z, right_weighted, left_weighted)

    @kernel.def_vmap
    def _batched_call(axis_size, in_batched, h, q, Z, right_weighted, left_weighted):
        """All members in one call: the kernel shares its (member, tile) items out over XLA's
        threads, where JAX's sequential rule would loop over members with a copy of each.
        Batched arguments come with the member axis first; the kernel reads an argument without
        it as shared by every member, except that both weight arrays must have it or neither."""
        if in_batched[3] != in_batched[4]:  # one weight array per member, the other shared
            shape = (axis_size,) + right_weighted.shape[-2:]
            right_weighted, left_weighted = (jnp.broadcast_to(w, shape) for w in (right_weighted, left_weighted))
        return _call(g, dry, axis_size, h, q, Z, right_weighted, left_weighted), (True, True, True)

    return kernel
