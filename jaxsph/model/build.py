"""Assembling a :class:`~jaxsph.model.Model` from choices: scheme, order, weights, kernel, blocks."""

from __future__ import annotations

from typing import Callable

import jax
import numpy as np

from .._errors import JaxsphError
from ..effects import check_effects
from ..schemes import SCHEMES, Scheme, get_scheme
from ..schemes.blocks import check_block
from ..schemes.fluxes import DEFAULT_FLUX, get_flux
from ..space.boundaries import check_pair
from ..space.kernels import get_kernel
from ..space.neighbours import build
from ..space.particles import ParticleSet
from ..space.reconstruction import get_limiter, get_reconstruction
from ..space.weights import KernelGradients, get_weights
from .model import Model
from .state import get_dtype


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

    ``weights`` is a weight family or its name (:mod:`jaxsph.space.weights`); ``None`` picks
    :func:`default_weights`. ``correction`` ("m1" or "none") applies to kernel-gradient weights.
    ``order`` 2 reconstructs the pair states with ``limiter`` (:mod:`jaxsph.space.reconstruction`).
    ``block`` ("auto", ``None`` or a number of particles) evaluates a first-order scheme block by
    block over the particles (:mod:`jaxsph.schemes.blocks`; the same values to round-off, faster
    on large sets on a CPU; ``"auto"`` blocks on the CPU backend only).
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
