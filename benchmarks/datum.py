"""Datum independence: the same run with a constant added to the topography.

    python benchmarks/datum.py [--schemes wb,hydrostatic]

bump-subcritical (N = 200, to its steady state), thacker (N = 400, one period) and dam-ritter
(N = 400); shifts of 1, 5 and 100 m (initial state and exact solution unchanged). Prints
max|h_shift - h_0|, max|q_shift - q_0| and the L1 error of each run.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

import jaxsph
from jaxsph.scenes import get_scene

jaxsph.enable_x64()  # float64 runs need JAX's 64-bit mode; importing jaxsph leaves it alone

CASES = (("bump-subcritical", 200), ("thacker", 400), ("dam-ritter", 400))


def shifted(name: str, c: float):
    sc = get_scene(name)
    return dataclasses.replace(
        sc, name=f"{name}+{c:g}",
        topography=lambda x: np.asarray(sc.topography(x), dtype=np.float64) + c,
        initial=lambda x, Z, dtype=np.float64: sc.initial(x, sc.topography(x), dtype),
        exact=None if sc.exact is None else (lambda x, Z, t: sc.exact(x, sc.topography(x), t)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--schemes", default="wb")
    parser.add_argument("--shifts", default="1,5,100")
    args = parser.parse_args()
    print(f"{'scheme':>12s} {'scene':>17s} {'shift':>6s} {'max|dh|':>9s} {'max|dq|':>9s} {'L1':>10s}")
    for scheme in args.schemes.split(","):
        for name, n in CASES:
            base = jaxsph.simulate(name, n, scheme=scheme)
            print(f"{scheme:>12s} {name:>17s} {0:6g} {0:9.1e} {0:9.1e} {base.l1_error():10.4e}", flush=True)
            for c in (float(v) for v in args.shifts.split(",")):
                r = jaxsph.simulate(shifted(name, c), n, scheme=scheme)
                print(f"{scheme:>12s} {name:>17s} {c:6g} {np.max(np.abs(r.h - base.h)):9.1e} "
                      f"{np.max(np.abs(r.q - base.q)):9.1e} {r.l1_error():10.4e}", flush=True)


if __name__ == "__main__":
    main()
