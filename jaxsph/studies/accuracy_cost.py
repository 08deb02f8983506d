"""What accuracy costs in time: the accuracy-cost study (``jaxsph study accuracy-cost``).

A sweep of scenes x methods x particle counts (optionally x pair weights x jitter x kernel
ratio), where a *method* is a scheme, a spatial order (with its limiter) and an integrator.
Every run is measured against the scene's exact solution and timed:

* errors: L1 (``sum_i w_i |e_i| / L``) and L-infinity of ``h`` and ``q``;
* cost: steps, compile time (first call), warm wall time (median of ``repeats`` runs of the
  compiled problem, with its minimum and maximum), particle updates per second
  ``N steps / wall``, wall time per step;
* the price of balance: each run's wall time per step relative to ``naive`` (the consistent,
  unbalanced baseline) with the same order, integrator, particles and N.

:func:`write_accuracy_cost` writes ``runs.csv`` (one row per run), ``orders.md`` (observed
orders: least-squares slopes of ``-log L1(h)`` against ``log N``, per scene and method) and
``work-precision.png`` (L1 error of ``h`` against warm wall time, one line per method, one panel
per scene).
"""

from __future__ import annotations

import itertools
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._errors import JaxsphError, real_number
from .._progress import Progress
from ..api import run, setup
from ..stepping.integrators import default_integrator, get_integrator
from ..model import check_order
from ..space.reconstruction import get_limiter
from ..scenes import get_scene
from .._user_files import is_file_spec
from ..schemes import get_scheme
from ..space import norms
from . import plotting, tables

#: scene -> final time used by the study (``None``: the scene's own stop); steady bump cases
#: run to a fixed time past their spin-up instead of to the residual tolerance, which minmod's
#: residual does not always reach (the error has settled by then: see the README)
STUDY_TIMES = {"bump-subcritical": 250.0, "bump-transcritical": 250.0}


#: seconds of warm wall time after which a point stops repeating once it has two runs (the
#: median of two is their mean; the spread is still reported)
LONG_RUN = 2.0


@dataclass(frozen=True)
class Method:
    """A scheme at a spatial order (``limiter`` for order 2) with a time integrator."""

    scheme: object  # a name of jaxsph.SCHEMES, a jaxsph.schemes.Scheme or "path/file.py:NAME"
    order: int = 1
    integrator: str | None = None  # None: Euler at first order, SSP-RK3 at second
    limiter: str = "minmod"

    def __post_init__(self):
        if self.integrator is None:
            object.__setattr__(self, "integrator", default_integrator(self.order))
        if is_file_spec(self.scheme):  # a user's file is loaded (and run) once
            object.__setattr__(self, "scheme", get_scheme(self.scheme))

    @property
    def scheme_name(self) -> str:
        """The scheme's name (a user's :class:`~jaxsph.schemes.Scheme` by its ``name``)."""
        return getattr(self.scheme, "name", self.scheme)

    @property
    def label(self) -> str:
        space = "o1" if self.order == 1 else f"o2 {self.limiter}"
        return f"{self.scheme_name} {space} {self.integrator}"

    def check(self) -> "Method":
        check_order(get_scheme(self.scheme), self.order, self.limiter)
        get_integrator(self.integrator)
        get_limiter(self.limiter)
        return self


DEFAULT_SCENES = ("bump-subcritical", "bump-transcritical", "dam-stoker", "thacker", "simple-wave")
DEFAULT_SCHEMES = ("naive", "hydrostatic", "wb", "fv")
DEFAULT_SIZES = (50, 100, 200)
QUICK_SCENES = ("dam-stoker", "simple-wave")
QUICK_SCHEMES = ("naive", "hydrostatic")
QUICK_SIZES = (50, 100)


def default_methods(schemes=DEFAULT_SCHEMES, orders=(1, 2), integrators=None, limiters=("minmod",)):
    """First order with Euler (the poster's, and at first order both cheaper and more accurate
    than SSP-RK3 in every scene of the default sweep), second order with SSP-RK3 (SSP-RK2 at
    CFL 0.9 leaves a slowly decaying mode in the steady bump runs), unless ``integrators`` is
    given, in which case every order runs with every integrator except second order with Euler
    (not stable for the limited reconstruction)."""
    methods = []
    for scheme in schemes:
        for order in orders:
            if integrators is None:
                chosen = ("euler",) if order == 1 else ("ssprk3",)
            else:
                chosen = [i for i in integrators if not (order == 2 and i == "euler")]
            for integrator in chosen:
                for limiter in (limiters if order == 2 else ("minmod",)):
                    methods.append(Method(scheme, order, integrator, limiter))
    return tuple(methods)


@dataclass(frozen=True)
class Run:
    """One point of the sweep."""

    scene: str
    method: Method
    n: int
    weights: str | None = None
    jitter: float = 0.0
    ratio: float = 1.3


def plan(scenes=DEFAULT_SCENES, methods=None, sizes=DEFAULT_SIZES, weights=(None,), jitters=(0.0,),
         ratios=(1.3,), quick=False) -> list[Run]:
    """Every run of the sweep, checked before any runs (unknown names fail here, in one line)."""
    if quick:
        scenes = QUICK_SCENES if scenes == DEFAULT_SCENES else scenes
        sizes = QUICK_SIZES if sizes == DEFAULT_SIZES else sizes
        methods = default_methods(QUICK_SCHEMES) if methods is None else methods
    methods = default_methods() if methods is None else methods
    for scene in scenes:
        if get_scene(scene).exact is None:
            raise JaxsphError(f"scene {scene!r} has no exact solution to measure errors against")
    methods = tuple(m.check() for m in methods)
    sizes = tuple(int(n) for n in sizes)
    if any(n < 10 for n in sizes):
        raise JaxsphError(f"particle counts must be at least 10, got {sizes}")
    for jitter in jitters:  # the checks setup makes, before the first run rather than at it
        jitter = real_number(jitter, "jitter", at_least=0)
        if jitter >= 0.5:
            raise JaxsphError(f"jitter must be below 0.5 (a fraction of the spacing), got {jitter:g}")
    for ratio in ratios:
        real_number(ratio, "kernel ratio l/dx", above=0)
    runs = []
    for scene, method, w, jitter, ratio, n in itertools.product(scenes, methods, weights, jitters, ratios, sizes):
        if method.scheme_name == "fv" and w not in (None, "fv"):
            continue  # fv is its weights
        runs.append(Run(scene, method, n, w, float(jitter), float(ratio)))
    if not runs:
        raise JaxsphError("the selection leaves no run")
    return runs


def errors(result) -> dict:
    """L1 and L-infinity errors of ``h`` and ``q`` against the exact solution
    (:func:`jaxsph.space.norms.errors`)."""
    h_exact, q_exact = result.exact()
    return norms.errors(result.w, result.h, result.q, h_exact, q_exact)


def measure(point: Run, repeats: int = 3) -> dict:
    """Set up, compile and run ``point`` ``repeats`` times (twice only, once two runs took more
    than :data:`LONG_RUN` seconds together); one row of ``runs.csv`` (``repeats``: the runs done)."""
    m = point.method
    problem = setup(point.scene, point.n, scheme=m.scheme, order=m.order, limiter=m.limiter,
                    weights=point.weights, jitter=point.jitter, ratio=point.ratio)
    t_final = STUDY_TIMES.get(point.scene)
    results = [run(problem, integrator=m.integrator, t_final=t_final)]
    while len(results) < repeats and not (len(results) >= 2 and sum(r.wall_time for r in results) > LONG_RUN):
        results.append(run(problem, integrator=m.integrator, t_final=t_final))
    first = results[0]
    walls = np.array([r.wall_time for r in results])
    wall = float(np.median(walls))
    row = {"scene": point.scene, "method": m.label, "scheme": m.scheme_name, "order": m.order,
           "limiter": m.limiter if m.order == 2 else "", "integrator": m.integrator,
           "weights": first.weights, "jitter": point.jitter, "ratio": point.ratio, "n": point.n,
           **errors(first), "t": first.t, "steps": first.steps,
           "compile_s": first.compile_time, "wall_s": wall, "wall_min_s": float(walls.min()),
           "wall_max_s": float(walls.max()), "repeats": len(results),
           "updates_per_s": point.n * first.steps / wall if wall > 0 else math.nan,
           "s_per_step": wall / max(first.steps, 1)}
    return row


def price_of_balance(rows) -> None:
    """Add ``cost_vs_naive``: wall time per step over naive's on the same run (same scene, order,
    integrator, particles, kernel ratio and N; naive with the same pair weights where the sweep
    has it, else naive's own, so that ``fv`` is compared too) (in place)."""
    key = ("scene", "order", "limiter", "integrator", "jitter", "ratio", "n")
    same_weights, any_weights = {}, {}
    for r in rows:
        if r["scheme"] == "naive":
            same_weights[tuple(r[k] for k in key) + (r["weights"],)] = r["s_per_step"]
            any_weights.setdefault(tuple(r[k] for k in key), r["s_per_step"])
    for r in rows:
        k = tuple(r[c] for c in key)
        base = same_weights.get(k + (r["weights"],), any_weights.get(k))
        r["cost_vs_naive"] = r["s_per_step"] / base if base else math.nan


def accuracy_cost_study(scenes=DEFAULT_SCENES, methods=None, sizes=DEFAULT_SIZES, *, weights=(None,),
                        jitters=(0.0,), ratios=(1.3,), repeats: int = 3, quick: bool = False,
                        progress: bool = True, stream=None) -> list[dict]:
    """Run the sweep (see the module docstring) and return one dict per run.

    ``methods``: :class:`Method` values (default :func:`default_methods`); ``quick``: two scenes,
    two schemes, N = 50 and 100 unless given (about a minute on two cores). A progress bar on
    stderr counts the runs.
    """
    repeats = int(repeats)
    if repeats < 1:
        raise JaxsphError(f"repeats must be at least 1, got {repeats}")
    runs = plan(scenes, methods, sizes, weights, jitters, ratios, quick=quick)
    with Progress(len(runs), "accuracy-cost", enabled=progress, stream=stream or sys.stderr, unit="runs") as bar:
        rows, start = [], time.perf_counter()
        for i, point in enumerate(runs):
            bar.label = f"accuracy-cost {point.scene} {point.method.label} N={point.n}"
            bar.update(i, i)
            rows.append(measure(point, repeats))
        bar.label = f"accuracy-cost done in {time.perf_counter() - start:.0f} s"
        bar.update(len(runs), len(runs))
    price_of_balance(rows)
    return rows


COLUMNS = ("scene", "method", "scheme", "order", "limiter", "integrator", "weights", "jitter", "ratio",
           "n", "l1_h", "linf_h", "l1_q", "linf_q", "t", "steps", "compile_s", "wall_s",
           "wall_min_s", "wall_max_s", "repeats", "updates_per_s", "s_per_step", "cost_vs_naive")


def observed_orders(rows, error="l1_h") -> dict:
    """``(scene, method, weights, jitter, ratio) -> (sizes, slope)``: least-squares slope of
    ``-log error`` against ``log N``."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["scene"], r["method"], r["weights"], r["jitter"], r["ratio"]), []).append(r)
    out = {}
    for key, group in groups.items():
        group = sorted(group, key=lambda r: r["n"])
        n = np.array([r["n"] for r in group], dtype=float)
        e = np.array([r[error] for r in group], dtype=float)
        if len(group) >= 2 and np.all(e > 0):
            out[key] = (tuple(int(v) for v in n), tables.observed_order(n, e))
    return out


def _ratio(value) -> str:
    return "-" if not math.isfinite(value) else f"{value:.2f}"


def orders_markdown(rows) -> str:
    """Markdown table of observed orders of ``L1(h)``, one row per scene and method."""
    orders = observed_orders(rows)
    cells = []
    for (scene, method, weights, jitter, ratio), (sizes, slope) in orders.items():
        last = max((r for r in rows if (r["scene"], r["method"], r["weights"], r["jitter"], r["ratio"])
                    == (scene, method, weights, jitter, ratio)), key=lambda r: r["n"])
        cells.append([scene, method, weights, f"{jitter:g}", f"{ratio:g}", "-".join(str(s) for s in sizes),
                      f"{slope:.2f}", f"{last['l1_h']:.3e}", f"{last['wall_s']:.3f}",
                      _ratio(last["cost_vs_naive"])])
    return tables.markdown_table(["scene", "method", "weights", "jitter", "l/dx", "N", "observed order L1(h)",
                                  "L1(h) at largest N", "wall [s] at largest N", "cost/step vs naive"], cells)


def pairs_table(rows, scenes=None) -> str:
    """Plain text: (L1 error of h, warm wall time) of every method at every N, per scene."""
    out = []
    for scene in dict.fromkeys(r["scene"] for r in rows):
        if scenes is not None and scene not in scenes:
            continue
        out.append(f"{scene}:")
        methods = dict.fromkeys(r["method"] for r in rows if r["scene"] == scene)
        for method in methods:
            group = sorted((r for r in rows if r["scene"] == scene and r["method"] == method),
                           key=lambda r: r["n"])
            cells = ", ".join(f"N={r['n']}: ({r['l1_h']:.3e}, {r['wall_s']:.3f} s)" for r in group)
            out.append(f"  {method:<28} {cells}")
    return "\n".join(out)


def write_accuracy_cost(rows, out) -> list[Path]:
    """Write ``runs.csv``, ``orders.md`` and ``work-precision.png`` to folder ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / "runs.csv", out / "orders.md", out / "work-precision.png"]
    tables.write_csv(paths[0], COLUMNS, rows)
    paths[1].write_text("# Observed orders (least squares over N)\n\n" + orders_markdown(rows) + "\n")
    plotting.plot_work_precision(rows, paths[2])
    return paths


__all__ = ["Method", "Run", "accuracy_cost_study", "default_methods", "errors", "measure", "observed_orders",
           "orders_markdown", "pairs_table", "plan", "price_of_balance", "write_accuracy_cost"]
