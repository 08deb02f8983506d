"""jaxsph: a differentiable JAX solver for well-balancedness studies of SPH-FV schemes
for the 1D shallow-water equations with topography.

Importing jaxsph changes no global JAX setting. Problems run in float64 by default (the
lake-at-rest and conservation checks are statements about float64 round-off), which JAX only
provides with ``jax_enable_x64`` on: call :func:`enable_x64` (or
``jax.config.update("jax_enable_x64", True)``) first, or pass ``dtype="float32"``. A float64
problem requested while x64 is off is refused, not silently run in float32.
"""

from ._compile import COMPILER_OPTIONS
from ._errors import JaxsphError
from .api import Problem, Result, check_params, check_state, run, setup, simulate
from .effects import EFFECTS, Chezy, DarcyWeisbach, EffectFields, Manning, Rain, Term
from .model import Model, Params, State, enable_x64, make_model
from .scenes import SCENES, Scene, get_scene, load_scene_file
from .schemes import SCHEMES, get_scheme
from .schemes.fluxes import FLUXES
from .space.boundaries import Inflow, Outflow, Periodic, Transmissive, Wall
from .space.kernels import KERNELS, Kernel, get_kernel
from .space.particles import ParticleSet, from_positions, jittered, lattice
from .space.weights import WEIGHTS, FiniteVolumeParticles, KernelGradients, Voronoi, get_weights
from .stepping import status
from .stepping.driver import integrate
from .stepping.ensembles import ensemble_rollout, host_devices
from .stepping.ensembles import stack as stack_members
from .stepping.integrators import INTEGRATORS, ExplicitRK
from .stepping.rollout import Rollout, rollout
from .stepping.status import Status
from .stepping.step import step
from .stepping.threads import threads_for
from .studies.accuracy_cost import accuracy_cost_study
from .studies.budget import WaterBudget, water_budget
from .studies.calibration import Calibration, calibrate, ensemble
from .studies.fits import Bump, EffectCoefficient, InitialDepth, KernelWidth, Topography, lake_at_rest
from .studies.observations import FinalState, Gauges, Snapshots
from .studies.stability import stability_study

__version__ = "0.1.0"

__all__ = [
    "COMPILER_OPTIONS", "EFFECTS", "FLUXES", "INTEGRATORS", "KERNELS", "SCENES", "SCHEMES", "WEIGHTS",
    "Bump", "Calibration", "EffectCoefficient", "FinalState", "Gauges", "InitialDepth", "KernelWidth",
    "Snapshots", "Topography", "calibrate", "ensemble", "lake_at_rest",
    "ensemble_rollout", "host_devices", "stack_members", "threads_for",
    "Chezy", "DarcyWeisbach", "accuracy_cost_study", "EffectFields", "ExplicitRK", "FiniteVolumeParticles", "Inflow",
    "JaxsphError", "Kernel", "KernelGradients", "Manning", "Model", "Outflow", "ParticleSet", "Params", "Periodic", "Problem", "Rain",
    "Result", "Rollout", "Scene", "State", "Status", "Term", "Transmissive", "Voronoi", "Wall", "WaterBudget",
    "check_params", "check_state", "enable_x64", "from_positions", "get_kernel", "get_scene", "get_scheme",
    "get_weights",
    "integrate", "jittered", "lattice", "load_scene_file", "make_model", "rollout", "run",
    "setup", "simulate", "stability_study", "status", "step", "water_budget",
]
