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
infiltration) is refused because it could dry a particle below zero. A ``schedule`` is traced
once with an abstract time when the problem is set up (it must be traceable, e.g. ``jnp.where``
rather than a Python ``if`` on ``t``, and return a scalar or one factor per particle), and
:meth:`Rain.check_run` samples it at 1025 evenly spaced times of a run before the run starts:
a negative or non-finite factor there is refused. Values between the samples are not checked
(a negative one shows up as a negative depth in the run's status).

On a dry, still bed the CFL rate is 0 and bounds no step, so rain there needs a step cap
(``max_dt``): ``adds_water = True`` tells the drivers to ask for one
(:func:`jaxsph.effects.check_step_cap`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import jax
import numpy as np

from .._errors import JaxsphError, call_user_code
from ._base import Term


@dataclass(frozen=True)
class Rain:
    """Rainfall intensity ``rate`` (m/s; uniform, per particle, or a function of ``x``) times an
    optional dimensionless ``schedule(t)``."""

    rate: object
    schedule: Callable | None = None
    name = "rain"
    adds_water = True  # a source of water even on a dry bed (see the module docstring)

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
            values = call_user_code("rain rate(x)", lambda: np.asarray(self.rate(x), dtype=np.float64))
            if values.shape not in ((), x.shape):
                raise JaxsphError(f"rain rate(x) returned shape {values.shape} for {x.size} particles: "
                                  "give a number or one value per particle")
            values = np.broadcast_to(values, x.shape).copy()
        else:
            values = np.asarray(self.rate, dtype=np.float64)
            if values.ndim == 1 and values.shape != x.shape:
                raise JaxsphError(f"rain rate has {values.size} values for {x.size} particles")
        _check_rates(values)
        if self.schedule is not None:
            self._check_schedule_shape(x.size, dtype)
        return values

    def _check_schedule_shape(self, n: int, dtype) -> None:
        """Trace ``schedule`` once with an abstract scalar time: it must be traceable and return
        a real scalar or one factor per particle."""
        t = jax.ShapeDtypeStruct((), np.dtype(dtype))
        try:
            out = jax.eval_shape(self.schedule, t)
        except (jax.errors.TracerBoolConversionError, jax.errors.ConcretizationTypeError):
            raise JaxsphError("rain schedule(t) must be traceable by JAX: it is called on a traced "
                              "time, so a Python if or float() on t fails; write e.g. "
                              "jnp.where(t < 600.0, 1.0, 0.0)") from None
        except Exception as err:
            raise JaxsphError(f"rain schedule(t) failed: {type(err).__name__}: {err}") from None
        shape, kind = getattr(out, "shape", None), np.dtype(getattr(out, "dtype", object)).kind
        if shape not in ((), (n,)) or kind not in "biuf":
            raise JaxsphError(f"rain schedule(t) must return a real number or one factor per particle "
                              f"({n}), got {getattr(out, 'dtype', type(out).__name__)} of shape {shape}")

    def check_run(self, t_final: float, dtype) -> None:
        """Refuse a run to ``t_final`` during which ``schedule`` is negative or not finite at one
        of 1025 evenly spaced sample times of ``[0, t_final]``."""
        if self.schedule is None:
            return
        times = np.linspace(0.0, float(t_final), 1025).astype(dtype)
        values = np.asarray(call_user_code("rain schedule(t)", jax.jit(jax.vmap(self.schedule)), times))
        values = values.reshape(len(times), -1)  # one row per time (one value, or one per particle)
        bad = ~np.isfinite(values) | (values < 0)
        if np.any(bad):
            first = int(np.argmax(bad.any(axis=1)))
            raise JaxsphError(f"rain schedule(t) is {float(values[first][bad[first]][0]):g} at t = "
                              f"{float(times[first]):g}: the factor must be finite and non-negative "
                              "(rain cannot remove water)")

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
