"""How jaxsph compiles its own programs: ``jax.jit`` with XLA options chosen for the step.

:data:`COMPILER_OPTIONS` asks XLA's CPU backend for 512-bit vectors where it would otherwise
pick 256-bit ones (``xla_cpu_prefer_vector_width``; a preference, so a CPU without AVX-512 keeps
its own width, and other backends ignore the CPU option). On the 2-core development machine
(AMD EPYC with AVX-512, jax 0.10.2, one thread, float64, dam-stoker, N = 1e4, 9 alternated runs
in one process, 2026-12-21) it made the first-order step 12-40 % faster in every scheme: ``wb``
64.6 -> 77.7 M updates/s, ``fv`` 73.4 -> 98.8, ``hydrostatic`` 36.6 -> 51.5, ``naive``
75.8 -> 85.4, ``hydrodynamic`` 6.0 -> 8.5 (medians); at N = 1e6, where the step waits for
memory, it changed nothing. The numbers are the same bit for bit up to the fused
multiply-adds XLA forms either way, and every exactness test runs through these programs.

The options are a property of a compiled program, not a global setting: they apply to the
programs jaxsph compiles (:func:`jit`) and change nothing else in the process. JAX accepts
compile options only on an outermost ``jit``; called while any JAX transformation is tracing
(inside another ``jit``, ``grad``, ``vmap``; also with concrete arguments, as a jitted closure
over a traced value is), a function made by :func:`jit` traces inline without them, as a plain
``jax.jit`` function would. Whether a trace is active is JAX's ``trace_state_clean`` (a private
function of the pinned jax 0.10.2; ``tests/test_minmax.py`` checks the cases). A program of
your own that calls jaxsph inside its own ``jax.jit`` gets them with
``jax.jit(f, compiler_options=jaxsph.COMPILER_OPTIONS)``.
"""

from __future__ import annotations

import functools

import jax
from jax._src.core import trace_state_clean

#: XLA options of every program jaxsph compiles (see the module docstring)
COMPILER_OPTIONS = {"xla_cpu_prefer_vector_width": 512}


def jit(fun=None, **kwargs):
    """``jax.jit`` with :data:`COMPILER_OPTIONS` where called outside any trace, plain
    ``jax.jit`` inside one (see the module docstring); usable as ``@jit``,
    ``@jit(static_argnames=...)`` or ``partial(jit, ...)``."""
    if fun is None:
        return lambda f: jit(f, **kwargs)
    outermost = jax.jit(fun, compiler_options=dict(COMPILER_OPTIONS), **kwargs)
    nested = jax.jit(fun, **kwargs)

    @functools.wraps(fun)
    def call(*args, **kw):  # a traced argument implies an active trace, so this check covers it
        return (outermost if trace_state_clean() else nested)(*args, **kw)

    call.lower = outermost.lower
    call._cache_size = lambda: outermost._cache_size() + nested._cache_size()
    return call
