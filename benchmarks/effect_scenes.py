"""Accuracy tables for the scenes that need effects or move shorelines.

* MacDonald channels with Manning friction (macdonald-sub, -super, -trans): run to steady state
  from the exact solution; L1 error of ``h`` and of ``q`` against the exact steady state, observed
  order between successive N.
* Thacker's bowl: L1 error of ``h`` after one period for every scheme; the relative mass change
  and the minimum depth over five periods (every step tracked).

    python benchmarks/effect_scenes.py [--particles 100 200 400] [--thacker 200 400 800] [--schemes wb hydrostatic hydrodynamic]
"""

from __future__ import annotations

import argparse
import math

import numpy as np

import jaxsph
from jaxsph.space import norms
from jaxsph.stepping import track_depth

jaxsph.enable_x64()  # float64 runs need JAX's 64-bit mode; importing jaxsph leaves it alone


def order(errors):
    return [""] + [f"{math.log2(a / b):.2f}" for a, b in zip(errors, errors[1:])]


def l1(w, a, b):
    return norms.l1(w, a - b)


def macdonald_table(counts, scheme="wb"):
    print(f"MacDonald channels, scheme {scheme}, Euler, CFL 0.9, to steady state (residual < 1e-7)")
    print(f"{'scene':16s} {'N':>5s} {'L1 h':>10s} {'order':>6s} {'L1 q':>10s} {'t [s]':>8s} {'steps':>6s} {'steady':>6s}")
    for scene in ["macdonald-sub", "macdonald-super", "macdonald-trans"]:
        rows = []
        for n in counts:
            r = jaxsph.simulate(scene, n, scheme=scheme)
            h_ex, q_ex = r.exact()
            rows.append((n, r.l1_error(), l1(r.w, r.q, q_ex), r.t, r.steps, r.converged))
        for (n, eh, eq, t, steps, ok), o in zip(rows, order([row[1] for row in rows])):
            print(f"{scene:16s} {n:5d} {eh:10.3e} {o:>6s} {eq:10.3e} {t:8.1f} {steps:6d} {str(ok):>6s}")


def thacker_table(counts):
    schemes = list(jaxsph.SCHEMES)
    print("Thacker's bowl, Euler, CFL 0.9: L1 error of h after one period (T = 2.006 s)")
    print(f"{'scheme':12s} " + " ".join(f"{'N=' + str(n):>10s}" for n in counts) + "   steps/period (largest N)")
    for scheme in schemes:
        errs, steps = [], 0
        for n in counts:
            r = jaxsph.simulate("thacker", n, scheme=scheme)
            errs.append(r.l1_error())
            steps = r.steps
        print(f"{scheme:12s} " + " ".join(f"{e:10.3e}" for e in errs) + f"   {steps}")
    n = 400
    print(f"\nThacker's bowl, N = {n}, five periods, every step tracked")
    print(f"{'scheme':12s} {'steps':>7s} {'min h':>10s} {'|dM|/M':>10s}")
    for scheme in schemes:
        p = jaxsph.setup("thacker", n, scheme=scheme)
        s, t, steps, h_min = track_depth(p.model, p.state0, p.params, 5 * p.scene.t_final)[:4]
        m0 = float(np.sum(p.w * np.asarray(p.state0.h)))
        m1 = float(np.sum(p.w * np.asarray(s.h)))
        print(f"{scheme:12s} {int(steps):7d} {float(h_min):10.2e} {abs(m1 - m0) / m0:10.2e}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, nargs="+", default=[100, 200, 400])
    parser.add_argument("--thacker", type=int, nargs="*", default=[200, 400, 800],
                        help="Thacker sizes (none: skip Thacker)")
    parser.add_argument("--schemes", nargs="+", default=["wb", "hydrostatic", "hydrodynamic"],
                        help="schemes of the MacDonald tables")
    args = parser.parse_args()
    for scheme in args.schemes:
        macdonald_table(args.particles, scheme)
        print()
    if args.thacker:
        thacker_table(args.thacker)


if __name__ == "__main__":
    main()
