"""JAX's persistent compilation cache in a per-user folder, for programs that want it.

Importing jaxsph turns nothing on: the library keeps no global state and writes no environment.
The command line calls :func:`use_compilation_cache` in its ``main`` (so a repeated identical
``jaxsph run`` loads its compiled programs instead of compiling them again); a program of your own
can call it too (``jaxsph.use_compilation_cache()``).

The folder (:func:`cache_dir`): ``$JAXSPH_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/jaxsph``,
else ``~/.cache/jaxsph``; ``JAXSPH_CACHE_DIR=off`` disables the cache. JAX keys each entry by the
program, the compiler options, the JAX/jaxlib versions and the machine, so one folder serves every
version; clearing it (``rm -rf ~/.cache/jaxsph``) is always safe. A folder that cannot be created
or written costs one warning line on stderr, and the run goes on without the cache.

The same folder keeps the text of ``jaxsph list`` (:func:`stored_text`), so that the listing is
printed without importing JAX; this module imports JAX only inside :func:`use_compilation_cache`.
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from pathlib import Path
from typing import Callable

#: the environment variable naming the folder (``off``: no cache)
ENV = "JAXSPH_CACHE_DIR"


def cache_dir(environ=None) -> Path | None:
    """The per-user cache folder this process would use (``None``: disabled by
    ``JAXSPH_CACHE_DIR=off``). ``environ``: a mapping read instead of ``os.environ``."""
    env = os.environ if environ is None else environ
    value = env.get(ENV, "").strip()
    if value.lower() == "off":
        return None
    if value:
        return Path(value).expanduser()
    xdg = env.get("XDG_CACHE_HOME", "").strip()
    if xdg and os.path.isabs(xdg):  # the XDG specification ignores a relative path
        return Path(xdg) / "jaxsph"
    return Path.home() / ".cache" / "jaxsph"


def writable_folder(path) -> Path:
    """``path`` created if missing and checked writable (a file made and removed in it);
    raises ``OSError`` if it cannot be."""
    folder = Path(path).expanduser()
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=folder, prefix=".write-test-"):
        pass
    return folder


def _warn(message: str) -> None:
    print(f"jaxsph: warning: {message}", file=sys.stderr, flush=True)


def use_compilation_cache(path=None) -> Path | None:
    """Turn on JAX's persistent compilation cache in folder ``path`` (default :func:`cache_dir`)
    for this process, for every program however short its compile (XLA's default is programs
    that compile for at least 1 s). Returns the folder, or ``None`` where the cache stays off:
    ``JAXSPH_CACHE_DIR=off`` (with ``path=None``), or a folder that cannot be created or written
    (one warning line on stderr; nothing is raised).

    This changes JAX's global settings ``jax_compilation_cache_dir`` and
    ``jax_persistent_cache_min_compile_time_secs``; JAX opens the folder at the first compile
    after the call. (``jax_persistent_cache_min_entry_size_bytes`` is left at its default 0:
    every entry is written.)"""
    if path is None:
        path = cache_dir()
        if path is None:
            return None
    try:
        folder = writable_folder(path)
    except OSError as err:
        reason = err.strerror or str(err)
        _warn(f"compilation cache off: cannot write the folder {str(path)!r} ({reason}); "
              f"set {ENV} to another folder, or to off")
        return None
    import jax  # here, not at module level: see the module docstring

    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return folder


def _fingerprint() -> str:
    """This Python (its version and environment), the package's folder, and the name, size and
    modification time of every file in it (its modules and the compiled kernel): what a text
    built from jaxsph's registries depends on."""
    package = Path(__file__).resolve().parent
    digest = hashlib.sha256(f"{sys.version} {sys.prefix} {package}".encode())
    for folder, dirs, files in sorted(os.walk(package)):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for name in sorted(files):
            if name.endswith((".py", ".so", ".pyd")):
                path = os.path.join(folder, name)
                stat = os.stat(path)
                digest.update(f"{os.path.relpath(path, package)} {stat.st_size} {stat.st_mtime_ns}\n".encode())
    return digest.hexdigest()[:20]


def stored_text(name: str, build: Callable[[], str]) -> str:
    """``build()``, kept in the cache folder as ``NAME-FINGERPRINT.txt`` (:func:`_fingerprint`:
    any edit or reinstall of the package makes a new one, and removes the old): later calls read
    it back instead of building it. With ``JAXSPH_CACHE_DIR=off``, or where the folder cannot be
    written, every call builds it."""
    folder = cache_dir()
    if folder is None:
        return build()
    file = folder / f"{name}-{_fingerprint()}.txt"
    try:
        return file.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        pass
    text = build()
    try:
        writable_folder(folder)
        for old in folder.glob(f"{name}-*.txt"):
            old.unlink(missing_ok=True)
        partial = folder / f".{file.name}.{os.getpid()}"
        partial.write_text(text, encoding="utf-8")
        os.replace(partial, file)
    except OSError:
        pass  # the text is returned all the same
    return text


__all__ = ["ENV", "cache_dir", "stored_text", "use_compilation_cache", "writable_folder"]
