"""``jaxsph demo``, the README's main job, end to end at a small size (full tier: it compiles
about 70 programs), and its input check (quick)."""

import csv

from conftest import FULL
from jaxsph.cli import main


@FULL
def test_demo_writes_its_tables_figures_and_animation(tmp_path, capsys):
    """Two processes (the default on two cores): the steady and lake tables, the lake figure, the
    accuracy-cost files and the animation are written, and every lake at rest stays exact where
    the README's table says the scheme keeps it exactly (wb, hydrostatic, fv and hydrodynamic:
    max|H - H0| = 0 and max|q| = 0 on both scenes, both particle sets and every weight family)."""
    assert main(["demo", "--particles", "20", "--quiet", "--out", str(tmp_path), "--workers", "2"]) == 0
    printed = capsys.readouterr().out
    assert "demo finished in" in printed
    for name in ("steady.csv", "lake-at-rest.csv", "lake-at-rest-errors.png", "bump-shock-spinup.gif",
                 "bump-subcritical.png", "accuracy-cost/runs.csv"):
        assert (tmp_path / name).is_file(), name
    with open(tmp_path / "lake-at-rest.csv") as f:
        lakes = list(csv.DictReader(f))
    assert len(lakes) == 2 * 2 * 6 + 2 * 5
    exact = [r for r in lakes if r["scheme"] in ("wb", "hydrostatic", "fv", "hydrodynamic")]
    assert exact and all(float(r["max_dH"]) == 0 and float(r["max_q"]) == 0 for r in exact), exact


def test_demo_refuses_no_workers(capsys):
    assert main(["demo", "--workers", "0", "--out", "unused"]) == 2
    assert "workers must be at least 1" in capsys.readouterr().err
