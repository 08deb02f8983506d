"""How many threads XLA's CPU backend uses, chosen per problem size before JAX starts.

XLA's CPU client runs a compiled program on one thread pool, sized when the backend starts: the
number of cores the process may use, or the value of the ``NPROC`` environment variable where
that is set. It splits large kernels over the pool and runs independent kernels side by side.
For the few-microsecond kernels of a small problem the hand-offs between threads cost more than
they save, and a one-thread pool ran the same program faster. The size cannot be changed per compiled program,
only per process, so the choice is made from the size of the problem the process is for.

Measured with ``benchmarks/throughput.py`` and ``benchmarks/gradients.py`` on the 2-core
development machine (wb, float64), best of several runs; two runs of the same configuration
differ by 10-40 % there:

* forward runs: one thread was faster at N = 1e4 (on two days) and at N = 1e5 on one of them
  (on the other two threads gained 1.4x at 1e5); at N = 1e6 two threads gained 1.7x on one day
  and nothing on the other;
* gradients (2 000 Euler steps): one thread was faster at N = 1 000 and 3 000 (0.19-0.31 s
  against 0.21-0.43 s at 1 000, 7 and 10 runs), two threads at N = 10 000 (2.4-2.5 s against
  3.3 s);
* forward runs of models evaluated in blocks (:mod:`jaxsph.blocks`, from N = 250 000 on): one
  thread was faster for wb, hydrostatic, fv and naive at N = 1e5 and 1e6 (wb 43.3 against 37.9
  M/s at 1e6, naive 50.1 against 22.5; 2026-12-21, ``benchmarks/throughput.py``), so a
  blocked forward run gets one;
* ``hydrodynamic`` (a Newton solve per pair: heavier kernels) was faster with two threads at
  every size measured, in two runs of ``benchmarks/throughput.py`` on 2026-12-21 (one / two
  threads, M/s: 1e4 10.7 / 12.0 and 10.5 / 12.8, 1e5 6.4 / 11.1 and 6.4 / 12.1, 1e6 in blocks
  8.6 / 10.8 and 8.2 / 10.0). A scheme says so by :attr:`jaxsph.schemes.Scheme.threads_from`
  (``hydrodynamic``: 10 000 particles), which replaces the size rule for its forward runs.

Nothing here runs on import. :func:`host_threads` sets ``NPROC`` and only works before the first
JAX array is made; the command line (``jaxsph run --threads``) and the benchmark scripts call it
with :func:`threads_for` of their problem size.
"""

from __future__ import annotations

import os

from ._errors import JaxsphError

#: forward runs of fewer interior particles than this get a one-thread pool
FORWARD_ONE_THREAD_BELOW = 300_000
#: reverse-mode gradients of fewer interior particles than this get a one-thread pool
GRADIENT_ONE_THREAD_BELOW = 5_000


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity where the platform reports one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # no affinity on this platform
        return os.cpu_count() or 1


def threads_for(n_particles: int, *, gradient: bool = False, blocked: bool = False,
                threads_from: int | None = None) -> int:
    """The thread count for a process that runs problems of ``n_particles`` interior particles:
    1 below :data:`FORWARD_ONE_THREAD_BELOW` (``gradient=True``: below
    :data:`GRADIENT_ONE_THREAD_BELOW`), else every available core. ``blocked=True`` (a forward
    run of a model evaluated in blocks, :mod:`jaxsph.blocks`): 1, since its kernels are
    block-sized; see :func:`blocked_forward`. ``threads_from`` (a scheme's
    :attr:`~jaxsph.schemes.Scheme.threads_from`, see :func:`scheme_threads_from`): for forward
    runs, every core from that many particles on and 1 below, blocked or not."""
    n_particles = int(n_particles)
    if n_particles < 1:
        raise JaxsphError(f"threads_for needs a positive particle count, got {n_particles}")
    if threads_from is not None:
        if isinstance(threads_from, bool) or not isinstance(threads_from, int) or threads_from < 1:
            raise JaxsphError(f"threads_from must be a positive number of particles or None, got {threads_from!r}")
        if not gradient:
            return 1 if n_particles < threads_from else available_cores()
    if blocked and not gradient:
        return 1
    below = GRADIENT_ONE_THREAD_BELOW if gradient else FORWARD_ONE_THREAD_BELOW
    return 1 if n_particles < below else available_cores()


def blocked_forward(n_particles: int, scheme="wb", order=1, limiter="minmod", block="auto",
                    flux="hll") -> bool:
    """Whether a model of these options is evaluated in blocks (:func:`jaxsph.blocks.check_block`),
    decided without starting JAX; ``False`` for options that ``setup`` will refuse by name."""
    from .blocks import check_block
    from .model import check_order
    from .schemes import get_scheme

    try:
        scheme = get_scheme(scheme)
        order = check_order(scheme, order, limiter).order
        return check_block(block, int(n_particles), order, scheme, flux=flux) is not None
    except (JaxsphError, ValueError, TypeError):
        return False


def scheme_threads_from(scheme, order=1, flux="hll") -> int | None:
    """A scheme's (a name or a :class:`jaxsph.schemes.Scheme`) ``threads_from``, looked up without
    starting JAX: :data:`jaxsph.native.THREADS_FROM` where its forward pass is the compiled
    kernel at this ``order`` with this ``flux`` (:func:`jaxsph.native.runs`); ``None`` for a name
    that ``setup`` will refuse."""
    from . import native
    from .schemes import get_scheme

    try:
        scheme = get_scheme(scheme)
        return native.THREADS_FROM if native.runs(scheme, int(order), flux) else scheme.threads_from
    except (JaxsphError, ValueError, TypeError):
        return None


def check_threads(count) -> int:
    """A thread count: a positive integer, or its decimal digits (a ``--threads`` value)."""
    text = str(count).strip()
    if isinstance(count, bool) or not text.isdigit() or int(text) < 1:
        raise JaxsphError(f"threads must be a positive integer or 'auto', got {count!r}")
    return int(text)


def backend_started() -> bool:
    """Whether JAX has started a backend (after which the pool size is fixed)."""
    from jax._src import xla_bridge

    return xla_bridge.backends_are_initialized()


def host_threads(count: int) -> None:
    """Give XLA's CPU backend a pool of ``count`` threads (sets ``NPROC``).

    Only possible before JAX starts its CPU backend (before the first array is made). Raises if
    the backend is already running and ``NPROC`` does not say ``count``: the pool it runs with
    cannot be changed from inside the process."""
    count = check_threads(count)
    if backend_started():
        if os.environ.get("NPROC") != str(count):
            raise JaxsphError(f"JAX's CPU backend is already running, with the thread pool it started "
                              f"with; call host_threads({count}) before any JAX array is made, or set "
                              f"NPROC={count} in the environment")
        return
    os.environ["NPROC"] = str(count)
