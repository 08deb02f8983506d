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
inflow ``q_in`` ``h_src`` while the edge  ``q_in``                           scene ``Z(x_g)``
                particle is subcritical;
                ``h_in`` if given, else
                ``h_c`` (critical depth)
                while it is dry or
                supercritical inwards
outflow ``h_o`` ``h_o`` (``h_src`` if the ``q_src``                          scene ``Z(x_g)``
                edge particle is
                supercritical)
=============== ========================= ================================== ===============

Open boundaries impose as many conditions as characteristics enter the domain, judged by the
edge particle's Froude number: one at a subcritical inflow (the discharge), two at a dry or
supercritical one (depth and discharge; without a given depth the critical depth
``h_c = (q_in^2/g)^(1/3)``, the least-energy state that carries ``q_in``: its slow wave
``u - c`` is 0, so the HLL flux from the ghost is then ``q_in`` exactly), one at a subcritical
outflow (the depth), none at a supercritical outflow. Discharges are never mirrored: an inflow
into the domain is ``q_in > 0`` at the left end and ``q_in < 0`` at the right.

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
    """Imposed discharge ``q_in`` into the domain (``q_in > 0`` at the left end, ``< 0`` at the
    right: discharges are never mirrored); how many conditions are imposed follows the
    characteristics at the edge particle, as at :class:`Outflow`.

    * Edge subcritical: one characteristic enters, so ``q_in`` alone is imposed and the ghost
      depth is the interior source's, ``h_src`` (a given ``depth`` is not imposed then: a
      supercritical state held against deep still water lets far less than ``q_in`` in, or
      water out).
    * Edge dry, or supercritical in the direction of ``q_in``: both characteristics enter and a
      depth is imposed as well: ``depth=h_in`` where given, else the critical depth
      ``h_c = (q_in^2 / g)^(1/3)``, the least-energy state that carries ``q_in``. It enters at
      Froude 1: its slow wave ``u - c`` is 0, so against a dry or supercritical interior the
      HLL flux from the ghost is ``q_in`` exactly. (``h_c`` itself, not ``max(h_src, h_c)``: a deeper
      source would make the ghost subcritical, and the flux would then mix in the interior's.)
    * Edge supercritical out of the domain: no characteristic enters and nothing can be
      imposed; treated as subcritical (``h_src``, ``q_in``).

    ``Inflow(0)`` without a depth is ``(h_src, 0)`` in every case.
    """

    discharge: float
    depth: float | None = None
    name = "inflow"
    uses_scene_topography = True
    slope_parity = (0.0, 0.0)  # imposed ghost states: first order in the ghost layer

    def __post_init__(self):
        object.__setattr__(self, "discharge", _finite("inflow", "discharge", self.discharge))
        if self.depth is not None:
            object.__setattr__(self, "depth", _positive_depth("inflow", self.depth))

    def _entry_depth(self, g) -> float:
        """The depth imposed where both characteristics enter: ``depth``, else the critical depth
        of the discharge (a Python float: no cube root in the traced program)."""
        if self.depth is not None:
            return self.depth
        return (self.discharge * self.discharge / g) ** (1.0 / 3.0)

    def ghost(self, h_src, q_src, h_edge, q_edge, g):
        q = jnp.full_like(q_src, self.discharge)
        if self.depth is None and self.discharge == 0.0:
            return h_src, q
        both = (h_edge <= 0) | (_supercritical(h_edge, q_edge, g) & (q_edge * self.discharge >= 0))
        return jnp.where(both, jnp.asarray(self._entry_depth(g), h_src.dtype), h_src), q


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
