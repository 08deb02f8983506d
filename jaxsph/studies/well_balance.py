"""The well-balancedness study: every scheme measured on equal terms and judged by its own claims.

``jaxsph study well-balance`` (and :func:`well_balance_study`) takes built-in schemes, scheme
values and ``path/file.py:NAME`` schemes alike and measures, in compiled loops:

* **lake at rest** (:func:`lake_runs`): the three lakes ``lake-immersed``, ``lake-emerged`` (dry
  crest) and ``lake-step`` (a discontinuous bed), each also with the bed shifted by 1, 5 and
  100 m (the datum), on the lattice, on 30 % and 45 % jittered particles and on a particle set
  you pass; by default in float64 with Euler, SSP-RK2 and SSP-RK3 at first order and SSP-RK3 at
  second order (where the scheme supports it; on the lattice, the 45 % set and yours), and in
  float32 with Euler (``Plan.lake_runs``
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

import time
from dataclasses import dataclass, field, replace

from .._errors import JaxsphError
from .._progress import Progress
from ..schemes import SCHEMES, get_scheme
from ..space.particles import ParticleSet
from ._workers import process_pool
from .stability import _selection
from .well_balance_report import markdown, summary_table, write_report
from .well_balance_runs import (DEFAULT, QUICK, Plan, Row, accuracy_runs, closed_runs, cost_runs, keep_runs,
                                lake_runs, scheme_name)

# -- the study ---------------------------------------------------------------------------------


def _selected(schemes) -> tuple:
    """The study's schemes: names, ``path/file.py:NAME`` or scheme values (default: every
    built-in scheme); each checked (a file loaded) before anything runs."""
    schemes = _selection(schemes, tuple(SCHEMES), "schemes", scheme_name)  # loads files, refuses unknown names
    names = [scheme_name(s) for s in schemes]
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
        for dtype, integrator, order, *only in plan.lake_runs:  # (dtype, integrator, order[, sets])
            if order in orders:
                jobs += [("lake", scheme, s, dtype, integrator, order) for s in sets
                         if not only or s in only[0] or s == "user"]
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
        """One line per failure: the claim and the run, or the run a scheme could not make."""
        return [f"{r.scheme} could not run {r.property} {r.case}: {r.detail}" if r.claim == "(runs)" else
                f"{r.scheme} fails '{r.claim}': {r.property}, {r.case}, {r.particles}, {r.dtype}, "
                f"{r.integrator}, order {r.order}, N = {r.n}: {r.detail}" for r in self.failures]


def well_balance_study(schemes=None, quick: bool = False, plan: Plan | None = None,
                       particles: ParticleSet | None = None, workers: int = 1, progress: bool = True,
                       out=None) -> Report:
    """Measure every property of the module docstring for ``schemes`` (names, ``FILE.py:NAME``
    or :class:`~jaxsph.schemes.Scheme` values; default: the built-in ones) and judge each scheme
    by its own claims. ``quick=True`` (or ``plan=QUICK``) is the small version; ``particles``
    adds a particle set of your own on the lakes' domain ``(0, 25)`` (the lakes on the other sets
    then take its particle count). ``workers > 1`` runs the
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



__all__ = ["DEFAULT", "QUICK", "Plan", "Report", "Row", "markdown", "plan_jobs", "run_job", "scheme_name",
           "summary_table", "well_balance_study", "write_report"]
