"""Consistency on disordered particles: L1 error of h against N for the pair-weight families.

    python benchmarks/consistency.py [--sizes 100,200,400,800] [--scenes bump-subcritical,dam-stoker]

Scheme ``wb`` (HLL, explicit Euler, CFL 0.9), lattice and jittered particles (same seed for every
N), kernel-gradient weights (``sph``, with the m1 correction) against finite-volume-particle
weights (``fvpm``). Prints one table per scene with the observed order between successive N.
"""

from __future__ import annotations

import argparse
import math
import time

import jaxsph

jaxsph.enable_x64()  # float64 runs need JAX's 64-bit mode; importing jaxsph leaves it alone


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="100,200,400,800")
    parser.add_argument("--scenes", default="bump-subcritical,dam-stoker")
    parser.add_argument("--jitters", default="0,0.3,0.45")
    parser.add_argument("--weights", default="sph,fvpm")
    parser.add_argument("--scheme", default="wb")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    sizes = [int(v) for v in args.sizes.split(",")]
    for scene in args.scenes.split(","):
        print(f"\n{scene}, scheme {args.scheme}: L1 error of h (observed order)")
        print(f"{'layout':>10s} {'weights':>8s} " + " ".join(f"{'N=' + str(n):>16s}" for n in sizes)
              + f" {'time':>8s}")
        for jitter in (float(v) for v in args.jitters.split(",")):
            layout = "lattice" if jitter == 0 else f"{jitter:.0%} jit"
            for weights in args.weights.split(","):
                start, cells, previous = time.perf_counter(), [], None
                for n in sizes:
                    r = jaxsph.simulate(scene, n, scheme=args.scheme, jitter=jitter, seed=args.seed,
                                        weights=weights)
                    error = r.l1_error()
                    order = "" if previous is None else f"({math.log2(previous / error):+.2f})"
                    cells.append(f"{error:9.3e}{order:>7s}")
                    previous = error
                print(f"{layout:>10s} {weights:>8s} " + " ".join(f"{c:>16s}" for c in cells)
                      + f" {time.perf_counter() - start:7.0f}s", flush=True)


if __name__ == "__main__":
    main()
