"""Throughput of the forward step, per scheme, problem size and core count, and of ensembles.

    python benchmarks/throughput.py [--sizes 10000 100000 1000000] [--schemes wb fv ...]
                                    [--cores 1 2 auto] [--members 8] [--ensemble-n 10000]
                                    [--dtype float64] [--steps S] [--repeats R]
                                    [--block auto|none|B]

Configuration: first order, explicit Euler, CFL step recomputed every step, Wendland C2,
l = 1.3 dx, HLL, scene ``dam-stoker`` (walls), float64 unless ``--dtype float32``. A rollout is
a ``lax.scan`` of a fixed number of steps, compiled once (compile time reported separately)
and timed warm as the best of ``--repeats`` runs. particle-updates/s = N * steps / wall seconds.
``--block`` is passed to ``setup`` (default "auto": blocks of at most 16 384 particles from 250 000 on,
:mod:`jaxsph.schemes.blocks`; "none" evaluates the whole set at once); the "block" column says what a row
ran with.

Every row runs in its own process, so that its peak memory can be read and its core count
set (this program sets the ``NPROC`` of each row's process, which sizes XLA's pool, before
JAX starts there): "1" pins the process to CPU 0 before JAX starts (XLA then makes a one-thread pool),
"2" leaves both (XLA's pool of two threads splits large kernels over them and runs independent
kernels side by side), "auto" leaves both with the pool :func:`jaxsph.stepping.threads.threads_for`
chooses for the row's N and scheme (one thread below 300 000 particles or where the model is
evaluated in blocks, except for a scheme with ``threads_from``: ``hydrodynamic`` gets both from
10 000 on; for an ensemble, N times members).

Tables:
1. schemes x N x cores: compile s, run s, M updates/s, peak resident memory per particle
   (peak RSS of the process minus that of a 1 000-particle run with the same cores, divided by
   N; "noise" where the two differ by less than 16 MiB, the spread measured at small N);
With ``--gpu`` every row runs on JAX's GPU instead (``benchmarks/gpu.sh``), memory being the
device's peak allocation.

2. ensembles at ``--ensemble-n``: one run against ``--members`` members in one compiled run
   (``Problem.ensemble``, one shared CFL step), on one device (vmap; XLA threads) and split
   over two host devices (XLA's pool of two threads; with two host devices the pool has at least
   two threads whatever the "auto" choice, see :func:`jaxsph.host_devices`), then
   the same with a fixed step (0.9 of the CFL step of the fastest member's start), with total
   and per-member rates and the ratio to the single run on two cores and on one core.
"""

from __future__ import annotations

import argparse
import os
import platform

from _child import main_or_child, run_child  # benchmarks/_child.py, beside this script



def scheme_value(name: str):
    """A scheme name, or "wb-xla": ``wb`` with its XLA code only (``jaxsph.schemes.WB_XLA``, never
    the compiled kernel of :mod:`jaxsph.schemes.wb_kernel`), for comparison."""
    from jaxsph.schemes import WB_XLA

    return WB_XLA if name == "wb-xla" else name


def child(spec: dict) -> dict:
    """Measure one configuration in this process (called with ``--child``)."""
    if spec["cores"] == 1:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    gpu = spec["cores"] == 0
    import resource
    import time

    import jaxsph  # starts no JAX backend: the pool and the host devices may still be chosen
    from jaxsph.stepping.threads import available_cores, blocked_forward, scheme_threads_from, threads_for

    scheme = scheme_value(spec["scheme"])
    if not gpu:
        size = spec["n"] * max(spec.get("members", 0), 1)
        blocked = blocked_forward(spec["n"], scheme, block=spec.get("block", "auto"))
        spec["threads"] = (threads_for(size, blocked=blocked, threads_from=scheme_threads_from(scheme))
                           if spec["cores"] == "auto" else available_cores())
        os.environ["NPROC"] = str(spec["threads"])  # this row's process: read when XLA's CPU backend starts

    if spec.get("devices", 1) > 1:
        jaxsph.host_devices(spec["devices"])
    import jax
    import jax.numpy as jnp
    import numpy as np

    jaxsph.enable_x64()

    def rss() -> int:
        """Peak resident memory of the process, or on a GPU the device's peak allocation."""
        if gpu:
            return int((jax.devices()[0].memory_stats() or {}).get("peak_bytes_in_use", 0))
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

    n, steps, members = spec["n"], spec["steps"], spec.get("members", 0)
    problem = jaxsph.setup("dam-stoker", n, scheme=scheme, ratio=1.3, dtype=spec["dtype"],
                           block=spec.get("block", "auto"))
    spec["block_size"] = problem.model.blocks.size if problem.model.blocks else 0
    if members:
        scale = jnp.linspace(0.9, 1.1, members, dtype=problem.model.dtype)[:, None]
        states = jaxsph.State(problem.state0.h[None] * scale, jnp.zeros((members, n), problem.model.dtype))
        devices = jax.devices()[: spec["devices"]]
        # a fixed step: 0.9 of the CFL step of the fastest member's start (the deepest one)
        dt = 0.81 / float(problem.tendency(jaxsph.State(states.h[-1], states.q[-1])).rate.max()) \
            if spec.get("fixed") else None

        # under jit, as the single run below: the members' host-side input checks (a NumPy pass
        # over every member, 10-20 % of this short run) are left out of both
        ensemble = jax.jit(lambda s, p: problem.ensemble(steps, s, p, dt=dt, cfl=0.9, check=False,
                                                         devices=devices).state,
                           compiler_options=jaxsph.COMPILER_OPTIONS)

        def run():
            return ensemble(states, problem.params)
    else:
        rollout = jax.jit(lambda s, p: problem.rollout(steps, s, p, cfl=0.9, check=False).state,
                          compiler_options=jaxsph.COMPILER_OPTIONS)  # as jaxsph compiles its own

        def run():
            return rollout(problem.state0, problem.params)

    start = time.perf_counter()
    jax.block_until_ready(run())  # compile and first run
    first = time.perf_counter() - start
    best = np.inf
    for _ in range(spec["repeats"]):
        start = time.perf_counter()
        jax.block_until_ready(run())
        best = min(best, time.perf_counter() - start)
    return dict(spec, compile_s=max(first - best, 0.0), run_s=best,
                rate=max(members, 1) * n * steps / best, rss=rss())


def measure(spec: dict) -> dict:
    """Run :func:`child` in a fresh interpreter and return what it measured."""
    return run_child(__file__, spec, env={k: v for k, v in os.environ.items() if k != "XLA_FLAGS"})


def default_steps(n: int) -> int:
    return max(50, int(2e7 // n))


#: resident memory differences below this are noise: on 2026-12-20 the 10 000-particle rows came
#: out 8 MB below to 8 MB above the 1 000-particle run, i.e. -829 to +781 bytes per particle
MEMORY_NOISE = 16 * 2**20


def per_particle(row: dict, baseline: dict, n: int) -> str:
    """Peak memory per particle above the 1 000-particle baseline, or why it is not shown."""
    if "rss" not in baseline:
        return "n/a"
    extra = row["rss"] - baseline["rss"]
    return "noise" if extra < MEMORY_NOISE else f"{extra / n:.0f}"


def throughput_table(args) -> None:
    where = "GPU memory: peak bytes in use" if args.gpu else "memory: peak resident"
    print(f"\n## Throughput ({args.dtype}; M particle-updates/s; {where} bytes per particle)\n")
    print(f"{'scheme':13s} {'N':>9s} {'cores':>5s} {'threads':>7s} {'block':>6s} {'steps':>6s} {'compile s':>9s} "
          f"{'run s':>7s} {'M upd/s':>8s} {'B/particle':>10s}")
    settings = [0] if args.gpu else args.cores
    for scheme in args.schemes:
        baselines = {cores: measure(dict(scheme=scheme, n=1000, steps=50, cores=cores, repeats=1, dtype=args.dtype))
                     for cores in settings}
        for n in args.sizes:
            rates = {}
            for cores in settings:
                spec = dict(scheme=scheme, n=n, steps=args.steps or default_steps(n), cores=cores,
                            repeats=args.repeats, dtype=args.dtype, block=args.block)
                r = measure(spec)
                if "error" in r:
                    print(f"{scheme:13s} {n:9d} {cores!s:>5s}  failed: {r['error']}", flush=True)
                    continue
                rates[cores] = r["rate"]
                print(f"{scheme:13s} {n:9d} {cores!s:>5s} {r.get('threads', 0):7d} "
                      f"{r['block_size'] or '-'!s:>6s} {r['steps']:6d} "
                      f"{r['compile_s']:9.2f} {r['run_s']:7.3f} {r['rate'] / 1e6:8.1f} "
                      f"{per_particle(r, baselines[cores], n):>10s}", flush=True)
            for two in (2, "auto"):
                if 1 in rates and two in rates:
                    print(f"{'':13s} {'':9s} {'':5s} {two} / 1 core: {rates[two] / rates[1]:.2f}x", flush=True)


def ensemble_table(args) -> None:
    n, members = args.ensemble_n, args.members
    steps = args.steps or max(50, int(2e6 // n))
    print(f"\n## Ensembles: wb, N = {n}, {steps} steps, shared CFL step unless 'fixed dt' ({args.dtype})\n")
    print(f"{'run':40s} {'M upd/s total':>13s} {'per member':>10s} {'vs 1 run, 2 cores':>17s} "
          f"{'vs 1 run, 1 core':>16s}")
    base = dict(scheme="wb", n=n, steps=steps, repeats=args.repeats, dtype=args.dtype, block=args.block)
    if args.gpu:
        single = measure(dict(base, cores=0))
        for name, r, m in (("one run, GPU", single, 1),
                           (f"{members} members, GPU (vmap)", measure(dict(base, cores=0, members=members, devices=1)), members)):
            if "error" in r:
                print(f"{name:40s} failed: {r['error']}")
                continue
            print(f"{name:40s} {r['rate'] / 1e6:13.1f} {r['rate'] / m / 1e6:10.1f} "
                  f"{r['rate'] / single['rate']:16.2f}x {'':>16s}", flush=True)
        return
    single2 = measure(dict(base, cores=2))
    single1 = measure(dict(base, cores=1))
    rows = [("one run, 2 cores", single2, 1), ("one run, 1 core", single1, 1),
            ("one run, auto threads", measure(dict(base, cores="auto")), 1)]
    # the shared CFL step, then a fixed step (no step to agree on: no collective per step)
    for fixed in (False, True):
        for cores in (2, "auto"):
            # two host devices give XLA's pool two threads whatever NPROC says (see
            # jaxsph.host_devices), so "auto" is the same pool as 2 there: one row only
            for devices in (1,) if cores == "auto" else (1, 2):
                name = f"{members} members, {'fixed dt' if fixed else 'CFL'}, {devices} dev., {cores} thr."
                spec = dict(base, cores=cores, members=members, devices=devices, fixed=fixed)
                rows.append((name, measure(spec), members))
    for name, r, m in rows:
        if "error" in r:
            print(f"{name:40s} failed: {r['error']}")
            continue
        print(f"{name:40s} {r['rate'] / 1e6:13.1f} {r['rate'] / m / 1e6:10.1f} "
              f"{r['rate'] / single2['rate']:16.2f}x {r['rate'] / single1['rate']:15.2f}x", flush=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    parser.add_argument("--schemes", nargs="+", default=["wb", "hydrostatic", "hydrodynamic", "fv", "poster", "naive"])
    parser.add_argument("--cores", nargs="+", default=[1, 2, "auto"], type=lambda v: v if v == "auto" else int(v),
                        choices=[1, 2, "auto"], help="1: pinned to one core; 2: both, XLA's pool of two "
                        "threads; auto: both, the pool jaxsph.threads_for chooses")
    parser.add_argument("--members", type=int, default=8)
    parser.add_argument("--ensemble-n", type=int, default=10_000)
    parser.add_argument("--dtype", default="float64", choices=["float64", "float32"])
    parser.add_argument("--steps", type=int, default=0, help="steps per run (default: about 2e7 / N, at least 50)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--block", default="auto", type=lambda v: v if v == "auto" else None if v == "none" else int(v),
                        help="particles per block (jaxsph.schemes.blocks): auto (default), none or a number")
    parser.add_argument("--skip", nargs="*", default=[], choices=["throughput", "ensembles"])
    parser.add_argument("--gpu", action="store_true",
                        help="run every row on JAX's GPU (cores column 0); refuses to run without one")
    args = parser.parse_args(argv)
    import jax

    import jaxsph
    from jaxsph.stepping.threads import available_cores

    if args.gpu and jax.devices()[0].platform != "gpu":
        print(f"no GPU visible to JAX (its default device is {jax.devices()[0].platform}): nothing measured")
        return 1
    print(f"# jaxsph {jaxsph.__version__}, jax {jax.__version__}, {platform.processor() or platform.machine()}, "
          f"{available_cores()} cores available")
    if "throughput" not in args.skip:
        throughput_table(args)
    if "ensembles" not in args.skip:
        ensemble_table(args)
    return 0


if __name__ == "__main__":
    main_or_child(child, main)
