"""The state, the differentiable parameters and the dtype of a discretisation.

* :class:`State` ``(h, q)`` at the interior particles: what time stepping advances.
* :class:`Params` ``(topography, kernel_width, effects)``: what gradients are taken with respect
  to; ``effects`` holds one parameter pytree per declared effect (e.g. a Manning ``n``).
* :class:`Frozen`: what depends on the parameters only (pair weights, extended topography, effect
  parameters), computed once per rollout by :meth:`jaxsph.model.Model.freeze`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .._errors import JaxsphError
from ..space.operators import PairOperator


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
