"""jaxsph: a differentiable JAX solver for well-balancedness studies of SPH-FV schemes
for the 1D shallow-water equations with topography.

Importing jaxsph switches JAX to 64-bit floats (``jax_enable_x64``), because the lake-at-rest
and conservation checks are statements about float64 round-off. Set the environment variable
``JAXSPH_NO_X64=1`` before importing to leave JAX's setting alone; ``dtype="float32"`` selects
single precision per problem either way.
"""

import os as _os

import jax as _jax

if not _os.environ.get("JAXSPH_NO_X64"):
    _jax.config.update("jax_enable_x64", True)

from ._errors import JaxsphError  # noqa: E402
from .api import Problem, Result, check_params, check_state, run, setup, simulate  # noqa: E402
from .boundaries import Inflow, Outflow, Periodic, Transmissive, Wall  # noqa: E402
from .budget import WaterBudget, water_budget  # noqa: E402
from .effects import EFFECTS, Chezy, DarcyWeisbach, EffectFields, Manning, Rain, Term  # noqa: E402
from .fluxes import FLUXES  # noqa: E402
from .integrators import INTEGRATORS, ExplicitRK  # noqa: E402
from .kernels import KERNELS, Kernel, get_kernel  # noqa: E402
from .model import Model, Params, State, make_model  # noqa: E402
from .particles import ParticleSet, from_positions, jittered, lattice  # noqa: E402
from .scenes import SCENES, Scene, get_scene, load_scene_file  # noqa: E402
from .schemes import SCHEMES, get_scheme  # noqa: E402
from .solver import Rollout, integrate, rollout, step  # noqa: E402
from .stability import stability_study  # noqa: E402
from .weights import WEIGHTS, FiniteVolumeParticles, KernelGradients, Voronoi, get_weights  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "EFFECTS", "FLUXES", "INTEGRATORS", "KERNELS", "SCENES", "SCHEMES", "WEIGHTS",
    "Chezy", "DarcyWeisbach", "EffectFields", "ExplicitRK", "FiniteVolumeParticles", "Inflow",
    "JaxsphError", "Kernel", "KernelGradients", "Manning", "Model", "Outflow", "ParticleSet", "Params", "Periodic", "Problem", "Rain",
    "Result", "Rollout", "Scene", "State", "Term", "Transmissive", "Voronoi", "Wall", "WaterBudget",
    "check_params", "check_state", "from_positions", "get_kernel", "get_scene", "get_scheme",
    "get_weights",
    "integrate", "jittered", "lattice", "load_scene_file", "make_model", "rollout", "run",
    "setup", "simulate", "stability_study", "step", "water_budget",
]
