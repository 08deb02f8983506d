"""The semi-discrete model: state, differentiable parameters, static configuration.

* :class:`State` ``(h, q)`` at the interior particles: what time stepping advances.
* :class:`Params` ``(topography, kernel_width, effects)``: what gradients are taken with respect
  to; ``effects`` holds one parameter pytree per declared effect (e.g. a Manning ``n``).
* :class:`Model`: everything static (particles, neighbourhood, scheme, flux, kernel, boundary
  conditions, declared effects, gravity, dtype). It is never traced; functions close over it.

``Model.tendency(state, frozen, t)`` evaluates ``dU/dt`` at time ``t``: the scheme's pair sums
plus the terms of exactly the declared effects (:mod:`jaxsph.effects`). :class:`Frozen` holds
what depends on the parameters only (pair weights, extended topography, effect parameters),
computed once per rollout by ``Model.freeze(params)``.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, fields as dataclass_fields
from functools import cached_property, partial
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import status
from ._errors import JaxsphError
from .blocks import Blocks, check_block
from .boundaries import check_pair
from .effects import EffectFields, check_effects, initial_parameters, total_terms
from .fluxes import DEFAULT_FLUX, get_flux
from .kernels import Kernel, get_kernel
from .neighbours import Neighbourhood, build, check_capacity, take
from .operators import PairOperator
from .particles import ParticleSet
from .reconstruction import FirstOrder, geometry, get_limiter, get_reconstruction
from .schemes import SCHEMES, Fields, Scheme, Tendency, fields, get_scheme
from .weights import KernelGradients, get_weights


class State(NamedTuple):
    """Depth ``h`` and discharge ``q = h u`` at the interior particles."""

    h: jnp.ndarray
    q: jnp.ndarray


class Params(NamedTuple):
    """Differentiable parameters: topography at the interior particles, kernel width ``l``, and
    one parameter pytree per declared effect (``effects[i]`` belongs to ``scene.effects[i]``,
    e.g. the Manning ``n`` as a 0-d array).

    Build it by keyword; ``Params(topography, kernel_width)`` (no effect parameters) means "the
    coefficients the scene declares".

    ``ghost_topography``: ``None`` (the scene's bed at the ghost positions of open boundaries;
    walls and periodic ghosts copy their source particle), or ``(left, right)`` arrays of ``K``
    values each that replace the scene's: a fitted or batched bed then extends beyond the domain
    as the candidate says (:meth:`Model.ghost_positions` gives where to evaluate it).
    """

    topography: jnp.ndarray
    kernel_width: jnp.ndarray
    effects: tuple = ()
    ghost_topography: tuple | None = None


class Frozen(NamedTuple):
    """Parameter-dependent, time-independent data of one rollout."""

    operator: PairOperator
    topography: jnp.ndarray  # extended (ghosts + interior)
    effects: tuple = ()  # one parameter pytree per declared effect


DTYPES = {"float64": jnp.float64, "float32": jnp.float32}


def enable_x64() -> None:
    """Switch JAX to 64-bit floats (``jax_enable_x64``), which float64 problems need.

    A global JAX setting: importing jaxsph leaves it alone, so a program calls this (or
    ``jax.config.update("jax_enable_x64", True)``) once, before building problems.
    """
    jax.config.update("jax_enable_x64", True)


def check_x64(dtype) -> None:
    """Refuse float64 while JAX's x64 switch is off: JAX would silently compute in float32."""
    if dtype == jnp.float64 and not jax.config.read("jax_enable_x64"):
        raise JaxsphError('float64 needs JAX\'s 64-bit mode, which is off: call jaxsph.enable_x64() '
                          '(or jax.config.update("jax_enable_x64", True)) first, or pass dtype="float32"')


def get_dtype(name):
    """The JAX dtype named ``name`` ("float64" or "float32", or the dtype itself); float64 only
    while x64 is on (:func:`check_x64`)."""
    if name in DTYPES.values():
        dtype = name
    else:
        try:
            dtype = DTYPES[str(name)]
        except KeyError:
            raise JaxsphError(f"unknown dtype {name!r}; choose float64 or float32") from None
    check_x64(dtype)
    return dtype


@dataclass(frozen=True, eq=False)
class Model:
    """Static configuration of a discretisation (see the module docstring)."""

    particles: ParticleSet
    neighbourhood: Neighbourhood
    scheme: Scheme
    flux: Callable
    kernel: Kernel
    weights: object  # a weight family (jaxsph.weights)
    left: object
    right: object
    ghost_topography: tuple  # scene Z at (left, right) ghost positions
    g: float = 9.81
    dtype: object = jnp.float64
    effects: tuple = ()
    reconstruction: object = FirstOrder()  # jaxsph.reconstruction: FirstOrder() or Muscl(limiter)
    blocks: Blocks | None = None  # jaxsph.blocks: first-order pair sums block by block

    def __post_init__(self):
        """Blocks given directly (``dataclasses.replace(model, blocks=Blocks(B))``) are checked
        as ``make_model(block=B)`` checks them: first order, a scheme that allows blocks, at most
        ``N`` particles per block."""
        if self.blocks is None:
            return
        if not isinstance(self.blocks, Blocks):
            raise JaxsphError(f"Model.blocks must be a jaxsph.blocks.Blocks or None, got {self.blocks!r}")
        try:
            check_block(self.blocks, self.particles.n, self.reconstruction.order, self.scheme, flux=self.flux)
        except JaxsphError as error:
            raise JaxsphError(f"Model.blocks: {error} (on a Model: blocks=None)") from None

    # -- identity by value: equal configurations share one compiled driver ----------------
    @cached_property
    def _key(self) -> tuple:
        """What the model is made of, as a hashable value: a digest of the host arrays
        (particles, neighbourhood, ghost topography) and the configuration objects themselves
        (frozen dataclasses compare by value; anything unhashable is taken by identity)."""
        digest = hashlib.sha256()
        for part in (self.particles, self.neighbourhood):
            for field in dataclass_fields(part):
                _digest_value(digest, getattr(part, field.name))
        for z in self.ghost_topography:
            _digest_value(digest, z)
        config = (self.scheme, self.flux, self.kernel, self.weights, self.left, self.right,
                  self.g, np.dtype(self.dtype).name, self.effects, self.reconstruction, self.blocks)
        return (digest.hexdigest(),) + tuple(_hashable(c) for c in config)

    def __hash__(self) -> int:
        return hash(self._key)

    def __eq__(self, other) -> bool:
        """Models are equal when built from equal particles, neighbourhoods and
        configuration, so a second ``setup`` of the same problem reuses the jitted drivers
        (JAX keys them on static arguments by ``==`` and ``hash``)."""
        return self is other or (isinstance(other, Model) and self._key == other._key)

    @property
    def n(self) -> int:
        return self.particles.n

    @property
    def order(self) -> int:
        return self.reconstruction.order

    # -- parameter-dependent, time-independent -------------------------------------------
    def check_width(self, width) -> None:
        """Refuse, on the host, a kernel width whose pairs reach past the neighbourhood or whose
        pair weights do not bridge the gap between neighbouring particles. A traced width
        (inside ``jit``/``grad``) is checked by :meth:`width_flags` in the run's status."""
        try:
            value = float(width)
        except (TypeError, jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError):
            return
        reach = self.weights.reach(self.kernel, value)
        if reach is not None:
            check_capacity(self.neighbourhood, float(reach))
        gap, after = self.largest_gap()
        bridge = self.weights.bridge(self.kernel, value)
        if bridge is not None and not gap < float(bridge):
            dx = self.particles.mean_spacing
            needed = value * gap / float(bridge) / dx
            raise JaxsphError(
                f"the kernel does not reach the neighbouring particles: {self.weights.name} weights of "
                f"the {self.kernel.name} kernel with width l = {value:.4g} (l/dx = {value / dx:.4g}, "
                f"dx = {dx:.4g}) bridge gaps shorter than {float(bridge):.4g}, but the gap after "
                f"x = {after:.6g} is {gap:.4g}; use a kernel ratio l/dx above {needed:.4g}")

    def largest_gap(self) -> tuple[float, float]:
        """The largest distance between neighbouring particles, ghosts included, and the
        position of the particle before it."""
        x = np.asarray(self.neighbourhood.x, dtype=np.float64)
        gaps = np.diff(x)
        i = int(np.argmax(gaps))
        return float(gaps[i]), float(x[i])

    def width_flags(self, width) -> jnp.ndarray:
        """Status flags of a (possibly traced) kernel width: ``KERNEL_OVER_CAPACITY`` past the
        neighbourhood's capacity (or not positive and finite), ``KERNEL_TOO_NARROW`` when the
        pair weights do not bridge the largest gap (see :meth:`check_width`)."""
        width = jnp.asarray(width, self.dtype)
        flags = status.flag(~(jnp.isfinite(width) & (width > 0)), status.KERNEL_OVER_CAPACITY)
        reach = self.weights.reach(self.kernel, width)
        cap = self.neighbourhood.radius
        if reach is not None and not np.isnan(cap):
            flags |= status.flag(reach > cap * (1 + 1e-6), status.KERNEL_OVER_CAPACITY)
        bridge = self.weights.bridge(self.kernel, width)
        if bridge is not None:
            flags |= status.flag(~(self.largest_gap()[0] < bridge), status.KERNEL_TOO_NARROW)
        return flags

    def operator(self, width) -> PairOperator:
        """Pair weights and volumes of the model's weight family at kernel width ``width``."""
        self.check_width(width)
        return _operator(self, width)

    def ghost_positions(self) -> tuple:
        """``(left, right)``: the positions of the ghost particles (NumPy arrays of ``K`` values)."""
        return self.neighbourhood.left_ghost_x, self.neighbourhood.right_ghost_x

    def extended_topography(self, topography, ghosts=None):
        """``Z`` over the extended set: the interior values, and at the ghosts a copy of the
        source particle (walls, periodic) or the scene's bed (open boundaries; ``ghosts``, a
        ``(left, right)`` pair, replaces the scene's values)."""
        nb = self.neighbourhood
        z_left, z_right = self.ghost_topography if ghosts is None else ghosts
        if ghosts is not None and any(jnp.shape(v) != (nb.offsets,) for v in ghosts):
            raise JaxsphError(f"ghost_topography needs {nb.offsets} values on each side, got shapes "
                              f"{[jnp.shape(v) for v in ghosts]}")
        left = z_left if self.left.uses_scene_topography else take(topography, nb.left_source)
        right = z_right if self.right.uses_scene_topography else take(topography, nb.right_source)
        return jnp.concatenate([jnp.asarray(left, self.dtype), topography, jnp.asarray(right, self.dtype)])

    def effect_parameters(self, params: Params) -> tuple:
        """``params.effects``, or the declared coefficients when it is empty."""
        given = tuple(params.effects)
        declared = initial_parameters(self.effects, self.particles.x, self.dtype)
        if not given:
            return declared
        if len(given) != len(self.effects):
            raise JaxsphError(
                f"params.effects has {len(given)} entries but the model declares "
                f"{len(self.effects)} effect(s) ({', '.join(e.name for e in self.effects) or 'none'})"
            )
        cast = []
        for effect, value, expected in zip(self.effects, given, declared):
            if jax.tree_util.tree_structure(value) != jax.tree_util.tree_structure(expected):
                raise JaxsphError(f"params.effects entry for {effect.name} should be shaped like "
                                  f"{expected!r}, got {value!r}")
            shapes = [jnp.shape(v) for v in jax.tree_util.tree_leaves(value)]
            wanted = [jnp.shape(v) for v in jax.tree_util.tree_leaves(expected)]
            if shapes != wanted:
                raise JaxsphError(f"params.effects entry for {effect.name} has shape(s) {shapes}, "
                                  f"expected {wanted}")
            cast.append(jax.tree_util.tree_map(lambda v: jnp.asarray(v, self.dtype), value))
        return tuple(cast)

    def freeze(self, params: Params) -> Frozen:
        return Frozen(self.operator(params.kernel_width),
                      self.extended_topography(params.topography, params.ghost_topography),
                      self.effect_parameters(params))

    # -- time-dependent ---------------------------------------------------------------------
    def extend(self, state: State):
        """Depth and discharge over the extended set, ghosts from the boundary conditions."""
        nb = self.neighbourhood
        h, q = state
        h_l, q_l = self.left.ghost(take(h, nb.left_source), take(q, nb.left_source), h[0], q[0], self.g)
        h_r, q_r = self.right.ghost(take(h, nb.right_source), take(q, nb.right_source), h[-1], q[-1], self.g)
        return jnp.concatenate([h_l, h, h_r]), jnp.concatenate([q_l, q, q_r])

    def fields(self, state: State, frozen: Frozen) -> Fields:
        """The scheme's per-particle fields over the extended set (ghosts included)."""
        h_ext, q_ext = self.extend(state)
        return fields(h_ext, q_ext, frozen.topography, self.g)

    def tendency(self, state: State, frozen: Frozen, t=0.0) -> Tendency:
        """``dh/dt``, ``dq/dt`` (plus a friction damping rate, if declared) and the CFL rate at
        the interior particles, at time ``t``. With :attr:`blocks` the scheme runs block by block
        over the particles (:mod:`jaxsph.blocks`: the same values to round-off)."""
        if self.blocks is not None:  # first order only (checked in __post_init__)
            h_ext, q_ext = self.extend(state)
            k = Tendency(*self.blocks.tendency(self._scheme_on_window, h_ext, q_ext,
                                                frozen.topography, frozen.operator, self.n))
        else:
            f = self.fields(state, frozen)
            if self.reconstruction.order == 1:
                k = self.scheme.tendency(f, frozen.operator, self.g, self.flux)
            else:
                pairs = self.reconstruction.pair_states(f, self.geometry, self.g)
                k = self.scheme.tendency(f, frozen.operator, self.g, self.flux, pairs)
        if not self.effects:
            return k
        dh, dq, damping = total_terms(self.effects, frozen.effects, t, state,
                                      self.effect_fields(frozen), k.dh, k.dq)
        return Tendency(dh, dq, k.rate, damping)

    def _scheme_on_window(self, h, q, Z, op: PairOperator) -> Tendency:
        """The first-order scheme over extended arrays ``h, q, Z`` and their pair operator."""
        return self.scheme.tendency(fields(h, q, Z, self.g), op, self.g, self.flux)

    @cached_property
    def geometry(self):
        """Pair-midpoint geometry of the reconstruction (:func:`jaxsph.reconstruction.geometry`),
        built on the host once per model."""
        return geometry(self.neighbourhood, self.left, self.right)

    def effect_fields(self, frozen: Frozen) -> EffectFields:
        """What effects read besides the state: interior positions, weights, topography, g."""
        K, n = self.neighbourhood.offsets, self.n
        return EffectFields(x=jnp.asarray(self.particles.x, self.dtype),
                            w=frozen.operator.volumes,
                            Z=frozen.topography[K : K + n], g=self.g)


class _ByIdentity:
    """An unhashable configuration object, compared by identity in :attr:`Model._key`."""

    __slots__ = ("obj",)

    def __init__(self, obj):
        self.obj = obj

    def __hash__(self):
        return id(self.obj)

    def __eq__(self, other):
        return isinstance(other, _ByIdentity) and other.obj is self.obj


def _hashable(value):
    try:
        hash(value)
    except TypeError:
        return _ByIdentity(value)
    return value


def _digest_value(digest, value) -> None:
    """Feed one field (array or scalar) into ``digest``, with its type, shape and bytes."""
    if isinstance(value, (np.ndarray, jax.Array)):
        array = np.ascontiguousarray(np.asarray(value))
        digest.update(f"{array.dtype.str}{array.shape}".encode())
        digest.update(array.tobytes())
    else:
        digest.update(repr((type(value).__name__, value)).encode())


def check_order(scheme: Scheme, order, limiter):
    """The reconstruction for ``order`` and ``limiter``, refused where ``scheme`` has no such order."""
    get_limiter(limiter)
    reconstruction = get_reconstruction(order, limiter)
    if reconstruction.order not in scheme.orders:
        raise JaxsphError(f"scheme {scheme.name!r} has no order {reconstruction.order}; second order "
                          f"exists for: {', '.join(n for n, s in SCHEMES.items() if 2 in s.orders)}")
    return reconstruction


def default_weights(scheme: Scheme, particles: ParticleSet):
    """The scheme's own family on a lattice; on any other particle set, the consistent
    finite-volume-particle weights in place of kernel gradients (their zeroth moment vanishes)."""
    family = scheme.weights
    if isinstance(family, KernelGradients) and particles.spacing is None:
        return get_weights("fvpm")
    return family


def resolve_weights(weights, correction, scheme: Scheme, particles: ParticleSet):
    """The weight family a model uses: ``weights`` (a name or a family value), else the default
    one. ``correction`` ("m1" or "none") sets the first-moment correction of kernel gradients
    named ``"sph"`` or chosen by default; it cannot apply to another family, nor override a
    ``KernelGradients`` value that says otherwise."""
    if weights is None:
        family = default_weights(scheme, particles)
        if correction != "m1":
            if not isinstance(scheme.weights, KernelGradients):
                raise JaxsphError(f"correction={correction!r} applies to kernel-gradient weights "
                                  f"(sph) only; scheme {scheme.name!r} uses {scheme.weights.name}")
            family = KernelGradients(correction)  # a correction only exists for kernel gradients
        return family
    if isinstance(weights, str):
        family = get_weights(weights)
        if isinstance(family, KernelGradients):
            return KernelGradients(correction)
    else:
        family = get_weights(weights)
        if isinstance(family, KernelGradients):
            if correction not in ("m1", family.correction):
                raise JaxsphError(f"correction={correction!r} contradicts the weights value {family!r}")
            return family
    if correction != "m1":
        raise JaxsphError(f"correction={correction!r} applies to kernel-gradient weights (sph) only, "
                          f"not to {family.name}")
    return family


def make_model(
    particles: ParticleSet,
    scheme="wb",
    left=None,
    right=None,
    *,
    kernel="wendland-c2",
    max_width: float,
    flux=DEFAULT_FLUX,
    weights=None,
    correction="m1",
    topography_fn: Callable | None = None,
    g: float = 9.81,
    dtype="float64",
    effects=(),
    order=1,
    limiter="minmod",
    block="auto",
) -> Model:
    """Assemble a :class:`Model`; ``max_width`` is the largest kernel width it must support.

    ``weights`` is a weight family or its name (:mod:`jaxsph.weights`); ``None`` picks
    :func:`default_weights`. ``correction`` ("m1" or "none") applies to kernel-gradient weights.
    ``order`` 2 reconstructs the pair states with ``limiter`` (:mod:`jaxsph.reconstruction`).
    ``block`` ("auto", ``None`` or a number of particles) evaluates a first-order scheme block by
    block over the particles (:mod:`jaxsph.blocks`; the same values to round-off, faster on large
    sets on a CPU; ``"auto"`` blocks on the CPU backend only).
    """
    effects = check_effects(effects)
    scheme = get_scheme(scheme)
    reconstruction = check_order(scheme, order, limiter)
    blocks = check_block(block, particles.n, reconstruction.order, scheme,
                         on_cpu=jax.default_backend() == "cpu", flux=flux)
    kernel = get_kernel(kernel)
    dtype = get_dtype(dtype)
    check_pair(left, right)
    family = resolve_weights(weights, correction, scheme, particles)
    reach = family.reach(kernel, float(max_width))
    if reach is None:
        nb = build(particles, left, right, offsets=1)
    else:
        nb = build(particles, left, right, radius=float(reach))
    if topography_fn is None:
        def topography_fn(x):
            return np.zeros_like(x)
    z_ghost = (
        np.asarray(topography_fn(nb.left_ghost_x), dtype=np.float64),
        np.asarray(topography_fn(nb.right_ghost_x), dtype=np.float64),
    )
    ghosts = (("left", left, nb.left_ghost_x, z_ghost[0]), ("right", right, nb.right_ghost_x, z_ghost[1]))
    for side, bc, x, z in ghosts:
        if bc.uses_scene_topography and not np.all(np.isfinite(z)):
            i = int(np.argmin(np.isfinite(z)))
            raise JaxsphError(
                f"the scene's topography is not finite at the {side} ghost particles, x in "
                f"[{np.min(x):.6g}, {np.max(x):.6g}] (Z({x[i]:.6g}) = {z[i]}); open boundaries "
                "read the topography beyond the domain: define it there"
            )
        if bc.uses_scene_topography and not scheme.datum_free and not np.all(z >= 0):
            raise JaxsphError(
                f"the scene's topography is negative (min {np.min(z):.3e}) at the {side} ghost "
                f"particles, x in [{np.min(x):.6g}, {np.max(x):.6g}]; the scheme needs Z >= 0 "
                "there too: use more particles or raise the scene's datum"
            )
    return Model(
        particles=particles,
        neighbourhood=nb,
        scheme=scheme,
        flux=get_flux(flux),
        kernel=kernel,
        weights=family,
        left=left,
        right=right,
        ghost_topography=z_ghost,
        g=float(g),
        dtype=dtype,
        effects=effects,
        reconstruction=reconstruction,
        blocks=blocks,
    )


@partial(jax.jit, static_argnames=("model",))
def _operator(model: Model, width) -> PairOperator:
    """:meth:`Model.operator` as one compiled program: called on the host (``Problem.w``, a
    run's set-up) the weight family's few dozen array operations would otherwise compile one
    by one for every new particle count (the 30 %-jittered ``fvpm`` weights of 137 particles:
    7 s of compilation on the 2-core machine); inside a trace it is inlined."""
    return model.weights.operator(model.neighbourhood, model.kernel, width, model.dtype)
