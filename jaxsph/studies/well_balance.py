"""The well-balancedness study: every scheme measured on equal terms and judged by its own claims.

``jaxsph study well-balance`` (and :func:`well_balance_study`) takes built-in schemes, scheme
values and ``path/file.py:NAME`` schemes alike and measures, in compiled loops:

* **lake at rest** (:func:`lake_runs`): the three lakes ``lake-immersed``, ``lake-emerged`` (dry
  crest) and ``lake-step`` (a discontinuous bed), each also with the bed shifted by 1, 5 and
  100 m (the datum), on the lattice, on 30 % and 45 % jittered particles and on a particle set
  you pass; by default in float64 with Euler, SSP-RK2 and SSP-RK3 at first order and SSP-RK3 at
  second order (where the scheme supports it), and in float32 with Euler (``Plan.lake_runs``
  chooses). One program per (scheme, particle set, dtype, integrator, order)
  advances the twelve lakes as one ``vmap`` for a fixed number of steps with the fixed step
  ``dt = CFL / max_i rate_i`` of the start, and keeps, over every step, ``max_i |H_i - H_i(0)|``
  and ``max_i |q_i|``. Reported in units of ``eps * scale`` (``scale = max_i H_i(0)`` for the
  surface, ``scale * sqrt(g scale)`` for the discharge); "exact" when 0.
* **conservation** (:func:`closed_runs`): relative mass change ``|M - M0| / M0`` of a dam break
  onto a dry bed and of one running up a dry beach, between walls; the momentum
  ``|sum_i w_i q_i|`` left after a symmetric hump of water has spread over a flat bed between
  walls (zero by symmetry), relative to ``sum_i w_i h_i sqrt(g max h)``;
* **positivity**: ``min_i h_i`` over every step of the two dam breaks (the dry bed at CFL 1);
* **moving steady states** (:func:`keep_runs`): started from the exact subcritical and
  supercritical flows over the bump, ``max |h - h(0)|`` and ``max |q - q(0)|`` after a number of
  steps (lattice and 30 % jitter), in ``eps * scale``; and (:func:`accuracy_runs`) the L1 error of
  ``h`` of the steady state reached from the lake at rest, for the four bump flows at three
  particle counts, with the observed order;
* **unsteady accuracy**: L1 error of ``h`` of ``dam-stoker`` and ``thacker`` at their reference
  times;
* **cost** (:func:`cost_runs`): time per step at N = 1 000 and 10 000 relative to ``naive``
  (first order, Euler, warm, best of three), run after everything else, alone.

A property is *judged* only for the schemes that claim it (``Scheme.claims``;
:data:`jaxsph.schemes.CLAIMS` says what each means), by these criteria:

==================  ===========================================================================
claim               passes when
==================  ===========================================================================
``lake-at-rest``    ``lake-immersed`` and ``lake-step``: both maxima exactly 0 over every step,
                    every particle set, dtype, integrator and order; with every datum shift
                    where the scheme is datum-free (``Scheme.datum_free``)
``wet-dry-lake``    the same for ``lake-emerged``
``mass``            ``|M - M0| / M0 <= 1e-12`` in both dam breaks
``positive``        every state finite and ``min h >= 0`` after every step, the run complete
``moving-steady``   both maxima ``<= 4096 eps * scale`` (``scale``: ``max h(0)``, ``max |q(0)|``)
==================  ===========================================================================

A lake whose start is not exactly at rest in its dtype (where no float depth puts ``h + Z`` on
the level: :func:`jaxsph.scenes.scene.exact_rest_depth`) is measured but not judged, and says so.
The accuracy and cost measurements are reported, never judged. The study fails (exit status 1)
when a scheme fails one of its own claims, and the report names each failing run.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import JaxsphError
from .._progress import Progress
from .._user_files import is_file_spec
from ..api import setup, simulate
from ..model import Frozen, State
from ..scenes import get_scene
from ..scenes.adversarial import BEACH, DRY_DAM
from ..scenes.scene import Scene, exact_rest_depth
from ..schemes import SCHEMES, get_scheme
from ..space.boundaries import Wall
from ..space.particles import ParticleSet
from ..stepping.integrators import get_integrator
from ..stepping.step import step
from . import tables
from ._workers import process_pool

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
    #: (dtype, integrator, order) of the lake runs; order 2 only where the scheme has it
    lake_runs: tuple = (("float64", "euler", 1), ("float64", "ssprk2", 1), ("float64", "ssprk3", 1),
                        ("float32", "euler", 1), ("float64", "ssprk3", 2))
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
             lake_runs=(("float64", "euler", 1), ("float32", "euler", 1), ("float64", "ssprk2", 2)),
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


def _particle_set(name: str, n: int, user_particles):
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
    label, jitter, given = _particle_set(particles, plan.lake_particles, user_particles)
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
    from .stability import mass, tracked_run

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


def cost_runs(schemes, plan: Plan = DEFAULT) -> list:
    """Time per step (first order, Euler, ``bump-subcritical``, warm, best of three) at each of
    ``plan.cost_sizes``, and its ratio to :data:`BASELINE`'s."""
    rows = []
    for n in plan.cost_sizes:
        times = {}
        for scheme in (BASELINE,) + tuple(s for s in schemes if s != BASELINE):
            problem = setup("bump-subcritical", n, scheme=scheme)
            jax.block_until_ready(problem.rollout(plan.cost_steps).state)
            best = math.inf
            for _ in range(3):
                t0 = time.perf_counter()
                jax.block_until_ready(problem.rollout(plan.cost_steps).state)
                best = min(best, time.perf_counter() - t0)
            times[scheme_name(scheme)] = best / plan.cost_steps
        for name, seconds in times.items():
            rows.append(Row("cost", case="bump-subcritical", scheme=name, n=n, steps=plan.cost_steps,
                            value=seconds / times[BASELINE], unit=f"x {BASELINE}",
                            detail=f"{seconds * 1e6:.1f} us per step", seconds=seconds))
    return rows


# -- the study ---------------------------------------------------------------------------------


def _selected(schemes) -> tuple:
    """The study's schemes: names, ``path/file.py:NAME`` or scheme values (default: every
    built-in scheme); each checked (a file loaded) before anything runs."""
    if schemes is None:
        return tuple(SCHEMES)
    if isinstance(schemes, str):
        schemes = [s.strip() for s in schemes.split(",") if s.strip()]
    schemes = tuple(schemes)
    if not schemes:
        raise JaxsphError(f"no schemes given; choose from: {', '.join(SCHEMES)} or FILE.py:NAME")
    names = [scheme_name(s) for s in schemes]  # loads files, refuses unknown names
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise JaxsphError(f"the schemes must have distinct names; given twice: {', '.join(repeated)}")
    return schemes


def plan_jobs(schemes, plan: Plan = DEFAULT, user_particles: ParticleSet | None = None) -> list:
    """The study's runs, as ``(kind, scheme, *arguments)`` tuples (the cost runs come after)."""
    jobs = []
    sets = plan.lake_sets + (("user",) if user_particles is not None else ())
    for scheme in schemes:
        orders = get_scheme(scheme).orders
        jobs += [("lake", scheme, s, d, i, o) for s in sets for d, i, o in plan.lake_runs if o in orders]
        jobs += [("closed", scheme)] if plan.closed else []
        jobs += [("keep", scheme)] if plan.keep_sets else []
        jobs += [("accuracy", scheme, scene, n) for scene in plan.steady_scenes for n in plan.steady_sizes]
        jobs += [("accuracy", scheme, scene, plan.unsteady_particles) for scene in plan.unsteady_scenes]
    return jobs


def run_job(job, plan: Plan = DEFAULT, user_particles: ParticleSet | None = None):
    """One job of :func:`plan_jobs`: ``(rows, extras)`` (lake histories or a steady profile). A
    run that jaxsph refuses (a scheme of one's own that cannot run the case) is a failed row."""
    kind, scheme, *args = job
    try:
        if kind == "lake":
            return lake_runs(scheme, *args, plan=plan, user_particles=user_particles)
        if kind == "closed":
            return closed_runs(scheme, plan), None
        if kind == "keep":
            return keep_runs(scheme, plan), None
        rows, profile = accuracy_runs(scheme, *args)
        return rows, profile
    except JaxsphError as error:
        case = " ".join(str(a) for a in args) or kind
        return [Row(kind, case=case, scheme=scheme_name(scheme), claim="(runs)", judged=True, passed=False,
                    detail=f"refused: {error}")], None


def _pool_job(packed):
    job, plan, user_particles = packed
    return run_job(job, plan, user_particles)


@dataclass
class Report:
    """What :func:`well_balance_study` measured: every row, the lake histories and the steady
    profiles (for the figures), and the failures of claims."""

    rows: list
    schemes: tuple
    plan: Plan
    histories: dict = field(default_factory=dict)
    profiles: list = field(default_factory=list)
    seconds: float = 0.0

    @property
    def failures(self) -> list:
        """The judged rows that failed (a scheme failing one of its own claims)."""
        return [r for r in self.rows if r.judged and not r.passed]

    @property
    def passed(self) -> bool:
        return not self.failures

    def failure_lines(self) -> list:
        return [f"{r.scheme} fails '{r.claim}': {r.property}, {r.case}, {r.particles}, {r.dtype}, "
                f"{r.integrator}, order {r.order}, N = {r.n}: {r.detail}" for r in self.failures]


def well_balance_study(schemes=None, quick: bool = False, plan: Plan | None = None,
                       particles: ParticleSet | None = None, workers: int = 1, progress: bool = True,
                       out=None) -> Report:
    """Measure every property of the module docstring for ``schemes`` (names, ``FILE.py:NAME``
    or :class:`~jaxsph.schemes.Scheme` values; default: the built-in ones) and judge each scheme
    by its own claims. ``quick=True`` (or ``plan=QUICK``) is the small version; ``particles``
    adds a particle set of your own on the lakes' domain ``(0, 25)``. ``workers > 1`` runs the
    jobs in that many processes where every scheme is a name or a file (the cost runs stay in
    this process, alone). ``out``: write the files (:func:`write_report`) there.
    """
    started = time.perf_counter()
    plan = plan or (QUICK if quick else DEFAULT)
    schemes = _selected(schemes)
    workers = int(workers)
    if workers < 1:
        raise JaxsphError(f"workers must be at least 1, got {workers}")
    if particles is not None:
        if not isinstance(particles, ParticleSet):
            raise JaxsphError(f"particles must be a jaxsph ParticleSet, got {type(particles).__name__}")
        plan = replace(plan, lake_particles=particles.n)
    jobs = plan_jobs(schemes, plan, particles)
    report = Report([], schemes, plan)
    pooled = workers > 1 and all(isinstance(s, str) for s in schemes)
    pool = process_pool(workers) if pooled else None
    with Progress(len(jobs) + 1, label="well-balance", enabled=progress) as bar:
        results = (pool.map(_pool_job, [(j, plan, particles) for j in jobs]) if pooled
                   else (run_job(j, plan, particles) for j in jobs))
        steps = 0
        for k, (rows, extras) in enumerate(results):
            if not pooled and k + 1 < len(jobs):
                bar.label = f"well-balance {scheme_name(jobs[k + 1][1])} {jobs[k + 1][0]}"
            report.rows += rows
            steps += sum(r.steps for r in rows)
            if isinstance(extras, dict):
                report.histories.update(extras)
            elif extras is not None:
                report.profiles.append(extras)
            bar.update(k + 1, steps)
        if pool is not None:
            pool.shutdown()
        bar.label = "well-balance cost"
        report.rows += cost_runs(schemes, plan)
        bar.label = "well-balance"
        bar.update(len(jobs) + 1, steps)
    report.seconds = time.perf_counter() - started
    if out is not None:
        write_report(report, out)
    return report


# -- the report --------------------------------------------------------------------------------


def _base(case: str) -> str:
    return case.split(" +")[0]


#: the summary's lines: (label, rows it takes, what the cell shows)
def _summary_lines(plan: Plan) -> list:
    lake = ("lake surface", "lake discharge")
    lines = [
        ("lake at rest, wet (immersed, step)", lambda r: r.property in lake and r.case in ("lake-immersed", "lake-step"), "eps"),
        ("lake at rest, wet/dry (emerged)", lambda r: r.property in lake and r.case == "lake-emerged", "eps"),
        ("lakes with the bed + 1, 5, 100 m", lambda r: r.property in lake and " +" in r.case, "eps"),
        ("mass, closed (relative)", lambda r: r.property == "mass", "value"),
        ("positivity: min h [m]", lambda r: r.property == "positivity", "min"),
        ("momentum, flat bed (relative)", lambda r: r.property == "momentum", "value"),
        ("moving steady state kept", lambda r: r.property.startswith("steady") and r.property.endswith("kept"), "eps"),
    ]
    top = max(plan.steady_sizes, default=0)
    for scene in plan.steady_scenes:
        lines.append((f"L1 {scene}, N = {top}",
                      lambda r, s=scene: r.property == "steady accuracy" and r.case == s and r.n == top, "value"))
        lines.append((f"observed order {scene}", ("order", scene), "order"))
    for scene in plan.unsteady_scenes:
        lines.append((f"L1 {scene}, N = {plan.unsteady_particles}",
                      lambda r, s=scene: r.property == "unsteady accuracy" and r.case == s, "value"))
    for n in plan.cost_sizes:
        lines.append((f"time per step / {BASELINE}, N = {n}", lambda r, n=n: r.property == "cost" and r.n == n, "value"))
    return lines


def _verdict(rows) -> str:
    judged = [r for r in rows if r.judged]
    if not judged:
        return "not claimed" if any(r.claim for r in rows) else ""
    return "pass" if all(r.passed for r in judged) else "**FAIL**"


def _worst(rows, what):
    values = [getattr(r, "eps_scale" if what == "eps" else "value") for r in rows]
    values = [v for v in values if v is not None]
    if not values:
        return None
    if any(v != v for v in values):
        return float("nan")
    return min(values) if what == "min" else max(values, key=abs)


def observed_orders(report: Report) -> dict:
    """``{(scene, scheme): order}`` of the steady L1 errors over the plan's particle counts."""
    points: dict = {}
    for r in report.rows:
        if r.property == "steady accuracy" and r.value is not None and r.value > 0:
            points.setdefault((r.case, r.scheme), []).append((r.n, r.value))
    return {k: tables.observed_order(*np.array(v).T) for k, v in points.items() if len(v) >= 2}


def summary_table(report: Report) -> str:
    """The property x scheme table: each cell the measured number (worst over the runs; ``eps``:
    in units of eps * scale, "exact" for 0) and whether it passes the scheme's own claim."""
    names = [scheme_name(s) for s in report.schemes]
    orders = observed_orders(report)
    cells = []
    for label, select, what in _summary_lines(report.plan):
        line = [label]
        for name in names:
            if what == "order":
                o = orders.get((select[1], name))
                line.append("-" if o is None else f"{o:.2f}")
                continue
            rows = [r for r in report.rows if r.scheme == name and select(r)]
            worst = _worst(rows, what)
            if worst is None:
                line.append("-")
                continue
            text = ("non-finite" if worst != worst else
                    "exact" if worst == 0 and what == "eps" else
                    f"{worst:.2g} eps" if what == "eps" else f"{worst:.3g}")
            verdict = _verdict(rows)
            line.append(text + (f" ({verdict})" if verdict else ""))
        if any(c != "-" for c in line[1:]):  # a line the plan did not measure is left out
            cells.append(line)
    return tables.markdown_table(["property"] + names, cells)


def provenance() -> str:
    """Where the numbers come from: date, CPU, cores, load, versions (a Markdown list)."""
    import datetime
    import os
    import platform

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as file:
            cpu = next((line.split(":", 1)[1].strip() for line in file if line.startswith("model name")), cpu)
    except OSError:
        pass
    from .. import __version__

    return "\n".join([
        f"- date: {datetime.datetime.now().astimezone().isoformat(timespec='seconds')}",
        f"- machine: {cpu}, {os.cpu_count()} cores, load {' / '.join(f'{v:.2f}' for v in os.getloadavg())} (1/5/15 min) at the end",
        f"- python {platform.python_version()}, jax {jax.__version__}, jaxsph {__version__}",
    ])


def markdown(report: Report, command: str | None = None) -> str:
    """``report.md``: the summary table, the verdict, the criteria and the failures."""
    claims = "\n".join(f"- **{scheme_name(s)}**: {', '.join(sorted(get_scheme(s).claims)) or 'nothing'}"
                       + ("" if get_scheme(s).datum_free else " (not datum-free)") for s in report.schemes)
    verdict = ("Every scheme holds every claim it makes." if report.passed else
               f"{len(report.failures)} run(s) fail a claim of their own scheme:\n\n"
               + "\n".join(f"- {line}" for line in report.failure_lines()))
    plan = report.plan
    return (f"# Well-balancedness study\n\n{summary_table(report)}\n\n{verdict}\n\n"
            f"## What each scheme claims\n\n{claims}\n\n"
            "## How it was measured\n\n"
            f"Lakes: N = {plan.lake_particles}, {plan.lake_steps} fixed steps at CFL {LAKE_CFL}, "
            f"particle sets {', '.join(plan.lake_sets)}, runs (dtype, integrator, order) "
            f"{', '.join('/'.join(map(str, r)) for r in plan.lake_runs)}; 'eps' cells are the worst "
            "max |H - H0| / (eps max H0) or max |q| / (eps max H0 sqrt(g max H0)) over every step, "
            "'exact' when 0. Judged: exactly 0 for a claimed lake; mass within "
            f"{MASS_TOL:.0e}; min h >= 0 with every state finite; moving steady states within "
            f"{KEEP_TOL} eps * scale after {plan.keep_steps} steps (N = {plan.keep_particles}). "
            f"Accuracy: L1 of h, steady states reached from rest at N = {', '.join(map(str, plan.steady_sizes))}; "
            "cost: best of three warm rollouts of first-order Euler steps. 'not claimed': measured, not "
            "judged. Every run is a row of runs.csv.\n\n"
            f"Study time {report.seconds:.0f} s.\n\n" + provenance() + "\n"
            + (f"- command: `{command}`\n" if command else ""))


def _plots(report: Report, out: Path) -> list:
    from .plotting import ZERO_FLOOR, _figure, _save

    paths = []
    fig, ax = _figure(1, 1, (7, 4))
    ax = ax[0, 0]
    for name in (scheme_name(s) for s in report.schemes):
        mine = {k: v for k, v in report.histories.items() if k[0] == name}
        if not mine:
            continue
        key = max(mine, key=lambda k: float(np.nan_to_num(mine[k][1][-1], nan=np.inf)))
        steps, drift = mine[key]
        exact = bool(np.all(np.nan_to_num(drift, nan=1.0) == 0))
        ax.loglog(steps, np.maximum(np.nan_to_num(drift, nan=1.0), ZERO_FLOOR),
                  label=f"{name}: every lake exactly at rest" if exact else
                  f"{name}: {key[5]}, {key[1]}, {key[2]}, {key[3]}, order {key[4]}")
    ax.set_xlabel("step (non-finite states drawn at 1 m)")
    ax.set_ylabel("max |H - H0| so far [m]")
    ax.set_title(f"Each scheme's worst lake (exact zeros drawn at {ZERO_FLOOR:g})")
    ax.legend(fontsize=7)
    _save(fig, out / "lake-deviation.png")
    paths.append(out / "lake-deviation.png")

    scenes = report.plan.steady_scenes if report.plan.steady_sizes else ()
    for filename, draw in (("convergence.png", _draw_convergence), ("profiles.png", _draw_profiles)):
        if not scenes:
            continue
        fig, axes = _figure(1, len(scenes), (4 * len(scenes), 3.6))
        for ax, scene in zip(axes[0], scenes):
            draw(ax, report, scene)
        _save(fig, out / filename)
        paths.append(out / filename)
    return paths


def _draw_convergence(ax, report, scene):
    for name in (scheme_name(s) for s in report.schemes):
        pts = sorted((r.n, r.value) for r in report.rows
                     if r.property == "steady accuracy" and r.case == scene and r.scheme == name)
        if pts:
            ax.loglog(*np.array(pts).T, "o-", label=name)
    ax.set_title(f"{scene}: L1 error of h")
    ax.set_xlabel("N")
    ax.legend(fontsize=7)


def _draw_profiles(ax, report, scene):
    top = max(report.plan.steady_sizes)
    spec = get_scene(scene)
    for s, name, n, x, h in report.profiles:
        if s == scene and n == top:
            ax.plot(x, h, label=name, lw=1)
    xs = np.linspace(*spec.domain, 1000)
    zs = spec.topography(xs)
    ax.plot(xs, spec.exact(xs, zs, 0.0)[0], "k--", lw=0.8, label="exact")
    ax.set_title(f"{scene}, N = {top}: h")
    ax.set_xlabel("x [m]")
    ax.legend(fontsize=7)


def write_report(report: Report, out, command: str | None = None) -> tuple:
    """Write ``report.md``, ``runs.csv`` and the figures (``lake-deviation.png``,
    ``convergence.png``, ``profiles.png``) to the folder ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = tables.write_csv(out / "runs.csv", COLUMNS, [asdict(r) for r in report.rows])
    md_path = out / "report.md"
    md_path.write_text(markdown(report, command))
    return (md_path, csv_path, *_plots(report, out))


__all__ = ["DEFAULT", "QUICK", "Plan", "Report", "Row", "plan_jobs", "run_job", "summary_table",
           "well_balance_study", "write_report"]
