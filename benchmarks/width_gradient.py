"""What the gradient of a calibration loss with respect to the kernel width costs under ``jit``.

    python benchmarks/width_gradient.py [--particles 1000] [--steps 2000] [--dt 0.002]
                                        [--repeats 5] [--write docs/width-gradient.md]

The configuration of the README's gradient example, scaled up: ``p = jaxsph.setup("dam-stoker",
N, max_ratio=2.0)``, a target ``h`` from ``p.rollout(steps, dt=dt)`` at the scene's width, and the
loss ``sum_i p.w_i (h_i - target_i)^2`` of a rollout at 1.2 times that width, through the public
API only: ``jax.jit(loss)`` against ``jax.jit(jax.grad(loss))`` for the plain scan and for
``checkpoint=True`` (two nested scans). Each row runs in a fresh interpreter, so that its peak
resident memory is its own. Columns: the best of ``repeats`` warm calls, forward and gradient
alternated (both see the same machine); their ratio; "temp MB", the scratch memory XLA allocates
for the compiled gradient program (``compiled.memory_analysis().temp_size_in_bytes``: what the
reverse pass stores); "peak RSS GB", the process's peak resident memory (JAX, compilation and
both programs included; an empty JAX process holds about 0.2 GB).
"""

from __future__ import annotations

import argparse
import os
import sys

from _child import main_or_child, provenance, run_child  # benchmarks/_child.py, beside this script

LEVELS = {"plain": 1, "checkpoint=True": True}


def child(spec: dict) -> dict:
    import resource
    import time

    import jax
    import jax.numpy as jnp

    import jaxsph

    jaxsph.enable_x64()
    n, steps, dt = spec["particles"], spec["steps"], spec["dt"]
    p = jaxsph.setup("dam-stoker", n, max_ratio=2.0)
    target = p.rollout(steps, dt=dt).state.h
    checkpoint = LEVELS[spec["rollout"]]

    def loss(params):
        out = p.rollout(steps, params=params, dt=dt, checkpoint=checkpoint)
        return jnp.sum(p.w * (out.state.h - target) ** 2)

    x = p.params._replace(kernel_width=p.params.kernel_width * 1.2)
    forward, gradient = jax.jit(loss), jax.jit(jax.grad(loss))
    temp = gradient.lower(x).compile().memory_analysis()

    def timed(fn):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(x))
        return time.perf_counter() - t0

    timed(forward), timed(gradient)  # compile, warm up
    rounds = [(timed(forward), timed(gradient)) for _ in range(spec["repeats"])]
    t_forward, t_gradient = (min(column) for column in zip(*rounds))
    slope = float(gradient(x).kernel_width)
    return dict(spec, forward=t_forward, gradient=t_gradient, slope=slope, path=p.model.kernel_path.reason,
                temp=None if temp is None else temp.temp_size_in_bytes,
                peak=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=1000)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--dt", type=float, default=0.002)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--write", metavar="FILE", help="also write the table to FILE (Markdown)")
    args = parser.parse_args()
    if args.particles < 10 or args.steps < 1 or not args.dt > 0 or args.repeats < 1:
        parser.error("--particles >= 10, --steps >= 1, --dt > 0 and --repeats >= 1")
    lines = ["# Cost of a kernel-width gradient under jit (benchmarks/width_gradient.py)", ""]
    lines += provenance(__file__, sys.argv[1:])
    lines += ["", f"dam-stoker, N = {args.particles}, max_ratio 2.0, {args.steps} Euler steps of "
              f"dt = {args.dt:g}, loss sum(p.w * (h - target)**2) at 1.2 x the scene's width", "",
              "| rollout | forward s | gradient s | ratio | dloss/dl | temp MB | peak RSS GB |",
              "|---|---|---|---|---|---|---|"]
    print("\n".join(lines), flush=True)
    paths = set()
    for rollout in LEVELS:
        spec = dict(particles=args.particles, steps=args.steps, dt=args.dt, repeats=args.repeats,
                    rollout=rollout)
        r = run_child(__file__, spec, env={k: v for k, v in os.environ.items() if k != "XLA_FLAGS"})
        if "error" in r:
            row = f"| {rollout} | failed: {r['error']} | | | | | |"
        else:
            temp = "n/a" if r["temp"] is None else f"{r['temp'] / 1e6:.1f}"
            row = (f"| {rollout} | {r['forward']:.3f} | {r['gradient']:.3f} | "
                   f"{r['gradient'] / r['forward']:.2f} | {r['slope']:.6e} | {temp} | {r['peak'] / 1e9:.2f} |")
        print(row, flush=True)
        lines.append(row)
        paths.add(r.get("path", "?"))
    tail = ["", f"- forward tendency: {'; '.join(sorted(paths))}",
            f"- load (1/5/15 min) at end: {' / '.join(f'{v:.2f}' for v in os.getloadavg())}"]
    print("\n".join(tail))
    lines += tail
    if args.write:
        with open(args.write, "w") as file:
            file.write("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    main_or_child(child, main)
