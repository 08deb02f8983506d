"""How many threads XLA's CPU backend should use, chosen per problem size.

XLA's CPU client runs a compiled program on one thread pool, sized when the backend starts: the
number of cores the process may use, or the value of the ``NPROC`` environment variable where that
is set. It splits large kernels over the pool and runs independent kernels side by side. For the
few-microsecond kernels of a small problem the hand-offs between threads cost more than they
save, and a one-thread pool runs the same program faster. The size cannot be changed per compiled
program, only per process, so the choice is made from the size of the problem the process is for
(measured: ``docs/lab-notes.md``).

Nothing here changes the process: :func:`threads_for` returns a count. The command line
(``jaxsph run --threads``) sets ``NPROC`` for its own process before JAX starts; a program of your
own sets ``NPROC`` in its environment before it imports JAX (``NPROC=1 python my_study.py``).
"""

from __future__ import annotations

import os

from .._errors import JaxsphError
from ..model import check_order
from ..schemes import get_scheme, wb_kernel
from ..schemes.blocks import check_block
from ..schemes.wb_kernel import kernel_path

#: forward runs of fewer interior particles than this get one thread (measured: docs/lab-notes.md)
FORWARD_ONE_THREAD_BELOW = 300_000
#: gradients (reverse mode) of fewer interior particles than this get one thread (measured: docs/lab-notes.md)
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
    run of a model evaluated in blocks, :mod:`jaxsph.schemes.blocks`): 1, since its kernels are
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
    """Whether a model of these options is evaluated in blocks
    (:func:`jaxsph.schemes.blocks.check_block`), decided without starting JAX; ``False`` for
    options that ``setup`` will refuse by name."""
    try:
        scheme = get_scheme(scheme)
        order = check_order(scheme, order, limiter).order
        return check_block(block, int(n_particles), order, scheme, flux=flux) is not None
    except (JaxsphError, ValueError, TypeError):
        return False


def scheme_threads_from(scheme, order=1, flux="hll") -> int | None:
    """A scheme's (a name or a :class:`jaxsph.schemes.Scheme`) ``threads_from``, looked up without
    starting JAX: :data:`jaxsph.schemes.wb_kernel.THREADS_FROM` where its forward pass is the
    compiled kernel at this ``order`` with this ``flux`` (:func:`jaxsph.schemes.wb_kernel.kernel_path`);
    ``None`` for a name that ``setup`` will refuse."""
    try:
        scheme = get_scheme(scheme)
        compiled = kernel_path(scheme, int(order), flux).compiled
        return wb_kernel.THREADS_FROM if compiled else scheme.threads_from
    except (JaxsphError, ValueError, TypeError):
        return None


def check_threads(count) -> int:
    """A thread count: a positive integer, or its decimal digits (a ``--threads`` value)."""
    text = str(count).strip()
    if isinstance(count, bool) or not text.isdigit() or int(text) < 1:
        raise JaxsphError(f"threads must be a positive integer or 'auto', got {count!r}")
    return int(text)
