"""How jaxsph compiles its own programs: ``jax.jit`` with XLA options chosen for the step.

:data:`COMPILER_OPTIONS` asks XLA's CPU backend for 512-bit vectors where it would otherwise
pick 256-bit ones (``xla_cpu_prefer_vector_width``; a preference, so a CPU without AVX-512 keeps
its own width, and other backends ignore the CPU option). Where the CPU has AVX-512 it makes the
first-order step faster in every scheme (measured: ``docs/lab-notes.md``); the numbers are the
same up to the fused multiply-adds XLA forms either way, and every exactness test runs through
these programs.

The options are a property of a compiled program, not a global setting: they apply to the
programs jaxsph compiles (:func:`jit`) and change nothing else in the process. JAX accepts
compile options only on an outermost ``jit``; called while any JAX transformation is tracing
(inside another ``jit``, ``grad``, ``vmap``; also with concrete arguments, as a jitted closure
over a traced value is), a function made by :func:`jit` traces inline without them, as a plain
``jax.jit`` function would. Whether a trace is active is :func:`jaxsph._compat.trace_state_clean`
(a private JAX function; ``tests/test_compat.py`` checks it). A program of
your own that calls jaxsph inside its own ``jax.jit`` gets them with
``jax.jit(f, compiler_options=jaxsph.COMPILER_OPTIONS)``.
"""

from __future__ import annotations

import functools

import jax

from ._compat import trace_state_clean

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
    return call
