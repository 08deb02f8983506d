"""The well-balance study's measurements, one function per kind of run (criteria and the study
itself: :mod:`jaxsph.studies.well_balance`).

Each function runs one kind of case for one scheme and returns :class:`Row` values, judged
against the scheme's own claims where it makes the row's claim.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import JaxsphError
from .._user_files import is_file_spec
from ..api import setup, simulate
from ..model import Frozen, State
from ..scenes import get_scene
from ..scenes.adversarial import BEACH, DRY_DAM
from ..scenes.scene import Scene, exact_rest_depth
from ..schemes import get_scheme
from ..space.boundaries import Wall
from ..space.particles import ParticleSet
from ..stepping.integrators import get_integrator
from ..stepping.step import step
from .stability import mass, tracked_run

LAKES = {"lake-immersed": "lake-at-rest", "lake-step": "lake-at-rest", "lake-emerged": "wet-dry-lake"}
SHIFTS = (0.0, 1.0, 5.0, 100.0)
JITTERS = {"lattice": 0.0, "jitter-30": 0.30, "jitter-45": 0.45}
STEADY_KEEP = ("bump-subcritical", "bump-supercritical")
STEADY_SCENES = ("bump-subcritical", "bump-supercritical", "bump-transcritical", "bump-shock")
UNSTEADY_SCENES = ("dam-stoker", "thacker")
#: moving steady states kept "to round-off": within this many eps * scale
KEEP_TOL = 4096
MASS_TOL = 1e-12
LAKE_CFL = 0.9
BASELINE = "naive"

COLUMNS = ("property", "case", "scheme", "particles", "dtype", "integrator", "order", "n", "steps",
           "value", "eps_scale", "unit", "claim", "judged", "passed", "detail", "seconds")


@dataclass(frozen=True)
class Plan:
    """How big the study is: the lake sweep, the run lengths, the particle counts."""

    lake_particles: int = 50
    lake_sets: tuple = ("lattice", "jitter-30", "jitter-45")
    lake_steps: int = 10_000
    #: (dtype, integrator, order) of the lake runs, on every particle set, or (dtype, integrator,
    #: order, sets) on those sets (and yours); order 2 only where the scheme has it
    lake_runs: tuple = (("float64", "euler", 1), ("float64", "ssprk2", 1), ("float64", "ssprk3", 1),
                        ("float32", "euler", 1), ("float64", "ssprk3", 2, ("lattice", "jitter-45", "user")))
    closed: bool = True  # the mass, positivity and momentum runs
    closed_particles: int = 200
    closed_time: float = 20.0
    keep_particles: int = 100
    keep_steps: int = 10_000
    keep_sets: tuple = ("lattice", "jitter-30")
    steady_sizes: tuple = (50, 100, 200)
    steady_scenes: tuple = STEADY_SCENES
    unsteady_scenes: tuple = UNSTEADY_SCENES
    unsteady_particles: int = 200
    cost_sizes: tuple = (1_000, 10_000)
    cost_steps: int = 200


DEFAULT = Plan()
QUICK = Plan(lake_sets=("lattice", "jitter-30"), lake_steps=1000,
             lake_runs=(("float64", "euler", 1), ("float32", "euler", 1, ("lattice",)),
                        ("float64", "ssprk2", 2, ("lattice",))),
             closed_particles=50, closed_time=3.0, keep_particles=50, keep_steps=1000,
             keep_sets=("jitter-30",), steady_sizes=(25, 50),
             steady_scenes=("bump-subcritical", "bump-transcritical"), unsteady_particles=50,
             cost_sizes=(1_000,), cost_steps=100)


@dataclass
class Row:
    """One measurement (see the module docstring; ``passed`` is ``None`` where not judged)."""

    property: str
    case: str
    scheme: str
    particles: str = "lattice"
    dtype: str = "float64"
    integrator: str = "euler"
    order: int = 1
    n: int = 0
    steps: int = 0
    value: float | None = None
    eps_scale: float | None = None
    unit: str = ""
    claim: str = ""
    judged: bool = False
    passed: bool | None = None
    detail: str = ""
    seconds: float = 0.0


def scheme_name(scheme) -> str:
    """A built-in scheme's name, or the ``name`` of a scheme value or of ``FILE.py:NAME``'s."""
    return scheme if isinstance(scheme, str) and not is_file_spec(scheme) else get_scheme(scheme).name


def _eps(dtype: str) -> float:
    return float(np.finfo(np.dtype(dtype)).eps)


def _judge(row: Row, claims, ok: bool, why: str = "") -> Row:
    """``row`` judged against ``row.claim`` where the scheme makes it."""
    if row.claim and row.claim in claims:
        row.judged, row.passed = True, bool(ok)
        if not ok and why:
            row.detail = (row.detail + "; " if row.detail else "") + why
    return row


# -- lakes at rest -----------------------------------------------------------------------------


def _lake_program(model, integrator: str, chunks: int, every: int):
    """The lake sweep of ``model`` as one program: members ``(state, extended topography)``,
    vmapped; ``chunks * every`` fixed steps, ``(max |H - H0|, max |q|)`` kept after each chunk.
    Not kept after the run (each configuration runs once in a study)."""
    method = get_integrator(integrator)
    K, n = model.neighbourhood.offsets, model.n

    def member(state0, topography, operator, cfl):
        frozen = Frozen(operator, topography, ())
        dt = cfl / jnp.max(model.tendency(state0, frozen, 0.0).rate)
        Z = topography[K:K + n]
        surface0 = state0.h + Z

        def one(_, c):
            s, t, drift, max_q, min_h, finite = c
            out = step(model, frozen, s, t, integrator=method, dt=dt)
            s = out.state
            finite = finite & jnp.all(jnp.isfinite(s.h)) & jnp.all(jnp.isfinite(s.q))
            return (s, out.t, jnp.maximum(drift, jnp.max(jnp.abs(s.h + Z - surface0))),
                    jnp.maximum(max_q, jnp.max(jnp.abs(s.q))), jnp.minimum(min_h, jnp.min(s.h)), finite)

        def chunk(c, _):
            c = jax.lax.fori_loop(0, every, one, c)
            return c, c[2]

        zero = jnp.zeros((), state0.h.dtype)
        start = (state0, zero, zero, zero, jnp.min(state0.h), jnp.asarray(True))
        (_, _, drift, max_q, min_h, finite), history = jax.lax.scan(chunk, start, None, length=chunks)
        # a non-finite state compares false with everything: report it as NaN
        nan = jnp.asarray(jnp.nan, zero.dtype)
        return (jnp.where(finite, drift, nan), jnp.where(finite, max_q, nan), min_h, finite, history)

    return jax.jit(jax.vmap(member, in_axes=(0, 0, None, None)))


def _particle_set(name: str, user_particles):
    """``(label, jitter, particles or None)`` of one of the study's particle sets."""
    if name == "user":
        return "user", 0.0, user_particles
    return name, JITTERS[name], None


def lake_runs(scheme, particles: str, dtype: str, integrator: str, order: int, plan: Plan = DEFAULT,
              user_particles: ParticleSet | None = None) -> tuple[list, dict]:
    """The twelve lakes (three beds x four datums) of one (scheme, particle set, dtype, integrator,
    order) in one compiled program; returns their rows and the surface-drift histories."""
    start = time.perf_counter()
    value = get_scheme(scheme)
    name = scheme_name(scheme)
    label, jitter, given = _particle_set(particles, user_particles)
    problem = setup("lake-immersed", plan.lake_particles, scheme=scheme, jitter=jitter, seed=1,
                    dtype=dtype, order=order, particles=given)
    model, x = problem.model, problem.x
    np_dtype = np.dtype(dtype).type
    members, states, beds = [], [], []
    for lake in LAKES:
        scene = get_scene(lake)
        bed = np.asarray(scene.topography(x), np.float64)
        for shift in SHIFTS:
            z = np.asarray(bed + shift, np_dtype)
            level = scene.notes["level"] + shift
            h = exact_rest_depth(z, level, np_dtype)
            wet = h > 0
            flat = bool(np.all((h + z)[wet] == np_dtype(level)))
            members.append((lake, shift, flat, float(np.max(h + z))))
            states.append(State(jnp.asarray(h, dtype), jnp.zeros(len(h), dtype)))
            beds.append(model.extended_topography(jnp.asarray(z, dtype), None))
    stacked = State(jnp.stack([s.h for s in states]), jnp.stack([s.q for s in states]))
    every = max(1, plan.lake_steps // 100)
    chunks = max(1, plan.lake_steps // every)
    operator = model.operator(problem.params.kernel_width)
    run = _lake_program(model, integrator, chunks, every)
    drift, max_q, min_h, finite, history = jax.device_get(
        run(stacked, jnp.stack(beds), operator, jnp.asarray(LAKE_CFL, dtype)))
    seconds = (time.perf_counter() - start) / len(members)
    eps, g = _eps(dtype), problem.scene.g
    rows, histories = [], {}
    for k, (lake, shift, flat, scale) in enumerate(members):
        case = lake if shift == 0 else f"{lake} +{shift:g} m"
        claim = LAKES[lake] if (shift == 0 or value.datum_free) else ""
        d, q = float(drift[k]), float(max_q[k])
        common = dict(case=case, scheme=name, particles=label, dtype=dtype, integrator=integrator,
                      order=order, n=model.n, steps=chunks * every, claim=claim, seconds=seconds)
        detail = "" if flat else "the start is not exactly at rest in this dtype: not judged"
        r_h = Row("lake surface", value=d, eps_scale=d / (eps * scale), unit="m", detail=detail, **common)
        r_q = Row("lake discharge", value=q, eps_scale=q / (eps * scale * math.sqrt(g * scale)),
                  unit="m^2/s", detail=detail, **common)
        for row, what, v in ((r_h, "max |H - H0|", d), (r_q, "max |q|", q)):
            if flat:
                _judge(row, value.claims, bool(finite[k]) and v == 0.0, f"{what} = {v:.3g} over {chunks * every} steps"
                       + ("" if finite[k] else " (a state became non-finite)"))
            rows.append(row)
        histories[(name, label, dtype, integrator, order, case)] = (
            np.arange(1, chunks + 1) * every, np.asarray(history[k], np.float64))
    return rows, histories


# -- closed boundaries: mass, momentum, positivity -----------------------------------------------


def _hump_scene() -> Scene:
    """A symmetric hump of water at rest on a flat bed between walls (momentum stays 0)."""
    def initial(x, Z, dtype=np.float64):
        x = np.asarray(x, np.float64)
        h = 1.0 + 0.5 * np.exp(-((x - 12.5) / 2.0) ** 2)
        return np.asarray(h, dtype), np.zeros_like(h, dtype=dtype)

    return Scene("well-balance-hump", "a hump of water at rest on a flat bed between walls",
                 (0.0, 25.0), lambda x: np.zeros_like(np.asarray(x, np.float64)), initial, Wall(), Wall(),
                 "unsteady", 5.0, None)


CLOSED = (("dam onto a dry bed, CFL 1", DRY_DAM, 1.0), ("dam up a dry beach", BEACH, LAKE_CFL),
          ("hump on a flat bed", None, LAKE_CFL))


def closed_runs(scheme, plan: Plan = DEFAULT) -> list:
    """Mass and positivity of the two dam breaks and momentum of the hump (see the module
    docstring), with the integrator of the scheme's first order (Euler)."""
    value, name = get_scheme(scheme), scheme_name(scheme)
    rows = []
    for case, scene, cfl in CLOSED:
        start = time.perf_counter()
        scene = scene or _hump_scene()
        t_final = plan.closed_time
        problem = setup(scene, plan.closed_particles, scheme=scheme)
        out = jax.device_get(tracked_run(problem, cfl=cfl, t_final=t_final, max_steps=200_000))
        w = problem.w
        h0 = np.asarray(problem.state0.h, np.float64)
        h1, q1 = (np.asarray(v, np.float64) for v in out.state)
        common = dict(case=case, scheme=name, n=problem.model.n, steps=int(out.steps))
        finite, min_h, t = bool(out.finite), float(out.min_h), float(out.t)
        seconds = time.perf_counter() - start
        if case.startswith("hump"):
            scale = mass(w, h0) * math.sqrt(scene.g * float(np.max(h0)))
            momentum = abs(float(np.sum(w * q1))) / scale if finite else float("nan")
            rows.append(Row("momentum", value=momentum, eps_scale=momentum / _eps("float64"),
                            unit="relative", detail="flat bed, walls: zero by symmetry", seconds=seconds, **common))
            continue
        change = (mass(w, h1) - mass(w, h0)) / mass(w, h0) if finite else float("nan")
        row = Row("mass", value=change, eps_scale=change / _eps("float64"), unit="relative", claim="mass",
                  seconds=seconds, **common)
        rows.append(_judge(row, value.claims, finite and abs(change) <= MASS_TOL,
                           f"mass changed by {change:+.2e} (bound {MASS_TOL:.0e})"))
        complete = finite and t >= t_final
        why = ("a state became non-finite" if not finite else
               f"min h = {min_h:.3e} < 0" if not min_h >= 0 else
               f"stopped at t = {t:.4g} < {t_final:g}")
        row = Row("positivity", value=min_h, unit="m", claim="positive", seconds=seconds, **common)
        rows.append(_judge(row, value.claims, complete and min_h >= 0, why))
    return rows


# -- moving steady states ----------------------------------------------------------------------


def keep_runs(scheme, plan: Plan = DEFAULT) -> list:
    """Start from the exact subcritical and supercritical flows over the bump at the particles and
    run ``plan.keep_steps`` CFL steps; rows of ``max |h - h(0)|`` and ``max |q - q(0)|``."""
    value, name = get_scheme(scheme), scheme_name(scheme)
    rows = []
    for scene_name in STEADY_KEEP:
        for particles in plan.keep_sets:
            start = time.perf_counter()
            problem = setup(scene_name, plan.keep_particles, scheme=scheme, jitter=JITTERS[particles], seed=2)
            x = problem.x
            h0, q0 = (np.asarray(v, np.float64) for v in problem.scene.exact(x, problem.scene.topography(x), 0.0))
            final = problem.rollout(plan.keep_steps, State(jnp.asarray(h0), jnp.asarray(q0)), check=False).state
            h1, q1 = (np.asarray(v, np.float64) for v in final)
            eps = _eps("float64")
            common = dict(case=scene_name, scheme=name, particles=particles, n=problem.model.n,
                          steps=plan.keep_steps, claim="moving-steady", seconds=time.perf_counter() - start)
            for prop, new, old, unit in (("steady depth kept", h1, h0, "m"), ("steady discharge kept", q1, q0, "m^2/s")):
                change = float(np.max(np.abs(new - old))) if np.all(np.isfinite(new)) else float("nan")
                scale = float(np.max(np.abs(old)))
                row = Row(prop, value=change, eps_scale=change / (eps * scale), unit=unit, **common)
                rows.append(_judge(row, value.claims, change <= KEEP_TOL * eps * scale,
                                   f"changed by {change:.3g} {unit} = {change / (eps * scale):.3g} eps*scale "
                                   f"> {KEEP_TOL} after {plan.keep_steps} steps"))
    return rows


def accuracy_runs(scheme, scene_name: str, n: int) -> list:
    """L1 error of ``h`` of ``scene_name`` at ``n`` particles (the steady state reached from the
    scene's start, or the reference time of an unsteady scene)."""
    start = time.perf_counter()
    result = simulate(scene_name, n, scheme=scheme)
    kind = "steady accuracy" if result.scene_spec.kind == "steady" else "unsteady accuracy"
    detail = "" if result.scene_spec.kind != "steady" or result.converged else "did not reach its steady state"
    return [Row(kind, case=scene_name, scheme=scheme_name(scheme), n=n, steps=result.steps,
                value=float(result.l1_error()), unit="m (L1 of h)", detail=detail,
                seconds=time.perf_counter() - start)], (scene_name, scheme_name(scheme), n, result.x,
                                                        np.asarray(result.h, np.float64))


def _time_per_step(scheme, n: int, steps: int) -> float:
    """Seconds per step of ``steps`` warm first-order Euler steps of ``bump-subcritical`` (best of
    three; the states are not checked: a scheme that breaks down is timed all the same)."""
    problem = setup("bump-subcritical", n, scheme=scheme)
    jax.block_until_ready(problem.rollout(steps, check=False).state)
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        jax.block_until_ready(problem.rollout(steps, check=False).state)
        best = min(best, time.perf_counter() - t0)
    return best / steps


def cost_runs(schemes, plan: Plan = DEFAULT) -> list:
    """Time per step (first order, Euler, ``bump-subcritical``, warm, best of three) at each of
    ``plan.cost_sizes``, and its ratio to :data:`BASELINE`'s."""
    rows = []
    for n in plan.cost_sizes:
        times = {}
        for scheme in (BASELINE,) + tuple(s for s in schemes if s != BASELINE):
            try:
                times[scheme_name(scheme)] = _time_per_step(scheme, n, plan.cost_steps)
            except JaxsphError as error:  # a scheme of one's own that cannot run the case: said, not judged
                rows.append(Row("cost", case="bump-subcritical", scheme=scheme_name(scheme), n=n,
                                detail=f"not timed: {error}"))
        for name, seconds in times.items():
            rows.append(Row("cost", case="bump-subcritical", scheme=name, n=n, steps=plan.cost_steps,
                            value=seconds / times[BASELINE], unit=f"x {BASELINE}",
                            detail=f"{seconds * 1e6:.1f} us per step", seconds=seconds))
    return rows


__all__ = ["COLUMNS", "DEFAULT", "QUICK", "Plan", "Row", "accuracy_runs", "closed_runs", "cost_runs",
           "keep_runs", "lake_runs", "scheme_name"]
