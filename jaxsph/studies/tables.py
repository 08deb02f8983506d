"""The studies' one table writer: CSV files, Markdown and plain-text tables, observed orders.

Every study writes its rows through these functions, so that the files of all studies read alike:
a CSV with a header row (floats written with ``repr``, so they read back bit for bit; ``None`` as an
empty cell), and Markdown or aligned plain-text tables for the terminal and the docs.
"""

from __future__ import annotations

import csv
import platform
from pathlib import Path

import numpy as np


def _csv_cell(value):
    if value is None:
        return ""
    return repr(float(value)) if isinstance(value, float) else value


def write_csv(path, columns, rows) -> Path:
    """Write ``rows`` (dicts, read by ``columns``; a missing key is an empty cell) to ``path``."""
    path = Path(path)
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_csv_cell(row.get(k)) for k in columns])
    return path


def markdown_table(headers, rows) -> str:
    """A Markdown table of ``rows`` (sequences of cell strings) under ``headers``."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def plain_table(rows, columns) -> str:
    """An aligned plain-text table; ``columns`` is a list of ``(key, header, format)``, a missing or
    ``None`` value is shown as ``-``."""
    cells = [[fmt.format(row[key]) if row.get(key) is not None else "-" for key, _, fmt in columns]
             for row in rows]
    heads = [head for _, head, _ in columns]
    widths = [max(len(h), *(len(c[i]) for c in cells)) if cells else len(h) for i, h in enumerate(heads)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(heads, widths)),
             "  ".join("-" * w for w in widths)]
    lines += ["  ".join(c.ljust(w) for c, w in zip(cell, widths)) for cell in cells]
    return "\n".join(lines)


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else what :mod:`platform` says: the machine in
    the header of a generated table."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as file:
            cpu = next((line.split(":", 1)[1].strip() for line in file if line.startswith("model name")), cpu)
    except OSError:
        pass
    return cpu


def observed_order(sizes, errors) -> float:
    """The least-squares slope of ``-log(error)`` against ``log(N)``: the observed order of
    convergence over particle counts ``sizes``."""
    n = np.asarray(sizes, dtype=float)
    e = np.asarray(errors, dtype=float)
    return float(-np.polyfit(np.log(n), np.log(e), 1)[0])
