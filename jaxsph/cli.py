"""Command line: ``jaxsph list``, ``jaxsph run SCENE ...``, ``jaxsph demo``, ``jaxsph study NAME``.

A thin layer over :func:`jaxsph.simulate` and :func:`jaxsph.studies.demo.demo`. Bad input prints
one line ``jaxsph: error: ...`` and exits with status 2; no traceback.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path

from . import __version__
from ._cache import stored_text
from ._defaults import (DEFAULT_CFL, DEFAULT_FLUX, DEFAULT_KERNEL, DEFAULT_LIMITER, DEFAULT_PARTICLES,
                        DEFAULT_RATIO, DEFAULT_SCHEME)
from ._errors import JaxsphError
from ._user_files import is_file_spec
from .cli_settings import THREADS_HELP, choose_threads, command_settings, settings

# Only these jax-free modules load with the parser: ``jaxsph --help`` and ``--version`` answer
# without importing JAX (which takes 1.3-2.8 s here). The modules a command needs, and JAX with
# them, are imported inside the function that runs the command.


class _Parser(argparse.ArgumentParser):
    """argparse, but usage errors are one line and go through the same exit path."""

    def error(self, message):
        raise JaxsphError(message)


def _listing() -> str:
    """The text of ``jaxsph list``, from the registries themselves (this imports JAX, and starts
    no backend)."""
    from .effects import EFFECTS, describe
    from .scenes import SCENES
    from .schemes import CLAIMS, SCHEMES, VARIANTS, wb_kernel
    from .schemes.fluxes import FLUXES
    from .space.kernels import KERNELS
    from .space.reconstruction import LIMITERS
    from .space.weights import WEIGHTS
    from .stepping.integrators import DEFAULT_INTEGRATOR, INTEGRATORS, SECOND_ORDER_INTEGRATOR

    lines = [f"scenes:  {'':20s} {'kind':9s} {'effects':32s} description"]
    lines += [f"  {name:20s} {s.kind:9s} {describe(s.effects):32s} {s.description}"
              for name, s in SCENES.items()]
    lines.append("  (or your own: jaxsph run path/to/file.py:NAME, NAME a jaxsph.Scene)")
    lines.append("schemes:")
    lines += [f"  {name:20s} {'(default) ' if name == DEFAULT_SCHEME else ''}{s.summary} "
              f"[weights {s.weights.name}; claims {', '.join(c for c in CLAIMS if c in s.claims) or 'nothing'}]"
              for name, s in SCHEMES.items()]
    lines.append("weights:      " + ", ".join(WEIGHTS)
                 + "   (default: the scheme's on a lattice, fvpm for sph on other particle sets)")
    lines.append("kernels:      " + ", ".join(KERNELS) + f"   (default {DEFAULT_KERNEL})")
    lines.append("integrators:  " + ", ".join(INTEGRATORS) + f"   (default {DEFAULT_INTEGRATOR}; "
                 f"{SECOND_ORDER_INTEGRATOR} at --order 2)")
    lines.append("fluxes:       " + ", ".join(FLUXES) + f"   (default {DEFAULT_FLUX})")

    second = ", ".join(n for n, s in SCHEMES.items() if 2 in s.orders)
    lines.append("limiters:     " + ", ".join(LIMITERS) + f"   (default {DEFAULT_LIMITER}; --order 2 for {second})")

    lines.append("variants:     " + ", ".join(f"{name} ({v.summary.rsplit('(', 1)[-1].rstrip(')')})"
                                             for name, v in VARIANTS.items()))
    lines.append("wb kernel:    " + ("compiled (jaxsph.schemes.wb_kernel: first order, HLL, CPU)"
                                     if wb_kernel.available()
                                     else f"not used ({wb_kernel.unavailable_reason()}); wb runs its XLA code"))
    lines.append("effects:      " + ", ".join(f"jaxsph.{e}" for e in EFFECTS)
                 + "   (values in Scene.effects)")
    return "\n".join(lines)


def _stored_listing() -> str:
    """``jaxsph list``'s text, kept in the cache folder (:func:`jaxsph._cache.stored_text`): the
    first ``list`` after an install or an edit of the package builds it from the registries
    (:func:`_listing`, which imports JAX); later ones read it back without importing JAX."""
    return stored_text("list", _listing)


def _parser() -> argparse.ArgumentParser:

    p = _Parser(prog="jaxsph", description="Well-balanced SPH-FV shallow-water solver (JAX).")
    p.add_argument("--version", action="version", version=f"jaxsph {__version__}")
    sub = p.add_subparsers(dest="command", metavar="{list,run,demo,study}", parser_class=_Parser)
    sub.add_parser("list", help="list scenes, schemes, kernels, integrators")

    run = sub.add_parser("run", help="simulate one scene")
    run.add_argument("scene", help="a scene name (jaxsph list) or path/to/file.py:NAME (the file is "
                                   "Python and runs with your rights: only files you trust)")
    run.add_argument("--particles", type=int, default=DEFAULT_PARTICLES,
                     help=f"interior particles N (default {DEFAULT_PARTICLES})")
    run.add_argument("--scheme", default=DEFAULT_SCHEME,
                     help=f"space discretisation: wb, poster, naive, hydrostatic, hydrodynamic or fv "
                          f"(default {DEFAULT_SCHEME}; jaxsph list says what each is), or "
                          "path/to/file.py:NAME, a jaxsph.schemes.Scheme of your own (the file is "
                          "Python and runs with your rights)")
    run.add_argument("--integrator", default=None, help="time integrator: euler, ssprk2 or ssprk3 (default: "
                                                            "euler at first order, ssprk3 at --order 2)")
    run.add_argument("--weights", default=None,
                     help="pair weights: sph, fv or fvpm (default: the scheme's on a lattice, "
                          "fvpm in place of sph on jittered particles)")
    run.add_argument("--kernel", default=DEFAULT_KERNEL,
                     help=f"SPH kernel: cubic-spline, wendland-c2 or wendland-c4 (default {DEFAULT_KERNEL})")
    run.add_argument("--flux", default=DEFAULT_FLUX,
                     help=f"two-point numerical flux: hll or rusanov (default {DEFAULT_FLUX})")
    run.add_argument("--ratio", type=float, default=DEFAULT_RATIO, help="kernel width l / dx")
    run.add_argument("--jitter", type=float, default=0.0, help="uniform jitter J: x += U[-J, J] dx")
    run.add_argument("--seed", type=int, default=0, help="seed of the jitter (a non-negative integer; default 0)")
    run.add_argument("--t-final", type=float, default=None,
                     help="stop at this time (default: steady state, or the scene's reference time)")
    run.add_argument("--cfl", type=float, default=DEFAULT_CFL,
                     help=f"CFL number of the time step, in (0, 1] (default {DEFAULT_CFL})")
    run.add_argument("--steady-tol", type=float, default=None,
                     help="a steady run stops once its residual is below this (default: the scene's)")
    run.add_argument("--max-steps", type=int, default=None,
                     help="refuse a run that would take more steps (default 10^7)")
    run.add_argument("--max-dt", type=float, default=None,
                     help="cap on the CFL step in seconds (default: the scene's, if any)")
    run.add_argument("--save-every", type=float, default=None, help="keep frames every S seconds")
    run.add_argument("--out", default=None,
                     help="write x, h, q, Z, t to FILE.npz (.npz is appended when missing; an "
                          "existing folder gets SCENE-SCHEME.npz inside it)")
    run.add_argument("--save-partial", action="store_true",
                     help="if the run is interrupted (Ctrl-C) or fails after it started, write what it "
                          "had done to --out (complete = False in the file: the frames saved so far, "
                          "h and q at the time it had reached)")
    run.add_argument("--plot", default=None,
                     help="write a profile plot to FILE (format from the extension, .png when "
                          "there is none; an existing folder gets SCENE-SCHEME.png inside it)")
    run.add_argument("--order", default="1", help="spatial order: 1, or 2 (limited MUSCL reconstruction; "
                     "wb, hydrostatic, fv, naive)")
    run.add_argument("--limiter", default=DEFAULT_LIMITER,
                     help=f"limiter of order 2: minmod or vanalbada (default {DEFAULT_LIMITER})")
    run.add_argument("--dtype", default="float64",
                     help="float64 (default: the exactness claims are about float64 round-off) or float32")
    run.add_argument("--block", default="auto",
                     help="particles per block of the first-order pair sums: auto (default: blocks of "
                          "at most 16384 from 250000 particles on), none, or a number; see jaxsph.schemes.blocks")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--threads", default="auto", help=THREADS_HELP)

    demo = sub.add_parser("demo", help="reproduce the poster's experiments (figures, animation, tables)")
    demo.add_argument("--out", default="jaxsph-demo", help="output folder (default jaxsph-demo)")
    demo.add_argument("--particles", type=int, default=200,
                      help="interior particles N of the demo's runs (at least 20; default 200)")
    demo.add_argument("--quiet", action="store_true", help="no progress bars")
    demo.add_argument("--threads", default="auto", help=THREADS_HELP)
    demo.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                      help="processes (default: 2, or 1 on one core): the accuracy-cost part runs "
                           "beside the others")

    study = sub.add_parser("study", help="run a study (stability: adversarial cases, every scheme "
                                         "x integrator; accuracy-cost: errors against wall time; "
                                         "well-balance: every scheme judged by its own claims)")
    study.add_argument("study", metavar="STUDY",
                       help="which study: stability, accuracy-cost or well-balance")
    study.add_argument("--quick", action="store_true", help="a small version (about a minute)")
    study.add_argument("--out", default=None, help="write the study's files to folder DIR "
                       "(stability: stability.csv, stability.md; accuracy-cost: runs.csv, orders.md, "
                       "work-precision.png; well-balance: report.md, runs.csv, lake-deviation.png, "
                       "convergence.png, profiles.png)")
    study.add_argument("--schemes", default=None, help="comma-separated schemes, names or FILE.py:NAME "
                                                       "(default: all built-in ones)")
    study.add_argument("--integrators", default=None, help="comma-separated integrators (default: all; "
                       "accuracy-cost: Euler and SSP-RK3 at first order, SSP-RK3 at second)")
    study.add_argument("--scenes", default=None, help="accuracy-cost: comma-separated scenes with exact "
                       "solutions (default: bump-subcritical, bump-transcritical, dam-stoker, thacker, simple-wave)")
    study.add_argument("--sizes", default=None, help="accuracy-cost: comma-separated particle counts (default 50,100,200)")
    study.add_argument("--orders", default=None, help="accuracy-cost: comma-separated spatial orders (default 1,2)")
    study.add_argument("--limiters", default=None, help="accuracy-cost: limiters of order 2 (default minmod)")
    study.add_argument("--weights", default=None, help="accuracy-cost: comma-separated pair weights "
                       "(default: each scheme's own)")
    study.add_argument("--jitters", default=None, help="accuracy-cost: comma-separated jitters (default 0)")
    study.add_argument("--ratios", default=None, help="accuracy-cost: comma-separated kernel ratios l/dx (default 1.3)")
    study.add_argument("--repeats", type=int, default=3, help="accuracy-cost: timed runs per point (median; default 3)")
    study.add_argument("--particles", default=None, metavar="FILE",
                       help="well-balance: positions of a particle set of your own for the lakes "
                            "(.npy, or text with one number per line, inside (0, 25))")
    study.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1),
                       help="processes running the cases (default: 2, or 1 on one core)")
    study.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _plot_formats() -> set[str]:
    from matplotlib.figure import Figure

    return set(Figure().canvas.get_supported_filetypes())


def _block(text: str):
    """``--block``: "auto", "none" or a number of particles (checked by
    :func:`jaxsph.schemes.blocks.check_block`)."""
    text = str(text).strip().lower()
    if text in ("auto", "none"):
        return None if text == "none" else "auto"
    if not (text.isascii() and text.isdigit() and int(text) > 0):
        raise JaxsphError(f"--block must be auto, none or a positive number of particles, got {text!r}")
    return int(text)


def _output_file(option: str, path: str | None, stem: str, suffix: str) -> Path | None:
    """The file ``--out``/``--plot`` will actually write, checked before the run.

    An existing folder gets ``stem + suffix`` inside it; a name without the suffix gets it
    appended (``.npz`` always, as ``np.savez`` does; a plot keeps any extension matplotlib can
    write, else gets ``.png``). Refused: an empty path, a missing or unwritable folder, an
    existing file that cannot be overwritten, a plot format matplotlib cannot write.
    """
    if path is None:
        return None
    if not path.strip():
        raise JaxsphError(f"{option}: empty file name")
    file = Path(path)
    if file.is_dir():
        file = file / (stem + suffix)
    if suffix == ".npz" and not file.name.endswith(".npz"):
        file = file.with_name(file.name + ".npz")
    if suffix == ".png":
        if not file.suffix:
            file = file.with_name(file.name + ".png")
        formats = _plot_formats()
        if file.suffix[1:].lower() not in formats:
            raise JaxsphError(f"{option}: cannot write a {file.suffix!r} plot; use one of: "
                              f"{', '.join(sorted('.' + f for f in formats))}")
    folder = file.resolve().parent
    if not folder.is_dir():
        raise JaxsphError(f"{option}: output folder {str(folder)!r} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise JaxsphError(f"{option}: output folder {str(folder)!r} is not writable")
    if file.is_dir() or (file.exists() and not os.access(file, os.W_OK)):
        raise JaxsphError(f"{option}: cannot overwrite {str(file)!r}")
    return file


def _run(args) -> None:
    from .api import simulate
    from .effects import describe
    from .scenes import get_scene

    scene = get_scene(args.scene)
    stem = re.sub(r"[^\w.-]", "_", f"{scene.name}-{getattr(args.scheme, 'name', args.scheme)}")
    out = _output_file("--out", args.out, stem, ".npz")
    plot = _output_file("--plot", args.plot, stem, ".png")
    if args.save_partial and out is None:
        raise JaxsphError("--save-partial writes to --out: give --out FILE too")
    try:
        r = simulate(scene, args.particles, scheme=args.scheme, integrator=args.integrator,
                     kernel=args.kernel, ratio=args.ratio, jitter=args.jitter, seed=args.seed,
                     t_final=args.t_final, cfl=args.cfl, flux=args.flux, steady_tol=args.steady_tol,
                     save_every=args.save_every, progress=not args.quiet, dtype=args.dtype,
                     max_dt=args.max_dt, weights=args.weights, order=args.order, limiter=args.limiter,
                     block=_block(args.block),
                     **({} if args.max_steps is None else {"max_steps": args.max_steps}))
    except (KeyboardInterrupt, JaxsphError) as stop:
        partial = getattr(stop, "partial_result", None)
        if args.save_partial and partial is not None:
            partial.save_npz(out)
            print(f"jaxsph: wrote the run's part up to t = {partial.t:.6g} s ({partial.steps} steps, "
                  f"{len(partial.times)} frames) to {out}", file=sys.stderr)
        raise
    status = ""
    if r.converged is not None:
        state = "steady" if r.converged else "NOT steady (maximum time reached)"
        status = f", residual {r.residual:.2e}: {state}"

    effects = describe(r.scene_spec.effects)
    order = "" if r.order == 1 else f", order 2 ({r.limiter})"
    chosen = " (the default at this order)" if getattr(args, "default_integrator", False) else ""
    print(f"{r.scene}: scheme {r.scheme}{order}, integrator {r.integrator}{chosen}, weights {r.weights}, "
          f"N = {r.n}, effects {effects}, t = {r.t:.6g} s, "
          f"{r.steps} steps{f' (+{r.rejected} retried)' if r.rejected else ''}, {r.wall_time:.2f} s "
          f"(+{r.compile_time:.2f} s compile){status}")
    print(f"forward tendency: {r.kernel_path}")
    # the run's files first: a scene's exact() that fails then loses nothing
    if out is not None:
        r.save_npz(out)
        print(f"wrote {out}")
    if plot is not None:
        from .studies import plotting

        plotting.plot_profile(r, str(plot))
        print(f"wrote {plot}")
    if r.exact() is not None:
        print(f"L1 error of h against the exact solution: {r.l1_error():.4e}")



def main(argv=None) -> int:
    """The command line (``argv``: its arguments, default ``sys.argv[1:]``); returns the exit
    status. ``--help``, ``--version`` and a ``list`` read back from the cache folder import no
    JAX; the other commands switch on JAX's x64 mode and its persistent compilation cache
    (:func:`jaxsph.cli_settings.settings`) and size XLA's thread pool (``NPROC``) while they run. Called from a
    program, ``main`` gives those settings back when it returns (the pool keeps the size it
    started with)."""
    with command_settings() as saved:
        return _main(argv, saved)


def _main(argv, saved: dict) -> int:
    """:func:`main` itself; ``saved`` collects the JAX settings it changes."""
    try:
        try:
            args = _parser().parse_args(argv)
        except SystemExit as done:  # --help, --version: printed, nothing else to do
            return done.code or 0
        if args.command is None:
            raise JaxsphError("missing command: use one of list, run, demo, study (jaxsph -h for help)")
        if args.command == "list":
            print(_stored_listing())
            if "jax" in sys.modules:  # JAX is loaded (by this listing, or by the calling program)
                settings(saved, use_cache=False)
        elif args.command == "run":
            settings(saved)
            from .stepping.integrators import resolve_integrator
            from .stepping.threads import blocked_forward

            if args.integrator is None:  # said on the summary line
                args.default_integrator = True
            args.integrator = resolve_integrator(args.integrator, args.order)
            if is_file_spec(args.scheme):  # a user's scheme: its file is loaded (and run) once
                from .schemes import get_scheme

                args.scheme = get_scheme(args.scheme)
            blocked = blocked_forward(args.particles, args.scheme, args.order, args.limiter, _block(args.block),
                                      args.flux)
            choose_threads(args.threads, args.particles, blocked, args.scheme, args.order, args.flux)
            _run(args)
        elif args.command == "study":
            settings(saved)
            from .cli_studies import study

            args.argv = list(sys.argv[1:] if argv is None else argv)  # the report says how it was made
            return study(args)
        else:
            if args.particles < 20:
                raise JaxsphError(f"demo needs at least 20 particles, got {args.particles}")
            settings(saved)
            from .studies.demo import demo

            choose_threads(args.threads, args.particles)
            demo(args.out, args.particles, progress=not args.quiet, workers=args.workers)
        sys.stdout.flush()  # inside the try: a reader that left (| head) raises here, not at exit
    except JaxsphError as err:
        print(f"jaxsph: error: {err}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. jaxsph list | head: the reader left, nothing to report
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as err:
        print(f"jaxsph: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("jaxsph: interrupted", file=sys.stderr)
        return 130
    return 0


def console() -> None:
    """The ``jaxsph`` command (and ``python -m jaxsph``): :func:`main`, then exit with its status.

    After Ctrl-C (status 130) the process ends with ``os._exit`` once stdout and stderr are
    flushed, skipping the interpreter's teardown: jaxlib's extension modules crashed there after an
    interrupted run (a segmentation fault in nanobind's module cleanup, 3 of 6 tries), and there
    is nothing left to tear down, since every output file is written whole or not at all."""
    code = main()
    if code == 130:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)
    sys.exit(code)


if __name__ == "__main__":
    console()
