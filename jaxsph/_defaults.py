"""The defaults of the command line's options, in a module that imports nothing.

The modules that own these values (:mod:`jaxsph.api`, :mod:`jaxsph.schemes`,
:mod:`jaxsph.schemes.fluxes`, :mod:`jaxsph.space.kernels`, :mod:`jaxsph.space.reconstruction`)
import them from here, so that ``jaxsph --help`` can build its parser without importing JAX and
every default still has one source. (``DEFAULT_INTEGRATOR`` stays in
:mod:`jaxsph.stepping.integrators`: the command line resolves it after the parse.)
"""

DEFAULT_PARTICLES = 200  # interior particles N
DEFAULT_RATIO = 1.3  # kernel width l / dx
DEFAULT_CFL = 0.9
DEFAULT_SCHEME = "wb"
DEFAULT_FLUX = "hll"
DEFAULT_KERNEL = "wendland-c2"
DEFAULT_LIMITER = "minmod"

__all__ = ["DEFAULT_CFL", "DEFAULT_FLUX", "DEFAULT_KERNEL", "DEFAULT_LIMITER", "DEFAULT_PARTICLES",
           "DEFAULT_RATIO", "DEFAULT_SCHEME"]
