"""User-facing entry points: :func:`setup` a problem, :func:`simulate` a scene.

``setup`` turns a scene and discretisation choices into a :class:`Problem`: the static
:class:`~jaxsph.model.Model`, the initial :class:`~jaxsph.model.State` and the differentiable
:class:`~jaxsph.model.Params`. ``simulate`` runs it forward and returns a :class:`Result`.
"""

from __future__ import annotations

import inspect
import math
import os
import time
from dataclasses import dataclass, field
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ._compile import jit
from ._errors import JaxsphError
from .effects import describe, initial_parameters
from .ensembles import _members as _ensemble_members
from .ensembles import ensemble_rollout
from .fluxes import DEFAULT_FLUX
from .integrators import DEFAULT_INTEGRATOR, get_integrator
from .kernels import DEFAULT_KERNEL, get_kernel
from .blocks import check_block
from .model import Model, Params, State, check_order, get_dtype, make_model
from .reconstruction import DEFAULT_LIMITER
from .particles import ParticleSet, check_count, check_seed, jittered, lattice
from .scenes import Scene, call_user_code, get_scene
from .schemes import DEFAULT_SCHEME, get_scheme
from .solver import (DEFAULT_MAX_STEPS, Rollout, as_model_arrays, check_cfl, check_dt, check_max_dt,
                     compiled_rollout, integrate, is_concrete, rollout, warm_up)
from .status import Status
from .weights import CORRECTIONS, FiniteVolumeParticles, KernelGradients, get_weights

DEFAULT_RATIO = 1.3
DEFAULT_CFL = 0.9
DEFAULT_PARTICLES = 200
MAX_FRAMES = 100_000  # saved frames per run (save_every): far more than any plot or gauge needs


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

    @property
    def x(self) -> np.ndarray:
        return self.model.particles.x

    @property
    def w(self) -> np.ndarray:
        """Volumes of the particles under the model's weight family at the problem's kernel
        width (Voronoi lengths for ``sph`` and ``fv``, ``int psi_i`` for ``fvpm``)."""
        return np.asarray(self.model.operator(self.params.kernel_width).volumes, dtype=np.float64)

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
        near ``Fr = 1``, at fronts and at rest; :func:`jaxsph.schemes.hydrodynamic_pairs`)."""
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
        to the scene's."""
        options = dict(options)
        if "cfl" in options:
            check_cfl(options["cfl"])
        if options.get("dt") is not None and is_concrete(options["dt"]):
            check_dt(options["dt"])
        options.setdefault("max_dt", self.scene.max_dt)
        check_max_dt(options["max_dt"])
        return options

    def rollout(self, n_steps: int, state: State | None = None, params: Params | None = None,
                check: bool = True, **options) -> Rollout:
        """Differentiable ``lax.scan`` rollout (see :func:`jaxsph.solver.rollout`).

        Concrete inputs are checked first and run one program compiled per model and options
        (:func:`jaxsph.solver.compiled_rollout`); traced inputs (inside your ``jit``, ``grad``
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
        """Many members in one compiled run (see :func:`jaxsph.ensembles.ensemble_rollout`):
        ``states`` of shape ``(members, N)`` and/or ``params`` stacked over members
        (:func:`jaxsph.ensembles.stack`); the other one is shared. Options as for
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


#: the keyword options of :meth:`Problem.rollout` that :func:`jaxsph.solver.compiled_rollout` takes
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


#: the keyword options of :meth:`Problem.ensemble`: those of :func:`jaxsph.ensembles.ensemble_rollout`
ENSEMBLE_OPTIONS = frozenset(name for name, p in inspect.signature(ensemble_rollout).parameters.items()
                             if p.kind is inspect.Parameter.KEYWORD_ONLY)


def _member(tree, i: int):
    """Member ``i`` of a pytree stacked over ensemble members."""
    return jax.tree_util.tree_map(lambda leaf: leaf[i], tree)


def _call_scene(scene: Scene, callback: str, *args):
    """Call a scene's callback; its own errors become one-line :class:`JaxsphError` messages."""
    return call_user_code(f"scene {scene.name!r}: {callback}()", getattr(scene, callback), *args)


def _scene_arrays(scene: Scene, particles: ParticleSet, dtype):
    """Topography and initial state at the particles, checked for shape and finiteness."""
    n = particles.n
    z = np.asarray(_call_scene(scene, "topography", particles.x), dtype=np.float64)
    if z.shape != (n,):
        raise JaxsphError(f"scene {scene.name!r}: topography(x) returned shape {z.shape} for {n} particles")
    state = _call_scene(scene, "initial", particles.x, z.astype(dtype), np.dtype(dtype).type)
    if not (isinstance(state, (tuple, list)) and len(state) == 2):
        raise JaxsphError(f"scene {scene.name!r}: initial(x, Z, dtype) must return (h, q)")
    h0, q0 = (np.asarray(v) for v in state)
    for name, v in (("h", h0), ("q", q0)):
        if v.shape != (n,):
            raise JaxsphError(f"scene {scene.name!r}: initial(x, Z, dtype) returned {name} of shape "
                              f"{v.shape} for {n} particles")
    return z, h0, q0


def physical_memory() -> int:
    """Bytes of physical memory of this machine (``SC_PAGE_SIZE * SC_PHYS_PAGES``)."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def bytes_per_particle(family, kernel, ratio: float) -> float:
    """An upper estimate of a run's peak memory per interior particle, in bytes (float64).

    Measured as peak RSS on the CPU (dam-stoker, a few Euler steps), with ``K`` stencil rows:

    * kernel gradients (and Voronoi weights, K = 1): about 130 B + 145 B per row (slope between
      N = 1e5 and 1e6: 420 B at ratio 1.3, K = 2; 1.0 kB at ratio 3, K = 6; ssprk3 adds
      120 B); taken as 150 B + 150 B per row;
    * fvpm: its quadrature holds ``pieces x nodes x (2K + 2)`` values per particle for each of
      the ``K`` rows (``pieces = 1 + 2 (1 + knots)`` per particle): 80 kB at ratio 1.3 (K = 5,
      16 nodes; slope between N = 3e4 and 1e5), 285 kB at ratio 2.6 (K = 10, N = 3e4), i.e.
      about ``3.5 x 8 B x pieces x nodes x K (2K + 2)``.

    ``K`` is taken as ``ceil(reach / dx)``, one row more than the lattice needs (a jittered
    set may need it), so the estimate runs up to 40 % high.
    """
    reach = family.reach(kernel, float(ratio))  # in units of dx
    rows = 1 if reach is None else max(1, math.ceil(reach))
    estimate = 150.0 + 150.0 * rows
    if isinstance(family, FiniteVolumeParticles):
        pieces = 1 + 2 * (1 + len(kernel.knots))
        estimate += 28.0 * pieces * family.nodes * rows * (2 * rows + 2)
    return estimate


def _planned_weights(scheme, weights, jitter: float, particles: ParticleSet | None):
    """The weight family :func:`jaxsph.model.default_weights` will pick, known before any
    particle is placed (kernel gradients become fvpm off the lattice)."""
    if weights is not None:
        return get_weights(weights)
    family = get_scheme(scheme).weights
    off_lattice = jitter != 0 if particles is None else particles.spacing is None
    if isinstance(family, KernelGradients) and off_lattice:
        return get_weights("fvpm")
    return family


def check_memory(n: int, family, kernel, ratio: float) -> None:
    """Refuse a particle count whose estimated footprint (:func:`bytes_per_particle`) exceeds
    the machine's physical memory, before anything is allocated."""
    need = n * bytes_per_particle(family, get_kernel(kernel), ratio)
    have = physical_memory()
    if need > have:
        raise JaxsphError(
            f"{n} particles do not fit in memory: a run with {family.name} weights needs about "
            f"{need / 2**30:.3g} GiB ({bytes_per_particle(family, get_kernel(kernel), ratio):.0f} "
            f"B per particle), this machine has {have / 2**30:.3g} GiB")


def make_particles(scene: Scene, n_particles: int, jitter: float = 0.0, seed: int = 0) -> ParticleSet:
    if jitter == 0:
        return lattice(n_particles, scene.domain)
    return jittered(n_particles, scene.domain, jitter=jitter, seed=seed)


def setup(scene="dam-stoker", n_particles: int = DEFAULT_PARTICLES, *, scheme=DEFAULT_SCHEME,
          kernel=DEFAULT_KERNEL, ratio: float = DEFAULT_RATIO, jitter: float = 0.0, seed: int = 0,
          flux=DEFAULT_FLUX, correction="m1", max_ratio: float | None = None, dtype="float64",
          particles: ParticleSet | None = None, weights=None, order=1,
          limiter=DEFAULT_LIMITER, block="auto") -> Problem:
    """Discretise ``scene`` on ``n_particles`` interior particles.

    ``ratio = l / dx`` sets the kernel width ``l`` (``dx = L / N``); the neighbourhood is built
    for ``max_ratio`` (default ``ratio``), the widest kernel the problem will be asked to use.
    ``weights`` picks the pair-weight family ("sph", "fv", "fvpm" or a family value, see
    :mod:`jaxsph.weights`); by default the scheme's own on a lattice and "fvpm" in place of
    kernel gradients on any other particle set. ``order=2`` reconstructs the pair states to the
    pair midpoints with ``limiter`` ("minmod" or "vanalbada"; :mod:`jaxsph.reconstruction`),
    for the schemes that have a second order (wb, hydrostatic, fv, naive). ``block`` ("auto",
    ``None`` or a number of particles) evaluates a first-order scheme block by block over the
    particles, which keeps its intermediate arrays in the caches on large sets (``"auto"``:
    nearly equal blocks of at most 16 384 from 250 000 interior particles on; :mod:`jaxsph.blocks`).
    """
    scene = get_scene(scene)
    scheme_value = get_scheme(scheme)
    reconstruction = check_order(scheme_value, order, limiter)
    get_kernel(kernel)
    dtype = get_dtype(dtype)
    if correction not in CORRECTIONS:
        raise JaxsphError(f"unknown correction {correction!r}; choose one of: {', '.join(CORRECTIONS)}")
    if weights is not None:
        get_weights(weights)
    ratio = float(ratio)
    if not (math.isfinite(ratio) and ratio > 0):
        raise JaxsphError(f"kernel ratio l/dx must be positive, got {ratio}")
    max_ratio = ratio if max_ratio is None else float(max_ratio)
    if max_ratio < ratio:
        raise JaxsphError(f"max_ratio ({max_ratio}) must be at least ratio ({ratio})")
    seed = check_seed(seed)
    if particles is None:
        n_particles = check_count(n_particles)
    else:
        if not isinstance(particles, ParticleSet):
            raise JaxsphError(f"particles must be a jaxsph ParticleSet, got {type(particles).__name__}")
        if tuple(particles.domain) != tuple(float(v) for v in scene.domain):
            raise JaxsphError(f"the particles cover {particles.domain}, not the scene's domain "
                              f"{tuple(float(v) for v in scene.domain)}")
        n_particles = particles.n
    check_block(block, n_particles, reconstruction.order, scheme_value, flux=flux)
    check_memory(n_particles, _planned_weights(scheme, weights, jitter, particles), kernel, max_ratio)
    if particles is None:
        particles = make_particles(scene, n_particles, jitter, seed)
    dx = particles.mean_spacing
    model = make_model(particles, scheme, scene.left, scene.right, kernel=kernel,
                       max_width=max_ratio * dx, flux=flux, weights=weights, correction=correction,
                       topography_fn=lambda x: _call_scene(scene, "topography", x), g=scene.g, dtype=dtype,
                       effects=scene.effects, order=order, limiter=limiter, block=block)
    z, h0, q0 = _scene_arrays(scene, particles, dtype)
    state0 = State(jnp.asarray(h0, dtype), jnp.asarray(q0, dtype))
    params = Params(topography=jnp.asarray(z, dtype), kernel_width=jnp.asarray(ratio * dx, dtype),
                    effects=initial_parameters(model.effects, particles.x, dtype))
    check_params(params, particles.n, model.scheme.datum_free)
    model.check_width(params.kernel_width)
    return Problem(scene, model, state0, params, ratio)


@dataclass
class Result:
    """Outcome of :func:`simulate`. Arrays are NumPy, over the interior particles (sorted)."""

    scene: str
    scheme: str
    integrator: str
    kernel: str
    weights: str
    ratio: float
    jitter: float
    x: np.ndarray
    w: np.ndarray
    h: np.ndarray
    q: np.ndarray
    Z: np.ndarray
    t: float
    steps: int
    residual: float
    converged: bool | None
    wall_time: float
    compile_time: float
    times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    history_h: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    history_q: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    scene_def: Scene | None = field(default=None, repr=False)
    share: np.ndarray | None = None  # hydrodynamic share per particle at the end (Problem.share)
    order: int = 1  # spatial order (2: limited reconstruction, see jaxsph.reconstruction)
    limiter: str | None = None  # the reconstruction's limiter (order 2)
    status: Status | None = None  # the run's status (only non-fatal flags: a failed run raises)
    rejected: int = 0  # CFL steps retried because a later stage broke the CFL condition

    @property
    def n(self) -> int:
        return int(self.x.size)

    @property
    def H(self) -> np.ndarray:
        return self.h + self.Z

    @property
    def u(self) -> np.ndarray:
        return np.where(self.h > 0, self.q / np.where(self.h > 0, self.h, 1.0), 0.0)

    @property
    def scene_spec(self) -> Scene:
        """The scene definition: the one the run used, else the registered one of that name."""
        return self.scene_def if self.scene_def is not None else get_scene(self.scene)

    def exact(self, t: float | None = None):
        """Exact ``(h, q)`` at the particles (``None`` if the scene has none)."""
        sc = self.scene_spec
        if sc.exact is None:
            return None
        return sc.exact(self.x, self.Z, self.t if t is None else t)

    def l1_error(self) -> float:
        """``(1/L) sum_i w_i |h_i - h_exact(x_i)|``."""
        ref = self.exact()
        if ref is None:
            raise JaxsphError(f"scene {self.scene!r} has no exact solution")
        return float(np.sum(self.w * np.abs(self.h - ref[0])) / np.sum(self.w))

    def gauges(self):
        """``(positions, times, h, q)`` at the scene's gauges, from the saved frames (run with
        ``save_every``); ``h`` and ``q`` have shape ``(len(times), len(positions))`` and are
        linear interpolations between the particles."""
        positions = np.asarray(self.scene_spec.gauges, dtype=np.float64)
        if positions.size == 0:
            raise JaxsphError(f"scene {self.scene!r} declares no gauges")
        if self.times.size == 0:
            raise JaxsphError("gauge series need saved frames: run with save_every")
        h = np.stack([np.interp(positions, self.x, frame) for frame in self.history_h])
        q = np.stack([np.interp(positions, self.x, frame) for frame in self.history_q])
        return positions, self.times, h, q

    def save_npz(self, path) -> None:
        np.savez(
            path, x=self.x, w=self.w, h=self.h, q=self.q, Z=self.Z, t=np.float64(self.t),
            steps=np.int64(self.steps), residual=np.float64(self.residual),
            times=self.times, history_h=self.history_h, history_q=self.history_q,
            scene=self.scene, scheme=self.scheme, integrator=self.integrator, kernel=self.kernel,
            weights=self.weights, order=np.int64(self.order), limiter=str(self.limiter),
            ratio=np.float64(self.ratio), jitter=np.float64(self.jitter),
            effects=describe(self.scene_spec.effects),
        )


def check_steady_tol(steady_tol) -> None:
    """``None`` (no steady-state stop) or a positive, finite residual tolerance: ``inf`` would
    call the initial state steady, ``0`` or less can never be reached."""
    if steady_tol is None:
        return
    value = _as_float("steady_tol", steady_tol)
    if not (math.isfinite(value) and value > 0):
        raise JaxsphError(f"steady_tol must be positive and finite, got {steady_tol!r}")


def check_save_every(save_every, t_final, n: int) -> None:
    """``None`` (no frames) or a positive, finite interval giving at most :data:`MAX_FRAMES`
    frames (``floor(t_final / save_every) + 1``) that fit in memory (``2 n`` float64 values
    per frame, kept twice: the frames and the stacked history)."""
    if save_every is None:
        return
    value = _as_float("save_every", save_every)
    if not (math.isfinite(value) and value > 0):
        raise JaxsphError(f"save_every must be positive and finite (seconds), got {save_every!r}")
    t_final = float(t_final)
    if not (math.isfinite(t_final) and t_final > 0):
        return  # the solver refuses such a final time
    count = t_final / value  # inf for a subnormal interval
    frames = math.floor(count) + 1 if math.isfinite(count) else math.inf
    frame_bytes = 2 * 2 * 8 * n
    if frames > MAX_FRAMES:
        raise JaxsphError(f"save_every = {save_every!r} asks for {frames:.3g} frames up to t = "
                          f"{t_final:g}, more than {MAX_FRAMES}: use save_every >= "
                          f"{t_final / (MAX_FRAMES - 1):.3g}")
    if frames * frame_bytes > physical_memory():
        raise JaxsphError(f"save_every = {save_every!r}: {frames} frames of {n} particles need "
                          f"{frames * frame_bytes / 2**30:.3g} GiB, this machine has "
                          f"{physical_memory() / 2**30:.3g} GiB")


def _as_float(name: str, value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise JaxsphError(f"{name} must be a number, got {value!r}") from None


def run(problem: Problem, *, integrator=DEFAULT_INTEGRATOR, t_final=None, cfl=DEFAULT_CFL,
        dt=None, steady_tol=None, save_every=None, progress=False, chunk_steps=2000,
        max_dt=None, max_steps=DEFAULT_MAX_STEPS) -> Result:
    """Run a :class:`Problem` forward (see :func:`simulate`); ``max_dt`` defaults to the scene's."""
    scene = problem.scene
    get_integrator(integrator)
    check_cfl(cfl)
    if t_final is None:
        t_final = scene.t_final
        if scene.kind == "steady" and steady_tol is None:
            steady_tol = scene.steady_tol
    if max_dt is None:
        max_dt = scene.max_dt
    check_steady_tol(steady_tol)
    check_save_every(save_every, t_final, problem.model.n)
    check_state(problem.state0, problem.model.n, problem.model.dtype)
    compile_start = time.perf_counter()
    warm_up(problem.model, problem.state0, problem.params, integrator=integrator, dt=dt)
    compile_time = time.perf_counter() - compile_start
    out = integrate(problem.model, problem.state0, problem.params, float(t_final),
                    integrator=integrator, cfl=cfl, dt=dt, steady_tol=steady_tol,
                    save_every=save_every, chunk_steps=chunk_steps, progress=progress,
                    label=scene.name, max_dt=max_dt, max_steps=max_steps)
    model = problem.model
    hist_h = np.stack([f.h for f in out.frames]) if save_every else np.zeros((0, model.n))
    hist_q = np.stack([f.q for f in out.frames]) if save_every else np.zeros((0, model.n))
    return Result(
        scene=scene.name, scheme=model.scheme.name,
        integrator=get_integrator(integrator).name,
        kernel=model.kernel.name, weights=model.weights.name, ratio=problem.ratio,
        order=model.order, limiter=getattr(model.reconstruction.limiter, "name", None),
        jitter=model.particles.jitter, x=np.asarray(model.particles.x), w=problem.w,
        h=np.asarray(out.state.h, dtype=np.float64), q=np.asarray(out.state.q, dtype=np.float64),
        Z=np.asarray(problem.params.topography, dtype=np.float64), t=out.t, steps=out.steps,
        residual=out.residual, converged=out.converged, wall_time=out.wall_time,
        compile_time=compile_time, times=out.times if save_every else np.zeros(0),
        history_h=hist_h, history_q=hist_q, scene_def=scene,
        share=None if model.scheme.share is None else problem.share(out.state),
        status=Status(*(np.asarray(v) for v in out.status)), rejected=out.rejected,
    )


def simulate(scene="dam-stoker", n_particles: int = DEFAULT_PARTICLES, *, scheme=DEFAULT_SCHEME,
             integrator=DEFAULT_INTEGRATOR, kernel=DEFAULT_KERNEL, ratio: float = DEFAULT_RATIO,
             jitter: float = 0.0, seed: int = 0, t_final: float | None = None,
             cfl: float = DEFAULT_CFL, dt: float | None = None, flux=DEFAULT_FLUX, correction="m1",
             steady_tol: float | None = None, save_every: float | None = None,
             progress: bool = False, dtype="float64", max_dt: float | None = None,
             weights=None, max_steps: int = DEFAULT_MAX_STEPS, order=1,
             limiter=DEFAULT_LIMITER, block="auto") -> Result:
    """Simulate a named scene and return a :class:`Result`.

    Steady scenes run until the residual (see :mod:`jaxsph.solver`) falls below the scene's
    tolerance (``steady_tol`` overrides it) or until their maximum time; giving ``t_final``
    runs to exactly that time instead. Other scenes stop at their reference time unless
    ``t_final`` is given. ``save_every`` (seconds) keeps frames in ``history_h/q``.
    ``max_dt`` caps the CFL step (default: the scene's ``max_dt``, if any). ``weights`` picks
    the pair-weight family (see :func:`setup`). A run that would take more than ``max_steps``
    steps is refused (see :func:`jaxsph.solver.integrate`); ``Result.status`` holds what the
    run's status found (:mod:`jaxsph.status`). ``block``: see :func:`setup`.
    """
    problem = setup(scene, n_particles, scheme=scheme, kernel=kernel, ratio=ratio, jitter=jitter,
                    seed=seed, flux=flux, correction=correction, dtype=dtype, weights=weights,
                    order=order, limiter=limiter, block=block)
    return run(problem, integrator=integrator, t_final=t_final, cfl=cfl, dt=dt,
               steady_tol=steady_tol, save_every=save_every, progress=progress, max_dt=max_dt,
               max_steps=max_steps)


__all__ = ["Problem", "Result", "setup", "simulate", "run", "check_state", "check_params"]
