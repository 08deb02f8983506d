"""Worker processes for studies that run their cases side by side.

Compiling, which dominates a study's time, is single-threaded, so two processes on two cores
nearly halve it. :func:`process_pool` starts them with ``spawn`` (a fork of a process that runs
XLA is not safe) and gives each the settings of the process that starts it: JAX's x64 mode and
its persistent compilation cache folder (a spawned interpreter starts with JAX's defaults).
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing

import jax


def _adopt(x64: bool, cache_dir, min_compile_time) -> None:
    """A worker's initializer: the parent's x64 mode and compilation cache folder."""
    jax.config.update("jax_enable_x64", x64)
    if cache_dir:
        jax.config.update("jax_compilation_cache_dir", cache_dir)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", min_compile_time)


def process_pool(workers: int) -> concurrent.futures.ProcessPoolExecutor:
    """``workers`` spawned processes with this process's x64 mode and compilation cache."""
    settings = (bool(jax.config.jax_enable_x64), jax.config.jax_compilation_cache_dir,
                jax.config.jax_persistent_cache_min_compile_time_secs)
    return concurrent.futures.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                                  initializer=_adopt, initargs=settings)
