"""The stability study's adversarial scenes: dams onto dry beds, beaches and cliffs, a double
rarefaction that dries a channel, a current over a discontinuous block (:mod:`jaxsph.studies.stability`)."""

from __future__ import annotations

import math

import numpy as np

from ..space.boundaries import Periodic, Wall
from .builtin import flat
from .scene import G, Scene, exact_rest_depth


def _dam_scene(name, description, topography, level, x_dam, domain, t_final, film=0.0):
    """Water at rest with surface ``level`` left of ``x_dam`` (where the bed is below it), a film
    of ``film`` metres (or dry) beyond; walls at both ends."""
    def initial(x, Z, dtype=np.float64):
        wet = exact_rest_depth(Z, level, dtype)
        h = np.where(np.asarray(x) < x_dam, wet, dtype(film)).astype(dtype)
        return h, np.zeros_like(h)

    return Scene(name, description, domain, topography, initial, Wall(), Wall(), "unsteady",
                 t_final, notes={"level": level, "x_dam": x_dam, "film": film})


DRY_DAM = _dam_scene("stability-dry-dam", "dam break, h = 1 | 1e-10 m, walls, t = 20 s", flat,
                     1.0, 5.0, (0.0, 10.0), 20.0, film=1e-10)


def _beach(x):
    """Flat for ``x < 8``, then a 1:4 beach rising to 3 m at the wall (``x = 20``)."""
    return np.maximum(0.0, 0.25 * (np.asarray(x, dtype=np.float64) - 8.0))


BEACH = _dam_scene("stability-beach", "dam break (h = 1, x < 4) running up a dry 1:4 beach, "
                   "walls, t = 20 s", _beach, 1.0, 4.0, (0.0, 20.0), 20.0)


def _cliff(x):
    """A vertical cliff 0.4 m high at ``x = 10`` (discontinuous bed)."""
    return np.where(np.asarray(x, dtype=np.float64) < 10.0, 0.0, 0.4)


CLIFF = _dam_scene("stability-cliff", "dam break (h = 1, x < 4) onto a dry cliff 0.4 m high at "
                   "x = 10, walls, t = 20 s", _cliff, 1.0, 4.0, (0.0, 20.0), 20.0)


def _double_rarefaction(depth=1.0, speed=10.0, x_mid=10.0):
    """``h = 1`` and ``u = -10 | +10`` m/s about ``x = 10``: ``2 sqrt(g h) = 6.26 < 10``, so the
    two rarefactions open a dry middle (numerically ~1e-10 m deep at N = 200; at 7 m/s the
    schemes' diffusion still leaves 1e-4 m); then the water hits the walls and returns."""
    def initial(x, Z, dtype=np.float64):
        h = np.full(np.shape(x), depth, dtype=dtype)
        q = np.where(np.asarray(x) < x_mid, -speed * depth, speed * depth).astype(dtype)
        return h, q

    return Scene("stability-double-rarefaction", "double rarefaction u = -10 | +10 m/s, h = 1, "
                 "dries the middle of a flat channel, walls, t = 10 s", (0.0, 20.0), flat,
                 initial, Wall(), Wall(), "unsteady", 10.0,
                 notes={"speed": speed, "critical_speed": 2.0 * math.sqrt(G * depth)})


DOUBLE_RAREFACTION = _double_rarefaction()


def _block(x):
    """A block 0.2 m high on ``[8, 12)`` (steps up and down)."""
    x = np.asarray(x, dtype=np.float64)
    return np.where((x >= 8.0) & (x < 12.0), 0.2, 0.0)


def _step_flow(level=1.0, discharge=1.0):
    def initial(x, Z, dtype=np.float64):
        h = exact_rest_depth(Z, level, dtype)
        return h, np.full(np.shape(h), discharge, dtype=dtype)

    return Scene("stability-step-flow", "current q = 1 over a discontinuous block (0.2 m, "
                 "H = 1), periodic, t = 50 s", (0.0, 20.0), _block, initial, Periodic(),
                 Periodic(), "unsteady", 50.0, notes={"level": level, "discharge": discharge})


STEP_FLOW = _step_flow()
