"""The command line's studies: ``jaxsph study stability | accuracy-cost | well-balance``.

Each study's module is imported when its command runs (so that ``jaxsph --help`` imports no
JAX); the parser of their options is in :mod:`jaxsph.cli`.
"""

from __future__ import annotations

import os
import shlex
from pathlib import Path

from ._errors import JaxsphError

STUDIES = ("stability", "accuracy-cost", "well-balance")
ACCURACY_ONLY = ("scenes", "sizes", "orders", "limiters", "weights", "jitters", "ratios")


def _items(text, kind=str, option=""):
    """A comma-separated option as a tuple of ``kind`` (None stays None)."""
    if text is None:
        return None
    try:
        values = tuple(kind(v.strip()) for v in text.split(",") if v.strip())
    except ValueError:
        raise JaxsphError(f"--{option}: cannot read {text!r} as comma-separated {kind.__name__} values") from None
    if not values:
        raise JaxsphError(f"--{option}: empty list")
    return values


def _accuracy_cost(args) -> int:
    """``jaxsph study accuracy-cost``: the sweep, its tables and (with --out) its files."""
    from .studies.accuracy_cost import (DEFAULT_SCENES, DEFAULT_SCHEMES, DEFAULT_SIZES, QUICK_SCHEMES,
                                        accuracy_cost_study, default_methods, orders_markdown,
                                        pairs_table, write_accuracy_cost)

    schemes = _items(args.schemes, option="schemes") or (QUICK_SCHEMES if args.quick else DEFAULT_SCHEMES)
    methods = default_methods(schemes, orders=_items(args.orders, int, "orders") or (1, 2),
                              integrators=_items(args.integrators, option="integrators"),
                              limiters=_items(args.limiters, option="limiters") or ("minmod",))
    weights = tuple(None if w in ("default", "own") else w
                    for w in (_items(args.weights, option="weights") or ("default",)))
    rows = accuracy_cost_study(_items(args.scenes, option="scenes") or DEFAULT_SCENES, methods,
                               _items(args.sizes, int, "sizes") or DEFAULT_SIZES, weights=weights,
                               jitters=_items(args.jitters, float, "jitters") or (0.0,),
                               ratios=_items(args.ratios, float, "ratios") or (1.3,),
                               repeats=args.repeats, quick=args.quick, progress=not args.quiet)
    print("Observed orders of the L1 error of h (least squares over N):\n\n" + orders_markdown(rows))
    print("\n(L1 error of h, warm wall time) per method and N:\n" + pairs_table(rows))
    if args.out is not None:
        for path in write_accuracy_cost(rows, args.out):
            print(f"wrote {path}")
    return 0


def _particles_file(path: str):
    """The particle set of ``--particles FILE`` on the lakes' domain (0, 25)."""
    import numpy as np

    from .space.particles import from_positions

    try:
        x = np.load(path) if path.endswith(".npy") else np.loadtxt(path, ndmin=1)
    except (OSError, ValueError) as error:
        raise JaxsphError(f"--particles {path!r}: cannot read positions ({error})") from None
    try:
        return from_positions(np.asarray(x, dtype=np.float64).ravel(), (0.0, 25.0))
    except JaxsphError as error:
        raise JaxsphError(f"--particles {path!r}: {error}") from None


def _well_balance(args) -> int:
    """``jaxsph study well-balance``: print the summary, write the files, exit 1 when a scheme
    fails one of its own claims."""
    from .studies.well_balance import markdown, well_balance_study, write_report

    given = [name for name in ACCURACY_ONLY + ("integrators",) if getattr(args, name) is not None]
    if given:
        raise JaxsphError(f"--{given[0]} does not apply to the well-balance study")
    particles = None if args.particles is None else _particles_file(args.particles)
    report = well_balance_study(args.schemes, quick=args.quick, particles=particles,
                                workers=args.workers, progress=not args.quiet)
    command = shlex.join(["jaxsph", *args.argv])
    print(markdown(report, command))
    if args.out is not None:
        for path in write_report(report, args.out, command):
            print(f"wrote {path}")
    return 0 if report.passed else 1


def study(args) -> int:
    """``jaxsph study stability`` (print the table, write the files, exit 1 if a run failed) or
    ``jaxsph study accuracy-cost``."""
    if args.study not in STUDIES:
        raise JaxsphError(f"unknown study {args.study!r}; choose one of: {', '.join(STUDIES)}")

    if args.out is not None:
        if not args.out.strip():
            raise JaxsphError("--out: empty folder name")
        out = Path(args.out)
        if out.exists() and not out.is_dir():
            raise JaxsphError(f"--out {args.out!r} exists and is not a folder")
        existing = out.resolve()
        while not existing.exists():  # missing folders are created, from the nearest existing one
            existing = existing.parent
        if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
            raise JaxsphError(f"--out: cannot create or write the folder {str(out.resolve())!r}")
    if args.particles is not None and args.study != "well-balance":
        raise JaxsphError("--particles applies to the well-balance study only")
    if args.study == "accuracy-cost":
        return _accuracy_cost(args)
    if args.study == "well-balance":
        return _well_balance(args)
    from .studies.stability import CRITERIA, markdown_table, stability_study, summary, write_stability

    given = [name for name in ACCURACY_ONLY if getattr(args, name) is not None]
    if given:
        raise JaxsphError(f"--{given[0]} applies to the accuracy-cost study only")
    rows = stability_study(quick=args.quick, schemes=args.schemes, integrators=args.integrators,
                           progress=not args.quiet, workers=args.workers)
    if not rows:
        raise JaxsphError("the selection leaves no case to run")
    print(CRITERIA + "\n\n" + markdown_table(rows) + "\n\n" + summary(rows))
    if args.out is not None:
        for path in write_stability(rows, args.out):
            print(f"wrote {path}")
    return 0 if all(row.passed for row in rows) else 1


__all__ = ["STUDIES", "study"]
