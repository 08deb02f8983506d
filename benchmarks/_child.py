"""One measurement of a benchmark script in a fresh interpreter (its own caches, memory peak and
thread pool): the script runs itself with ``--child SPEC`` (a JSON object) and prints the
measurement as its last line of JSON.

    rows = [run_child(__file__, spec, env=...) for spec in specs]   # in the table
    main_or_child(child, main)                                       # at the script's end
"""

from __future__ import annotations

import json
import os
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
