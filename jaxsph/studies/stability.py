"""Stability study: adversarial cases run long, every scheme x integrator where it applies.

``jaxsph study stability`` (and :func:`stability_study`) tries hard to break the solver: dry beds
with a 1e-10 m film, the emerged lake for 100 000 steps, a double rarefaction that dries the middle
of a channel, dams onto a beach and onto a cliff, a current over a discontinuous step, the
transcritical flow with a shock for a long time, Thacker's bowl for 10 periods, 45 % jitter, the
narrowest kernel the neighbourhood allows, CFL 1, and float32 beside float64.

Each run is ONE jitted ``lax.while_loop`` (:func:`tracked_run`) that keeps, over every step, the
smallest depth ``min_i h_i``, a finite flag (the loop stops at the first non-finite state, whose
minimum depth is not counted), the step count and, for lakes, the largest
``max_i |H_i - H_i(0)|`` and ``max_i |q_i|``. A blow-up never raises: it is a row with
``finite = False`` and ``passed = False``. At the end, on the host in float64::

    mass   M = sum_i w_i h_i
    energy E = sum_i w_i (q_i^2 / (2 h_i) + g h_i^2 / 2 + g h_i Z_i)    (kinetic 0 where h_i <= 0)

with ``w_i`` the model's volumes (:attr:`jaxsph.Problem.w`) and ``Z`` from the scene's datum
(``min Z = 0``); ``mass_rel_change = (M - M0) / M0``, ``energy_rel_change = (E - E0) / E0``.

Criteria (a run passes when every check that applies to its case holds):

* always: every state finite, ``min h >= 0`` after every step, the run reached its end;
* ``mass`` (closed boundaries: walls, periodic): ``|M - M0| / M0 <= 1e-12`` (float64),
  ``<= 1e3 eps32 = 1.19e-4`` (float32);
* ``energy`` (dam breaks: a step in depth at rest between walls, whose exact entropy solution
  loses energy): ``E <= E0 (1 + 1e-12)`` (float64), ``E <= E0 (1 + 1e3 eps32)`` (float32);
* ``rest`` (lakes at rest): ``max_i |H_i - H_i(0)| <= 1e-13`` m and ``max_i |q_i| <= 1e-13``
  m^2/s over every step (float64), both ``<= 1e3 eps32 max_i H_i(0)`` (float32).

A scheme is judged against its own claims (``Scheme.claims``): ``rest`` applies to those that
claim ``wet-dry-lake`` (the lakes here are emerged), ``mass`` to those that claim ``mass``
(:data:`~jaxsph.studies.stability_cases.CLAIMED_BY`); a scheme of one's own claims nothing unless
it says so.

"The narrowest kernel the neighbourhood allows" (:func:`narrowest_ratio`): the support radius
``kappa l`` must reach the neighbouring particle across the widest gap (ghost mirrors included),
else a particle has no neighbour; the case takes ``kappa l = 1.1 x`` that gap, i.e.
``ratio = l / dx = 0.55`` on a lattice with the Wendland C2 kernel (``kappa = 2``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._compile import jit
from .._errors import JaxsphError
from .._progress import Progress
from .._user_files import is_file_spec
from ..api import DEFAULT_CFL, make_particles, setup
from ..model import State
from ..scenes import get_scene
from ..schemes import get_scheme
from ..space.weights import Voronoi
from ..stepping.integrators import get_integrator
from ..stepping.step import cfl_attempt, cfl_step, keep_if, step
from ._workers import process_pool
from . import tables
from .stability_cases import (ALL_INTEGRATORS, ALL_SCHEMES, CASES, CHECKS, CLAIMED_BY, DRY_DAM, KERNEL_SCHEMES,
                              Case, narrowest_ratio)

COLUMNS = ("case", "scheme", "integrator", "finite", "min_h", "mass_rel_change",
           "energy_rel_change", "rest_drift", "steps", "passed")

EPS32 = float(np.finfo(np.float32).eps)
#: float64 bounds (units of the problem: relative mass and energy, metres of surface)
MASS_TOL = 1e-12
ENERGY_TOL = 1e-12
REST_TOL = 1e-13
#: float32 bounds, in float32 eps units (relative; the rest bound times max H(0))
FLOAT32_TOL = 1e3 * EPS32
#: a run to a final time gives up (passed = False) after this many times its first CFL steps
STEP_CAP_FACTOR = 100



# -- one run -------------------------------------------------------------------------------------


class Track(NamedTuple):
    """Carry of :func:`tracked_run`: what is kept over every step."""

    state: State
    t: jnp.ndarray
    steps: jnp.ndarray
    finite: jnp.ndarray  # every state so far finite
    min_h: jnp.ndarray  # min_i h_i over every finite state
    drift: jnp.ndarray  # max_i |H_i - H_i(0)| over every finite state
    max_q: jnp.ndarray  # max_i |q_i| over every finite state
    shrink: jnp.ndarray  # factor on the next CFL step (jaxsph.stepping.step.cfl_attempt)


def tracked_run(problem, *, integrator="euler", cfl=DEFAULT_CFL, dt=None, t_final=None,
                max_steps: int, max_dt=None) -> Track:
    """Run ``problem`` from its initial state until ``t_final`` (the last step shortened to land
    on it) or for ``max_steps`` steps, whichever comes first, stopping early at the first
    non-finite state. One jitted ``lax.while_loop``; never raises on a blow-up.

    ``dt`` fixes the step (else CFL steps, capped at ``max_dt``).
    """
    model = problem.model
    method = get_integrator(integrator)
    dtype = model.dtype
    t_stop = jnp.asarray(np.inf if t_final is None else t_final, dtype)

    @jit
    def run(state0, params, t_stop, limit):
        frozen = model.freeze(params)
        surface0 = state0.h + params.topography

        def cond(c: Track):
            return c.finite & (c.t < t_stop) & (c.steps < limit)

        def body(c: Track):
            if dt is None:  # CFL steps, retried where a later stage breaks the CFL condition
                a = cfl_attempt(model, frozen, c.state, c.t, c.shrink, integrator=method, cfl=cfl,
                                t_stop=t_stop, max_dt=max_dt)
                out, ok, shrink = a.out, a.accepted, a.shrink
            else:
                out = step(model, frozen, c.state, c.t, integrator=method, dt=dt, t_stop=t_stop)
                ok, shrink = jnp.asarray(True), c.shrink
            s = keep_if(ok, out.state, c.state)
            t = jnp.where(ok, out.t, c.t)
            finite = jnp.all(jnp.isfinite(s.h)) & jnp.all(jnp.isfinite(s.q)) & jnp.isfinite(t)

            def keep(old, new):
                return jnp.where(finite, jnp.maximum(old, new), old)

            return Track(s, t, c.steps + ok, finite,
                         jnp.where(finite, jnp.minimum(c.min_h, jnp.min(s.h)), c.min_h),
                         keep(c.drift, jnp.max(jnp.abs(s.h + params.topography - surface0))),
                         keep(c.max_q, jnp.max(jnp.abs(s.q))), shrink)

        zero = jnp.zeros((), dtype)
        start = Track(state0, zero, jnp.asarray(0), jnp.asarray(True), jnp.min(state0.h), zero,
                      jnp.max(jnp.abs(state0.q)), jnp.ones((), dtype))
        return jax.lax.while_loop(cond, body, start)

    return run(problem.state0, problem.params, t_stop, jnp.asarray(int(max_steps)))


def mass(w, h) -> float:
    """``sum_i w_i h_i`` (float64)."""
    return float(np.sum(np.asarray(w, np.float64) * np.asarray(h, np.float64)))


def energy(w, h, q, Z, g) -> float:
    """``sum_i w_i (q_i^2 / (2 h_i) + g h_i^2 / 2 + g h_i Z_i)``, kinetic 0 where ``h_i <= 0``."""
    h, q, Z, w = (np.asarray(v, np.float64) for v in (h, q, Z, w))
    wet = h > 0
    kinetic = np.where(wet, q * q / (2.0 * np.where(wet, h, 1.0)), 0.0)
    return float(np.sum(w * (kinetic + 0.5 * g * h * h + g * h * Z)))


@dataclass
class Row:
    """One run of the study (``None``: the check does not apply to the case)."""

    case: str
    scheme: str
    integrator: str
    finite: bool | None
    min_h: float | None
    mass_rel_change: float | None
    energy_rel_change: float | None
    rest_drift: float | None
    steps: int
    passed: bool
    failures: tuple = ()
    max_q: float | None = None
    t: float | None = None
    seconds: float = 0.0

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in COLUMNS}


def tolerances(dtype: str, surface_scale: float = 1.0) -> dict:
    """Bounds per check (see the module docstring); ``surface_scale`` = ``max_i H_i(0)``."""
    if dtype == "float32":
        return {"mass": FLOAT32_TOL, "energy": FLOAT32_TOL, "rest": FLOAT32_TOL * surface_scale}
    return {"mass": MASS_TOL, "energy": ENERGY_TOL, "rest": REST_TOL}


def _step_cap(problem, case: Case, cfl: float) -> int:
    """Steps allowed: the fixed count, ``t_final / dt`` for a fixed step, else
    ``STEP_CAP_FACTOR`` times ``t_final`` over the first CFL step (a collapsing step is a failure,
    not a hang)."""
    if case.steps is not None:
        return int(case.steps)
    if case.dt is not None:
        return int(math.ceil(case.t_final / case.dt)) + 1
    rate = problem.tendency().rate
    dt0 = float(cfl_step(rate, cfl))
    if problem.scene.max_dt is not None:
        dt0 = min(dt0, float(problem.scene.max_dt))
    return max(1000, int(STEP_CAP_FACTOR * case.t_final / dt0))


def build_problem(case: Case, scheme: str):
    """The case's :class:`jaxsph.Problem` for ``scheme``."""
    scene = get_scene(case.scene)
    ratio = case.ratio
    if ratio == "narrowest":
        ratio = narrowest_ratio(make_particles(scene, case.particles, case.jitter, case.seed))
    return setup(scene, case.particles, scheme=scheme, ratio=float(ratio), jitter=case.jitter,
                 seed=case.seed, dtype=case.dtype)


def run_case(case: Case, scheme: str, integrator: str) -> Row:
    """Run one case with one scheme and integrator and judge it (see the module docstring)."""
    start = time.perf_counter()
    problem = build_problem(case, scheme)
    scene = problem.scene
    cap = _step_cap(problem, case, case.cfl)
    out = tracked_run(problem, integrator=integrator, cfl=case.cfl, dt=case.dt,
                      t_final=case.t_final, max_steps=cap, max_dt=scene.max_dt)
    jax.block_until_ready(out)
    w = problem.w
    Z = np.asarray(problem.params.topography, np.float64)
    h0, q0 = (np.asarray(v, np.float64) for v in problem.state0)
    h1, q1 = (np.asarray(v, np.float64) for v in out.state)
    finite = bool(out.finite)
    steps, t = int(out.steps), float(out.t)
    tol = tolerances(case.dtype, float(np.max(h0 + Z)))
    values = {"mass": None, "energy": None, "rest": None}
    checks = case.checks_for(scheme)
    if finite:
        if "mass" in checks:
            m0 = mass(w, h0)
            values["mass"] = (mass(w, h1) - m0) / m0
        if "energy" in checks:
            e0 = energy(w, h0, q0, Z, scene.g)
            values["energy"] = (energy(w, h1, q1, Z, scene.g) - e0) / e0
        if "rest" in checks:
            values["rest"] = float(out.drift)
    failures = []
    if not finite:
        failures.append(f"non-finite after step {steps} (t = {t:.6g})")
    min_h = float(out.min_h)
    if not min_h >= 0:
        failures.append(f"negative depth {min_h:.3e}")
    if finite:
        if case.steps is None and t < case.t_final:
            failures.append(f"stopped at t = {t:.6g} < {case.t_final:.6g} after {steps} steps")
        if values["mass"] is not None and not abs(values["mass"]) <= tol["mass"]:
            failures.append(f"mass changed by {values['mass']:+.2e} > {tol['mass']:.0e}")
        if values["energy"] is not None and not values["energy"] <= tol["energy"]:
            failures.append(f"energy rose by {values['energy']:+.2e} > {tol['energy']:.0e}")
        if values["rest"] is not None and not values["rest"] <= tol["rest"]:
            failures.append(f"lake drifted by {values['rest']:.2e} m > {tol['rest']:.0e} m")
        if values["rest"] is not None and not float(out.max_q) <= tol["rest"]:
            failures.append(f"lake moved: max |q| = {float(out.max_q):.2e} m^2/s > {tol['rest']:.0e}")
    return Row(case.name, getattr(scheme, "name", scheme), integrator, finite, min_h, values["mass"], values["energy"],
               values["rest"], steps, not failures, tuple(failures),
               max_q=float(out.max_q) if "rest" in checks else None, t=t,
               seconds=time.perf_counter() - start)


# -- the study -----------------------------------------------------------------------------------


def _selection(names, known: tuple, what: str, check) -> tuple:
    if names is None:
        return known
    if isinstance(names, str):
        names = [n.strip() for n in names.split(",") if n.strip()]
    names = tuple(names)
    if not names:
        raise JaxsphError(f"no {what} given; choose from: {', '.join(known)}")
    for n in names:
        check(n)
    return names


def _user_schemes(schemes) -> tuple:
    """The selection's schemes that are not built in (a :class:`~jaxsph.schemes.Scheme` value or
    ``"path/file.py:NAME"``), loaded once."""
    return tuple(get_scheme(s) for s in schemes if not (isinstance(s, str) and s in ALL_SCHEMES))


def _takes(case: Case, scheme) -> bool:
    """Whether a user's ``scheme`` runs in ``case``: in every case open to all schemes, and in
    those open to the kernel schemes where its weights are not ``fv``'s Voronoi cells; it is
    judged against its own claims, as every scheme is."""
    if case.schemes == ALL_SCHEMES:
        return True
    return case.schemes == KERNEL_SCHEMES and not isinstance(scheme.weights, Voronoi)


def plan(quick: bool = False, schemes=None, integrators=None, cases=CASES) -> list:
    """``(case, scheme, integrator)`` runs of the study: every applicable pair at full size; in
    quick mode each case's ``quick_pairs`` (or, when the selection removes them all, its first
    applicable scheme and integrator), every case at least once where the selection allows.
    A user's scheme (:func:`_takes`) runs with every integrator, or in quick mode with the
    case's first. A selection that leaves no run is refused."""
    # names are checked here, files loaded (and run) once, by _user_schemes
    schemes = _selection(schemes, ALL_SCHEMES, "schemes", lambda s: is_file_spec(s) or get_scheme(s))
    integrators = _selection(integrators, ALL_INTEGRATORS, "integrators", get_integrator)
    users = _user_schemes(schemes)
    runs = []
    for case in cases:
        sized = case.sized(quick)
        ok_s = [s for s in case.schemes if s in schemes]
        ok_i = [i for i in case.integrators if i in integrators]
        own = [u for u in users if _takes(case, u)]
        if not ok_i or not (ok_s or own):
            continue
        known = {(s, i) for s, i, _ in case.known_failures}
        if quick:
            pairs = [(s, i) for s, i in case.quick_pairs if s in ok_s and i in ok_i]
            pairs = pairs or ([(ok_s[0], ok_i[0])] if ok_s else [])
            pairs += [(u, ok_i[0]) for u in own]
        else:
            pairs = [(s, i) for s in ok_s for i in ok_i if (s, i) not in known]
            pairs += [(u, i) for u in own for i in ok_i]
        runs += [(sized, s, i) for s, i in pairs]
    if not runs:
        raise JaxsphError("the selection of schemes and integrators leaves no run of the study")
    return runs


def _run_job(job) -> "Row":
    """One run in a worker process (:func:`jaxsph.studies._workers.process_pool`)."""
    index, quick, scheme, integrator = job
    return run_case(CASES[index].sized(quick), scheme, integrator)


def stability_study(quick: bool = False, schemes=None, integrators=None, progress: bool = True,
                    cases=CASES, workers: int = 1) -> list:
    """Run the stability study and return one :class:`Row` per (case, scheme, integrator).

    ``quick=True`` runs a small version of every case (about a minute on 2 cores);
    ``schemes``/``integrators`` (names or comma-separated strings) restrict the sweep.
    ``workers > 1`` runs the built-in cases in that many processes (compilation, which
    dominates, is single-threaded); rows come back in plan order either way.
    """
    workers = int(workers)
    if workers < 1:
        raise JaxsphError(f"workers must be at least 1, got {workers}")
    runs = plan(quick, schemes, integrators, cases)
    with Progress(len(runs), label="stability", enabled=progress) as bar:
        rows = []
        total_steps = 0
        named = all(isinstance(scheme, str) for _, scheme, _ in runs)  # a worker reloads by name
        if workers > 1 and cases is CASES and len(runs) > 1 and named:
            index = {case.name: k for k, case in enumerate(CASES)}
            jobs = [(index[case.name], quick, scheme, integrator) for case, scheme, integrator in runs]
            with process_pool(workers) as pool:
                for k, row in enumerate(pool.map(_run_job, jobs)):
                    total_steps += row.steps
                    rows.append(row)
                    bar.update(k + 1, total_steps)
        else:
            for k, (case, scheme, integrator) in enumerate(runs):
                bar.label = f"stability {case.name} {getattr(scheme, 'name', scheme)} {integrator}"
                bar.update(k, total_steps)
                row = run_case(case, scheme, integrator)
                total_steps += row.steps
                rows.append(row)
        bar.label = "stability"
        bar.update(len(runs), total_steps)
    return rows


# -- output --------------------------------------------------------------------------------------


def _cell(value, fmt):
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "NO"
    return fmt.format(value)


_FORMATS = {"finite": "{}", "min_h": "{:.3e}", "mass_rel_change": "{:+.2e}",
            "energy_rel_change": "{:+.2e}", "rest_drift": "{:.2e}", "steps": "{}"}

CRITERIA = (
    f"Criteria: finite, min h >= 0 after every step; mass |M - M0|/M0 <= {MASS_TOL:.0e} with "
    f"closed boundaries; dam-break energy E <= E0 (1 + {ENERGY_TOL:.0e}); lake drift "
    f"max |H - H0| <= {REST_TOL:.0e} m and max |q| <= {REST_TOL:.0e} m^2/s over every step "
    f"(only for schemes that claim it: each scheme is judged against its own claims, and naive and "
    f"poster do not claim wet/dry lakes). float32: {FLOAT32_TOL:.2e} = 1e3 eps32 "
    "relative (drift: times max H0). '-': the check does not apply to the case."
)


def markdown_table(rows) -> str:
    """The rows as a markdown table (with a ``why`` column for failed runs)."""
    cells = [[row.case, row.scheme, row.integrator]
             + [_cell(getattr(row, k), _FORMATS[k]) for k in COLUMNS[3:-1]]
             + ["yes" if row.passed else "**NO**", "; ".join(row.failures)] for row in rows]
    return tables.markdown_table(list(COLUMNS) + ["why"], cells)


def known_failures(cases=CASES) -> list:
    """``(case, scheme, integrator, reason)`` of the baseline runs the study does not run
    because they are known to fail (``Case.known_failures``)."""
    return [(case.name, s, i, why) for case in cases for s, i, why in case.known_failures]


def summary(rows, cases=CASES) -> str:
    failed = [r for r in rows if not r.passed]
    count = len({r.case for r in rows})
    text = (f"{len(rows) - len(failed)} of {len(rows)} runs passed ({count} cases)"
            + ("" if not failed else "; failed: " + ", ".join(
                f"{r.case} {r.scheme} {r.integrator}" for r in failed)))
    known = known_failures(cases)
    if known:
        text += "\nNot run, known to fail: " + "; ".join(f"{c} {s} {i} ({why})" for c, s, i, why in known)
    return text


def write_stability(rows, out_dir) -> tuple:
    """Write ``out_dir/stability.csv`` (columns ``COLUMNS``; empty where a check does not apply)
    and ``out_dir/stability.md``; returns both paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = tables.write_csv(out / "stability.csv", COLUMNS, [row.as_dict() for row in rows])
    md_path = out / "stability.md"
    md_path.write_text("# Stability study\n\n" + CRITERIA + "\n\n" + markdown_table(rows) + "\n\n"
                       + summary(rows) + "\n")
    return csv_path, md_path


__all__ = ["CASES", "CHECKS", "CLAIMED_BY", "COLUMNS", "Case", "DRY_DAM", "Row", "narrowest_ratio",
           "run_case", "stability_study", "tracked_run", "write_stability"]
