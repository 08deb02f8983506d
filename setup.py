"""Build of jaxsph's one compiled kernel (jaxsph/schemes/wb_tendency.cc, :mod:`jaxsph.schemes.wb_kernel`).

Everything else is in pyproject.toml. The kernel is an XLA FFI handler; its headers come with
jaxlib, a build requirement. ``optional=True``: where no C++ compiler is found (or jaxlib's
headers are not there), the package installs without it and ``wb`` runs its XLA code
(``jaxsph.schemes.wb_kernel.available()`` says which).

The build bakes the SHA-256 of the source it compiles into the kernel (the macro
``JAXSPH_WB_SOURCE_SHA256``, read back as ``jaxsph_wb_source_sha256()``): where a checkout's
``wb_tendency.cc`` no longer matches the kernel that was built from it (edited, not reinstalled),
``jaxsph.schemes.wb_kernel`` runs the XLA code and warns once, instead of running the stale kernel.
"""

import hashlib
import os
import platform

from setuptools import Extension, setup


def jaxlib_include() -> str | None:
    try:
        import jaxlib
    except ImportError:  # e.g. --no-build-isolation without jaxlib: no kernel, the XLA code runs
        return None
    path = os.path.join(os.path.dirname(jaxlib.__file__), "include")
    return path if os.path.isfile(os.path.join(path, "xla", "ffi", "api", "ffi.h")) else None


# -march=native: the kernel is built for the machine that installs it (a source install); no
# -ffast-math and no contracted multiply-adds: every operation is rounded as written
FLAGS = ["-std=c++17", "-O3", "-march=native", "-fno-math-errno", "-ffp-contract=off",
         "-Wno-attributes", "-Wno-return-type"]
if platform.machine().lower() in ("x86_64", "amd64"):
    FLAGS.append("-mprefer-vector-width=512")  # AVX-512 where the CPU has it (gcc's default is 256)

SOURCE = "jaxsph/schemes/wb_tendency.cc"


def source_sha256(path: str = SOURCE) -> str:
    """The SHA-256 (hex) of the file's bytes, taken as ``jaxsph.schemes.wb_kernel.source_sha256``
    takes it (the two must agree: a mismatch marks the kernel stale)."""
    with open(os.path.join(os.path.dirname(os.path.abspath(__file__)), path), "rb") as file:
        return hashlib.sha256(file.read()).hexdigest()


include = jaxlib_include()
kernels = [] if include is None else [
    Extension("jaxsph.schemes._wb_native", [SOURCE], include_dirs=[include],
              define_macros=[("JAXSPH_WB_SOURCE_SHA256", f'"{source_sha256()}"')],
              extra_compile_args=FLAGS, language="c++", optional=True)]
setup(ext_modules=kernels)
