"""Boundary conditions, imposed through ghost particles.

A ghost layer at least one support radius wide lies beyond each end of the domain. Ghost
*positions* are mirror images of the interior particles (``x_g = 2a - x_m``), or shifted copies
(``x_g = x_m - L``) for periodic boundaries, so every interior particle sees a full kernel and
the uniform lattice continues as a lattice through the boundary. Each ghost remembers its
*source*: the interior particle it mirrors or copies.

Ghost *states* are recomputed from the interior at every stage (``src`` is the ghost's source
particle, ``edge`` the interior particle at that end); ghost topography is fixed once:

=============== ========================= ================================== ===============
condition       depth ``h_g``             discharge ``q_g``                  topography
=============== ========================= ================================== ===============
wall            ``h_src``                 ``-q_src``                         ``Z_src``
periodic        ``h_src``                 ``q_src``                          ``Z_src``
transmissive    ``h_src``                 ``q_src``                          scene ``Z(x_g)``
inflow ``q_in`` ``h_src`` (``h_in`` if    ``q_in``                           scene ``Z(x_g)``
                given: supercritical)
outflow ``h_o`` ``h_o`` (``h_src`` if the ``q_src``                          scene ``Z(x_g)``
                edge particle is
                supercritical)
=============== ========================= ================================== ===============

Second order (:mod:`jaxsph.space.reconstruction`) also needs the ghosts' slopes: ``slope_parity``
``(even, odd)`` multiplies the source particle's slopes of ``h``, ``H`` (even) and ``u`` (odd):
``(-1, 1)`` at a wall (mirror image), ``(1, 1)`` periodic, ``(0, 0)`` at open boundaries.

The wall mirrors the topography as well as the water: the reflected state is then the exact
mirror image, so wall fluxes cancel pairwise (mass is conserved) and a lake at rest stays at
rest next to the wall whatever the bottom does there. Open boundaries take the topography
beyond the domain from the scene.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax.numpy as jnp

from .._errors import JaxsphError


def _finite(name: str, field: str, value) -> float:
    """``value`` as a finite float, or a one-line error naming the boundary and its field."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise JaxsphError(f"{name} {field} must be a number, got {value!r}") from None
    if not math.isfinite(number):
        raise JaxsphError(f"{name} {field} must be finite, got {value!r}")
    return number


def _positive_depth(name: str, value) -> float:
    """An imposed depth: finite and positive (a ghost of depth 0 is a dry bed, which imposes
    nothing: leave the depth out instead)."""
    depth = _finite(name, "depth", value)
    if not depth > 0:
        raise JaxsphError(f"{name} depth must be positive, got {value!r}")
    return depth


def _supercritical(h, q, g):
    """Froude number ``|u| / sqrt(g h)`` at least 1 (``q^2 >= g h^3``; a dry edge counts as free)."""
    return q * q >= g * h * h * h


@dataclass(frozen=True)
class Wall:
    """Reflecting wall: mirror depth and topography, reverse the discharge."""

    name = "wall"
    uses_scene_topography = False
    slope_parity = (-1.0, 1.0)  # (h, H: even mirror image; u: odd) for second order

    def ghost(self, h_src, q_src, h_edge, q_edge, g):
        return h_src, -q_src


@dataclass(frozen=True)
class Periodic:
    """Periodic: ghosts are copies of the particles at the other end."""

    name = "periodic"
    uses_scene_topography = False
    slope_parity = (1.0, 1.0)  # copies

    def ghost(self, h_src, q_src, h_edge, q_edge, g):
        return h_src, q_src


@dataclass(frozen=True)
class Transmissive:
    """Zero-gradient (free) boundary: mirror depth and discharge."""

    name = "transmissive"
    uses_scene_topography = True
    slope_parity = (0.0, 0.0)  # imposed ghost states: first order in the ghost layer

    def ghost(self, h_src, q_src, h_edge, q_edge, g):
        return h_src, q_src


@dataclass(frozen=True)
class Inflow:
    """Imposed discharge ``q_in``; depth from the interior (subcritical inflow), or imposed as
    well with ``depth=h_in`` (a supercritical inflow needs both, since both characteristics
    enter the domain)."""

    discharge: float
    depth: float | None = None
    name = "inflow"
    uses_scene_topography = True
    slope_parity = (0.0, 0.0)  # imposed ghost states: first order in the ghost layer

    def __post_init__(self):
        object.__setattr__(self, "discharge", _finite("inflow", "discharge", self.discharge))
        if self.depth is not None:
            object.__setattr__(self, "depth", _positive_depth("inflow", self.depth))

    def ghost(self, h_src, q_src, h_edge, q_edge, g):
        h = h_src if self.depth is None else jnp.full_like(h_src, self.depth)
        return h, jnp.full_like(q_src, self.discharge)


@dataclass(frozen=True)
class Outflow:
    """Imposed depth ``h_out`` while the flow at the edge particle is subcritical.

    When the edge particle is supercritical (``|u| >= sqrt(g h)``) no condition may be imposed
    and the boundary becomes free (zero gradient).
    """

    depth: float
    name = "outflow"
    uses_scene_topography = True
    slope_parity = (0.0, 0.0)  # imposed ghost states: first order in the ghost layer

    def __post_init__(self):
        object.__setattr__(self, "depth", _positive_depth("outflow", self.depth))

    def ghost(self, h_src, q_src, h_edge, q_edge, g):
        free = _supercritical(h_edge, q_edge, g)
        return jnp.where(free, h_src, self.depth), q_src


BOUNDARIES = {
    "wall": Wall,
    "periodic": Periodic,
    "transmissive": Transmissive,
    "inflow": Inflow,
    "outflow": Outflow,
}


def check_pair(left, right) -> None:
    """Periodicity is a property of both ends at once."""
    if isinstance(left, Periodic) != isinstance(right, Periodic):
        raise JaxsphError("periodic boundaries must be periodic at both ends")
    for bc in (left, right):
        if not isinstance(bc, tuple(BOUNDARIES.values())):
            raise JaxsphError(
                f"unknown boundary condition {bc!r}; use one of: {', '.join(BOUNDARIES)}"
            )
        if isinstance(bc, Inflow):
            _finite("inflow", "discharge", bc.discharge)
        if isinstance(bc, (Outflow, Inflow)) and bc.depth is not None:
            _positive_depth(bc.name, bc.depth)
