"""A run's health as a value: a bitmask carried through the compiled loop (scan or while).

Errors that arise inside ``jit`` cannot raise there. Every step ORs what it finds into a
:class:`Status` in the loop carry, with the time and step of the first finding; the host turns
it into one :class:`~jaxsph.JaxsphError` (:meth:`Status.raise_if_failed`) naming the cause and
the time. Under ``jit`` the same value is returned to the caller (``Rollout.status``).

Flags (``FLAGS``)::

    NEGATIVE_DEPTH        min_i h_i < 0 after a step (or in the initial state)
    NON_FINITE            a NaN or infinity in the state or the time step
    CFL_ABOVE_ONE         a step with Courant number dt * max_i rate_i > 1 (a fixed dt that is
                          too long: positivity is no longer guaranteed; not fatal by itself)
    KERNEL_OVER_CAPACITY  the kernel reaches beyond the neighbourhood the model was built for
    KERNEL_TOO_NARROW     the kernel does not reach the neighbouring particle (pair weights 0)
    NO_PROGRESS           a step did not advance the time (dt below the resolution of t)

Every flag except ``CFL_ABOVE_ONE`` is *fatal*: the forward driver stops at the step that set
it. A rollout (``lax.scan``) cannot stop; it records the first failure and carries on.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from .._errors import JaxsphError

NEGATIVE_DEPTH = 1
NON_FINITE = 2
CFL_ABOVE_ONE = 4
KERNEL_OVER_CAPACITY = 8
KERNEL_TOO_NARROW = 16
NO_PROGRESS = 32

FLAGS = {
    "negative depth": NEGATIVE_DEPTH,
    "non-finite value": NON_FINITE,
    "CFL number above 1": CFL_ABOVE_ONE,
    "kernel over capacity": KERNEL_OVER_CAPACITY,
    "kernel too narrow": KERNEL_TOO_NARROW,
    "no time progress": NO_PROGRESS,
}
FATAL = NEGATIVE_DEPTH | NON_FINITE | KERNEL_OVER_CAPACITY | KERNEL_TOO_NARROW | NO_PROGRESS

_HINTS = {
    NEGATIVE_DEPTH: "lower the CFL number (or the fixed dt)",
    NON_FINITE: "check the input; with a fixed dt, shorten it",
    CFL_ABOVE_ONE: "the fixed dt is longer than the CFL limit",
    KERNEL_OVER_CAPACITY: "rebuild the problem with a larger max_ratio",
    KERNEL_TOO_NARROW: "widen the kernel (ratio) so that it reaches the neighbouring particles",
    NO_PROGRESS: "the time step is below the resolution of t: raise the CFL number or dt",
}


class Status(NamedTuple):
    """``flags`` (int32 bitmask of everything found), ``first`` (the flags of the first
    finding, or of the first fatal one if a non-fatal one came before: the cause; later flags
    are often its consequences), and the time and step index of that finding (``time`` is NaN and ``step`` -1 while ``flags == 0``; step 0 is the input,
    step ``k`` the ``k``-th step, which started at ``time``). A pytree: it lives in loop
    carries and comes back from ``jit``."""

    flags: jnp.ndarray
    first: jnp.ndarray
    time: jnp.ndarray
    step: jnp.ndarray

    @property
    def ok(self) -> bool:
        """No fatal flag (host only)."""
        return not int(self.flags) & FATAL

    def causes(self) -> list[str]:
        """Names of the flags that are set (host only)."""
        flags = int(self.flags)
        return [name for name, bit in FLAGS.items() if flags & bit]

    def describe(self) -> str:
        """One line: the cause, where it first appeared, what followed, and what to do (host
        only)."""
        flags, first = int(self.flags), int(self.first)
        if not flags:
            return "ok"
        names = [name for name, bit in FLAGS.items() if first & bit]
        later = [name for name, bit in FLAGS.items() if flags & bit and not first & bit]
        step = int(self.step)
        where = "in the input" if step == 0 else f"in step {step}, from t = {float(self.time):.6g}"
        text = f"{', '.join(names)} ({where}"
        text += f"; later also {', '.join(later)})" if later else ")"
        hints = "; ".join(_HINTS[bit] for bit in FLAGS.values() if first & bit)
        return f"{text}: {hints}"

    def raise_if_failed(self, context: str = "the run") -> None:
        """Raise one :class:`~jaxsph.JaxsphError` if a fatal flag is set (host only)."""
        if not self.ok:
            raise JaxsphError(f"{context} failed: {self.describe()}")


def clean(dtype) -> Status:
    """The status of a run that has found nothing yet."""
    zero = jnp.asarray(0, jnp.int32)
    return Status(zero, zero, jnp.asarray(np.nan, dtype), jnp.asarray(-1, jnp.int32))


def merge(status: Status, flags, t, step) -> Status:
    """OR ``flags`` into ``status``. The first nonzero flags fix ``first``, ``time`` and
    ``step``, unless they were not fatal and fatal ones come later: the cause of a failure is
    what ``first`` names."""
    flags = jnp.asarray(flags, jnp.int32)
    nothing_yet = (status.flags == 0) & (flags != 0)
    first_fatal = ((status.first & FATAL) == 0) & ((flags & FATAL) != 0)
    first = nothing_yet | first_fatal
    return Status(status.flags | flags, jnp.where(first, flags, status.first),
                  jnp.where(first, jnp.asarray(t, status.time.dtype), status.time),
                  jnp.where(first, jnp.asarray(step, jnp.int32), status.step))


def flag(condition, bit) -> jnp.ndarray:
    """``bit`` where ``condition`` holds, else 0 (int32)."""
    return jnp.where(condition, jnp.int32(bit), jnp.int32(0))


def state_flags(h, q) -> jnp.ndarray:
    """``NEGATIVE_DEPTH`` and ``NON_FINITE`` of a state ``(h, q)``."""
    finite = jnp.all(jnp.isfinite(h)) & jnp.all(jnp.isfinite(q))
    return flag(~finite, NON_FINITE) | flag(jnp.min(h) < 0, NEGATIVE_DEPTH)
