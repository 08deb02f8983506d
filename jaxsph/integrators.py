"""Explicit time integrators (DESIGN section 3), in increment form.

Each integrator receives the first-stage tendency ``k1 = L(U^n)`` (already evaluated, since it
also gives the CFL step) and returns ``U^{n+1}``:

* ``euler``:  ``U^{n+1} = U^n + dt k1``
* ``ssprk2`` (Heun; Shu & Osher 1988):
  ``k2 = L(U^n + dt k1)``, ``U^{n+1} = U^n + dt/2 (k1 + k2)``
* ``ssprk3`` (Shu & Osher 1988):
  ``k2 = L(U^n + dt k1)``, ``k3 = L(U^n + dt/4 (k1 + k2))``,
  ``U^{n+1} = U^n + dt/6 (k1 + k2 + 4 k3)``

The increment form is algebraically the Shu-Osher convex-combination form, but a state whose
tendencies are exactly zero is returned bit for bit (``0.75 U + 0.25 U`` is not always ``U``
in floating point), which keeps the lake at rest exact.
"""

from __future__ import annotations

from .model import State
from ._errors import JaxsphError


def _add(state: State, dt, k) -> State:
    return State(state.h + dt * k.dh, state.q + dt * k.dq)


def _combine(state: State, dt, ks, coefficients) -> State:
    dh = sum(c * k.dh for c, k in zip(coefficients, ks))
    dq = sum(c * k.dq for c, k in zip(coefficients, ks))
    return State(state.h + dt * dh, state.q + dt * dq)


def euler(rhs, state: State, k1, dt) -> State:
    return _add(state, dt, k1)


def ssprk2(rhs, state: State, k1, dt) -> State:
    k2 = rhs(_add(state, dt, k1))
    return _combine(state, 0.5 * dt, (k1, k2), (1.0, 1.0))


def ssprk3(rhs, state: State, k1, dt) -> State:
    k2 = rhs(_add(state, dt, k1))
    k3 = rhs(_combine(state, 0.25 * dt, (k1, k2), (1.0, 1.0)))
    return _combine(state, dt / 6.0, (k1, k2, k3), (1.0, 1.0, 4.0))


INTEGRATORS = {"euler": euler, "ssprk2": ssprk2, "ssprk3": ssprk3}
DEFAULT_INTEGRATOR = "euler"


def get_integrator(name):
    if callable(name):
        return name
    try:
        return INTEGRATORS[name]
    except KeyError:
        raise JaxsphError(
            f"unknown integrator {name!r}; choose one of: {', '.join(INTEGRATORS)}"
        ) from None
