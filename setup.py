"""Build of jaxsph's one compiled kernel (jaxsph/native_src/wb_tendency.cc, :mod:`jaxsph.native`).

Everything else is in pyproject.toml. The kernel is an XLA FFI handler; its headers come with
jaxlib (a build requirement). ``optional=True``: where no C++ compiler is found the package
installs without it and ``wb`` runs its XLA code (``jaxsph.native.available()`` says which).
"""

import os

from setuptools import Extension, setup


def jaxlib_include() -> str:
    import jaxlib

    return os.path.join(os.path.dirname(jaxlib.__file__), "include")


# -march=native: the kernel is built for the machine that installs it (a source install); no
# -ffast-math: every operation is rounded as written, as jaxsph's exactness arguments assume
FLAGS = ["-std=c++17", "-O3", "-march=native", "-mprefer-vector-width=512", "-fno-math-errno",
         "-ffp-contract=off", "-Wno-attributes", "-Wno-return-type"]

setup(ext_modules=[Extension("jaxsph._wb_native", ["jaxsph/native_src/wb_tendency.cc"],
                             include_dirs=[jaxlib_include()], extra_compile_args=FLAGS,
                             language="c++", optional=True)])
