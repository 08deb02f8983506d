"""A scene: a test case's domain, bed, initial state, boundaries, effects and kind of run.

A scene declares its domain, topography, initial state, boundary conditions, the physical effects
it calls for (friction, rain: :mod:`jaxsph.effects`; none by default) and what kind of run it calls
for:

* ``rest``: a lake at rest; the exact solution is the initial state at all times; runs to a
  reference time;
* ``steady``: starts from its initial state and runs to steady state (residual below
  ``steady_tol``) within ``t_final``;
* ``unsteady``: stops at its reference time ``t_final``.

A user's own scene is a :class:`Scene` value; the callbacks are

* ``topography(x) -> Z``: NumPy in and out (evaluated once, at particles and ghosts);
* ``initial(x, Z, dtype) -> (h, q)``: NumPy arrays of that dtype;
* ``exact(x, Z, t) -> (h, q)`` (optional): NumPy, float64.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .._errors import JaxsphError
from ..effects import check_effects

#: gravity of the built-in scenes (m/s^2)
G = 9.81


def exact_rest_depth(Z, level, dtype=np.float64):
    """Depth ``h`` with ``fl(h + Z) == level`` exactly wherever wet (dry where ``Z >= level``).

    ``level - Z`` rounded may miss the level by an ulp after adding ``Z`` back; nudging ``h`` by
    ulps fixes that, so a lake at rest starts at rest in floating point, not only in exact
    arithmetic. Not always possible: where every candidate ``h + Z`` is a rounding tie no
    float ``h`` hits the level (about 9 % of random float64 beds, and some float32 ones; no
    built-in float64 scene), and that particle keeps the nearest ``h``, one ulp off. Beds and
    levels on a coarse binary grid (multiples of ``2^-30``, say) always have an exact ``h``.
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


KINDS = ("rest", "steady", "unsteady")


@dataclass(frozen=True)
class Scene:
    """A test case (see the module docstring for ``kind`` and the callback signatures).

    ``effects`` is a tuple of effect values (e.g. ``(Manning(0.03), Rain(1e-5))``); only these
    are compiled into the right-hand side. ``gauges`` are positions where
    :meth:`jaxsph.Result.gauges` reports time series of ``h`` and ``q``.
    """

    name: str
    description: str
    domain: tuple
    topography: Callable  # x -> Z
    initial: Callable  # (x, Z, dtype) -> (h, q)
    left: object
    right: object
    kind: str  # "rest", "steady" or "unsteady"
    t_final: float  # reference time (rest/unsteady) or maximum time (steady)
    exact: Callable | None = None  # (x, Z, t) -> (h, q)
    steady_tol: float = 1e-7
    g: float = G
    notes: dict = field(default_factory=dict)
    effects: tuple = ()
    gauges: tuple = ()
    max_dt: float | None = None  # cap on the CFL step (e.g. rain on a dry bed, where it is 0)

    def __post_init__(self):
        try:
            lo, hi = (float(v) for v in self.domain)
            g, t_final = float(self.g), float(self.t_final)
        except (TypeError, ValueError):
            raise JaxsphError(f"scene {self.name!r}: domain must be two numbers (a, b) and g, "
                              f"t_final numbers; got domain={self.domain!r}, g={self.g!r}, "
                              f"t_final={self.t_final!r}") from None
        if self.kind not in KINDS:
            raise JaxsphError(f"scene {self.name!r}: unknown kind {self.kind!r}; choose one of: {', '.join(KINDS)}")
        if not (g > 0 and np.isfinite(g)):
            raise JaxsphError(f"scene {self.name!r}: gravity g must be positive, got {self.g}")
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise JaxsphError(f"scene {self.name!r}: domain must be (a, b) with a < b, got {self.domain}")
        if not (t_final > 0 and np.isfinite(t_final)):
            raise JaxsphError(f"scene {self.name!r}: t_final must be positive and finite, got {self.t_final}")
        try:
            steady_tol = float(self.steady_tol)
        except (TypeError, ValueError):
            steady_tol = float("nan")
        if not (steady_tol > 0 and np.isfinite(steady_tol)):
            raise JaxsphError(f"scene {self.name!r}: steady_tol must be positive and finite, got {self.steady_tol!r}")
        for name in ("topography", "initial"):
            if not callable(getattr(self, name)):
                raise JaxsphError(f"scene {self.name!r}: {name} must be a function")
        object.__setattr__(self, "effects", check_effects(self.effects))
        gauges = tuple(float(x) for x in self.gauges)
        if any(not lo <= x <= hi for x in gauges):
            raise JaxsphError(f"scene {self.name!r}: gauges must lie in the domain {self.domain}, got {gauges}")
        object.__setattr__(self, "gauges", gauges)
        if self.max_dt is not None and not (float(self.max_dt) > 0 and np.isfinite(self.max_dt)):
            raise JaxsphError(f"scene {self.name!r}: max_dt must be positive and finite, got {self.max_dt}")
