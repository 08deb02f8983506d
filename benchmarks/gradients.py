"""What a gradient costs: forward time, reverse-mode gradient time, their ratio and peak memory.

    python benchmarks/gradients.py [--sizes 1000,10000] [--steps 2000] [--levels 1,2,3]
                                   [--cores auto] [--scheme wb] [--long]

Each row runs in its own process (so that its peak resident memory is its own): scene
bump-subcritical started with its inflow discharge everywhere, lattice, ``scheme`` (default
``wb``), explicit Euler with a fixed step (CFL 0.5 of the start), loss ``sum_i w_i h_i^2`` of
the final state. ``levels`` is the rollout's ``checkpoint`` (1: one plain scan, 2: two nested
scans of about sqrt(steps) steps, 3: three of about steps^(1/3)). Times are the best of five
warm calls, forward and gradient alternated (so that both see the same machine); "peak RSS"
is the process's peak resident memory (compilation and JAX included; an empty JAX process
holds about 0.2 GB). ``--cores`` says how each row's process runs (a comma-separated list makes
a column of the table): ``1`` pins it to one CPU before JAX starts; ``2`` lets it use both cores
with XLA's default pool of two threads; ``auto`` (the default) lets it use both cores with the
pool that :func:`jaxsph.stepping.threads.threads_for` chooses for a gradient of that size (one thread
below 5 000 particles). The "threads" column is the pool's size, set as the ``NPROC`` of the row's
process before JAX starts there. ``--long`` adds the 10 000-step
gradient at N = 1000 with 2 and 3 levels.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys


def measure(n: int, steps: int, levels: int, scheme: str, cores: str) -> dict:
    import os
    import resource
    import time

    import jaxsph  # starts no JAX backend: the pool can still be sized
    from jaxsph.stepping.threads import available_cores, threads_for

    if cores == "1":  # before JAX starts its thread pools
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    threads = threads_for(n, gradient=True) if cores == "auto" else available_cores()
    os.environ["NPROC"] = str(threads)  # this row's process: XLA reads it when its CPU backend starts
    import jax
    import jax.numpy as jnp

    jaxsph.enable_x64()
    p = jaxsph.setup("bump-subcritical", n, scheme=scheme)
    start = jaxsph.State(p.state0.h, jnp.full(n, p.scene.notes["discharge"]))
    dt = 0.5 / float(p.tendency(start).rate.max())
    w = jnp.asarray(p.w)

    def loss(params):
        out = p.rollout(steps, state=start, params=params, dt=dt, checkpoint=levels, check=False)
        return jnp.sum(w * out.state.h ** 2)

    forward, gradient = (jax.jit(f, compiler_options=jaxsph.COMPILER_OPTIONS) for f in (loss, jax.grad(loss)))

    def timed(fn):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(p.params))
        return time.perf_counter() - t0

    timed(forward), timed(gradient)  # compile, warm up
    rounds = [(timed(forward), timed(gradient)) for _ in range(5)]  # alternated: same noise
    t_forward, t_gradient = (min(column) for column in zip(*rounds))
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # kB on Linux
    return {"n": n, "steps": steps, "levels": levels, "cores": cores, "threads": threads, "forward": t_forward,
            "gradient": t_gradient, "peak": peak}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1000,10000")
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--levels", default="1,2,3")
    parser.add_argument("--cores", default="auto", help="1, 2, auto or a comma-separated list")
    parser.add_argument("--scheme", default="wb")
    parser.add_argument("--long", action="store_true", help="also 10 000 steps at N = 1000")
    parser.add_argument("--one", help=argparse.SUPPRESS)  # internal: n,steps,levels,cores of one row
    args = parser.parse_args()
    if args.one:
        n, steps, levels, cores = args.one.split(",")
        print(json.dumps(measure(int(n), int(steps), int(levels), args.scheme, cores)))
        return
    core_counts = [v.strip() for v in args.cores.split(",")]
    if not set(core_counts) <= {"1", "2", "auto"}:
        parser.error(f"--cores takes 1, 2, auto or a comma-separated list of them, not {args.cores!r}")
    cases = [(n, args.steps, lv) for n in (int(v) for v in args.sizes.split(","))
             for lv in (int(v) for v in args.levels.split(","))]
    if args.long:
        cases += [(1000, 10000, 2), (1000, 10000, 3)]
    rows = [case + (cores,) for case in cases for cores in core_counts]
    print(f"scheme {args.scheme}, bump-subcritical, Euler, fixed dt")
    print(f"{'N':>6s} {'steps':>6s} {'levels':>6s} {'cores':>5s} {'threads':>7s} {'forward s':>10s} "
          f"{'gradient s':>11s} {'ratio':>6s} {'peak RSS GB':>12s}")
    for n, steps, levels, cores in rows:
        done = subprocess.run([sys.executable, __file__, "--one", f"{n},{steps},{levels},{cores}",
                               "--scheme", args.scheme], capture_output=True, text=True)
        if done.returncode != 0:
            print(f"{n:6d} {steps:6d} {levels:6d} {cores:>5s}  failed: {done.stderr.strip().splitlines()[-1]}",
                  flush=True)
            continue
        r = json.loads(done.stdout.strip().splitlines()[-1])
        print(f"{n:6d} {steps:6d} {levels:6d} {cores:>5s} {r['threads']:7d} {r['forward']:10.3f} "
              f"{r['gradient']:11.3f} {r['gradient'] / r['forward']:6.1f} {r['peak'] / 1e9:12.2f}", flush=True)


if __name__ == "__main__":
    main()
