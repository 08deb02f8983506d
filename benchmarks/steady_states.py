"""Moving steady states: how close each scheme's discrete steady state lies to the exact one.

    python benchmarks/steady_states.py [--sizes 50,100,200,400] [--schemes hydrodynamic,wb,hydrostatic,fv]
    python benchmarks/steady_states.py --exact-start --steps 10000

Default table: the four bump scenes (Goutal & Maurel; SWASHES 3.1) run from their initial state
to steady state, L1 error of ``h`` against the exact solution. bump-subcritical and
bump-supercritical run to a residual of ``--tol`` (1e-12), so that a fully well-balanced scheme
shows round-off instead of the tolerance; bump-transcritical and bump-shock run to their default
tolerance (1e-7) within the scene's maximum time. ``--jitter 0.3`` runs on disordered particles
(default weights: fvpm).

``--exact-start``: start bump-subcritical and bump-supercritical from the exact solution at
the particles and report ``max|h - h_exact|`` and ``max|q - q_exact|`` after ``--steps`` steps.

Lattice (unless ``--jitter``), HLL, explicit Euler, CFL 0.9.
"""

from __future__ import annotations

import argparse
import time

import jax.numpy as jnp
import numpy as np

import jaxsph
from jaxsph.model import State

jaxsph.enable_x64()  # float64 runs need JAX's 64-bit mode; importing jaxsph leaves it alone

BUMPS = ("bump-subcritical", "bump-supercritical", "bump-transcritical", "bump-shock")
TIGHT = ("bump-subcritical", "bump-supercritical")


def exact_start(scene: str, n: int, scheme: str, jitter: float, steps: int):
    """``max|h - h_exact|``, ``max|q - q_exact|`` after ``steps`` steps from the exact state."""
    problem = jaxsph.setup(scene, n, scheme=scheme, jitter=jitter)
    x = problem.x
    h, q = problem.scene.exact(x, problem.scene.topography(x), 0.0)
    final = problem.rollout(steps, state=State(jnp.asarray(h), jnp.asarray(q))).state
    return float(np.max(np.abs(np.asarray(final.h) - h))), float(np.max(np.abs(np.asarray(final.q) - q)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="50,100,200,400")
    parser.add_argument("--schemes", default="hydrodynamic,wb,hydrostatic,fv")
    parser.add_argument("--scenes", default=",".join(BUMPS))
    parser.add_argument("--jitter", type=float, default=0.0)
    parser.add_argument("--tol", type=float, default=1e-12,
                        help="steady tolerance for bump-subcritical and bump-supercritical")
    parser.add_argument("--exact-start", action="store_true")
    parser.add_argument("--steps", type=int, default=10000)
    args = parser.parse_args()
    sizes = [int(v) for v in args.sizes.split(",")]
    schemes = args.schemes.split(",")
    if args.exact_start:
        print(f"exact start, {args.steps} steps, jitter {args.jitter}")
        print(f"{'scene':>20s} {'scheme':>13s} {'N':>5s} {'max|dh|':>10s} {'max|dq|':>10s}")
        for scene in TIGHT:
            for scheme in schemes:
                for n in sizes:
                    dh, dq = exact_start(scene, n, scheme, args.jitter, args.steps)
                    print(f"{scene:>20s} {scheme:>13s} {n:5d} {dh:10.2e} {dq:10.2e}", flush=True)
        return
    print(f"steady states from the initial state, jitter {args.jitter}; tol {args.tol:g} for "
          f"{' and '.join(TIGHT)}, scene default otherwise")
    print(f"{'scene':>20s} {'scheme':>13s} {'N':>5s} {'L1(h)':>10s} {'residual':>9s} "
          f"{'t':>8s} {'steps':>7s} {'wall s':>7s}")
    for scene in args.scenes.split(","):
        tol = args.tol if scene in TIGHT else None
        for scheme in schemes:
            for n in sizes:
                start = time.perf_counter()
                result = jaxsph.simulate(scene, n, scheme=scheme, jitter=args.jitter, steady_tol=tol)
                wall = time.perf_counter() - start
                print(f"{scene:>20s} {scheme:>13s} {n:5d} {result.l1_error():10.3e} "
                      f"{result.residual:9.1e} {result.t:8.1f} {result.steps:7d} {wall:7.1f}", flush=True)


if __name__ == "__main__":
    main()
