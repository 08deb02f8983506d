"""Studies built on :func:`jaxsph.simulate`: lake-at-rest errors, accuracy against exact
solutions, what accuracy costs in time, and the demo that reproduces the poster's experiments.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from .._errors import JaxsphError
from .._defaults import DEFAULT_KERNEL, DEFAULT_RATIO
from ..api import Result, check_memory, simulate
from ..schemes import SCHEMES
from . import plotting, tables
from ._workers import process_pool
from .accuracy_cost import Method, accuracy_cost_study, orders_markdown, pairs_table, write_accuracy_cost

STEADY_SCENES = ("bump-subcritical", "bump-supercritical", "bump-transcritical", "bump-shock")
LAKE_SCENES = ("lake-immersed", "lake-emerged")


def lake_errors(result: Result) -> dict:
    """``max |H - H0|`` over the initially wet particles, ``max |q|``, and whether every dry
    particle stayed exactly dry."""
    scene = result.scene_spec
    level = scene.notes["level"]
    h0 = scene.initial(result.x, result.Z)[0]
    wet = h0 > 0
    return {
        "max_dH": float(np.max(np.abs(result.H[wet] - level))) if wet.any() else 0.0,
        "max_q": float(np.max(np.abs(result.q))),
        "dry_kept": bool(np.all(result.h[~wet] == 0)),
    }


def particles_label(jitter: float) -> str:
    return "uniform" if jitter == 0 else f"jittered {100 * jitter:.0f}%"


def lake_study(n: int, schemes=tuple(SCHEMES), scenes=LAKE_SCENES, jitters=(0.0, 0.4),
               t_final: float | None = None, seed: int = 0, progress: bool = False,
               weights=None) -> list[dict]:
    """Lake-at-rest errors per scene, particle set and scheme (``weights``: as in ``simulate``)."""
    rows = []
    for scene in scenes:
        for jitter in jitters:
            for scheme in schemes:
                r = simulate(scene, n, scheme=scheme, jitter=jitter, seed=seed, t_final=t_final,
                             progress=progress, weights=weights)
                label = particles_label(jitter) + ("" if weights is None else f", {r.weights}")
                rows.append({"scene": scene, "particles": label, "scheme": scheme, "weights": r.weights,
                             "n": n, "t": r.t, "steps": r.steps, **lake_errors(r),
                             "wall_time": r.wall_time, "result": r})
    return rows


def accuracy_study(scenes, schemes, sizes, jitter: float = 0.0, progress: bool = False,
                   weights=None) -> list[dict]:
    """L1 error of ``h`` against the exact solution, with wall time (compile excluded)."""
    rows = []
    for scene in scenes:
        for scheme in schemes:
            for n in sizes:
                r = simulate(scene, n, scheme=scheme, jitter=jitter, progress=progress, weights=weights)
                rows.append({"scene": scene, "scheme": scheme, "particles": particles_label(jitter),
                             "weights": r.weights,
                             "n": n, "l1": r.l1_error(),
                             "t": r.t, "steps": r.steps, "converged": r.converged,
                             "wall_time": r.wall_time, "result": r})
    return rows


def observed_orders(rows) -> dict:
    """Least-squares slope of ``-log(error)`` against ``log(N)`` per (scene, scheme)
    (:func:`jaxsph.studies.tables.observed_order`)."""
    groups: dict = {}
    for row in rows:
        groups.setdefault((row["scene"], row["scheme"]), []).append((row["n"], row["l1"]))
    return {key: tables.observed_order(*np.array(pts, dtype=float).T)
            for key, pts in groups.items() if len(pts) >= 2}


STEADY_COLUMNS = [("scene", "scene", "{}"), ("particles", "particles", "{}"),
                  ("scheme", "scheme", "{}"), ("weights", "weights", "{}"), ("n", "N", "{}"),
                  ("l1", "L1 error h", "{:.3e}"), ("converged", "steady", "{}"),
                  ("t", "t [s]", "{:.1f}"), ("steps", "steps", "{}"),
                  ("wall_time", "wall [s]", "{:.2f}")]
LAKE_COLUMNS = [("scene", "scene", "{}"), ("particles", "particles", "{}"),
                ("scheme", "scheme", "{}"), ("weights", "weights", "{}"),
                ("max_dH", "max|H-H0|", "{:.2e}"),
                ("max_q", "max|q|", "{:.2e}"), ("dry_kept", "dry kept", "{}"),
                ("steps", "steps", "{}"), ("wall_time", "wall [s]", "{:.2f}")]

def demo(out="jaxsph-demo", n: int = 200, progress: bool = True, echo=print, workers: int = 1) -> dict:
    """Reproduce the poster's experiments and write figures, an animation and tables to ``out``.

    1. the four steady bump cases (sub-, super-, transcritical, shock) from their initial state,
       with schemes wb, poster, hydrodynamic and fv, against their exact solutions (profiles of
       wb and hydrodynamic, the latter with the share of hydrodynamic pairs), and bump-subcritical on
       40 %-jittered particles: wb with kernel-gradient weights (which lose consistency there),
       wb with finite-volume-particle weights (the default there) and fv;
    2. lakes at rest (immersed, emerged) on uniform and 40 %-jittered particles, all schemes,
       run for 20 s, with the default weights and, jittered, with kernel gradients (the
       poster's own setting);
    3. what accuracy costs in time (:func:`jaxsph.accuracy_cost_study`): bump-subcritical and
       dam-stoker at N = n/4, n/2, n with naive, wb and fv at first and second order (two
       timed repeats), written to ``out/accuracy-cost/``;
    4. an animation of the shock case spinning up from rest.

    ``workers = 2`` runs 1, 2 and 4 in a second process (spawned, with this process's x64 mode
    and compilation cache folder) while this one runs 3: compiling, single-threaded, is most of
    the demo's time. The timed runs of 3 then share the machine with the other process's work
    (each process runs its small problems on one thread). Returns the rows of the three tables
    (without the results themselves) and the folder.
    """
    workers = int(workers)
    if workers < 1:
        raise JaxsphError(f"workers must be at least 1, got {workers}")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise JaxsphError(f"the demo writes a folder, and {out} exists and is not one; choose "
                          "another out folder")
    # the largest runs are N particles on the lattice with the default kernel: refused here,
    # before the folder is made, when they would not fit in memory
    check_memory(int(n), SCHEMES["wb"].weights, DEFAULT_KERNEL, DEFAULT_RATIO)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    echo(f"jaxsph demo: N = {n} particles, writing to {out}/")
    if workers > 1:
        with process_pool(1) as pool:
            poster = pool.submit(poster_experiments, out, n, False)  # one progress bar: this process's
            cost, cost_files = cost_experiment(out, n, progress)
            steady, lakes = poster.result()
    else:
        steady, lakes = poster_experiments(out, n, progress)
        cost, cost_files = cost_experiment(out, n, progress)

    echo("\nSteady flows over the bump (from the lake at rest to steady state):")
    echo(tables.plain_table(steady, STEADY_COLUMNS))
    echo("\nLakes at rest, t = 20 s (max|H-H0| over wet particles; 0 means exactly 0):")
    echo(tables.plain_table(lakes, LAKE_COLUMNS))
    echo("\nWhat accuracy costs in time (jaxsph study accuracy-cost; warm wall time, mean of 2):")
    echo(orders_markdown(cost))
    echo(pairs_table(cost))
    echo("files: " + ", ".join(str(p.relative_to(out)) for p in cost_files))
    files = sorted(p.name for p in out.iterdir())
    echo(f"\nwrote {len(files)} files to {out}/: {', '.join(files)}")
    echo(f"demo finished in {time.perf_counter() - start:.1f} s")
    return {"steady": steady, "lakes": lakes, "cost": cost, "out": os.fspath(out)}


def _without_results(rows) -> list[dict]:
    return [{k: v for k, v in row.items() if k != "result"} for row in rows]


def poster_experiments(out, n: int, progress: bool) -> tuple[list, list]:
    """Parts 1, 2 and 4 of :func:`demo`: the steady and lake tables (rows without results), their
    figures and CSV files, and the animation, written to ``out``."""
    out = Path(out)
    steady = accuracy_study(STEADY_SCENES, ("wb", "poster", "hydrodynamic", "fv"), (n,), progress=progress)
    # the loss of consistency on disordered particles (S_i != 0), shown, not hidden
    steady += accuracy_study(("bump-subcritical",), ("wb",), (n,), jitter=0.4, progress=progress,
                             weights="sph")
    steady += accuracy_study(("bump-subcritical",), ("wb", "fv"), (n,), jitter=0.4, progress=progress)
    for row in steady:
        if row["scheme"] == "wb":
            suffix = "" if row["particles"] == "uniform" else f"-jittered-{row['weights']}"
            plotting.plot_profile(row["result"], out / f"{row['scene']}{suffix}.png")
        if row["scheme"] == "hydrodynamic":
            plotting.plot_profile(row["result"], out / f"{row['scene']}-hydrodynamic.png")

    lakes = lake_study(n, progress=progress)
    # the poster's own setting: kernel gradients on disordered particles
    lakes += lake_study(n, schemes=tuple(s for s in SCHEMES if s != "fv"), jitters=(0.4,),
                        progress=progress, weights="sph")
    for row in lakes:
        if row["scheme"] in ("wb", "naive") and row["particles"] != "uniform":
            plotting.plot_profile(row["result"],
                                  out / f"{row['scene']}-jittered-{row['scheme']}-{row['weights']}.png")
    plotting.plot_lake_errors(lakes, out / "lake-at-rest-errors.png")

    movie = simulate("bump-shock", n, save_every=10.0, progress=progress)
    plotting.animate(movie, out / "bump-shock-spinup.gif")

    tables.write_csv(out / "steady.csv", [k for k, _, _ in STEADY_COLUMNS], steady)
    tables.write_csv(out / "lake-at-rest.csv", [k for k, _, _ in LAKE_COLUMNS], lakes)
    return _without_results(steady), _without_results(lakes)


def cost_experiment(out, n: int, progress: bool) -> tuple[list, list]:
    """Part 3 of :func:`demo`: the accuracy-cost rows and the files written to ``out/accuracy-cost``."""
    sizes = sorted({max(20, n // 4), max(20, n // 2), n})
    methods = [Method(scheme, 1, "euler") for scheme in ("naive", "wb", "fv")]
    methods += [Method(scheme, 2, "ssprk3") for scheme in ("naive", "wb", "fv")]
    cost = accuracy_cost_study(("bump-subcritical", "dam-stoker"), methods, sizes, repeats=2,
                               progress=progress)
    return cost, write_accuracy_cost(cost, Path(out) / "accuracy-cost")
