"""Compile time per program: the forward driver of ``jaxsph.simulate`` for each configuration, and CLI latency.

    python benchmarks/compile.py [--scene dam-stoker] [--particles 200]
                                 [--schemes wb,fv,...] [--integrators euler,ssprk3]
                                 [--orders 1,2] [--weights sph,fv,fvpm] [--variants] [--quick]
                                 [--repeats R] [--skip programs|cli] [--timeout S]

Table 1, one row per scheme x order x weights x integrator that :func:`jaxsph.setup` accepts
(a combination it refuses with a :class:`jaxsph.JaxsphError` is listed as skipped), on
``--scene`` with ``--particles`` interior particles, float64, CFL steps (no fixed ``dt``): the
program :func:`jaxsph.stepping.driver.warm_up` compiles before a run, i.e. the while-loop of
:func:`jaxsph.stepping.driver._advance` with the arguments :func:`~jaxsph.stepping.driver._call_advance`
gives it (captured from ``warm_up`` itself, so this follows the driver), jitted with
:data:`jaxsph.COMPILER_OPTIONS` as jaxsph jits it, and timed in three parts:

* ``trace s``: Python tracing to a jaxpr (``jax.jit(...).trace``);
* ``lower s``: lowering the jaxpr to StableHLO (``.lower()``);
* ``XLA s``: XLA's compilation of the lowered module (``.compile()``), which is most of it;

and ``start s``: ``warm_up``'s other program, :func:`~jaxsph.stepping.driver._start` (the initial
status), traced, compiled and run. ``rhs`` is how many times ``Model.tendency`` was traced into
the program (the integrator's stages), ``eqns`` the jaxpr's equations counted into every nested
jaxpr (cond branches, loop bodies), ``SHLO ops`` the StableHLO operations, and of XLA's
optimized HLO (``compiled.as_text()``): ``HLO instr`` its instructions, ``fusions`` its ``fusion``
instructions, ``cond`` its ``conditional`` instructions, ``kernel`` the custom calls of the
compiled ``wb`` kernel (:mod:`jaxsph.schemes.wb_kernel`) and ``KiB`` the size of its text.

Every row runs in its own fresh interpreter (``--child``), so no in-memory cache of JAX (jit,
tracing, lowering) carries over from another row; the persistent compilation cache is off in
each (``JAX_COMPILATION_CACHE_DIR`` removed from its environment, ``JAXSPH_CACHE_DIR=off``,
``jax_compilation_cache_dir`` set to ``None`` and checked), so nothing is read from or written to
disk. ``XLA_FLAGS`` is removed too. Rows run one after another; with ``--repeats R`` each row runs in
``R`` fresh processes and every time column is the fastest of them (under load the spread is
large).

Table 2, CLI latency: wall time of ``jaxsph --help``, ``jaxsph list`` and ``jaxsph run <scene>
--quiet`` (``--particles``), each in a new process, the run twice with ``JAXSPH_CACHE_DIR`` set to a
fresh temporary folder (the second run may read what the first one cached) and twice with
``JAXSPH_CACHE_DIR=off``; for the runs also the seconds its summary line gives as compile time
(``(+X.XX s compile)``).

``--quick``: wb, fv and hydrodynamic, Euler and SSPRK3, order 1, their default weights, and the CLI
table. ``--variants`` adds :data:`jaxsph.schemes.VARIANTS` (wb-xla, wb-autodiff) to the schemes.
The machine's load (``os.getloadavg``) is printed before and after: timings under load run long.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import subprocess
import sys
import tempfile
import time

from _child import main_or_child, provenance, run_child  # benchmarks/_child.py, beside this script

#: environment variables that would give a row a persistent compilation cache or other XLA options
CACHE_VARIABLES = ("JAX_COMPILATION_CACHE_DIR", "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
                   "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "XLA_FLAGS")


def child_env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in CACHE_VARIABLES}
    env.update(extra)
    return env


def count_eqns(jaxpr) -> int:
    """Equations of ``jaxpr`` and of every jaxpr nested in its equations' parameters."""
    from jax.extend.core import ClosedJaxpr, Jaxpr

    def nested(value):
        if isinstance(value, ClosedJaxpr):
            yield value.jaxpr
        elif isinstance(value, Jaxpr):
            yield value
        elif isinstance(value, (tuple, list)):
            for v in value:
                yield from nested(v)

    total = 0
    for eqn in jaxpr.eqns:
        total += 1
        for value in eqn.params.values():
            for sub in nested(value):
                total += count_eqns(sub)
    return total


def hlo_counts(text: str) -> dict:
    """Counts in XLA's optimized HLO text (every computation of the module)."""
    instructions = [line for line in text.splitlines() if re.match(r"\s+(ROOT )?%\S+ = ", line)]

    def opcode(name: str) -> int:
        return sum(1 for line in instructions if re.search(rf"\s{name}\(", line))

    kernel = sum(1 for line in instructions if "custom-call(" in line and "jaxsph_wb_tendency" in line)
    return dict(hlo_instr=len(instructions), fusions=opcode("fusion"), whiles=opcode("while"),
                conds=opcode("conditional"), custom_calls=opcode("custom-call"), kernel=kernel,
                hlo_kib=len(text.encode()) / 1024)


def child(spec: dict) -> dict:
    """Measure one configuration in this process (called with ``--child``)."""
    start = time.perf_counter()
    import jax

    import jaxsph
    from jaxsph.model.model import Model
    from jaxsph.stepping import driver

    jax.config.update("jax_compilation_cache_dir", None)
    if jax.config.jax_compilation_cache_dir:
        raise RuntimeError("a persistent compilation cache is configured")
    jaxsph.enable_x64()
    out = dict(spec, import_s=time.perf_counter() - start)
    try:
        begin = time.perf_counter()
        problem = jaxsph.setup(spec["scene"], spec["n"], scheme=spec["scheme"], order=spec["order"],
                               weights=spec["weights"])
        out["setup_s"] = time.perf_counter() - begin
    except jaxsph.JaxsphError as error:
        return dict(out, skipped=str(error))
    out["kernel_path"] = problem.model.kernel_path.reason

    calls = {"rhs": 0}
    tendency = Model.tendency

    def counted(self, *args, **kwargs):
        calls["rhs"] += 1
        return tendency(self, *args, **kwargs)

    class Captured(Exception):
        pass

    captured = {}

    def capture(*args, **kwargs):
        captured.update(args=args, kwargs=kwargs)
        raise Captured

    advance = driver._advance
    driver._advance = capture  # warm_up compiles and runs _start, then calls _advance: stop there
    begin = time.perf_counter()
    try:
        driver.warm_up(problem.model, problem.state0, problem.params, integrator=spec["integrator"])
    except Captured:
        pass
    finally:
        driver._advance = advance
    out["start_s"] = time.perf_counter() - begin

    # the driver's own function, jitted as jaxsph._compile.jit jits it (keep the static
    # arguments in step with the decorator of jaxsph.stepping.driver._advance)
    program = jax.jit(advance.__wrapped__, static_argnames=("model", "integrator", "fixed_dt"),
                      compiler_options=dict(jaxsph.COMPILER_OPTIONS))
    Model.tendency = counted
    try:
        begin = time.perf_counter()
        traced = program.trace(*captured["args"], **captured["kwargs"])
        out["trace_s"] = time.perf_counter() - begin
    finally:
        Model.tendency = tendency
    begin = time.perf_counter()
    lowered = traced.lower()
    out["lower_s"] = time.perf_counter() - begin
    begin = time.perf_counter()
    compiled = lowered.compile()  # only the first: a second compile of the same module is cached in memory
    out["xla_s"] = time.perf_counter() - begin
    if jax.config.jax_compilation_cache_dir:  # set by jaxsph while it ran: the row may have hit a cache
        raise RuntimeError(f"jaxsph configured a persistent compilation cache "
                           f"({jax.config.jax_compilation_cache_dir}) although JAXSPH_CACHE_DIR=off")
    out["rhs"] = calls["rhs"]
    out["eqns"] = count_eqns(traced.jaxpr.jaxpr)
    out["shlo_ops"] = sum(1 for line in lowered.as_text().splitlines() if re.search(r"\bstablehlo\.|\bfunc\.call\b|\bchlo\.", line))
    out.update(hlo_counts(compiled.as_text()))
    if spec.get("dump"):
        with open(spec["dump"], "w") as file:
            file.write(compiled.as_text())
    return out


TIMES = ("import_s", "setup_s", "start_s", "trace_s", "lower_s", "xla_s")


def measure(spec: dict, timeout: float) -> dict:
    """Run :func:`child` ``spec["repeats"]`` times, each in a fresh interpreter, and return what
    the first measured with each time the fastest of all runs."""
    runs = [measure_once(spec, timeout) for _ in range(max(1, spec.get("repeats", 1)))]
    out = runs[0]
    for key in TIMES:
        values = [r[key] for r in runs if key in r]
        if values:
            out[key] = min(values)
    return out


def measure_once(spec: dict, timeout: float) -> dict:
    """Run :func:`child` in a fresh interpreter and return what it measured."""
    begin = time.perf_counter()
    out = run_child(__file__, spec, env=child_env(JAXSPH_CACHE_DIR="off"), timeout=timeout)
    return out if "error" in out else dict(out, wall_s=time.perf_counter() - begin)


def grid(args) -> list:
    import jaxsph
    from jaxsph.schemes import VARIANTS, get_scheme

    schemes = args.schemes or (list(jaxsph.SCHEMES) + (list(VARIANTS) if args.variants else []))
    rows = []
    for scheme in schemes:
        orders = [o for o in args.orders if o in get_scheme(scheme).orders]
        for order in orders:
            for weights in args.weights or [get_scheme(scheme).weights.name]:  # --quick: its own
                for integrator in args.integrators:
                    rows.append(dict(scene=args.scene, n=args.particles, scheme=scheme, order=order,
                                     weights=weights, integrator=integrator, repeats=args.repeats))
    return rows


COLUMNS = (("scheme", "{scheme}"), ("order", "{order}"), ("weights", "{weights}"),
           ("integrator", "{integrator}"), ("start s", "{start_s:.2f}"), ("trace s", "{trace_s:.2f}"),
           ("lower s", "{lower_s:.2f}"), ("XLA s", "{xla_s:.2f}"), ("total s", "{total_s:.2f}"),
           ("rhs", "{rhs}"), ("eqns", "{eqns}"), ("SHLO ops", "{shlo_ops}"), ("HLO instr", "{hlo_instr}"),
           ("fusions", "{fusions}"), ("cond", "{conds}"), ("kernel", "{kernel}"), ("KiB", "{hlo_kib:.0f}"))


def programs_table(args) -> list:
    rows = grid(args)
    print(f"\n## Compile time of the forward driver (`_advance`), {args.scene}, N = {args.particles}, "
          f"float64, CFL steps\n")
    print("total s = trace + lower + XLA (the `_advance` program); start s: the `_start` program "
          "(trace, compile, run); one fresh process per row.\n")
    print("| " + " | ".join(name for name, _ in COLUMNS) + " |")
    print("|" + "|".join("---" if i < 4 else "---:" for i in range(len(COLUMNS))) + "|", flush=True)
    results, skipped = [], []
    for spec in rows:
        r = measure(spec, args.timeout)
        head = f"| {spec['scheme']} | {spec['order']} | {spec['weights']} | {spec['integrator']} |"
        if "skipped" in r:
            skipped.append((spec, r["skipped"]))
            continue
        if "error" in r:
            print(f"{head} failed: {r['error']} |", flush=True)
            results.append(r)
            continue
        r["total_s"] = r["trace_s"] + r["lower_s"] + r["xla_s"]
        print("| " + " | ".join(fmt.format(**r) for _, fmt in COLUMNS) + " |", flush=True)
        results.append(r)
    if skipped:
        print("\nSkipped (refused by `jaxsph.setup`):\n")
        reasons = {}
        for spec, reason in skipped:
            reasons.setdefault(reason, []).append(f"{spec['scheme']}/{spec['order']}/{spec['weights']}/{spec['integrator']}")
        for reason, which in reasons.items():
            print(f"- {', '.join(which)}: {reason}")
    done = [r for r in results if "total_s" in r]
    if done:
        top = sorted(done, key=lambda r: -r["total_s"])
        print(f"\n{len(done)} programs, {sum(r['total_s'] for r in done):.1f} s trace+lower+XLA in all "
              f"(XLA {sum(r['xla_s'] for r in done):.1f} s); slowest: "
              + ", ".join(f"{r['scheme']}/{r['order']}/{r['weights']}/{r['integrator']} {r['total_s']:.2f} s"
                          for r in top[:3]))
    return results


SUMMARY = re.compile(r"\(\+([0-9.]+) s compile\)")


def cli_run(argv: list, env: dict, timeout: float) -> tuple:
    begin = time.perf_counter()
    try:
        done = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None, None, f"timed out after {timeout:g} s"
    wall = time.perf_counter() - begin
    match = SUMMARY.search(done.stdout)
    error = None if done.returncode == 0 else (done.stderr.strip().splitlines() or ["failed"])[-1]
    return wall, float(match.group(1)) if match else None, error


def cli_table(args) -> None:
    script = os.path.join(os.path.dirname(sys.executable), "jaxsph")  # the console script beside this Python
    exe = [script] if os.access(script, os.X_OK) else [sys.executable, "-m", "jaxsph"]
    print(f"\n## CLI latency (each command in a new process: `{' '.join(exe)}`)\n")
    print("| command | JAXSPH_CACHE_DIR | run | wall s | compile s (summary line) |")
    print("|---|---|---:|---:|---:|", flush=True)
    with tempfile.TemporaryDirectory(prefix="jaxsph-compile-bench-") as folder:
        run = ["run", args.scene, "--quiet", "--particles", str(args.particles), "--out", os.path.join(folder, "out.npz")]
        cache = os.path.join(folder, "cache")
        os.mkdir(cache)
        cases = [(["--help"], "off", 1), (["list"], "off", 1)]
        cases += [(run, "fresh folder", k) for k in (1, 2)] + [(run, "off", k) for k in (1, 2)]
        for command, setting, k in cases:
            env = child_env(JAXSPH_CACHE_DIR=cache if setting == "fresh folder" else "off")
            wall, compiled, error = cli_run(exe + command, env, args.timeout)
            shown = "jaxsph " + " ".join(shlex.quote(c) for c in command if not c.startswith(folder))
            shown = shown.replace(" --out", "")
            cell = "-" if compiled is None else f"{compiled:.2f}"
            wall_cell = "failed" if wall is None else f"{wall:.2f}"
            if error:
                cell += f" ({error})"
            print(f"| `{shown}` | {setting} | {k} | {wall_cell} | {cell} |", flush=True)
        print(f"\nCache folder after the runs: {sum(len(f) for _, _, f in os.walk(cache))} files.")


def header(args, argv) -> None:
    print("# Compile times (benchmarks/compile.py)\n")
    print("\n".join(provenance(__file__, argv)))
    print("- persistent compilation cache: off in every measured process (JAXSPH_CACHE_DIR=off, "
          "jax_compilation_cache_dir = None)", flush=True)


def comma_list(kind=str):
    return lambda value: [kind(v) for v in value.split(",") if v]


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="dam-stoker")
    parser.add_argument("--particles", type=int, default=200)
    parser.add_argument("--schemes", type=comma_list(), default=None,
                        help="comma list (default: every scheme of jaxsph.SCHEMES)")
    parser.add_argument("--variants", action="store_true", help="also jaxsph.schemes.VARIANTS")
    parser.add_argument("--integrators", type=comma_list(), default=None, help="comma list (default: all)")
    parser.add_argument("--orders", type=comma_list(int), default=[1, 2], help="comma list (default: 1,2)")
    parser.add_argument("--weights", type=comma_list(), default=None, help="comma list (default: all)")
    parser.add_argument("--quick", action="store_true", help="a small subset (see above)")
    parser.add_argument("--skip", choices=["programs", "cli"], action="append", default=[])
    parser.add_argument("--repeats", type=int, default=1,
                        help="fresh processes per row; each time column gives the fastest (default 1)")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds per process")
    args = parser.parse_args(argv)
    import jaxsph

    if args.quick:
        args.schemes = args.schemes or ["wb", "fv", "hydrodynamic"]
        args.integrators = args.integrators or ["euler", "ssprk3"]
        args.orders = [1]
    args.integrators = args.integrators or list(jaxsph.INTEGRATORS)
    if not args.quick:
        args.weights = args.weights or list(jaxsph.WEIGHTS)
    for name, chosen, known in (("integrator", args.integrators, jaxsph.INTEGRATORS),
                                ("weights", args.weights or [], jaxsph.WEIGHTS)):
        unknown = [v for v in chosen if v not in known]
        if unknown:
            parser.error(f"unknown {name} {', '.join(unknown)}; choose from {', '.join(known)}")
    from jaxsph.schemes import get_scheme
    for scheme in args.schemes or []:
        try:
            get_scheme(scheme)
        except jaxsph.JaxsphError as error:
            parser.error(str(error))
    begin = time.perf_counter()
    header(args, argv)
    if "programs" not in args.skip:
        programs_table(args)
    if "cli" not in args.skip:
        cli_table(args)
    print(f"\n- load (1/5/15 min) at end: {' / '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(f"- whole script: {time.perf_counter() - begin:.0f} s wall")
    return 0


if __name__ == "__main__":
    main_or_child(child, main)
