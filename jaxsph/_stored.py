"""Store pair terms before the pair sums read them: a fusion boundary for XLA's CPU backend.

A pair sum reads each pair term twice, at the pair's left particle ``a`` and at its right one
``a + k`` (:func:`jaxsph.space.operators.pair_sum`). XLA fuses a chain of cheap elementwise
operations into every kernel that reads it. Left to itself it computed the whole pair computation
(frames, speeds, flux, upwind fraction: a few hundred operations) again for each read, inside a
loop over particles that also picks the shifted positions and does not vectorise. Those loops
then took a large share of a step: the kernels of ``wb``'s pair sums in the forward step, and
the kernels that sum the cotangents of the hand-written reverse mode
(:mod:`jaxsph.schemes.wb_adjoint`) back onto the particles in the backward step (measured:
``docs/lab-notes.md``).

No fusion crosses a conditional: its operands are stored before it runs. :func:`stored_then`
runs ``fn`` as the taken branch of a ``lax.cond`` whose predicate is true for every value
(``x == x`` or ``x != x``, NaN included) and which XLA cannot fold. The other branch returns
zeros and is never taken. Derivatives go through as through any ``lax.cond``. Values agree with
``fn(operands)`` to round-off: inside a kernel XLA may contract a multiply and an add into one
fused multiply-add, which a stored product cannot join (``tests/schemes/test_stored.py``; the
differences seen: ``docs/lab-notes.md``). Equal free surfaces still
give exactly zero pair terms, so lakes at rest stay exact. Under ``vmap`` the predicate is
batched and JAX turns the conditional into a select of both branches: values are unchanged,
the boundary is gone, and the zeros cost a fill.

XLA's CPU backend does not merge sibling kernels into one loop with several outputs (no
multi-output fusion there), so each stored array is computed in its own loop from the arrays
its inputs were stored in. What to store is therefore a trade: ``wb`` stores each row's mass
flux, momentum flux, ``dp`` and upwind candidates and lets the sums form the pair terms from
them, since storing its four pair terms computed the flux again in each of their loops (see
:func:`jaxsph.schemes.wb._wb_sums`; the whole step is faster for it, measured:
``docs/lab-notes.md``).

Used by ``wb``, ``hydrostatic``, ``naive`` and ``hydrodynamic`` (``hydrodynamic``, whose pair
computation is the heaviest, gains most; for ``hydrostatic`` and ``naive`` the change was within
the noise of the measurement: ``docs/lab-notes.md``). Not by ``poster``: its flat wet regions
are exactly at rest only when the sums are fused with the pair terms (stored, ``dq`` is 4.4e-17
there).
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


@jax.custom_batching.custom_vmap
def anywhere(mask):
    """``jnp.any(mask)``; under ``vmap``, whether any member has a true entry (one unbatched
    boolean). A ``lax.cond`` on it stays a conditional for a batch of members (each member takes
    the branch that is right for all of them), where a batched predicate would make JAX run
    both branches and select."""
    return jnp.any(mask)


@anywhere.def_vmap
def _anywhere_batched(axis_size, in_batched, mask):
    return jnp.any(mask), False
