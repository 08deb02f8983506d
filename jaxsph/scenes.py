"""Named test scenes, each with its exact solution where one exists.

A scene declares its domain, topography, initial state, boundary conditions and what kind of
run it calls for:

* ``rest``: a lake at rest; the exact solution is the initial state at all times; runs to a
  reference time (default 20 s).
* ``steady``: starts from the lake at rest at the outflow level and runs to steady state
  (residual below ``steady_tol``) within ``t_max``.
* ``unsteady``: stops at its reference time ``t_final``.

Bump topography (Goutal & Maurel 1997): ``Z = max(0, 0.2 - 0.05 (x - 10)^2)`` on ``[0, 25]``.
Datum: all scenes have ``min Z >= 0`` so that ``H = h + Z > 0`` where wet (DESIGN section 1).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from . import exact
from ._errors import JaxsphError
from .boundaries import Inflow, Outflow, Wall

G = 9.81


def bump(x):
    """``max(0, 0.2 - 0.05 (x - 10)^2)``."""
    x = np.asarray(x, dtype=np.float64)
    return np.maximum(0.0, 0.2 - 0.05 * (x - 10.0) ** 2)


def step_topography(x):
    """``0.1`` for ``x < 12.5``, ``0.3`` beyond, plus ``0.05 sin x``."""
    x = np.asarray(x, dtype=np.float64)
    return np.where(x < 12.5, 0.1, 0.3) + 0.05 * np.sin(x)


def flat(x):
    return np.zeros_like(np.asarray(x, dtype=np.float64))


def exact_rest_depth(Z, level, dtype=np.float64):
    """Depth ``h`` with ``fl(h + Z) == level`` exactly wherever wet (dry where ``Z >= level``).

    ``level - Z`` rounded may miss the level by an ulp after adding ``Z`` back; nudging ``h`` by
    ulps fixes that, so a lake at rest starts at rest in floating point, not only in exact
    arithmetic.
    """
    Z = np.asarray(Z, dtype=dtype)
    level = dtype(level)
    wet = Z < level
    h = np.where(wet, level - Z, dtype(0))
    for _ in range(8):
        miss = np.where(wet, (h + Z) - level, dtype(0))
        if not np.any(miss):
            break
        h = np.where(miss > 0, np.nextafter(h, dtype(-np.inf)), np.where(miss < 0, np.nextafter(h, dtype(np.inf)), h))
    return np.maximum(h, dtype(0))


@dataclass(frozen=True)
class Scene:
    """A named test case (see the module docstring for ``kind``)."""

    name: str
    description: str
    domain: tuple
    topography: Callable
    initial: Callable  # (x, Z, dtype) -> (h, q)
    left: object
    right: object
    kind: str  # "rest", "steady" or "unsteady"
    t_final: float  # reference time (rest/unsteady) or maximum time (steady)
    exact: Callable | None = None  # (x, Z, t) -> (h, q)
    steady_tol: float = 1e-7
    g: float = G
    notes: dict = field(default_factory=dict)


def _lake(name, description, topo, level):
    def initial(x, Z, dtype=np.float64):
        return exact_rest_depth(Z, level, dtype), np.zeros_like(np.asarray(Z, dtype=dtype))

    def solution(x, Z, t):
        return exact.lake_at_rest(Z, level)

    return Scene(name, description, (0.0, 25.0), topo, initial, Wall(), Wall(), "rest", 20.0,
                 solution, notes={"level": level})


def _bump_steady(name, description, q, h_out, solution):
    def initial(x, Z, dtype=np.float64):
        return exact_rest_depth(Z, h_out, dtype), np.zeros_like(np.asarray(Z, dtype=dtype))

    return Scene(name, description, (0.0, 25.0), bump, initial, Inflow(q), Outflow(h_out),
                 "steady", 1000.0, solution, notes={"discharge": q, "outflow_depth": h_out})


def _dam(name, description, h_left, h_right):
    x_dam = 5.0

    def initial(x, Z, dtype=np.float64):
        h = np.where(np.asarray(x) < x_dam, h_left, h_right).astype(dtype)
        return h, np.zeros_like(h)

    def solution(x, Z, t):
        if t <= 0:
            return initial(x, Z)
        return exact.dam_break(x, t, h_left, h_right, x_dam, G)

    return Scene(name, description, (0.0, 10.0), flat, initial, Wall(), Wall(), "unsteady", 6.0,
                 solution, notes={"h_left": h_left, "h_right": h_right, "x_dam": x_dam})


def _shock_solution():
    q, h_out = 0.18, 0.33
    x_s = exact.shock_position(bump, q, h_out, G, 10.0, 0.2, 25.0)

    def solution(x, Z, t):
        return exact.bump_shock(x, Z, q, h_out, G, 10.0, 0.2, x_s)

    return solution, x_s


_SHOCK, _X_SHOCK = _shock_solution()

SCENES = {
    s.name: s
    for s in [
        _lake("lake-immersed", "lake at rest over the bump, H = 0.5 (fully wet)", bump, 0.5),
        _lake("lake-emerged", "lake at rest over the bump, H = 0.1 (dry crest)", bump, 0.1),
        _lake("lake-step", "lake at rest over a step plus 0.05 sin x, H = 0.5", step_topography, 0.5),
        _bump_steady(
            "bump-subcritical", "steady subcritical flow over the bump, q = 4.42, h_out = 2",
            4.42, 2.0, lambda x, Z, t: exact.bump_subcritical(x, Z, 4.42, 2.0, G)),
        _bump_steady(
            "bump-transcritical",
            "steady transcritical flow over the bump, q = 1.53, h_out = 0.66 while subcritical",
            1.53, 0.66, lambda x, Z, t: exact.bump_transcritical(x, Z, 1.53, G, 10.0, 0.2)),
        _bump_steady(
            "bump-shock", f"transcritical flow with a hydraulic jump at x = {_X_SHOCK:.3f}, "
            "q = 0.18, h_out = 0.33", 0.18, 0.33, _SHOCK),
        _dam("dam-stoker", "wet dam break (Stoker), h = 0.005 | 0.001, t = 6", 0.005, 0.001),
        _dam("dam-ritter", "dry dam break (Ritter), h = 0.005 | 0, t = 6", 0.005, 0.0),
    ]
}


def get_scene(name) -> Scene:
    if isinstance(name, Scene):
        return name
    try:
        return SCENES[name]
    except KeyError:
        raise JaxsphError(f"unknown scene {name!r}; choose one of: {', '.join(SCENES)}") from None
