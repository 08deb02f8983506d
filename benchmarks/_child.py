"""One measurement of a benchmark script in a fresh interpreter (its own caches, memory peak and
thread pool): the script runs itself with ``--child SPEC`` (a JSON object) and prints the
measurement as its last line of JSON.

    rows = [run_child(__file__, spec, env=...) for spec in specs]   # in the table
    main_or_child(child, main)                                       # at the script's end

:func:`provenance` gives the lines that head a generated table: date, machine, load, versions,
commit and command.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import shlex
import subprocess
import sys

CHILD = "--child"


def run_child(script: str, spec: dict, *, env=None, timeout=None) -> dict:
    """``child(spec)`` of ``script`` in a new interpreter (``env``: its environment), or ``spec``
    with an ``error``: the child's last line on stderr, its exit status, or the timeout."""
    try:
        done = subprocess.run([sys.executable, os.path.abspath(script), CHILD, json.dumps(spec)],
                              capture_output=True, text=True, env=env, timeout=timeout)
    except subprocess.TimeoutExpired:
        return dict(spec, error=f"timed out after {timeout:g} s")
    if done.returncode:
        lines = done.stderr.strip().splitlines()
        return dict(spec, error=lines[-1] if lines else f"exit status {done.returncode}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main_or_child(child, main) -> None:
    """Run as a child (``--child SPEC``: print ``child(SPEC)`` as JSON) or as the script."""
    if len(sys.argv) == 3 and sys.argv[1] == CHILD:
        print(json.dumps(child(json.loads(sys.argv[2]))))
    else:
        sys.exit(main())


def provenance(script: str, argv) -> list[str]:
    """Markdown list items saying where a table comes from: date, CPU and cores, load at start,
    Python/JAX/jaxsph versions, the git commit of the jaxsph measured, and the command."""
    import jax
    import jaxlib

    import jaxsph

    from jaxsph.studies.tables import cpu_model

    cpu = cpu_model()
    package = os.path.dirname(os.path.abspath(jaxsph.__file__))
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                cwd=package).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, cwd=package).stdout.strip()
        commit = f"git {commit}{' with uncommitted changes' if dirty else ''}" if commit else "not a git checkout"
    except OSError:
        commit = "git unknown"
    name = os.path.relpath(os.path.abspath(script), os.path.dirname(package))
    return [f"- date: {datetime.datetime.now().astimezone().isoformat(timespec='seconds')}",
            f"- machine: {cpu}, {os.cpu_count()} cores ({len(os.sched_getaffinity(0))} available), "
            f"{platform.system()} {platform.release()}",
            f"- load (1/5/15 min) at start: {' / '.join(f'{v:.2f}' for v in os.getloadavg())}",
            f"- python {platform.python_version()}, jax {jax.__version__}, jaxlib {jaxlib.__version__}, "
            f"jaxsph {jaxsph.__version__} from {package} ({commit})",
            f"- command: `python {' '.join(shlex.quote(a) for a in [name, *argv])}`"]
