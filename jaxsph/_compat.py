"""The private JAX APIs jaxsph relies on, in one place.

Each is a thin function here, so that nothing else in jaxsph imports from ``jax._src``, and
``tests/test_compat.py`` fails loudly (naming the API) when a JAX release moves or changes one:

* :func:`trace_state_clean`: whether no JAX transformation is tracing. ``jax.jit`` accepts
  compiler options only on an outermost call (:mod:`jaxsph._compile` needs to know which call
  is outermost); JAX has no public query for it.
* :func:`backends_started`: whether JAX has started a backend, after which the size of XLA's CPU
  thread pool and the number of CPU devices are fixed (the command line checks this before it
  applies ``--threads``); JAX has no public query for it either.
"""

from __future__ import annotations

from jax._src import xla_bridge as _xla_bridge
from jax._src.core import trace_state_clean as _trace_state_clean


def trace_state_clean() -> bool:
    """``True`` outside every JAX trace (``jit``, ``grad``, ``vmap``, ...)."""
    return bool(_trace_state_clean())


def backends_started() -> bool:
    """Whether JAX has initialised a backend in this process."""
    return bool(_xla_bridge.backends_are_initialized())
