"""A small text progress bar for long runs (written to stderr)."""

from __future__ import annotations

import sys
import time


class Progress:
    """``[#####-----]  52%  t = 3.12 / 6  (1840 steps, 1.2 s)``, redrawn in place."""

    width = 28

    def __init__(self, total: float, label: str = "", enabled: bool = True, stream=None, unit=None):
        self.unit = unit  # None: simulated time and steps; else a count of e.g. "runs"
        self.total = float(total)
        self.label = label
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.start = time.perf_counter()
        self._drawn = False

    def update(self, t: float, steps: int, residual: float | None = None) -> None:
        if not self.enabled:
            return
        frac = min(max(t / self.total, 0.0), 1.0) if self.total > 0 else 1.0
        filled = int(round(frac * self.width))
        bar = "#" * filled + "-" * (self.width - filled)
        extra = f", residual {residual:.2e}" if residual is not None else ""
        if self.unit is not None:
            line = (f"\r{self.label + ' ' if self.label else ''}[{bar}] {100 * frac:5.1f}%  "
                    f"{int(t)} / {int(self.total)} {self.unit}, {time.perf_counter() - self.start:.0f} s")
            self.stream.write(line.ljust(getattr(self, "_width", 0)))
            self._width = len(line)
            self.stream.flush()
            self._drawn = True
            return
        line = (
            f"\r{self.label + ' ' if self.label else ''}[{bar}] {100 * frac:5.1f}%  "
            f"t = {t:.4g} / {self.total:.4g}  ({steps} steps, "
            f"{time.perf_counter() - self.start:.1f} s{extra})"
        )
        self.stream.write(line)
        self.stream.flush()
        self._drawn = True

    def close(self) -> None:
        """End the bar's line (once), so that what follows, an error message included, starts on
        a line of its own."""
        if self.enabled and self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False

    def __enter__(self) -> "Progress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
