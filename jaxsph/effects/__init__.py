"""Effects a scene declares: physical terms added to the scheme's right-hand side.

A scene lists its effects as values, e.g. ``(Manning(0.033), Rain(1e-5))``. The model's
right-hand side is the scheme's pair sums plus exactly the declared effects' terms, summed in
Python while JAX traces the step: an effect that a scene does not declare is not in the compiled
program at all (no multiplication by zero, no ``lax.cond``).

An effect is a small frozen value with

* ``name``: a short identifier, also the ``jax.named_scope`` its work is traced under;
* ``parameters(x, dtype)``: its differentiable coefficients as a pytree of arrays (they travel in
  :class:`jaxsph.Params` ``.effects``, one entry per declared effect, so ``jax.grad`` reaches them);
* ``term(t, state, fields, params) -> Term``: its contribution, a pure function of the time ``t``
  (integrators pass stage times), the interior :class:`~jaxsph.State`, the :class:`EffectFields`
  and its own ``params``.

A :class:`Term` holds explicit additions to ``dh/dt`` and ``dq/dt`` and, for stiff terms, a
non-negative *damping rate* ``k`` of the discharge (``dq/dt = -k q``). The integrators apply
damping semi-implicitly in every Euler sub-step of length ``dt`` (:mod:`jaxsph.stepping.integrators`)::

    q_new = (q + dt L_q) / (1 + dt k)

Dividing by ``1 + dt k >= 1`` never reverses the flow and stays finite however large ``k`` gets.

Two optional members: ``adds_water = True`` marks a source of water that acts on a dry, still
bed, where the CFL rate bounds no step (:func:`check_step_cap`), and ``check_run(t_final,
dtype)`` checks what only a run's duration can show (rain's schedule, say) before the run starts
(:func:`check_run`).

Adding an effect means adding a module with its class here and one line in :data:`EFFECTS`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import JaxsphError
from ._base import EffectFields, Term
from .friction import Chezy, DarcyWeisbach, Manning
from .rain import Rain


#: the effects shipped with jaxsph: how to declare each one (``jaxsph list`` shows these)
EFFECTS = {
    "Manning(n)": Manning,
    "Chezy(C)": Chezy,
    "DarcyWeisbach(f)": DarcyWeisbach,
    "Rain(rate, schedule=None)": Rain,
}


def _add(total, extra):
    if extra is None:
        return total
    return extra if total is None else total + extra


def check_effects(effects) -> tuple:
    """Effects must be a tuple of values with ``name``, ``parameters`` and ``term``."""
    if effects is None:
        return ()
    if not isinstance(effects, (tuple, list)):
        raise JaxsphError(f"effects must be a tuple of effect values, got {type(effects).__name__}")
    for e in effects:
        for attr in ("name", "parameters", "term"):
            if not hasattr(e, attr):
                raise JaxsphError(
                    f"{e!r} is not an effect: it needs a name, parameters(x, dtype) and "
                    "term(t, state, fields, params)"
                )
    names = [e.name for e in effects]
    if len(set(names)) != len(names):
        raise JaxsphError(f"effect names must be unique within a scene, got {names}")
    return tuple(effects)


def initial_parameters(effects, x, dtype) -> tuple:
    """One parameter pytree per declared effect, from the values the scene declares."""
    return tuple(jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype), e.parameters(x, dtype))
                 for e in effects)


def total_terms(effects, params, t, state, fields: EffectFields, dh=None, dq=None):
    """Add the declared effects' terms to ``dh`` and ``dq``: returns ``(dh, dq, damping)``, each
    ``None`` where nothing contributes.

    Each effect is traced, its additions included, under its own ``jax.named_scope(effect.name)``.
    """
    damping = None
    for effect, p in zip(effects, params):
        with jax.named_scope(effect.name):
            term = effect.term(t, state, fields, p)
            dh, dq, damping = _add(dh, term.dh), _add(dq, term.dq), _add(damping, term.damping)
    return dh, dq, damping


def net_dq(k, state):
    """``dq/dt`` with the damping term included explicitly, ``dq - d q`` (for residuals)."""
    return k.dq if k.damping is None else k.dq - k.damping * state.q


def check_step_cap(effects, h, dt, max_dt) -> None:
    """Refuse a CFL-stepped run (``dt`` and ``max_dt`` both ``None``) of a completely dry bed
    ``h`` when an effect adds water to it: the CFL rate of a dry, still bed is 0, so the first
    step would cover the whole run and the water would pile up where it falls."""
    if dt is not None or max_dt is not None or np.any(np.asarray(h) > 0):
        return
    sources = [getattr(e, "label", e.name) for e in effects if getattr(e, "adds_water", False)]
    if sources:
        raise JaxsphError(f"the bed is dry and still, so the CFL condition bounds no step while "
                          f"{', '.join(sources)} adds water: give a step cap (Scene.max_dt, max_dt= "
                          "or --max-dt)")


def check_run(effects, t_final, dtype) -> None:
    """Each effect's own check of a run to ``t_final`` (its ``check_run``, where it has one)."""
    for e in effects:
        check = getattr(e, "check_run", None)
        if check is not None:
            check(t_final, dtype)


def describe(effects) -> str:
    """One line for listings, e.g. ``manning(n=0.033), rain``."""
    if not effects:
        return "-"
    return ", ".join(getattr(e, "label", e.name) for e in effects)


__all__ = [
    "EFFECTS", "Chezy", "DarcyWeisbach", "EffectFields", "Manning",
    "Rain", "Term", "check_effects", "check_run", "check_step_cap", "describe", "initial_parameters", "net_dq",
    "total_terms",
]
