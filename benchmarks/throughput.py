"""Throughput of the forward step: particle-updates per second.

    python benchmarks/throughput.py [--sizes 1000 10000 100000] [--schemes wb hydrostatic hydrodynamic fv] [--steps S]

Configuration (issue 2): first order, explicit Euler, CFL step recomputed every step, Wendland C2,
l = 1.3 dx, float64, HLL, scene ``dam-stoker`` (walls). The rollout is a ``lax.scan`` of a fixed
number of steps, compiled once (compile time reported separately) and timed warm as the best
of several repetitions. particle-updates/s = N * steps / wall seconds.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import jax
import numpy as np

import jaxsph

jaxsph.enable_x64()  # float64 runs need JAX's 64-bit mode; importing jaxsph leaves it alone


def measure(scheme: str, n: int, steps: int, repeats: int = 3):
    problem = jaxsph.setup("dam-stoker", n, scheme=scheme, ratio=1.3)
    run = jax.jit(lambda state, params: problem.rollout(steps, state, params, cfl=0.9).state)
    start = time.perf_counter()
    compiled = run.lower(problem.state0, problem.params).compile()
    compile_s = time.perf_counter() - start
    jax.block_until_ready(compiled(problem.state0, problem.params))
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(compiled(problem.state0, problem.params))
        best = min(best, time.perf_counter() - start)
    return compile_s, best, n * steps / best


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[1_000, 10_000, 100_000])
    parser.add_argument("--schemes", nargs="+", default=["wb", "hydrostatic", "hydrodynamic", "fv"])
    parser.add_argument("--steps", type=int, default=0, help="steps per run (default: about 2e7 / N, at least 50)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    print(f"# jaxsph {jaxsph.__version__}, jax {jax.__version__}, {jax.devices()[0].platform}, "
          f"{os.cpu_count()} CPUs, {platform.processor() or platform.machine()}")
    print(f"{'scheme':12s} {'N':>8s} {'steps':>6s} {'compile s':>10s} {'run s':>8s} {'M updates/s':>12s}")
    for scheme in args.schemes:
        for n in args.sizes:
            steps = args.steps or max(50, int(2e7 // n))
            compile_s, run_s, rate = measure(scheme, n, steps, args.repeats)
            print(f"{scheme:12s} {n:8d} {steps:6d} {compile_s:10.2f} {run_s:8.3f} {rate / 1e6:12.2f}", flush=True)


if __name__ == "__main__":
    main()
