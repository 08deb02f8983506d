"""Figures for :class:`~jaxsph.result.Result` objects and study tables (matplotlib only).

Every function builds a :class:`matplotlib.figure.Figure` on the Agg canvas, so nothing needs a
display and no global pyplot state is touched. Pass ``path`` to save a PNG; the figure is
returned either way. matplotlib is imported when the first figure is drawn, not with jaxsph.
"""

from __future__ import annotations

import math
from functools import partial

from typing import TYPE_CHECKING

import numpy as np

from .._errors import JaxsphError
from ..scenes import call_user_code

if TYPE_CHECKING:  # matplotlib is imported when a figure is drawn
    from matplotlib.figure import Figure

DPI = 120
#: float64 machine epsilon, drawn as a reference line in :func:`plot_lake_errors`
EPSILON = float(np.finfo(np.float64).eps)
#: height at which exact zeros are drawn on a log axis
ZERO_FLOOR = 1e-18

_TOPO = dict(color="0.75", edgecolor="0.45", linewidth=0.8, label="topography Z")


def _figure(nrows, ncols, figsize, **subplots):
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # matplotlib: imported on first use
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, squeeze=False, **subplots)


def _save(fig, path):
    if path is not None:
        fig.savefig(path, dpi=DPI)
    return fig


def _scene(result):
    """The result's scene definition, or ``None`` for an unknown scene."""
    try:
        return result.scene_spec
    except JaxsphError:
        return None


def _exact_fn(result):
    """The scene's exact solution ``(x, Z, t) -> (h, q)``, or ``None``."""
    scene = _scene(result)
    if scene is None or scene.exact is None:
        return None
    return partial(call_user_code, f"scene {scene.name!r}: exact()", scene.exact)


def _exact_label(result):
    scene = _scene(result)
    return "exact steady state" if scene is not None and scene.kind == "steady" else "exact"


def _default_title(result, t=None):
    t = result.t if t is None else t
    return f"{result.scene} — scheme {result.scheme}, N = {result.n}, t = {t:.3g} s"


def plot_profile(result, path=None, title=None) -> Figure:
    """Free surface over the topography (top) and discharge (bottom) at the final time.

    Top: Z filled grey, H = h + Z with a marker per particle (hollow where dry, h == 0) and
    the exact free surface dashed when the scene has one. Bottom: q, exact q dashed, and for
    scheme ``hydrodynamic`` the share of each particle's pairs that use the hydrodynamic
    reconstruction (right axis; 0 = hydrostatic fallback).
    """
    fig, axes = _figure(2, 1, (8, 6), sharex=True, height_ratios=(3, 2))
    top, bottom = axes[:, 0]
    x, Z, H = result.x, result.Z, result.H
    dry = result.h == 0
    exact = _exact_fn(result)
    ref = None if exact is None else exact(x, Z, result.t)
    label = _exact_label(result)

    top.fill_between(x, 0.0, Z, **_TOPO)
    top.plot(x, H, "-", color="C0", linewidth=1.2, label="free surface H = h + Z")
    top.plot(x[~dry], H[~dry], "o", color="C0", markersize=3, label="wet particle")
    if dry.any():
        top.plot(x[dry], H[dry], "o", markerfacecolor="white", markeredgecolor="C0",
                 markersize=4, label="dry particle (h = 0)")
    if ref is not None:
        top.plot(x, ref[0] + Z, "--", color="k", linewidth=1.0, label=label)
    top.set_ylabel("elevation [m]")
    top.legend(loc="best", fontsize="small")

    bottom.plot(x, result.q, "-o", color="C1", markersize=2.5, linewidth=1.0, label="q")
    if ref is not None:
        bottom.plot(x, ref[1], "--", color="k", linewidth=1.0, label=label)
    bottom.set_xlabel("x [m]")
    bottom.set_ylabel("q [m$^2$/s]")
    bottom.legend(loc="upper left", fontsize="small")
    share = getattr(result, "share", None)
    if share is not None:  # scheme hydrodynamic: where its reconstruction is used
        right = bottom.twinx()
        right.fill_between(x, 0.0, share, step="mid", color="C2", alpha=0.2, linewidth=0)
        right.step(x, share, where="mid", color="C2", linewidth=0.8,
                   label="hydrodynamic share of pairs")
        right.set_ylim(0.0, 1.05)
        right.set_ylabel("hydrodynamic share", color="C2")
        right.legend(loc="lower right", fontsize="small")

    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
    fig.suptitle(_default_title(result) if title is None else title)
    return _save(fig, path)


def _groups(rows, keys):
    """Rows grouped by the values of ``keys``, in order of first appearance."""
    out = {}
    for row in rows:
        out.setdefault(tuple(row[k] for k in keys), []).append(row)
    return out


def plot_convergence(rows, path=None, title=None) -> Figure:
    """L1 error against N (log-log), one line per (scene, scheme), with a slope -1 reference.

    When rows carry ``"wall_time"``, a second panel plots the error against wall time: what a
    given accuracy costs.
    """
    if not rows:
        raise JaxsphError("plot_convergence needs at least one row")
    timed = [r for r in rows if r.get("wall_time") is not None]
    fig, axes = _figure(1, 2 if timed else 1, (12 if timed else 7, 5))
    by_n = axes[0, 0]

    for (scene, scheme), group in _groups(rows, ("scene", "scheme")).items():
        group = sorted(group, key=lambda r: r["n"])
        label = f"{scene}, {scheme}"
        by_n.plot([r["n"] for r in group], [r["l1"] for r in group], "o-", label=label)
        timed_group = [r for r in group if r.get("wall_time") is not None]  # in N order
        if timed_group:
            axes[0, 1].plot([r["wall_time"] for r in timed_group], [r["l1"] for r in timed_group],
                            "o-", label=label)

    # slope -1 through the geometric mean of the data
    n = np.array([r["n"] for r in rows], dtype=float)
    l1 = np.array([r["l1"] for r in rows], dtype=float)
    ok = (n > 0) & (l1 > 0)
    if ok.any():
        c = math.exp(np.mean(np.log(n[ok] * l1[ok])))
        ns = np.array([n[ok].min(), n[ok].max()])
        by_n.plot(ns, c / ns, "--", color="0.4", label="∝ 1/N (first order)")

    by_n.set(xscale="log", yscale="log", xlabel="number of particles N",
             ylabel="L1 error in h [m]", title="error against resolution")
    by_n.legend(fontsize="small")
    if timed:
        axes[0, 1].set(xscale="log", yscale="log", xlabel="wall time [s]",
                       ylabel="L1 error in h [m]", title="what accuracy costs in time")
        axes[0, 1].legend(fontsize="small")
    for ax in axes.flat:
        ax.grid(True, which="both", alpha=0.3)
    if title is not None:
        fig.suptitle(title)
    return _save(fig, path)


def plot_work_precision(rows, path=None, title=None) -> Figure:
    """Work-precision: L1 error of ``h`` against warm wall time (log-log), one line per method
    (in N order, labelled with its smallest and largest N), one panel per scene. ``rows``: the
    dicts of :func:`jaxsph.studies.accuracy_cost.accuracy_cost_study`."""
    if not rows:
        raise JaxsphError("plot_work_precision needs at least one row")
    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    cols = min(3, len(scenes))
    nrows = math.ceil(len(scenes) / cols)
    fig, axes = _figure(nrows, cols, (5.6 * cols, 4.4 * nrows))
    for ax, scene in zip(axes.flat, scenes):
        mine = [r for r in rows if r["scene"] == scene]
        for variant, group in _groups(mine, ("method", "weights", "jitter", "ratio")).items():
            group = sorted(group, key=lambda r: r["n"])
            method, weights, jitter, ratio = variant
            extra = "" if jitter == 0 else f", jitter {jitter:g}"
            dashed = "--" if group[0]["order"] == 1 else "-"
            ax.plot([r["wall_s"] for r in group], [r["l1_h"] for r in group], "o" + dashed, ms=4,
                    label=f"{method}{extra}")
            ax.annotate(f"N={group[-1]['n']}", (group[-1]["wall_s"], group[-1]["l1_h"]),
                        fontsize="x-small", xytext=(3, 3), textcoords="offset points")
        ax.set(xscale="log", yscale="log", xlabel="warm wall time [s] (median)",
               ylabel="L1 error in h [m]", title=scene)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize="x-small")
    for ax in list(axes.flat)[len(scenes):]:
        ax.set_visible(False)
    fig.suptitle(title or "what accuracy costs in time (dashed: first order, solid: second order)")
    return _save(fig, path)


def _departure(row):
    """``max(|max_dH|, |max_q|)``; NaN if either is (Python's ``max`` may drop a NaN)."""
    return float(np.max(np.abs([row["max_dH"], row["max_q"]])))


def plot_lake_errors(rows, path=None, title=None) -> Figure:
    """Grouped bars (log scale) of max(|H - H0|, |q|) per scheme, grouped by (scene, particles).

    Exact zeros are drawn hatched at :data:`ZERO_FLOOR` and marked "0 (exact)"; a horizontal
    line marks machine epsilon.
    """
    if not rows:
        raise JaxsphError("plot_lake_errors needs at least one row")
    groups = list(_groups(rows, ("scene", "particles")))
    schemes = list(_groups(rows, ("scheme",)))
    value = {(r["scene"], r["particles"], r["scheme"]): _departure(r) for r in rows}
    positive = [v for v in value.values() if v > 0 and math.isfinite(v)]
    floor = min([ZERO_FLOOR] + [v / 10 for v in positive])

    fig, axes = _figure(1, 1, (max(7.0, 1.0 + 0.5 * len(groups) * len(schemes)), 5))
    ax = axes[0, 0]
    width = 0.8 / len(schemes)
    for j, (scheme,) in enumerate(schemes):
        for i, group in enumerate(groups):
            v = value.get((*group, scheme))
            if v is None:
                continue
            pos = i + (j - (len(schemes) - 1) / 2) * width
            if not math.isfinite(v):
                ax.annotate("not finite", (pos, floor), rotation=90, ha="center", va="bottom",
                            fontsize="x-small", color=f"C{j}")
            elif v == 0:
                ax.bar(pos, floor, width, color="white", edgecolor=f"C{j}", hatch="///")
                ax.annotate("0 (exact)", (pos, floor), xytext=(0, 3), textcoords="offset points",
                            rotation=90, ha="center", va="bottom", fontsize="x-small")
            else:
                ax.bar(pos, v, width, color=f"C{j}")

    ax.axhline(EPSILON, color="k", linestyle=":", linewidth=1.0)
    ax.annotate(f"machine epsilon {EPSILON:.1e}", (1.0, EPSILON),
                xycoords=("axes fraction", "data"), xytext=(-4, 3), textcoords="offset points",
                ha="right", va="bottom", fontsize="small")
    ax.set_yscale("log")
    top = max(positive + [EPSILON]) * 100
    ax.set_ylim(floor / 10, top)
    ax.set_xticks(range(len(groups)), [f"{scene}\n{particles}" for scene, particles in groups])
    ax.set_ylabel("max(|H − H$_0$|, |q|)")
    ax.grid(True, axis="y", which="major", alpha=0.3)
    from matplotlib.patches import Patch

    handles = [Patch(color=f"C{j}", label=s) for j, (s,) in enumerate(schemes)]
    handles.append(Patch(facecolor="white", edgecolor="0.3", hatch="///",
                         label=f"exact zero (drawn at {floor:.0e})"))
    fig.legend(handles=handles, loc="outside right upper", fontsize="small", title="scheme")
    ax.set_title("lake at rest: largest departure from rest" if title is None else title)
    return _save(fig, path)


def animate(result, path, fps=10) -> None:
    """Save the saved history of ``result`` as a GIF: Z filled, H = h + Z, exact H if known."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    times, hist_h = np.asarray(result.times), np.asarray(result.history_h)
    if times.size < 2 or hist_h.shape[0] < 2:
        raise JaxsphError("the result has no history to animate (fewer than 2 frames); "
                          "run simulate(..., save_every=SECONDS) to keep frames")
    x, Z = result.x, result.Z
    exact = _exact_fn(result)
    refs = None if exact is None else [exact(x, Z, t)[0] + Z for t in times]

    fig, axes = _figure(1, 1, (8, 4))
    ax = axes[0, 0]
    ax.fill_between(x, 0.0, Z, **_TOPO)
    (line,) = ax.plot(x, hist_h[0] + Z, "-o", color="C0", markersize=2.5, linewidth=1.2,
                      label="free surface H = h + Z")
    exact_line = None
    if refs is not None:
        (exact_line,) = ax.plot(x, refs[0], "--", color="k", linewidth=1.0,
                                label=_exact_label(result))
    every = np.concatenate([hist_h + Z, Z[None, :]] + ([np.stack(refs)] if refs else []))
    lo, hi = float(every.min()), float(every.max())
    pad = 0.05 * (hi - lo) if hi > lo else 0.05 * max(abs(hi), 1.0)
    ax.set(ylim=(lo - pad, hi + pad), xlabel="x [m]", ylabel="elevation [m]")
    ax.margins(x=0.01)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize="small")

    def draw(k):
        line.set_ydata(hist_h[k] + Z)
        if exact_line is not None:
            exact_line.set_ydata(refs[k])
        ax.set_title(_default_title(result, times[k]))
        return (line,) if exact_line is None else (line, exact_line)

    anim = FuncAnimation(fig, draw, frames=len(times), blit=False)
    anim.save(path, writer=PillowWriter(fps=fps), dpi=DPI)


__all__ = ["plot_profile", "plot_convergence", "plot_lake_errors", "animate"]
