"""What an effect costs: time per step and size of the compiled step, with and without effects.

    python benchmarks/effects.py [--sizes 1000 10000] [--scheme wb] [--steps S] [--repeats R]

The same scene (``macdonald-sub``: q = 2 over its friction-shaped bed, inflow/outflow) is run
with no effect, with each effect alone and with all of them. Each run is a jitted ``lax.scan``
of ``S`` Euler steps with the CFL step, compiled once (compile time excluded), timed warm as the
best of ``R`` repetitions, interleaved so that drifts in machine load hit every variant alike.
``ops`` counts the StableHLO operations in the lowered (not yet optimised) one-step program and
``scopes`` lists the effect scopes found in it, so that "an undeclared effect is not in the
program" can be read off the table.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time

import jax
import numpy as np

import jaxsph

jaxsph.enable_x64()  # float64 runs need JAX's 64-bit mode; importing jaxsph leaves it alone

VARIANTS = {
    "none": (),
    "manning": (jaxsph.Manning(0.033),),
    "chezy": (jaxsph.Chezy(40.0),),
    "darcy-weisbach": (jaxsph.DarcyWeisbach(0.05),),
    "rain": (jaxsph.Rain(1e-5),),
    "rain(t)": (jaxsph.Rain(1e-5, schedule=lambda t: 1.0 + 0.5 * jax.numpy.sin(0.01 * t)),),
    "all": (jaxsph.Manning(0.033), jaxsph.Rain(1e-5, schedule=lambda t: 1.0 + 0.5 * jax.numpy.sin(0.01 * t))),
}
SCOPES = ("manning_friction", "chezy_friction", "darcy_weisbach_friction", "rain")


def problem_for(effects, n, scheme):
    scene = dataclasses.replace(jaxsph.get_scene("macdonald-sub"), effects=effects)
    return jaxsph.setup(scene, n, scheme=scheme)


def lowered_step(problem):
    frozen = problem.model.freeze(problem.params)
    fn = jax.jit(lambda s, t: jaxsph.step(problem.model, frozen, s, t).state)
    text = fn.lower(problem.state0, 0.0).as_text(debug_info=True)
    ops = sum(1 for line in text.splitlines() if "stablehlo." in line and "=" in line)
    return ops, [s for s in SCOPES if s in text]


def compiled_rollout(problem, steps):
    run = jax.jit(lambda state, params: problem.rollout(steps, state, params).state)
    start = time.perf_counter()
    compiled = run.lower(problem.state0, problem.params).compile()
    jax.block_until_ready(compiled(problem.state0, problem.params))
    return compiled, time.perf_counter() - start


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[1_000, 10_000])
    parser.add_argument("--scheme", default="wb")
    parser.add_argument("--steps", type=int, default=0, help="steps per run (default: about 1e7 / N)")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    print(f"# jaxsph {jaxsph.__version__}, jax {jax.__version__}, {jax.devices()[0].platform}, "
          f"{os.cpu_count()} CPUs, {platform.processor() or platform.machine()}; scheme {args.scheme}, "
          "Euler, CFL step, float64")
    print(f"{'effects':16s} {'N':>6s} {'steps':>6s} {'us/step':>9s} {'x none':>7s} {'ops':>6s} "
          f"{'compile s':>9s}  scopes in the program")
    for n in args.sizes:
        steps = args.steps or max(50, int(1e7 / n))
        runs = {}
        for name, effects in VARIANTS.items():
            p = problem_for(effects, n, args.scheme)
            compiled, compile_s = compiled_rollout(p, steps)
            runs[name] = (p, compiled, compile_s, lowered_step(p))
        best = {name: np.inf for name in VARIANTS}
        for _ in range(args.repeats):
            for name, (p, compiled, _, _) in runs.items():
                start = time.perf_counter()
                jax.block_until_ready(compiled(p.state0, p.params))
                best[name] = min(best[name], time.perf_counter() - start)
        for name, (p, compiled, compile_s, (ops, scopes)) in runs.items():
            per_step = best[name] / steps * 1e6
            ratio = best[name] / best["none"]
            print(f"{name:16s} {n:6d} {steps:6d} {per_step:9.2f} {ratio:7.2f} {ops:6d} {compile_s:9.2f}  "
                  f"{', '.join(scopes) or '-'}")


if __name__ == "__main__":
    main()
