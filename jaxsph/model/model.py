"""The semi-discrete model: everything static about a discretisation, and its right-hand side.

:class:`Model` holds the particles, neighbourhood, scheme, flux, kernel, weight family, boundary
conditions, declared effects, gravity, dtype, reconstruction and blocking. It is never traced;
functions close over it (or take it as a static argument: models compare by value, so equal
configurations share compiled programs).

``Model.tendency(state, frozen, t)`` evaluates ``dU/dt`` at time ``t``: the scheme's pair sums
(:meth:`Model.scheme_tendency`, over the whole set or block by block, first or second order) plus
the terms of exactly the declared effects (:mod:`jaxsph.effects`).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, fields as dataclass_fields
from functools import cached_property, partial
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import JaxsphError, call_user_code
from .._static import static
from ..effects import EffectFields, initial_parameters, total_terms
from ..schemes import SCHEMES, VARIANTS, Fields, Scheme, Tendency, fields
from ..schemes._pairs import pair_fields
from ..schemes.blocks import Blocks, check_block
from ..schemes.wb_kernel import KernelPath, kernel_path
from ..space.kernels import Kernel
from ..space.neighbours import Neighbourhood, check_capacity, take
from ..space.operators import PairOperator
from ..space.particles import ParticleSet
from ..space.reconstruction import FirstOrder, geometry
from .state import Frozen, Params, State

#: the schemes jaxsph ships: their tendencies are called directly, a user's through
#: :func:`~jaxsph._errors.call_user_code`
BUILT_IN_SCHEMES = tuple(SCHEMES.values()) + tuple(VARIANTS.values())


@dataclass(frozen=True, eq=False)
class Model:
    """Static configuration of a discretisation (see the module docstring)."""

    particles: ParticleSet
    neighbourhood: Neighbourhood
    scheme: Scheme
    flux: Callable
    kernel: Kernel
    weights: object  # a weight family (jaxsph.space.weights)
    left: object
    right: object
    ghost_topography: tuple  # scene Z at (left, right) ghost positions
    g: float = 9.81
    dtype: object = jnp.float64
    effects: tuple = ()
    reconstruction: object = FirstOrder()  # space.reconstruction: FirstOrder() or Muscl(limiter)
    blocks: Blocks | None = None  # schemes.blocks: first-order pair sums block by block

    def __post_init__(self):
        """Blocks given directly (``dataclasses.replace(model, blocks=Blocks(B))``) are checked
        as ``make_model(block=B)`` checks them: first order, a scheme that allows blocks, at most
        ``N`` particles per block."""
        if self.blocks is None:
            return
        if not isinstance(self.blocks, Blocks):
            raise JaxsphError(f"Model.blocks must be a jaxsph.schemes.blocks.Blocks or None, got {self.blocks!r}")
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
        return (digest.hexdigest(),) + tuple(static(c) for c in config)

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
        (inside ``jit``/``grad``) is checked by :meth:`width_out_of_range` in the run's status."""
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

    def width_out_of_range(self, width):
        """For a (possibly traced) kernel width: ``(over, narrow)``, whether its pairs reach past
        the neighbourhood's capacity (or it is not positive and finite), and whether its pair
        weights fail to bridge the largest gap (see :meth:`check_width`)."""
        width = jnp.asarray(width, self.dtype)
        over = ~(jnp.isfinite(width) & (width > 0))
        reach = self.weights.reach(self.kernel, width)
        cap = self.neighbourhood.radius
        if reach is not None and not np.isnan(cap):
            over = over | (reach > cap * (1 + 1e-6))
        narrow = jnp.asarray(False)
        bridge = self.weights.bridge(self.kernel, width)
        if bridge is not None:
            narrow = ~(self.largest_gap()[0] < bridge)
        return over, narrow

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

    def scheme_tendency(self, state: State, frozen: Frozen) -> Tendency:
        """The scheme's pair sums alone (no effects): ``dh/dt``, ``dq/dt`` and the CFL rate at the
        interior particles. With :attr:`blocks` the scheme runs block by block over the particles
        (:mod:`jaxsph.schemes.blocks`: the same values to round-off); at second order on the
        midpoint states of the reconstruction."""
        h_ext, q_ext = self.extend(state)
        if self.blocks is not None:  # first order only (checked in __post_init__)
            return Tendency(*self.blocks.tendency(self.first_order, h_ext, q_ext, frozen.topography,
                                                  frozen.operator, self.n))
        if self.order == 1:
            return self.first_order(h_ext, q_ext, frozen.topography, frozen.operator)
        f = fields(h_ext, q_ext, frozen.topography, self.g)
        pairs = pair_fields(self.reconstruction.pair_states(f, self.geometry), self.g)
        return self._call_scheme(f, frozen.operator, self.g, self.flux, pairs)

    def first_order(self, h, q, Z, op: PairOperator) -> Tendency:
        """The scheme at first order over extended arrays ``h, q, Z`` and their pair operator (a
        whole set or a block's window)."""
        return self._call_scheme(fields(h, q, Z, self.g), op, self.g, self.flux)

    def _call_scheme(self, *args) -> Tendency:
        """``scheme.tendency(*args)``. A user's scheme (one not in :data:`~jaxsph.schemes.SCHEMES`
        or :data:`~jaxsph.schemes.VARIANTS`) reports what its code raises while JAX traces it in
        one :class:`JaxsphError` line, and must return a :class:`~jaxsph.schemes.Tendency` (or
        the three arrays ``dh, dq, rate``)."""
        if any(self.scheme is s for s in BUILT_IN_SCHEMES):
            return self.scheme.tendency(*args)
        where = f"scheme {self.scheme.name!r}: tendency()"
        out = call_user_code(where, self.scheme.tendency, *args)
        if isinstance(out, Tendency):
            return out
        if isinstance(out, (tuple, list)) and len(out) == 3:
            return Tendency(*out)
        raise JaxsphError(f"{where} must return a jaxsph.schemes.Tendency(dh, dq, rate), got "
                          f"{type(out).__name__}")

    def tendency(self, state: State, frozen: Frozen, t=0.0) -> Tendency:
        """``dh/dt``, ``dq/dt`` (plus a friction damping rate, if declared) and the CFL rate at
        the interior particles, at time ``t``: :meth:`scheme_tendency` and the declared effects."""
        k = self.scheme_tendency(state, frozen)
        if not self.effects:
            return k
        dh, dq, damping = total_terms(self.effects, frozen.effects, t, state,
                                      self.effect_fields(frozen), k.dh, k.dq)
        return Tendency(dh, dq, k.rate, damping)

    @cached_property
    def kernel_path(self) -> KernelPath:
        """Where the scheme's forward tendency runs (the compiled ``wb`` kernel or XLA's code) and
        why (:func:`jaxsph.schemes.wb_kernel.kernel_path`)."""
        return kernel_path(self.scheme, self.order, self.flux, (self.dtype,), self.neighbourhood.offsets)

    @cached_property
    def geometry(self):
        """Pair-midpoint geometry of the reconstruction (:func:`jaxsph.space.reconstruction.geometry`),
        built on the host once per model."""
        return geometry(self.neighbourhood, self.left, self.right)

    def effect_fields(self, frozen: Frozen) -> EffectFields:
        """What effects read besides the state: interior positions, weights, topography, g."""
        K, n = self.neighbourhood.offsets, self.n
        return EffectFields(x=jnp.asarray(self.particles.x, self.dtype),
                            w=frozen.operator.volumes,
                            Z=frozen.topography[K : K + n], g=self.g)


def _digest_value(digest, value) -> None:
    """Feed one field (array or scalar) into ``digest``, with its type, shape and bytes."""
    if isinstance(value, (np.ndarray, jax.Array)):
        array = np.ascontiguousarray(np.asarray(value))
        digest.update(f"{array.dtype.str}{array.shape}".encode())
        digest.update(array.tobytes())
    else:
        digest.update(repr((type(value).__name__, value)).encode())


@partial(jax.jit, static_argnames=("model",))
def _operator(model: Model, width) -> PairOperator:
    """:meth:`Model.operator` as one compiled program: called on the host (``Problem.w``, a
    run's set-up) the weight family's few dozen array operations would otherwise compile one by
    one for every new particle count; inside a trace it is inlined."""
    return model.weights.operator(model.neighbourhood, model.kernel, width, model.dtype)
