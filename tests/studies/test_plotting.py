"""Plotting: each function writes a real image file; edge cases (no history, exact zeros)."""

import dataclasses
import math

import pytest

import jaxsph
from jaxsph.studies import plotting

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _magic(path, n):
    data = path.read_bytes()
    assert len(data) > 1000, f"{path.name} is suspiciously small ({len(data)} bytes)"
    return data[:n]


@pytest.fixture(scope="module")
def dam():
    """A short dam break with saved frames (exact solution known)."""
    return jaxsph.simulate("dam-stoker", 50, t_final=0.5, save_every=0.1)


@pytest.fixture(scope="module")
def lake():
    """A jittered emerged lake at rest: has dry particles, no history."""
    return jaxsph.simulate("lake-emerged", 50, jitter=0.4, t_final=0.2)


def _labels(ax):
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_profile_png(dam, tmp_path):
    path = tmp_path / "profile.png"
    fig = plotting.plot_profile(dam, path)
    assert _magic(path, 8) == PNG_MAGIC
    top, bottom = fig.axes
    assert fig.get_suptitle() == "dam-stoker — scheme wb, N = 50, t = 0.5 s"
    assert "exact" in _labels(top) and "exact" in _labels(bottom)
    assert bottom.get_xlabel() == "x [m]" and "m$^2$/s" in bottom.get_ylabel()


def test_profile_marks_dry_particles(lake):
    assert (lake.h == 0).any(), "the emerged lake should have dry particles"
    fig = plotting.plot_profile(lake, title="custom")
    assert fig.get_suptitle() == "custom"
    assert "dry particle (h = 0)" in _labels(fig.axes[0])


def test_profile_without_exact_solution(lake, tmp_path):
    # a user's own scene without an exact solution, carried by the result
    own = dataclasses.replace(lake.scene_def, name="my-own-scene", exact=None)
    custom = dataclasses.replace(lake, scene="my-own-scene", scene_def=own)
    # ... and a result that only names a scene that is not registered
    unknown = dataclasses.replace(lake, scene="my-own-scene", scene_def=None)
    for i, result in enumerate((custom, unknown)):
        path = tmp_path / f"custom{i}.png"
        fig = plotting.plot_profile(result, path)
        assert _magic(path, 8) == PNG_MAGIC
        assert not any("exact" in s for s in _labels(fig.axes[0]))


def test_convergence_png(tmp_path):
    rows = [dict(scene="dam-stoker", scheme=s, n=n, l1=c / n, wall_time=1e-4 * n)
            for s, c in (("wb", 1e-2), ("naive", 3e-2)) for n in (50, 100, 200)]
    path = tmp_path / "convergence.png"
    fig = plotting.plot_convergence(rows, path, title="convergence")
    assert _magic(path, 8) == PNG_MAGIC
    assert len(fig.axes) == 2  # wall times present: error vs time panel
    assert fig.axes[0].get_xscale() == "log" and fig.axes[0].get_yscale() == "log"
    assert any("1/N" in s for s in _labels(fig.axes[0]))


def test_convergence_without_wall_time(tmp_path):
    rows = [dict(scene="dam-ritter", scheme="wb", n=n, l1=1.0 / n) for n in (50, 100)]
    fig = plotting.plot_convergence(rows, tmp_path / "c.png")
    assert len(fig.axes) == 1


def _lake_rows():
    rows = []
    for particles in ("uniform", "jittered 40%"):
        rows.append(dict(scene="lake-emerged", scheme="wb", particles=particles,
                         max_dH=0.0, max_q=0.0))
        rows.append(dict(scene="lake-emerged", scheme="naive", particles=particles,
                         max_dH=2e-2, max_q=1e-2))
        rows.append(dict(scene="lake-emerged", scheme="poster", particles=particles,
                         max_dH=0.0, max_q=9e-17))
    return rows


def test_lake_errors_exact_zeros(tmp_path):
    path = tmp_path / "lake.png"
    fig = plotting.plot_lake_errors(_lake_rows(), path)
    assert _magic(path, 8) == PNG_MAGIC
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    texts = [t.get_text() for t in ax.texts]
    assert texts.count("0 (exact)") == 2  # wb, uniform and jittered
    assert any("machine epsilon" in t for t in texts)
    hatched = [p for p in ax.patches if p.get_hatch()]
    assert len(hatched) == 2
    assert all(math.isclose(p.get_height(), plotting.ZERO_FLOOR) for p in hatched)
    assert ax.get_ylim()[0] < plotting.ZERO_FLOOR  # the floor bars are visible


def test_lake_errors_all_zero_and_non_finite(tmp_path):
    rows = [dict(scene="lake-step", scheme="wb", particles="uniform", max_dH=0.0, max_q=0.0),
            dict(scene="lake-step", scheme="naive", particles="uniform",
                 max_dH=math.nan, max_q=1.0)]
    path = tmp_path / "lake0.png"
    plotting.plot_lake_errors(rows, path)
    assert _magic(path, 8) == PNG_MAGIC


def test_animate_gif(dam, tmp_path):
    assert len(dam.times) >= 2
    path = tmp_path / "dam.gif"
    assert plotting.animate(dam, path, fps=5) is None
    assert _magic(path, 4) == b"GIF8"


def test_animate_without_history_raises(lake, tmp_path):
    with pytest.raises(jaxsph.JaxsphError, match="save_every"):
        plotting.animate(lake, tmp_path / "none.gif")
    assert not (tmp_path / "none.gif").exists()
