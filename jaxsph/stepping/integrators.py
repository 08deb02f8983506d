"""Explicit time integrators as Butcher tableaux, in increment form.

An integrator is a value: :class:`ExplicitRK` with stage coefficients ``a``, weights ``b`` and
stage times ``c``. One step from ``(U^n, t)`` with step ``dt``::

    k_1 = L(U^n, t)
    k_s = L(U^n + dt sum_{j<s} a_sj k_j,  t + c_s dt)
    U^{n+1} = U^n + dt sum_s b_s k_s

* ``euler``: ``b = (1)``
* ``ssprk2`` (Heun; Shu & Osher 1988): ``a_21 = 1``, ``b = (1/2, 1/2)``, ``c = (0, 1)``
* ``ssprk3`` (Shu & Osher 1988): ``a_21 = 1``, ``a_31 = a_32 = 1/4``, ``b = (1/6, 1/6, 2/3)``,
  ``c = (0, 1, 1/2)``

The increment form is algebraically the Shu-Osher convex-combination form, but a state whose
tendencies are exactly zero is returned bit for bit (``0.75 U + 0.25 U`` is not always ``U``
in floating point), which keeps the lake at rest exact. Stage times reach the right-hand side,
so time-dependent effects (a rain schedule) are sampled where each stage lives.

**Stiff damping of the discharge** (friction: a tendency with ``damping = k``, ``dq/dt = L_q -
k q``) is applied semi-implicitly in every forward-Euler sub-step ``E`` of the Shu-Osher form::

    E(U)_h = h + dt L_h,     E(U)_q = (q + dt L_q) / (1 + dt k)
    U_s = alpha_s U^n + (1 - alpha_s) E(U_{s-1})        (alpha = ``shu_osher``)

The depth keeps the increment form above (friction does not touch it); the discharge is
combined in this convex form, written out directly (an increment ``q + dt (L_q - k q)/(1 + dt
k)`` cancels when ``dt k`` is large, and can then even flip the sign of ``q`` in float32).
Friction alone thus gives ``q / (1 + dt k)`` per sub-step: the sign is kept and ``|q|`` never
grows, exactly in floating point, and at rest (``q = 0``) the discharge stays exactly 0.

**Round-off negative depths** (``-16 eps max h <= h < 0``) after any stage are set to 0
(:func:`drop_round_off`); anything more negative is left for the run's status to flag.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from .._errors import JaxsphError, JaxsphWarning
from ..model import State


@dataclass(frozen=True)
class ExplicitRK:
    """An explicit Runge-Kutta method in increment form (see the module docstring).

    ``shu_osher`` holds ``alpha_s`` for stages ``2..S`` and the update, for methods whose
    stages are ``alpha_s U^n + (1 - alpha_s) E(U_{s-1})``; it is needed only for damped
    (friction) tendencies.
    """

    name: str
    a: tuple  # a[s-1] = (a_s1, ..., a_s,s-1) for stages s = 2..S
    b: tuple
    c: tuple
    shu_osher: tuple | None = None

    def __post_init__(self):
        """Tableaux given as lists become tuples, so that a method is hashable (jitted drivers
        take it as a static argument)."""
        def frozen(v):
            return tuple(frozen(x) for x in v) if isinstance(v, (list, tuple)) else v

        for name in ("a", "b", "c", "shu_osher"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, frozen(value))

    @property
    def stages(self) -> int:
        return len(self.b)

    def __call__(self, rhs, state: State, k1, t, dt) -> State:
        return self.step(rhs, state, k1, t, dt)[0]

    def step(self, rhs, state: State, k1, t, dt):
        """``(U^{n+1}, stages)`` where ``stages`` lists ``(U_s, t_s, k_s)`` for every stage.

        ``rhs(U, t)`` is the right-hand side; ``k1 = rhs(U^n, t)`` is passed in because the
        caller already needs it for the CFL step.
        """
        damped = k1.damping is not None
        if damped and self.shu_osher is None:
            raise JaxsphError(f"integrator {self.name!r} has no Shu-Osher form, which friction needs")
        stages = [(state, t, k1)]
        rows = list(self.a) + [self.b]
        for i, (coefficients, c) in enumerate(zip(rows, list(self.c[1:]) + [None])):
            u = _combine(state, dt, [k for _, _, k in stages], coefficients)
            if damped:
                previous, _, k_prev = stages[-1]
                alpha = self.shu_osher[i]
                q_euler = (previous.q + dt * k_prev.dq) / (1.0 + dt * k_prev.damping)
                u = State(u.h, q_euler if alpha == 0 else alpha * state.q + (1.0 - alpha) * q_euler)
            u = State(drop_round_off(u.h, state.h), u.q)
            if c is None:
                return u, stages
            t_s = t + c * dt
            stages.append((u, t_s, rhs(u, t_s)))


#: depths in ``[-ROUND_OFF * eps * max_i h_i, 0)`` after a stage are round-off of a
#: non-negative update and are set to 0 (see :func:`drop_round_off`)
ROUND_OFF = 16


@jax.custom_jvp
def drop_round_off(h_new, h_old):
    """``h_new`` with round-off negatives set to 0::

        h_i <- 0   where   -ROUND_OFF * eps * max_j h_old_j <= h_i < 0

    Under the CFL rule every Euler stage is a convex combination of non-negative states in
    exact arithmetic, but the pair sum into a dry particle next to water moving away from it
    can round to about -1e-18 (a tenth of ``eps * max h``). Such a value is not a depth, yet
    the run's status would count it as one and stop. Only round-off is dropped: a larger
    negative depth (an unstable step) stays and is flagged. The mass this adds is below
    ``ROUND_OFF * eps * max h`` per particle, within the round-off of the mass itself; a
    positive or zero depth is returned bit for bit (the lake at rest is untouched).

    Differentiated as the identity in ``h_new`` (see :func:`_drop_round_off_jvp`)."""
    eps = jnp.finfo(h_new.dtype).eps
    floor = -ROUND_OFF * eps * jnp.max(h_old)
    return jnp.where((h_new < 0) & (h_new >= floor), jnp.zeros_like(h_new), h_new)


@drop_round_off.defjvp
def _drop_round_off_jvp(primals, tangents):
    """``d(drop_round_off) = dh_new``: the values it changes are round-off (at most
    ``ROUND_OFF * eps * max h``), so it is differentiated as the update it cleans, whose
    derivative is what finite differences of a loss see (a perturbation of the parameters moves
    such a depth out of the round-off band). JAX's own rule would be 0 on the dropped
    particles and would keep a mask per stage and step for the backward pass, which XLA's CPU
    backend computes by repeating the whole depth update (a measurable part of a gradient;
    measured: ``docs/lab-notes.md``)."""
    return drop_round_off(*primals), tangents[0]


def _combine(state: State, dt, ks, coefficients) -> State:
    """``U + dt sum_s c_s k_s`` (terms with ``c_s = 0`` are left out; ``c_s = 1`` not multiplied)."""
    dh = dq = None
    for c, k in zip(coefficients, ks):
        if c == 0:
            continue
        th, tq = (k.dh, k.dq) if c == 1 else (c * k.dh, c * k.dq)
        dh = th if dh is None else dh + th
        dq = tq if dq is None else dq + tq
    if dh is None:
        return state
    return State(state.h + dt * dh, state.q + dt * dq)


euler = ExplicitRK("euler", a=(), b=(1.0,), c=(0.0,), shu_osher=(0.0,))
ssprk2 = ExplicitRK("ssprk2", a=((1.0,),), b=(0.5, 0.5), c=(0.0, 1.0), shu_osher=(0.0, 0.5))
ssprk3 = ExplicitRK("ssprk3", a=((1.0,), (0.25, 0.25)), b=(1.0 / 6.0, 1.0 / 6.0, 2.0 / 3.0),
                    c=(0.0, 1.0, 0.5), shu_osher=(0.0, 0.75, 1.0 / 3.0))

INTEGRATORS = {m.name: m for m in (euler, ssprk2, ssprk3)}
#: the integrator of a first-order run when none is given
DEFAULT_INTEGRATOR = "euler"
#: the integrator of a second-order run when none is given. Explicit Euler is first order in
#: time, so a second-order reconstruction needs at least SSP-RK2 to converge at second order;
#: SSP-RK3 is the default because SSP-RK2 leaves a slowly decaying mode in steady runs at CFL
#: 0.9 (bump-subcritical at second order, N = 200: steady after 522 s of simulated time instead
#: of 215 s; N = 400: not steady by 1000 s; the README's "Second order"). Both keep the
#: positivity of the Euler step under the same CFL condition.
SECOND_ORDER_INTEGRATOR = "ssprk3"


def _second_order(order) -> bool:
    """Whether ``order`` means the second order (``2`` or ``"2"``, as the command line passes
    it); any other value is checked, and refused if bad, where the model is built."""
    return str(order).strip() == "2"


def default_integrator(order) -> str:
    """The integrator a run of space order ``order`` gets when none is given."""
    return SECOND_ORDER_INTEGRATOR if _second_order(order) else DEFAULT_INTEGRATOR


def resolve_integrator(integrator, order: int) -> str:
    """``integrator`` (a name or an :class:`ExplicitRK`) checked, or the default of ``order``
    when ``None``. An explicit Euler integrator at second order warns (once per call site) that
    the run is first order in time."""
    if integrator is None:
        return default_integrator(order)
    method = get_integrator(integrator)
    if _second_order(order) and method.name == "euler":
        warnings.warn("explicit Euler with a second-order reconstruction is first order in time: "
                      f"errors fall like dx, not dx^2; use integrator {SECOND_ORDER_INTEGRATOR!r} "
                      "(the default at order 2) or ssprk2", JaxsphWarning, stacklevel=3)
    return integrator


def get_integrator(name) -> ExplicitRK:
    if isinstance(name, ExplicitRK):
        return name
    try:
        return INTEGRATORS[name]
    except (KeyError, TypeError):
        raise JaxsphError(
            f"unknown integrator {name!r}; choose one of: {', '.join(INTEGRATORS)}"
        ) from None
