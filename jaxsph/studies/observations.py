"""What a calibration observes: each observation a mean-square misfit in the observed
quantity's units squared.

* :class:`FinalState`: the state at one time (after a run long enough to settle, the way to fit
  a steady state);
* :class:`Snapshots`: states at several times;
* :class:`Gauges`: time series at given positions, linearly interpolated between particles
  (:func:`gauge_matrix`).

The observed quantity is ``"H"`` (the free surface ``h + Z``), ``"h"`` (the depth) or ``"q"``
(the discharge). Every observation time must be a whole number of the run's fixed step
(:func:`observation_steps`).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from .._errors import JaxsphError, real_number

QUANTITIES = ("H", "h", "q")


def _quantity(name):
    if name not in QUANTITIES:
        raise JaxsphError(f"unknown observed quantity {name!r}; choose one of: {', '.join(QUANTITIES)}")
    return name


def _pick(quantity, h, q, z):
    return {"H": lambda: h + z, "h": lambda: h, "q": lambda: q}[quantity]()


@dataclass(frozen=True)
class FinalState:
    """The state at ``time`` (the end of the run unless later observations go on): ``values[i]``
    of ``quantity`` ("H" the free surface, "h" the depth, "q" the discharge) at every particle.
    With a run long enough to settle it is the way to fit a steady state."""

    time: float
    values: object
    quantity: str = "H"
    weight: float = 1.0

    @property
    def times(self):
        return np.array([float(self.time)])

    def expected_shape(self, problem, n_times):
        return (problem.model.n,)

    def predict(self, frames, problem, z):
        h, q = frames[0]
        return _pick(_quantity(self.quantity), h, q, z)

    @property
    def observed(self):
        return jnp.asarray(self.values)


@dataclass(frozen=True)
class Snapshots:
    """States at several ``times``: ``values[t, i]`` of ``quantity`` at every particle."""

    times: object
    values: object
    quantity: str = "H"
    weight: float = 1.0

    def expected_shape(self, problem, n_times):
        return (n_times, problem.model.n)

    def predict(self, frames, problem, z):
        return jnp.stack([_pick(_quantity(self.quantity), h, q, z) for h, q in frames])

    @property
    def observed(self):
        return jnp.asarray(self.values)


def gauge_matrix(x_particles, positions) -> np.ndarray:
    """The linear interpolation from particle values to ``positions`` (rows: gauges)."""
    x = np.asarray(x_particles, np.float64)
    try:
        positions = np.atleast_1d(np.asarray(positions, np.float64))
    except (TypeError, ValueError):
        raise JaxsphError(f"gauge positions must be real numbers, got {positions!r}") from None
    if positions.ndim != 1:
        raise JaxsphError(f"gauge positions must be a list of numbers, got an array of shape "
                          f"{positions.shape}")
    if positions.size == 0:
        raise JaxsphError("Gauges observes no positions: give at least one gauge position")
    if not np.all(np.isfinite(positions)):
        raise JaxsphError(f"gauge positions must be finite, got {positions}")
    if np.any(positions < x[0]) or np.any(positions > x[-1]):
        raise JaxsphError(f"gauge positions must lie between the first and last particle "
                          f"({x[0]:.6g} to {x[-1]:.6g}), got {positions}")
    j = np.clip(np.searchsorted(x, positions) - 1, 0, len(x) - 2)
    theta = (positions - x[j]) / (x[j + 1] - x[j])
    m = np.zeros((len(positions), len(x)))
    m[np.arange(len(positions)), j] = 1 - theta
    m[np.arange(len(positions)), j + 1] = theta
    return m


@dataclass(frozen=True)
class Gauges:
    """Time series at fixed ``positions`` (linear interpolation between particles): ``values[t, g]``
    of ``quantity`` at ``times[t]`` and ``positions[g]``."""

    positions: object
    times: object
    values: object
    quantity: str = "H"
    weight: float = 1.0

    def expected_shape(self, problem, n_times):
        return (n_times, np.size(self.positions))

    def predict(self, frames, problem, z):
        m = jnp.asarray(gauge_matrix(problem.x, self.positions))
        return jnp.stack([m @ _pick(_quantity(self.quantity), h, q, z) for h, q in frames])

    @property
    def observed(self):
        return jnp.asarray(self.values)


# -- observation times ------------------------------------------------------------------------


def observation_steps(observations, dt):
    """The step index of every observation time (they must be whole numbers of steps)."""
    steps = []
    for obs in observations:
        times = np.atleast_1d(np.asarray(obs.times, np.float64))
        if np.any(times <= 0) or not np.all(np.isfinite(times)):
            raise JaxsphError(f"observation times must be positive and finite, got {times}")
        k = np.rint(times / dt)
        if np.any(np.abs(k * dt - times) > 1e-9 * np.maximum(times, dt)):
            raise JaxsphError(f"observation times {times} are not whole numbers of the step dt = "
                              f"{dt:.6g} s; pass a dt that divides them")
        steps.append(k.astype(int))
    return steps


def check_times(observations) -> np.ndarray:
    """All observation times, each positive and finite."""
    for o in observations:
        if np.size(o.times) == 0:
            raise JaxsphError(f"{type(o).__name__} observes no times: give at least one")
    times = np.concatenate([np.atleast_1d(np.asarray(o.times, np.float64)) for o in observations])
    if np.any(~np.isfinite(times)) or np.any(times <= 0):
        raise JaxsphError(f"observation times must be positive and finite, got {times}")
    return times


def check_observations(problem, observations, steps=None) -> None:
    """Refuse, before anything is compiled, observations that observe nothing (no times, no
    gauge positions), an unknown quantity, a weight that is negative or not finite, gauge
    positions that are not finite or outside the particles, and observed values of the wrong
    shape (for the number of times each observes) or with NaN or infinite entries. ``steps``:
    each observation's step indices (default: its times, which give the same counts)."""
    if steps is None:
        steps = [np.atleast_1d(np.asarray(o.times, np.float64)) for o in observations]
    for obs, ks in zip(observations, steps):
        name = type(obs).__name__
        real_number(obs.weight, f"{name} weight", at_least=0)
        if len(ks) == 0:
            raise JaxsphError(f"{name} observes no times: give at least one")
        if hasattr(obs, "quantity"):
            _quantity(obs.quantity)
        if isinstance(obs, Gauges):
            gauge_matrix(problem.x, obs.positions)
        expected = obs.expected_shape(problem, len(ks))
        if tuple(np.shape(obs.values)) != expected:
            raise JaxsphError(f"{type(obs).__name__} values have shape {np.shape(obs.values)}, "
                              f"expected {expected}")
        if not np.all(np.isfinite(np.asarray(obs.values, np.float64))):
            raise JaxsphError(f"{type(obs).__name__} values contain NaN or infinite values")
