"""Store pair terms before the pair sums read them: a fusion boundary for XLA's CPU backend.

A pair sum reads each pair term twice, at the pair's left particle ``a`` and at its right one
``a + k`` (:func:`jaxsph.operators.pair_sum`). XLA fuses a chain of cheap elementwise operations
into every kernel that reads it, so left to itself it computes the whole pair computation
(frames, speeds, flux, upwind fraction: a few hundred operations) once per read, inside a loop
over particles that also selects the shifted positions and does not vectorise. On the 2-core
development machine this made the two kernels of ``wb``'s pair sums a third of a forward step at
N = 1 000, and the shifted sums of its hand-written reverse mode (:mod:`jaxsph.wb_adjoint`) half
of a backward step.

No fusion crosses a conditional: its operands are stored before it runs. :func:`stored_then`
runs ``fn`` as the taken branch of a ``lax.cond`` whose predicate is true for every value
(``x == x`` or ``x != x``, so NaN included) and which XLA cannot fold; the other branch,
zeros, is never taken. Values are those of ``fn(operands)`` bit for bit, and derivatives go
through as through any ``lax.cond``. Under ``vmap`` the predicate is batched and JAX turns the
conditional into a select of both branches: values are unchanged, the boundary is gone (the
zeros cost a fill).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _always(x):
    """A boolean that is true for every value of ``x`` (NaN too) but that XLA cannot fold."""
    x = jnp.ravel(x)[0]
    return (x == x) | (x != x)


def stored_then(fn, operands, probe):
    """``fn(operands)``, with the arrays of ``operands`` stored before ``fn`` reads them.
    ``probe``: any array the result depends on (its first element makes the predicate)."""
    def never(ops):
        return jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(fn, ops))

    return jax.lax.cond(_always(probe), fn, never, operands)
