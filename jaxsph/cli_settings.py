"""The process settings of a command: JAX's x64 mode and persistent compilation cache
(:func:`settings`), the size of XLA's CPU thread pool (:func:`choose_threads`), and
:func:`command_settings`, which gives them back to a program that called :func:`jaxsph.cli.main`.

Imports inside the functions, as in :mod:`jaxsph.cli`: ``jaxsph --help`` loads this module
without JAX.
"""

from __future__ import annotations

import contextlib
import os

from ._cache import use_compilation_cache
from ._errors import JaxsphError


@contextlib.contextmanager
def command_settings():
    """Run a command, then put back ``NPROC`` and the JAX settings it changed (the dict it
    yields collects their previous values; XLA's pool keeps the size it started with)."""
    saved: dict = {}
    nproc = os.environ.get("NPROC")
    try:
        yield saved
    finally:
        if nproc is None:
            os.environ.pop("NPROC", None)
        else:
            os.environ["NPROC"] = nproc
        if saved:
            import jax

            for name, value in saved.items():
                jax.config.update(name, value)


#: the JAX settings :func:`settings` changes, restored by :func:`command_settings`
_JAX_SETTINGS = ("jax_enable_x64", "jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs")


def settings(saved: dict, use_cache: bool = True) -> None:
    """The command's JAX settings: x64 (float64 runs need it) and, with ``use_cache``, JAX's
    persistent compilation cache in the per-user folder (:func:`jaxsph.use_compilation_cache`),
    unless the program that called ``main`` chose a cache folder itself. Their previous values go
    into ``saved`` (:func:`command_settings` puts them back). The studies' worker processes take both settings
    from this process (:func:`jaxsph.studies._workers.process_pool`)."""
    import jax

    from .model import enable_x64

    for name in _JAX_SETTINGS:
        saved.setdefault(name, getattr(jax.config, name))
    enable_x64()
    if not use_cache:
        return
    if jax.config.jax_compilation_cache_dir is not None:
        return
    use_compilation_cache()


THREADS_HELP = ("threads of XLA's CPU pool: a number, or auto (default: one thread for small problems, "
                "where hand-offs between threads cost more than they save; see jaxsph.stepping.threads)")


def backends_started() -> bool:
    """:func:`jaxsph._compat.backends_started`, imported when asked (it imports JAX)."""
    from ._compat import backends_started as started

    return started()


def choose_threads(option: str, n_particles: int, blocked: bool = False, scheme=None, order=1,
                   flux="hll") -> None:
    """Size XLA's CPU thread pool for this command's process: ``NPROC``, which XLA reads when its
    CPU backend starts (nothing else in jaxsph writes the environment, and
    :func:`command_settings` puts it back). ``auto`` is
    :func:`jaxsph.stepping.threads.threads_for` (``blocked``: the run's model is evaluated in blocks;
    ``scheme``: its ``threads_from`` at this ``order`` with this ``flux``). Where a backend already
    runs (``main`` called from a program that uses JAX) the pool is fixed: ``auto`` leaves it, and
    an explicit count that differs from it is refused."""
    from .stepping.threads import check_threads, scheme_threads_from, threads_for

    if option == "auto":
        if backends_started():
            return
        count = threads_for(max(int(n_particles), 1), blocked=blocked,
                            threads_from=None if scheme is None else scheme_threads_from(scheme, order, flux))
    else:
        count = check_threads(option)
        if backends_started():
            if os.environ.get("NPROC") != str(count):
                raise JaxsphError(f"--threads {count}: JAX's CPU backend already runs with the thread "
                                  "pool it started with; set NPROC before the program starts JAX")
            return
    os.environ["NPROC"] = str(count)
