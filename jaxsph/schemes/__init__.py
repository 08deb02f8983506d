"""The schemes: the right-hand side ``dU_i/dt`` of the pair sums, one module per scheme.

Every scheme has the form ``dU_i/dt = -sum_j 2 w_j T_ij Psi_ij (+ source)`` with antisymmetric pair
weights ``Psi_ij`` (:mod:`jaxsph.space.weights`); its module states its mathematics and reference:

* :mod:`~jaxsph.schemes.wb` (default): exactly well balanced on any particle set, wet/dry too;
* :mod:`~jaxsph.schemes.poster`: the poster's own source term;
* :mod:`~jaxsph.schemes.naive`: physical flux and a pointwise source (not balanced);
* :mod:`~jaxsph.schemes.hydrostatic`: Audusse's hydrostatic reconstruction, and ``fv``;
* :mod:`~jaxsph.schemes.hydrodynamic`: fully well balanced (moving steady states).

What they share (the depths, the safe square root, the upwind choice, the pressure difference,
the pair inputs and sums) is in :mod:`jaxsph.schemes._pairs`; the two-point fluxes are in
:mod:`jaxsph.schemes.fluxes`. A scheme is a :class:`Scheme` value; adding one means a module and
one entry in :data:`SCHEMES`. A scheme written pair by pair needs only its pair function:
:func:`pairwise` (:mod:`jaxsph.schemes.pairwise`) does the rest.
"""

from __future__ import annotations

from .._defaults import DEFAULT_SCHEME
from .._errors import JaxsphError
from .._user_files import is_file_spec, load_named
from ._pairs import DRY_DEPTH, FILM_DEPTH, Fields, Tendency, fields
from ._scheme import CLAIMS, Scheme
from .pairwise import PairTerms, pairwise, reconstruction_terms
from .hydrodynamic import HYDRODYNAMIC
from .hydrostatic import FV, HYDROSTATIC
from .naive import NAIVE
from .poster import POSTER
from .wb import WB, WB_AUTODIFF, WB_XLA

#: the built-in schemes, by name
SCHEMES = {s.name: s for s in (WB, POSTER, NAIVE, HYDROSTATIC, HYDRODYNAMIC, FV)}
#: other implementations of a scheme in SCHEMES, by name: the same values (to round-off)
VARIANTS = {s.name: s for s in (WB_XLA, WB_AUTODIFF)}


def get_scheme(name: str | Scheme) -> Scheme:
    """A :class:`Scheme`: itself, a name of :data:`SCHEMES` or :data:`VARIANTS`, or a user's
    scheme from a Python file, ``"path/to/file.py:NAME"`` (the file runs with the user's rights;
    ``NAME`` is a :class:`Scheme` or a function of no arguments returning one)."""
    if isinstance(name, Scheme):
        return name
    if is_file_spec(name):
        return load_named(name, Scheme, "scheme")
    try:
        return SCHEMES[name] if name in SCHEMES else VARIANTS[name]
    except (KeyError, TypeError):
        raise JaxsphError(f"unknown scheme {name!r}; choose one of: {', '.join(SCHEMES)} "
                          f"(variants: {', '.join(VARIANTS)}), or path/to/file.py:NAME") from None


__all__ = ["CLAIMS", "DEFAULT_SCHEME", "DRY_DEPTH", "FILM_DEPTH", "Fields", "PairTerms", "SCHEMES", "Scheme", "Tendency",
           "pairwise", "reconstruction_terms",
           "VARIANTS", "WB_AUTODIFF", "WB_XLA", "fields", "get_scheme"]
