"""jaxsph: a differentiable JAX solver for well-balancedness studies of SPH-FV schemes
for the 1D shallow-water equations with topography.

Importing jaxsph changes no global JAX setting. Problems run in float64 by default (the
lake-at-rest and conservation checks are statements about float64 round-off), which JAX only
provides with ``jax_enable_x64`` on: call :func:`enable_x64` (or
``jax.config.update("jax_enable_x64", True)``) first, or pass ``dtype="float32"``. A float64
problem requested while x64 is off is refused, not silently run in float32.

The names are loaded on first use (PEP 562): ``import jaxsph`` reads this file only, so the
command line's ``jaxsph --help`` does not wait for JAX; ``jaxsph.simulate`` or
``from jaxsph import simulate`` imports the modules that name needs (and JAX) then. An unknown
name is an ``AttributeError``, as for any module.
"""

from __future__ import annotations

import importlib
import importlib.util

__version__ = "0.1.0"

#: where each public name lives: ``{module: names}``
_WHERE = {
    "._compile": ("COMPILER_OPTIONS",),
    "._errors": ("JaxsphError", "JaxsphWarning"),
    ".api": ("Problem", "Result", "check_params", "check_state", "run", "setup", "simulate"),
    ".effects": ("EFFECTS", "Chezy", "DarcyWeisbach", "EffectFields", "Manning", "Rain", "Term"),
    ".model": ("Model", "Params", "State", "enable_x64", "make_model"),
    ".scenes": ("SCENES", "Scene", "get_scene", "load_scene_file"),
    ".schemes": ("SCHEMES", "get_scheme"),
    ".schemes.fluxes": ("FLUXES",),
    ".space.boundaries": ("Inflow", "Outflow", "Periodic", "Transmissive", "Wall"),
    ".space.kernels": ("KERNELS", "Kernel", "get_kernel"),
    ".space.particles": ("ParticleSet", "from_positions", "jittered", "lattice"),
    ".space.weights": ("WEIGHTS", "FiniteVolumeParticles", "KernelGradients", "Voronoi", "get_weights"),
    ".stepping": ("status",),
    ".stepping.driver": ("integrate",),
    ".stepping.ensembles": ("ensemble_rollout", "host_devices"),
    ".stepping.integrators": ("INTEGRATORS", "ExplicitRK"),
    ".stepping.rollout": ("Rollout", "rollout"),
    ".stepping.status": ("Status",),
    ".stepping.step": ("step",),
    ".stepping.threads": ("threads_for",),
    ".studies.accuracy_cost": ("accuracy_cost_study",),
    ".studies.budget": ("WaterBudget", "water_budget"),
    ".studies.calibration": ("Calibration", "calibrate", "ensemble"),
    ".studies.fits": ("Bump", "EffectCoefficient", "InitialDepth", "KernelWidth", "Topography", "lake_at_rest"),
    ".studies.observations": ("FinalState", "Gauges", "Snapshots"),
    ".studies.stability": ("stability_study",),
    ".studies.well_balance": ("well_balance_study",),
    "._cache": ("use_compilation_cache",),
}
#: ``{public name: (module, name there)}``
_ORIGIN = {name: (module, name) for module, names in _WHERE.items() for name in names}
_ORIGIN["stack_members"] = (".stepping.ensembles", "stack")


def __getattr__(name: str):
    """A public name (imported from its module on first use, then kept here), or a submodule
    (``jaxsph.scenes``)."""
    if name in _ORIGIN:
        module, inner = _ORIGIN[name]
        value = getattr(importlib.import_module(module, __name__), inner)
        globals()[name] = value
        return value
    if name.isidentifier() and importlib.util.find_spec(f"{__name__}.{name}") is not None:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))


__all__ = [
    "COMPILER_OPTIONS", "EFFECTS", "FLUXES", "INTEGRATORS", "KERNELS", "SCENES", "SCHEMES", "WEIGHTS",
    "Bump", "Calibration", "EffectCoefficient", "FinalState", "Gauges", "InitialDepth", "KernelWidth",
    "Snapshots", "Topography", "calibrate", "ensemble", "lake_at_rest",
    "ensemble_rollout", "host_devices", "stack_members", "threads_for",
    "Chezy", "DarcyWeisbach", "accuracy_cost_study", "EffectFields", "ExplicitRK", "FiniteVolumeParticles", "Inflow",
    "JaxsphError", "JaxsphWarning", "Kernel", "KernelGradients", "Manning", "Model", "Outflow", "ParticleSet", "Params", "Periodic", "Problem", "Rain",
    "Result", "Rollout", "Scene", "State", "Status", "Term", "Transmissive", "Voronoi", "Wall", "WaterBudget",
    "check_params", "check_state", "enable_x64", "from_positions", "get_kernel", "get_scene", "get_scheme",
    "get_weights",
    "integrate", "jittered", "lattice", "load_scene_file", "make_model", "rollout", "run",
    "setup", "simulate", "stability_study", "status", "step", "use_compilation_cache", "water_budget",
    "well_balance_study",
]
