"""Cache blocking: the scheme's pair sums evaluated block by block over the particles.

A first-order tendency at interior particle ``p`` reads the extended fields at ``p - K .. p + K``
and the pair weights of the pairs that end at ``p`` (``K`` stencil rows,
:mod:`jaxsph.space.operators`).
So a block of ``B`` interior particles ``[s, s + B)`` needs the extended arrays on
``[s, s + B + 2 K)`` and the weight columns ``[s, s + B + K)``, and nothing else. Evaluating the
scheme on such windows, one after another in a loop, does the same arithmetic on the same
numbers as one evaluation over the whole set. The values agree to round-off, not always bit for
bit: a particle may fall in the vectorised part of one of XLA's loops over the whole set and in
the scalar remainder of the loop over its block, and the two can contract a multiply and an add
differently (most outputs are bitwise equal, and the differences stay below ``eps`` times the
largest value; measured: ``docs/lab-notes.md``). Equal free surfaces give exact zeros however
the compiler contracts (:func:`jaxsph.schemes._pairs.pair_fluxes`), so lakes at rest stay
exactly at rest (``tests/schemes/test_blocks.py``, which also checks wb, fv, hydrostatic and
naive, every boundary type, wet/dry beds, jittered particles, a rollout, a gradient and
``vmap``).

Why: XLA's CPU backend computes each stored intermediate array of the scheme in its own loop
over the particles (:mod:`jaxsph._stored`). Over a million particles those arrays live in main
memory, and one ``wb`` step moves several hundred bytes per particle to and from it. Over a
block of at most 16 384 particles they stay in the caches, and only the block's inputs and the
tendency travel to and from memory, which makes large sets faster. On smaller sets the whole
set's arrays are served well enough by the last-level cache that the blocks' loop costs more
than it saves, hence :data:`AUTO_FROM` (measured: ``docs/lab-notes.md``).

Each window is handed to the scheme through :func:`jaxsph._stored.stored_then`, with the loop
index as the probe: the windows are stored before the scheme reads them. Without that boundary
XLA fuses the dynamic slices into every kernel of the scheme, whose loops then do not vectorise
(blocked runs were then slower than unblocked ones). The predicate comes from the loop
counter, which ``vmap`` does not batch, so the boundary also holds for ensembles.

``poster`` is never blocked, nor is a scheme of your own unless its ``Scheme.blocks`` says so,
and ``"auto"`` blocks on the CPU backend only (:func:`check_block`). Where the set is not a
whole number of blocks, the last block starts at ``N - B`` and overlaps the one before it; the overlap is
computed twice, and the later block's values are kept. Only first-order schemes are blocked;
a second-order reconstruction reads a wider stencil and its pair geometry, and is evaluated
over the whole set (``Model.tendency``).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import JaxsphError
from .._stored import stored_then
from ..space.operators import PairOperator
from .wb_kernel import kernel_path

#: the largest block of ``block="auto"``, among the fastest sizes at N = 1e6 (measured: docs/lab-notes.md)
DEFAULT_BLOCK = 16_384
#: ``block="auto"`` blocks sets of at least this many interior particles (measured: docs/lab-notes.md)
AUTO_FROM = 250_000


def is_particle_count(value) -> bool:
    """Whether ``value`` is a positive integer (not a bool): a block size."""
    return not isinstance(value, bool) and isinstance(value, (int, np.integer)) and value >= 1


@dataclass(frozen=True)
class Blocks:
    """Evaluate a first-order tendency in blocks of ``size`` interior particles."""

    size: int

    def __post_init__(self):
        if not is_particle_count(self.size):
            raise JaxsphError(f"a block must hold a positive number of particles, got {self.size!r}")

    def starts(self, n: int) -> np.ndarray:
        """First interior particle of each block: ``0, B, 2B, ...`` and ``N - B`` for the last
        (which overlaps its predecessor where ``B`` does not divide ``N``)."""
        count = -(-n // self.size)
        return np.minimum(np.arange(count) * self.size, n - self.size)

    def tendency(self, scheme_tendency, h, q, Z, op: PairOperator, n: int):
        """``scheme_tendency(h, q, Z, op)`` (over extended arrays and a pair operator, returning a
        :class:`jaxsph.schemes.Tendency` without damping) evaluated block by block and assembled
        over the ``n`` interior particles."""
        K = op.offsets
        B = self.size
        starts = jnp.asarray(self.starts(n))

        def window(start):
            ext = tuple(jax.lax.dynamic_slice(v, (start,), (B + 2 * K,)) for v in (h, q, Z))
            weights = tuple(jax.lax.dynamic_slice(w, (0, start), (K, B + K))
                            for w in (op.right_weighted, op.left_weighted))
            return ext, weights, jax.lax.dynamic_slice(op.volumes, (start,), (B,))

        def evaluate(operands):
            (hb, qb, Zb), (right_weighted, left_weighted), volumes = operands
            k = scheme_tendency(hb, qb, Zb, PairOperator(right_weighted, left_weighted, volumes))
            return k.dh, k.dq, k.rate

        def body(i, out):
            start = starts[i]
            values = stored_then(evaluate, window(start), start.astype(h.dtype))
            return tuple(jax.lax.dynamic_update_slice(o, v, (start,)) for o, v in zip(out, values))

        # the dtypes the scheme gives (h, q and Z may differ in dtype inside a user's trace)
        empty = tuple(jnp.zeros(n, v.dtype) for v in jax.eval_shape(evaluate, window(starts[0])))
        return jax.lax.fori_loop(0, starts.shape[0], body, empty)


def even_size(n: int, largest: int = DEFAULT_BLOCK) -> int:
    """The size of ``ceil(n / largest)`` nearly equal blocks covering ``n`` particles, so that the
    last block overlaps its predecessor by less than the block count (at N = 1e5, blocks of
    16 384 would recompute 15 % of the particles; the nearly equal blocks of 14 286 ran faster,
    measured: ``docs/lab-notes.md``)."""
    count = -(-n // largest)
    return -(-n // count)


def check_block(block, n: int, order: int, scheme, on_cpu: bool = True, flux="hll") -> Blocks | None:
    """The blocking of a model of ``n`` interior particles with ``scheme`` (a
    :class:`jaxsph.schemes.Scheme`): ``"auto"`` (nearly equal blocks of at most
    :data:`DEFAULT_BLOCK` particles, :func:`even_size`, for first-order models of at least
    :data:`AUTO_FROM` particles whose scheme allows blocks), ``None`` (one
    evaluation over the whole set), or a block size in particles (first order only, at most
    ``n``).

    ``on_cpu=False`` (JAX's default backend is a GPU or another accelerator): ``"auto"`` gives
    ``None``. Blocking is a measure for CPU caches, measured on a CPU only; on a GPU the loop
    would run the blocks one after another.

    Schemes allow blocks by :attr:`jaxsph.schemes.Scheme.blocks` (opt-in: a scheme of your own
    is evaluated whole unless it says otherwise), and not where the scheme's forward pass is the
    compiled kernel of :mod:`jaxsph.schemes.wb_kernel` (:attr:`jaxsph.schemes.Scheme.native` at
    first order with the ``flux`` HLL, :func:`jaxsph.schemes.wb_kernel.kernel_path`), which takes
    the particles tile by tile itself and ran faster whole than in blocks (measured:
    ``docs/lab-notes.md``). ``poster`` does not allow blocks: its flat wet regions on the lattice
    are exactly at rest only where XLA fuses its pair terms into its sums over the whole set, and
    in blocks they read ``dq = 4.4e-17`` (``tests/schemes/test_poster.py``)."""
    if isinstance(block, Blocks):
        block = block.size
    if block is None:
        return None
    if isinstance(block, str):
        if block != "auto":
            raise JaxsphError(f"block must be 'auto', None or a positive number of particles, got {block!r}")
        auto = (on_cpu and order == 1 and scheme.blocks and n >= AUTO_FROM
                and not kernel_path(scheme, order, flux).compiled)
        return Blocks(even_size(n)) if auto else None
    if not is_particle_count(block):
        raise JaxsphError(f"block must be 'auto', None or a positive number of particles, got {block!r}")
    if not scheme.blocks:
        raise JaxsphError(f"scheme {scheme.name!r} is not evaluated in blocks (Scheme.blocks is False; "
                          "poster's exact flat lakes need one evaluation over the whole set); use "
                          "block=None or 'auto'")
    if order != 1:
        raise JaxsphError("block: only first-order models are evaluated in blocks (a second-order "
                          "reconstruction reads a wider stencil); use block=None or 'auto'")
    if block > n:
        raise JaxsphError(f"block ({block}) is larger than the particle set ({n} interior particles)")
    return Blocks(int(block))
