"""Moving shorelines: Thacker's bowl (planar surface swinging in a parabola, SWASHES 4.2.2).

    python benchmarks/shorelines.py [--sizes 200,400,800] [--schemes wb,hydrostatic,fv]
                                    [--order 1|2] [--integrator euler|ssprk2|ssprk3]

For each scheme and N (lattice, HLL, CFL 0.9; explicit Euler at first order, SSP-RK2 at
second order unless ``--integrator`` says otherwise): L1 error of h after one and two
periods, time steps per period, and the largest depth at particles more than two spacings
outside the exact wet interval ("beyond", in metres; films and shoreline drift both count).
``--periods 5`` adds a long run reporting min h and the relative mass change.
"""

from __future__ import annotations

import argparse

import numpy as np

import jaxsph
from jaxsph.scenes import get_scene

jaxsph.enable_x64()  # float64 runs need JAX's 64-bit mode; importing jaxsph leaves it alone


def beyond_shore(result) -> float:
    """Largest depth more than two spacings outside the exact wet interval (0 if none)."""
    h_exact, _ = result.exact()
    wet = result.x[h_exact > 0]
    dx = result.scene_spec.domain[1] / result.n
    outside = (result.x < wet.min() - 2 * dx) | (result.x > wet.max() + 2 * dx)
    return float(result.h[outside].max()) if outside.any() else 0.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="200,400,800")
    parser.add_argument("--schemes", default="wb,hydrostatic,fv")
    parser.add_argument("--periods", type=int, default=2, help="2, or 5 for the long check too")
    parser.add_argument("--order", type=int, default=1, choices=(1, 2))
    parser.add_argument("--integrator", default=None,
                        help="default: euler at first order, ssprk2 at second order")
    args = parser.parse_args()
    integrator = args.integrator or ("euler" if args.order == 1 else "ssprk2")
    options = dict(order=args.order, integrator=integrator)
    period = get_scene("thacker").notes["period"]
    print(f"thacker, period T = {period:.4f} s, order {args.order}, {integrator}")
    print(f"{'scheme':>12s} {'N':>5s} {'L1(T)':>10s} {'L1(2T)':>10s} {'steps/T':>8s} "
          f"{'beyond(T)':>10s} {'beyond(2T)':>10s}" + ("  min h(5T)  mass(5T)" if args.periods >= 5 else ""))
    for scheme in args.schemes.split(","):
        for n in (int(v) for v in args.sizes.split(",")):
            one = jaxsph.simulate("thacker", n, scheme=scheme, t_final=period, **options)
            two = jaxsph.simulate("thacker", n, scheme=scheme, t_final=2 * period, **options)
            line = (f"{scheme:>12s} {n:5d} {one.l1_error():10.3e} {two.l1_error():10.3e} "
                    f"{one.steps:8d} {beyond_shore(one):10.2e} {beyond_shore(two):10.2e}")
            if args.periods >= 5:
                long = jaxsph.simulate("thacker", n, scheme=scheme, t_final=5 * period,
                                       save_every=period, **options)
                masses = long.history_h @ long.w
                drift = float(np.max(np.abs(masses - masses[0])) / masses[0])
                line += f"  {float(long.history_h.min()):9.2e} {drift:9.1e}"
            print(line, flush=True)


if __name__ == "__main__":
    main()
