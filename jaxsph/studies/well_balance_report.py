"""The well-balance study's files: the property x scheme summary, ``report.md``, ``runs.csv`` and
the figures (the study: :mod:`jaxsph.studies.well_balance`)."""

from __future__ import annotations

import datetime
import os
import platform
from dataclasses import asdict
from importlib import metadata
from pathlib import Path

import jax
import numpy as np

from ..scenes import get_scene
from ..schemes import get_scheme
from . import tables
from .plotting import ZERO_FLOOR, _figure, _save
from .well_balance_runs import BASELINE, COLUMNS, KEEP_TOL, LAKE_CFL, MASS_TOL, Plan, scheme_name

# -- the report --------------------------------------------------------------------------------


def _summary_lines(plan: Plan) -> list:
    """The summary's lines: ``(label, which rows it takes, what the cell shows)``."""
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


def observed_orders(report) -> dict:
    """``{(scene, scheme): order}`` of the steady L1 errors over the plan's particle counts."""
    points: dict = {}
    for r in report.rows:
        if r.property == "steady accuracy" and r.value is not None and r.value > 0:
            points.setdefault((r.case, r.scheme), []).append((r.n, r.value))
    return {k: tables.observed_order(*np.array(v).T) for k, v in points.items() if len(v) >= 2}


def summary_table(report) -> str:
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
    try:
        version = metadata.version("jaxsph")
    except metadata.PackageNotFoundError:
        version = "not installed"
    return "\n".join([
        f"- date: {datetime.datetime.now().astimezone().isoformat(timespec='seconds')}",
        f"- machine: {tables.cpu_model()}, {os.cpu_count()} cores, load {' / '.join(f'{v:.2f}' for v in os.getloadavg())} (1/5/15 min) at the end",
        f"- python {platform.python_version()}, jax {jax.__version__}, jaxsph {version}",
    ])


def _runs_text(plan: Plan) -> str:
    """The plan's lake runs as ``dtype/integrator/order`` (with the sets a run is limited to)."""
    parts = []
    for dtype, integrator, order, *only in plan.lake_runs:
        parts.append(f"{dtype}/{integrator}/{order}" + (f" ({', '.join(only[0])} only)" if only else ""))
    return ", ".join(parts)


def markdown(report, command: str | None = None) -> str:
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
            f"{_runs_text(plan)}; 'eps' cells are the worst "
            "max |H - H0| / (eps max H0) or max |q| / (eps max H0 sqrt(g max H0)) over every step, "
            "'exact' when 0. Judged: exactly 0 for a claimed lake; mass within "
            f"{MASS_TOL:.0e}; min h >= 0 with every state finite; moving steady states within "
            f"{KEEP_TOL} eps * scale after {plan.keep_steps} steps (N = {plan.keep_particles}). "
            f"Accuracy: L1 of h, steady states reached from rest at N = {', '.join(map(str, plan.steady_sizes))}; "
            "cost: best of three warm rollouts of first-order Euler steps. 'not claimed': measured, not "
            "judged. Every run is a row of runs.csv.\n\n"
            f"Study time {report.seconds:.0f} s.\n\n" + provenance() + "\n"
            + (f"- command: `{command}`\n" if command else ""))


def _plots(report, out: Path) -> list:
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


def write_report(report, out, command: str | None = None) -> tuple:
    """Write ``report.md``, ``runs.csv`` and the figures (``lake-deviation.png``,
    ``convergence.png``, ``profiles.png``) to the folder ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = tables.write_csv(out / "runs.csv", COLUMNS, [asdict(r) for r in report.rows])
    md_path = out / "report.md"
    md_path.write_text(markdown(report, command))
    return (md_path, csv_path, *_plots(report, out))



__all__ = ["markdown", "observed_orders", "provenance", "summary_table", "write_report"]
