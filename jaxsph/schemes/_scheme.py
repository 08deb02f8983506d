"""What a scheme is to the rest of jaxsph: a named right-hand side and the facts a study needs."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from .._errors import JaxsphError

#: what a scheme may claim (``Scheme.claims``), and what each claim means; a study judges a
#: scheme against its own claims, not against another scheme's
CLAIMS = {
    "lake-at-rest": "a wet lake at rest, over any bed, stays at rest bit for bit on any particle set",
    "wet-dry-lake": "a lake at rest with dry banks (an emerged bed) stays at rest bit for bit",
    "moving-steady": "its own discrete moving steady states (constant discharge, no friction, all "
                     "particles wet and away from Froude 1) are kept to round-off",
    "positive": "depths stay non-negative under the CFL condition (CFL <= 1)",
    "mass": "mass is conserved to round-off (closed boundaries)",
}


@dataclass(frozen=True)
class Scheme:
    """A named space discretisation and the facts a study needs about it, among them what it
    claims (``claims``, names of :data:`CLAIMS`).

    ``tendency(fields, operator, g, flux[, pairs])`` returns the :class:`~jaxsph.schemes.Tendency`
    of the pair sums over the extended :class:`~jaxsph.schemes.Fields` (``pairs``: the midpoint
    states of a second-order reconstruction, for schemes with order 2 in ``orders``).
    """

    name: str
    tendency: Callable
    weights: object  # its default weight family (jaxsph.space.weights) on a lattice
    summary: str
    datum_free: bool = True  # uses differences of Z only: any datum, negative Z included
    share: Callable | None = None  # (fields, operator, g) -> per-particle reconstruction share
    orders: tuple = (1,)  # spatial orders it supports; declare (1, 2) where tendency(..., pairs)
    #                       takes the midpoint states of jaxsph.space.reconstruction.Muscl
    blocks: bool = False  # may be evaluated block by block over the particles (schemes.blocks):
    #                       only schemes whose tendency at a particle reads nothing beyond its
    #                       stencil, and whose exactness survives (poster's does not)
    threads_from: int | None = None  # forward runs of at least this many particles use every
    #                                   core (stepping.threads.threads_for); None: the size rule there
    native: bool = False  # its first-order HLL forward pass may run the compiled kernel
    #                       (schemes.wb_kernel.kernel_path decides where it does)
    claims: frozenset = frozenset()  # names of CLAIMS: what it promises (none unless declared)

    def __post_init__(self):
        claims = frozenset((self.claims,) if isinstance(self.claims, str) else self.claims)
        unknown = sorted(claims - set(CLAIMS))
        if unknown:
            raise JaxsphError(f"scheme {self.name!r}: unknown claims {unknown}; choose from {', '.join(CLAIMS)}")
        object.__setattr__(self, "claims", claims)
