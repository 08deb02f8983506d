"""``minimum`` and ``maximum`` as a compare and a select, with the derivative of ``jnp.minimum``
and ``jnp.maximum``.

XLA's CPU backend lowers ``lax.min``/``lax.max`` to LLVM's ``llvm.minimum``/``llvm.maximum``, which
must propagate NaN and order signed zeros; in vector code each costs several instructions. A
compare and a select cost two, so a loop of minima and maxima runs faster with these (measured:
``docs/lab-notes.md``). ``wb``'s pair terms hold some twenty minima and maxima per pair (wave
speeds, the pair's datum, the CFL speed).

Values: ``minimum(a, b) = b if b < a else a`` and ``maximum(a, b) = b if b > a else a``. For
numbers they equal ``jnp.minimum``/``jnp.maximum`` exactly (one of the two arguments is returned
unchanged, so equal free surfaces still give bitwise equal pair states), except that of two zeros
of opposite sign the first is returned. A NaN in ``a`` is returned; a NaN in ``b`` alone is not
(XLA's versions return NaN for either). Nothing in jaxsph relies on the difference: a NaN in the
state reaches the tendency through the fluxes' products, and the run's status flags it.

Derivative: JAX's rule for ``lax.min``/``lax.max``, so that gradients are unchanged: the tangent of
the selected argument, and half of each on a tie.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def share(x, result, other):
    """How much of ``result``'s tangent is ``x``'s: 1 where ``x`` alone is selected, 1/2 on a
    tie, 0 otherwise (JAX's rule for ``lax.min``/``lax.max``)."""
    return jnp.where(x == result, jnp.where(other == result, 0.5, 1.0), 0.0)


@jax.custom_jvp
def minimum(a, b):
    """``min(a, b)`` as a select (see the module docstring)."""
    return jnp.where(b < a, b, a)


@jax.custom_jvp
def maximum(a, b):
    """``max(a, b)`` as a select (see the module docstring)."""
    return jnp.where(b > a, b, a)


def _jvp(fn, primals, tangents):
    a, b = primals
    t_a, t_b = tangents
    result = fn(a, b)
    return result, t_a * share(a, result, b) + t_b * share(b, result, a)


minimum.defjvp(lambda primals, tangents: _jvp(minimum, primals, tangents))
maximum.defjvp(lambda primals, tangents: _jvp(maximum, primals, tangents))
