"""Rain: a mass source ``dh/dt += R(t, x)`` (as in SWASHES, Delestre et al. 2013, section 3.3).

``R(t, x_i) = rate_i * schedule(t)`` in metres per second, where

* ``rate`` is a number (uniform rain), one value per interior particle, or a function of the
  positions ``x -> rate(x)`` evaluated once when the problem is set up; it is the effect's
  differentiable parameter;
* ``schedule`` is an optional function of time returning a dimensionless factor (a hyetograph),
  traced with JAX, e.g. ``lambda t: jnp.where(t < 600.0, 1.0, 0.0)``; without one the rain is
  constant in time.

Rain adds water and no momentum: the falling drops are taken to carry no horizontal velocity.
The depth stays non-negative for any non-negative ``R``; a negative rate (evaporation,
infiltration) is refused because it could dry a particle below zero. A ``schedule`` is a traced
function and cannot be checked when the scene is built: it must not return negative values.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .._errors import JaxsphError
from ._base import Term


@dataclass(frozen=True)
class Rain:
    """Rainfall intensity ``rate`` (m/s; uniform, per particle, or a function of ``x``) times an
    optional dimensionless ``schedule(t)``."""

    rate: object
    schedule: Callable | None = None
    name = "rain"

    def __post_init__(self):
        rate = self.rate
        if not callable(rate):
            try:
                values = np.asarray(rate, dtype=np.float64)
            except (TypeError, ValueError):
                raise JaxsphError(f"rain rate must be a number, one value per particle or a function "
                                  f"of x, got {rate!r}") from None
            if values.ndim > 1:
                raise JaxsphError(f"rain rate must be a number or one value per particle, got shape {values.shape}")
            _check_rates(values)
            object.__setattr__(self, "rate", float(values) if values.ndim == 0 else tuple(values.tolist()))
        if self.schedule is not None and not callable(self.schedule):
            raise JaxsphError(f"rain schedule must be a function of time, got {self.schedule!r}")

    @property
    def label(self) -> str:
        rate = f"R={self.rate:g}" if isinstance(self.rate, float) else "R per particle"
        return f"rain({rate}{', scheduled' if self.schedule is not None else ''})"

    def parameters(self, x, dtype):
        x = np.asarray(x, dtype=np.float64)
        if callable(self.rate):
            values = np.broadcast_to(np.asarray(self.rate(x), dtype=np.float64), x.shape).copy()
        else:
            values = np.asarray(self.rate, dtype=np.float64)
            if values.ndim == 1 and values.shape != x.shape:
                raise JaxsphError(f"rain rate has {values.size} values for {x.size} particles")
        _check_rates(values)
        return values

    def intensity(self, t, rate):
        """``R(t)`` at the particles (or a scalar for uniform rain)."""
        return rate if self.schedule is None else rate * self.schedule(t)

    def term(self, t, state, fields, rate):
        return Term(dh=self.intensity(t, rate))


def _check_rates(values):
    if not np.all(np.isfinite(values)):
        raise JaxsphError("rain rate contains NaN or infinite values")
    if np.any(values < 0):
        raise JaxsphError(f"rain rate must be non-negative, got min {values.min():.3e}")
