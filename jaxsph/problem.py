"""A discretised scene as a value: :class:`Problem`, and the checks of its inputs.

A :class:`Problem` holds the static :class:`~jaxsph.model.Model`, the initial
:class:`~jaxsph.model.State` and the differentiable :class:`~jaxsph.model.Params`
(:func:`jaxsph.setup` builds one). Its methods evaluate the tendency, run differentiable rollouts
and ensembles; on concrete inputs they check them on the host first and run programs compiled once
per model and options.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ._compat import trace_state_clean
from ._compile import jit
from ._errors import JaxsphError
from .effects import check_step_cap
from .model import Model, Params, State
from .scenes import Scene
from .stepping import (Rollout, as_model_arrays, check_cfl, check_dt, check_max_dt, compiled_rollout,
                       is_concrete, rollout)
from .stepping.ensembles import _members as _ensemble_members
from .stepping.integrators import resolve_integrator
from .stepping.ensembles import ensemble_rollout


def check_state_layout(state, n: int, dtype) -> None:
    """Refuse a state that is not ``(h, q)`` with shape ``(n,)`` each, in the model's floating
    dtype (shapes and dtypes are static, so this works on traced states too)."""
    if not (isinstance(state, (tuple, list)) and len(state) == 2):
        raise JaxsphError(f"the state must be a pair (h, q), got {type(state).__name__}")
    expected = np.dtype(dtype)
    for name, value in zip(("h", "q"), state):
        shape, given = tuple(jnp.shape(value)), jnp.result_type(value)
        if shape != (n,):
            raise JaxsphError(f"state {name} must have shape ({n},), one value per interior "
                              f"particle, got shape {shape}")
        if given != expected:
            raise JaxsphError(f"state {name} must have the model's dtype {expected.name}, got "
                              f"{np.dtype(given).name}")


def check_state(state: State, n: int | None = None, dtype=None) -> None:
    """Refuse NaN/infinite values and negative depths (host check on concrete arrays); with
    ``n`` and ``dtype``, also a state of another shape or dtype (:func:`check_state_layout`)."""
    if n is not None:
        check_state_layout(state, n, jnp.float64 if dtype is None else dtype)
    h, q = (np.asarray(v) for v in state)
    if not (np.all(np.isfinite(h)) and np.all(np.isfinite(q))):
        raise JaxsphError("the state contains NaN or infinite values")
    if np.any(h < 0):
        i = int(np.argmin(h))
        raise JaxsphError(f"negative depth in the state: h[{i}] = {h[i]:.3e}")


def check_params(params: Params, n: int, datum_free: bool = False) -> None:
    """Refuse malformed or non-finite parameters; a negative topography too unless the scheme is
    datum-free (``Scheme.datum_free``: it uses differences of ``Z`` only)."""
    z = np.asarray(params.topography)
    if z.shape != (n,):
        raise JaxsphError(f"topography must have one value per particle ({n}), got shape {z.shape}")
    if not np.all(np.isfinite(z)):
        raise JaxsphError("topography contains NaN or infinite values")
    if not datum_free and np.any(z < 0):
        raise JaxsphError(
            f"topography must be non-negative (min Z = {z.min():.3e}) for this scheme: it needs "
            "H = h + Z > 0 where wet, so shift the datum so that min Z >= 0"
        )
    if params.ghost_topography is not None:
        ghosts = params.ghost_topography
        if len(ghosts) != 2:
            raise JaxsphError("ghost_topography must be a (left, right) pair of arrays")
        for side, values in zip(("left", "right"), ghosts):
            if not is_concrete(values):
                continue
            values = np.asarray(values)
            if not np.all(np.isfinite(values)):
                raise JaxsphError(f"ghost_topography ({side}) contains NaN or infinite values")
            if not datum_free and np.any(values < 0):
                raise JaxsphError(f"ghost_topography ({side}) must be non-negative for this scheme")
    width = float(np.asarray(params.kernel_width))
    if not (math.isfinite(width) and width > 0):
        raise JaxsphError(f"kernel width must be positive and finite, got {width}")
    for leaf in jax.tree_util.tree_leaves(params.effects):
        if not is_concrete(leaf):
            continue
        values = np.asarray(leaf)
        if not np.all(np.isfinite(values)):
            raise JaxsphError("an effect parameter (params.effects) contains NaN or infinite values")
        if np.any(values < 0):
            raise JaxsphError(f"effect parameters (friction coefficients, rain rates) must be "
                              f"non-negative, got {values.min():.3e}")


@dataclass(frozen=True, eq=False)
class Problem:
    """A scene discretised: static model, initial state, differentiable parameters."""

    scene: Scene
    model: Model
    state0: State
    params: Params
    ratio: float

    def __post_init__(self):
        # the volumes at the problem's own kernel width, computed once on the host, so that
        # ``w`` is a constant (not a traced value) inside a user's jit, grad, vmap or scan
        object.__setattr__(self, "_volumes", None)
        if trace_state_clean() and is_concrete(self.params.kernel_width):
            self._host_volumes()

    def _host_volumes(self) -> np.ndarray:
        """The volumes at ``params.kernel_width`` as a read-only NumPy array, computed on the
        first call outside every trace (the compiled ``Model.operator`` program) and kept."""
        if self._volumes is None:
            if not (trace_state_clean() and is_concrete(self.params.kernel_width)):
                raise JaxsphError("Problem.w is computed outside jit/grad/vmap from a concrete "
                                  "kernel width; inside a trace use Problem.volumes(kernel_width)")
            volumes = np.array(self.model.operator(self.params.kernel_width).volumes, dtype=np.float64)
            volumes.setflags(write=False)
            object.__setattr__(self, "_volumes", volumes)
        return self._volumes

    @property
    def x(self) -> np.ndarray:
        """Positions of the interior particles (a NumPy array, constant under every transformation)."""
        return self.model.particles.x

    @property
    def w(self) -> np.ndarray:
        """Volumes of the particles under the model's weight family at the problem's kernel
        width ``params.kernel_width`` (Voronoi lengths for ``sph`` and ``fv``, ``int psi_i`` for
        ``fvpm``): a read-only NumPy array computed once when the problem is built, so a loss may
        use it inside ``jit``, ``grad``, ``vmap`` and ``lax.scan``. The volumes at another, possibly
        traced, width are :meth:`volumes`."""
        return self._host_volumes()

    def volumes(self, kernel_width=None):
        """The volumes at ``kernel_width`` (default: the problem's) as a JAX array: traceable and
        differentiable in the width (``fvpm``'s ``int psi_i`` depend on it; ``sph`` and ``fv``
        volumes do not)."""
        width = self.params.kernel_width if kernel_width is None else kernel_width
        return self.model.operator(width).volumes  # checks a concrete width; traces inline in a trace

    @property
    def dx(self) -> float:
        """Mean spacing ``L / N`` (the ``dx`` in ``kernel_width = ratio * dx``)."""
        return self.model.particles.mean_spacing

    def tendency(self, state: State | None = None, params: Params | None = None, t=0.0):
        """``dh/dt``, ``dq/dt``, CFL rate (and friction damping rate, if declared) at a state
        (default: the initial one) and time ``t``."""
        state = self.state0 if state is None else state
        params = self.params if params is None else params
        if all(is_concrete(v) for v in jax.tree_util.tree_leaves((state, params, t))):
            self.model.check_width(params.kernel_width)
            state, params = as_model_arrays(self.model, (state, params))
            return _compiled_tendency(self.model, state, params, jnp.asarray(t, self.model.dtype))
        return self.model.tendency(state, self.model.freeze(params), t)

    def share(self, state: State | None = None, params: Params | None = None) -> np.ndarray:
        """Per particle, the share of its pairs that use the scheme's own reconstruction rather
        than the hydrostatic fallback (scheme ``hydrodynamic``: 1 where fully well balanced, 0
        near ``Fr = 1``, at fronts and at rest;
        :func:`jaxsph.schemes.hydrodynamic.hydrodynamic_pairs`)."""
        share = self.model.scheme.share
        if share is None:
            raise JaxsphError(f"scheme {self.model.scheme.name!r} has no reconstruction share "
                              "(only hydrodynamic blends two reconstructions)")
        state = self.state0 if state is None else state
        params = self.params if params is None else params
        self.model.check_width(params.kernel_width)
        state, params = as_model_arrays(self.model, (state, params))
        return np.asarray(_compiled_share(self.model, state, params), dtype=np.float64)

    def _check_inputs(self, state: State, params: Params) -> None:
        """Refuse, on the host, a bad concrete state (NaN, negative depth; its layout is checked
        before) or bad parameters (shape, NaN, datum, kernel width)."""
        check_state(state)
        check_params(params, self.model.n, self.model.scheme.datum_free)
        self.model.check_width(params.kernel_width)

    def _checked_step_options(self, options: dict) -> dict:
        """``cfl``, ``dt`` and ``max_dt`` of a rollout checked on the host; ``max_dt`` defaults
        to the scene's, ``integrator`` to the model order's
        (:func:`jaxsph.stepping.integrators.resolve_integrator`)."""
        options = dict(options)
        options["integrator"] = resolve_integrator(options.get("integrator"), self.model.order)
        if "cfl" in options:
            check_cfl(options["cfl"])
        if options.get("dt") is not None and is_concrete(options["dt"]):
            check_dt(options["dt"])
        options.setdefault("max_dt", self.scene.max_dt)
        check_max_dt(options["max_dt"])
        if is_concrete(self.state0.h):
            check_step_cap(self.model.effects, self.state0.h, options.get("dt"), options["max_dt"])
        return options

    def rollout(self, n_steps: int, state: State | None = None, params: Params | None = None,
                check: bool = True, **options) -> Rollout:
        """Differentiable ``lax.scan`` rollout (see :func:`jaxsph.stepping.rollout.rollout`).

        Concrete inputs are checked first and run one program compiled per model and options
        (:func:`jaxsph.stepping.rollout.compiled_rollout`); traced inputs (inside your ``jit``, ``grad``
        or ``vmap``) trace the rollout inline. ``Rollout.status`` records what went wrong inside
        the scan, and with ``check=True`` (default) a fatal status raises a
        :class:`JaxsphError` when the result is concrete (not under ``jit``/``grad``, where
        the caller reads ``status`` instead).
        """
        state = self.state0 if state is None else state
        params = self.params if params is None else params
        check_state_layout(state, self.model.n, self.model.dtype)
        concrete = all(is_concrete(v) for v in jax.tree_util.tree_leaves((state, params)))
        if concrete:
            self._check_inputs(state, params)
        options = self._checked_step_options(options)
        concrete &= all(is_concrete(v) for v in jax.tree_util.tree_leaves(options))
        if concrete and set(options) <= COMPILED_ROLLOUT_OPTIONS:
            out = compiled_rollout(self.model, state, params, n_steps, **options)
        else:
            out = rollout(self.model, state, params, n_steps, **options)
        if check and is_concrete(out.status.flags):
            out.status.raise_if_failed("the rollout")
        return out

    def ensemble(self, n_steps: int, states: State | None = None, params: Params | None = None,
                 check: bool = True, **options) -> Rollout:
        """Many members in one compiled run (see
        :func:`jaxsph.stepping.ensembles.ensemble_rollout`): ``states`` of shape ``(members, N)``
        and/or ``params`` stacked over members (:func:`jaxsph.stepping.ensembles.stack`); the
        other one is shared. Options as for
        :meth:`rollout` plus ``devices``; ``dt=None`` takes one shared CFL step per step.
        Every member's inputs are checked first, and with ``check=True`` a member whose
        status is fatal raises, naming the member."""
        states = self.state0 if states is None else states
        params = self.params if params is None else params
        unknown = sorted(set(options) - ENSEMBLE_OPTIONS)
        if unknown:
            raise JaxsphError(f"ensembles take the options {', '.join(sorted(ENSEMBLE_OPTIONS))}, "
                              f"not {', '.join(unknown)}")
        members, state_axis, param_axis, states = _ensemble_members(self.model, states, params)
        if all(is_concrete(v) for v in jax.tree_util.tree_leaves((states, params))):
            # copied to the host once: slicing device arrays member by member (split over
            # devices, perhaps) cost more than a short ensemble's run
            host_states, host_params = jax.device_get((states, params))
            for i in range(members):
                try:
                    self._check_inputs(host_states if state_axis is None else _member(host_states, i),
                                       host_params if param_axis is None else _member(host_params, i))
                except JaxsphError as error:
                    raise JaxsphError(f"ensemble member {i}: {error}") from None
        options = self._checked_step_options(options)
        out = ensemble_rollout(self.model, states, params, n_steps, **options)
        if check and is_concrete(out.status.flags):
            status = jax.device_get(out.status)
            for i in range(members):
                _member(status, i).raise_if_failed(f"ensemble member {i}")
        return out


#: the keyword options of :meth:`Problem.rollout` that
#: :func:`jaxsph.stepping.rollout.compiled_rollout` takes
COMPILED_ROLLOUT_OPTIONS = frozenset(name for name, p in inspect.signature(compiled_rollout).parameters.items()
                                     if p.kind is inspect.Parameter.KEYWORD_ONLY)


@partial(jit, static_argnames=("model",))
def _compiled_tendency(model: Model, state: State, params: Params, t):
    """:meth:`Problem.tendency` on concrete inputs, compiled once per model (outside ``jit`` the
    scheme's ``lax.cond`` branches would be traced and compiled again at every call)."""
    return model.tendency(state, model.freeze(params), t)


@partial(jit, static_argnames=("model",))
def _compiled_share(model: Model, state: State, params: Params):
    """:meth:`Problem.share` as one program per model."""
    frozen = model.freeze(params)
    return model.scheme.share(model.fields(state, frozen), frozen.operator, model.g)


#: the keyword options of :meth:`Problem.ensemble`: those of
#: :func:`jaxsph.stepping.ensembles.ensemble_rollout`
ENSEMBLE_OPTIONS = frozenset(name for name, p in inspect.signature(ensemble_rollout).parameters.items()
                             if p.kind is inspect.Parameter.KEYWORD_ONLY)


def _member(tree, i: int):
    """Member ``i`` of a pytree stacked over ensemble members."""
    return jax.tree_util.tree_map(lambda leaf: leaf[i], tree)
