"""The built-in scenes (:data:`SCENES`), each with its exact solution where one exists.

Bump topography (Goutal & Maurel 1997): ``Z = max(0, 0.2 - 0.05 (x - 10)^2)`` on ``[0, 25]``.
Datum: all scenes have ``min Z >= 0``, which scheme ``poster`` needs (``H = h + Z > 0`` where
wet; the other schemes use differences of ``Z`` only); scenes from the
literature with another datum are shifted by a constant (``notes["datum_shift"]``), which
changes neither ``h`` nor ``q``.
"""

from __future__ import annotations

import functools

import numpy as np

from ..effects import Manning, Rain
from ..space.boundaries import Inflow, Outflow, Periodic, Transmissive, Wall
from . import exact
from .scene import G, Scene, exact_rest_depth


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
    ``Z`` by under 1e-14 m; measured: ``docs/lab-notes.md``), then is shifted by a constant so
    that ``Z >= 0`` on ``[-100, 1100]`` (the domain and any ghost layer; minimum by
    :func:`_minimum`). The run starts from the exact solution; it measures how far the scheme's
    discrete steady state lies from it.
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
    the subcritical Bernoulli branch, :func:`jaxsph.scenes.exact.shock_position`); solved on first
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
