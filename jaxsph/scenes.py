"""Named test scenes, each with its exact solution where one exists.

A scene declares its domain, topography, initial state, boundary conditions, the physical
effects it calls for (friction, rain: :mod:`jaxsph.effects`; none by default) and what kind of
run it calls for:

* ``rest``: a lake at rest; the exact solution is the initial state at all times; runs to a
  reference time (default 20 s).
* ``steady``: starts from its initial state (the bump cases: the lake at rest at the outflow
  level; bump-supercritical: the uniform inflow state) and runs to steady state
  (residual below ``steady_tol``) within ``t_max``.
* ``unsteady``: stops at its reference time ``t_final``.

Bump topography (Goutal & Maurel 1997): ``Z = max(0, 0.2 - 0.05 (x - 10)^2)`` on ``[0, 25]``.
Datum: all scenes have ``min Z >= 0``, which scheme ``poster`` needs (``H = h + Z > 0`` where
wet, DESIGN section 1; the other schemes use differences of ``Z`` only); scenes from the
literature with another datum are shifted by a constant (``notes["datum_shift"]``), which
changes neither ``h`` nor ``q``.

A user's own scene is a :class:`Scene` value; the callbacks are

* ``topography(x) -> Z``: NumPy in and out (evaluated once, at particles and ghosts);
* ``initial(x, Z, dtype) -> (h, q)``: NumPy arrays of that dtype;
* ``exact(x, Z, t) -> (h, q)`` (optional): NumPy, float64.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from . import exact
from ._errors import JaxsphError
from .boundaries import Inflow, Outflow, Periodic, Transmissive, Wall
from .effects import Manning, Rain, check_effects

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


def _bump_supercritical(q, h_in):
    """Supercritical flow over the bump: depth and discharge imposed at the inflow, free
    outflow; starts from the uniform inflow state, and the exact steady state is supercritical
    everywhere (Bernoulli head from the inflow)."""
    def initial(x, Z, dtype=np.float64):
        shape = np.shape(np.asarray(Z))
        return np.full(shape, h_in, dtype=dtype), np.full(shape, q, dtype=dtype)

    def solution(x, Z, t):
        return exact.bump_supercritical(x, Z, q, h_in, G)

    return Scene("bump-supercritical", f"steady supercritical flow over the bump, q = {q}, "
                 f"h_in = {h_in}", (0.0, 25.0), bump, initial, Inflow(q, depth=h_in),
                 Transmissive(), "steady", 1000.0, solution,
                 notes={"discharge": q, "inflow_depth": h_in})


def _dam(name, description, h_left, h_right, effects=()):
    """Dam break at ``x = 5`` on ``[0, 10]``; the exact solution holds only without friction."""
    x_dam = 5.0

    def initial(x, Z, dtype=np.float64):
        h = np.where(np.asarray(x) < x_dam, h_left, h_right).astype(dtype)
        return h, np.zeros_like(h)

    def solution(x, Z, t):
        if t <= 0:
            return initial(x, Z)
        return exact.dam_break(x, t, h_left, h_right, x_dam, G)

    return Scene(name, description, (0.0, 10.0), flat, initial, Wall(), Wall(), "unsteady", 6.0,
                 None if effects else solution,
                 notes={"h_left": h_left, "h_right": h_right, "x_dam": x_dam}, effects=effects,
                 gauges=(6.0, 8.0))


def _initial_from(solution):
    """The scene ``initial`` callback that starts from the exact ``solution`` at ``t = 0``."""
    def initial(x, Z, dtype=np.float64):
        h, q = solution(x, Z, 0.0)
        return np.asarray(h).astype(dtype), np.asarray(q).astype(dtype)

    return initial


def _thacker():
    """Thacker's planar surface in a parabolic bowl (SWASHES 4.2.2): L = 4, a = 1, h0 = 0.5.

    SWASHES' bowl ``Z = h0 ((x - L/2)^2 / a^2 - 1)`` is shifted up by ``h0`` so ``min Z = 0``.
    The water body spans ``[x_c + s - a, x_c + s + a]`` with ``|s| <= a/2``, i.e. stays inside
    ``[0.5, 3.5]``: the walls at 0 and 4 are never reached. Default final time: one period.
    """
    length, a, h0 = 4.0, 1.0, 0.5
    centre = 0.5 * length
    omega = np.sqrt(2.0 * G * h0) / a
    period = 2.0 * np.pi / omega

    def bowl(x):
        x = np.asarray(x, dtype=np.float64)
        return h0 * ((x - centre) / a) ** 2

    def solution(x, Z, t):
        return exact.thacker(x, t, h0, a, centre, G)

    initial = _initial_from(solution)

    return Scene("thacker", f"Thacker: planar surface swinging in a parabolic bowl, moving "
                 f"shorelines, T = {period:.4f} s", (0.0, length), bowl, initial, Wall(), Wall(),
                 "unsteady", float(period), solution,
                 notes={"h0": h0, "a": a, "omega": float(omega), "period": float(period),
                        "datum_shift": h0}, gauges=(centre,))


def _simple_wave():
    """A smooth wave that steepens but has not broken yet: second order shows here."""
    amplitude, length, h_ref = 0.05, 10.0, 1.0
    breaking = 1.0 / (1.5 * np.sqrt(G / h_ref) * amplitude * 2.0 * np.pi / length)

    def solution(x, Z, t):
        return exact.simple_wave(x, t, amplitude, length, h_ref, G)

    initial = _initial_from(solution)

    return Scene("simple-wave", f"smooth right-going simple wave, periodic flat channel, "
                 f"h = 1 + 0.05 sin(2 pi x / 10), t = 2 s (breaks at {breaking:.2f} s)",
                 (0.0, length), flat, initial, Periodic(), Periodic(), "unsteady", 2.0, solution,
                 notes={"amplitude": amplitude, "h_ref": h_ref, "breaking_time": float(breaking)})


_HC2 = (4.0 / G) ** (1.0 / 3.0)  # critical depth of q = 2


def _macdonald(name, description, q, n, depth, depth_slope, left, right, breaks=()):
    """MacDonald-type steady channel with Manning friction (SWASHES 3.2), L = 1000.

    ``Z`` solves ``Z' = -(1 - q^2/(g h^3)) h' - n^2 q^2 / h^(10/3)``, ``Z(1000) = 0``, by
    composite Gauss-Legendre quadrature (64 panels x 10 nodes per piece; doubling both changes
    ``Z`` by under 1e-14 m; 2e-15 measured), then is shifted by a constant so that ``Z >= 0`` on
    ``[-100, 1100]`` (the domain and any ghost layer; minimum by :func:`_minimum`). The run starts from the exact solution;
    it measures how far the scheme's discrete steady state lies from it.
    """
    raw = exact.macdonald_topography(depth, depth_slope, q, n, G, 1000.0, breaks=breaks)

    shift = -_minimum(raw, -100.0, 1100.0)

    def topography(x):
        return raw(x) + shift

    def solution(x, Z, t):
        x = np.asarray(x, dtype=np.float64)
        return depth(x), np.full_like(x, q)

    initial = _initial_from(solution)

    return Scene(name, description, (0.0, 1000.0), topography, initial, left(depth), right(depth),
                 "steady", 20000.0, solution,
                 notes={"discharge": q, "manning": n, "datum_shift": shift},
                 effects=(Manning(n),), gauges=(250.0, 500.0, 750.0))


def _minimum(fun, lo, hi, coarse=241, fine=201):
    """``min fun`` on ``[lo, hi]``: a coarse grid, then a fine one around the coarse minimum
    (the MacDonald beds are smooth, so this finds the minimum to ~1e-12 m at a fraction of the
    cost of one fine grid over the whole range)."""
    x = np.linspace(lo, hi, coarse)
    i = int(np.argmin(fun(x)))
    width = (hi - lo) / (coarse - 1)
    local = np.linspace(max(lo, x[i] - width), min(hi, x[i] + width), fine)
    return float(min(np.min(fun(local)), np.min(fun(x))))


def _gauss_bump(amplitude, width):
    """``h = h_c (1 + amplitude exp(-width (x/1000 - 1/2)^2))`` and its derivative."""
    def depth(x):
        return _HC2 * (1.0 + amplitude * np.exp(-width * (x / 1000.0 - 0.5) ** 2))

    def depth_slope(x):
        s = x / 1000.0 - 0.5
        return _HC2 * amplitude * np.exp(-width * s * s) * (-2.0 * width * s / 1000.0)

    return depth, depth_slope


def _tanh_profile():
    """``h_c (1 - tanh(3 s)/3)`` for ``x <= 500``, ``h_c (1 - tanh(6 s)/6)`` beyond; ``s = x/1000 - 1/2``."""
    def depth(x):
        s = x / 1000.0 - 0.5
        return _HC2 * np.where(x <= 500.0, 1.0 - np.tanh(3.0 * s) / 3.0, 1.0 - np.tanh(6.0 * s) / 6.0)

    def depth_slope(x):
        s = x / 1000.0 - 0.5
        a = np.where(x <= 500.0, 3.0, 6.0)
        return -_HC2 * (1.0 - np.tanh(a * s) ** 2) / 1000.0

    return depth, depth_slope


def _rain_plane():
    """Rain on an initially dry plane (slope 1 %, 100 m) draining through a free outflow.

    ``R = 5e-5`` m/s (180 mm/h), Manning ``n = 0.033``, wall upstream. While the plane is dry
    the CFL rate is zero, so the scene caps the step at ``max_dt = 1`` s. At equilibrium the
    discharge is ``q(x) = R x`` (kinematic wave: reached after about 430 s); no exact depth.
    The water balance (rain in = outflow + storage) is checked by :func:`jaxsph.water_budget`.
    """
    slope, length, rate, n = 0.01, 100.0, 5e-5, 0.033
    datum = 0.1  # min Z = 0.1 in the domain: ghosts up to 10 m beyond the outlet stay above 0

    def plane(x):
        return datum + slope * (length - np.asarray(x, dtype=np.float64))

    def initial(x, Z, dtype=np.float64):
        zeros = np.zeros_like(np.asarray(x, dtype=dtype))
        return zeros, zeros.copy()

    return Scene("rain-plane", "rain (5e-5 m/s) on a dry 1 % plane with Manning n = 0.033, free "
                 "outflow, t = 1200 s", (0.0, length), plane, initial, Wall(), Transmissive(),
                 "unsteady", 1200.0, None,
                 notes={"rain_rate": rate, "slope": slope, "manning": n,
                        "equilibrium_discharge": rate * length, "datum_shift": datum},
                 effects=(Rain(rate), Manning(n)), gauges=(50.0, 100.0), max_dt=1.0)


_SHOCK_Q, _SHOCK_H_OUT = 0.18, 0.33


@functools.cache
def shock_position() -> float:
    """Position of bump-shock's hydraulic jump (Rankine-Hugoniot between the supercritical and
    the subcritical Bernoulli branch, :func:`jaxsph.exact.shock_position`); solved on first
    use and kept, so that importing jaxsph solves nothing."""
    return exact.shock_position(bump, _SHOCK_Q, _SHOCK_H_OUT, G, 10.0, 0.2, 25.0)


def _shock_solution(x, Z, t):
    return exact.bump_shock(x, Z, _SHOCK_Q, _SHOCK_H_OUT, G, 10.0, 0.2, shock_position())


SCENES = {
    s.name: s
    for s in [
        _lake("lake-immersed", "lake at rest over the bump, H = 0.5 (fully wet)", bump, 0.5),
        _lake("lake-emerged", "lake at rest over the bump, H = 0.1 (dry crest)", bump, 0.1),
        _lake("lake-step", "lake at rest over a step plus 0.05 sin x, H = 0.5", step_topography, 0.5),
        _bump_steady(
            "bump-subcritical", "steady subcritical flow over the bump, q = 4.42, h_out = 2",
            4.42, 2.0, lambda x, Z, t: exact.bump_subcritical(x, Z, 4.42, 2.0, G)),
        _bump_supercritical(25.0567, 2.0),
        _bump_steady(
            "bump-transcritical",
            "steady transcritical flow over the bump, q = 1.53, h_out = 0.66 while subcritical",
            1.53, 0.66, lambda x, Z, t: exact.bump_transcritical(x, Z, 1.53, G, 10.0, 0.2)),
        _bump_steady(
            "bump-shock", "transcritical flow with a hydraulic jump downstream of the crest, "
            "q = 0.18, h_out = 0.33", _SHOCK_Q, _SHOCK_H_OUT, _shock_solution),
        _dam("dam-stoker", "wet dam break (Stoker), h = 0.005 | 0.001, t = 6", 0.005, 0.001),
        _dam("dam-ritter", "dry dam break (Ritter), h = 0.005 | 0, t = 6", 0.005, 0.0),
        _dam("dam-stoker-manning", "Stoker's dam break with Manning friction n = 0.01 (no exact "
             "solution)", 0.005, 0.001, effects=(Manning(0.01),)),
        _dam("dam-ritter-manning", "Ritter's dam break with Manning friction n = 0.01 (no exact "
             "solution)", 0.005, 0.0, effects=(Manning(0.01),)),
        _thacker(),
        _simple_wave(),
        _macdonald("macdonald-sub", "MacDonald subcritical channel, Manning n = 0.033, q = 2",
                   2.0, 0.033, *_gauss_bump(0.5, 16.0),
                   left=lambda h: Inflow(2.0), right=lambda h: Outflow(float(h(1000.0)))),
        _macdonald("macdonald-super", "MacDonald supercritical channel, Manning n = 0.04, q = 2.5",
                   2.5, 0.04, *_gauss_bump(-0.2, 36.0),
                   left=lambda h: Inflow(2.5, depth=float(h(0.0))), right=lambda h: Transmissive()),
        _macdonald("macdonald-trans", "MacDonald transcritical channel (sub to super at x = 500), "
                   "Manning n = 0.0218, q = 2", 2.0, 0.0218, *_tanh_profile(),
                   left=lambda h: Inflow(2.0), right=lambda h: Transmissive(), breaks=(500.0,)),
        _rain_plane(),
    ]
}


def get_scene(name) -> Scene:
    """A :class:`Scene`: itself, a registered name, or ``"path/to/file.py:NAME"`` (see
    :func:`load_scene_file`)."""
    if isinstance(name, Scene):
        return name
    if isinstance(name, str) and (".py:" in name or name.endswith(".py")):
        return load_scene_file(name)
    if not isinstance(name, str):
        hint = " (a Problem is run with jaxsph.run(problem))" if type(name).__name__ == "Problem" else ""
        raise JaxsphError(f"a scene is a name, a Scene or 'path/to/file.py:NAME', not a "
                          f"{type(name).__name__}{hint}; choose one of: {', '.join(SCENES)}")
    try:
        return SCENES[name]
    except (KeyError, TypeError):
        raise JaxsphError(f"unknown scene {name!r}; choose one of: {', '.join(SCENES)} "
                          "(or path/to/file.py:NAME)") from None


def call_user_code(where: str, fn, *args):
    """Call a user's function; whatever it raises becomes a one-line :class:`JaxsphError` that
    says ``where`` (a jaxsph error keeps its text behind that prefix)."""
    try:
        return fn(*args)
    except JaxsphError as err:
        raise JaxsphError(f"{where}: {err}") from None
    except Exception as err:  # the user's code: report it in one line
        raise JaxsphError(f"{where} failed: {type(err).__name__}: {err}") from None


def load_scene_file(spec: str) -> Scene:
    """Load the scene ``NAME`` defined in a user's Python file, ``"path/to/file.py:NAME"``.

    ``NAME`` may be a :class:`Scene` or a function of no arguments returning one. Without
    ``:NAME`` the file must define exactly one :class:`Scene`.
    """
    import importlib.util
    import sys
    from pathlib import Path

    path_text, _, attr = spec.partition(".py:") if ".py:" in spec else (spec[:-3], "", "")
    path = Path(path_text + ".py")
    if not path.is_file():
        raise JaxsphError(f"scene file {str(path)!r} not found")
    module_name = f"_jaxsph_user_scene_{abs(hash(str(path.resolve())))}"
    loader = importlib.util.spec_from_file_location(module_name, path)
    module = importlib.util.module_from_spec(loader)
    sys.modules[module_name] = module
    try:
        call_user_code(f"loading {path}", loader.loader.exec_module, module)
    finally:
        sys.modules.pop(module_name, None)
    found = {k: v for k, v in vars(module).items() if isinstance(v, Scene)}
    if not attr:
        if len(found) != 1:
            raise JaxsphError(f"{path} defines {len(found)} scenes ({', '.join(found) or 'none'}); "
                              f"name one: {path}:NAME")
        return next(iter(found.values()))
    if not hasattr(module, attr):
        raise JaxsphError(f"{path} defines no {attr!r} (scenes there: {', '.join(found) or 'none'})")
    value = getattr(module, attr)
    called = callable(value) and not isinstance(value, Scene)
    if called:
        value = call_user_code(f"{path}:{attr}()", value)
    if not isinstance(value, Scene):
        what = f"{attr}() returned" if called else f"{attr} is"
        raise JaxsphError(f"{path}: {what} a value of type {type(value).__name__}, not a jaxsph.Scene")
    return value
