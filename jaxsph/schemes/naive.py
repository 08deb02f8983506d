"""Scheme ``naive``: the consistent baseline that is not well balanced.

HLL (or Rusanov) on the physical system ``(h, q)`` and a pointwise source::

    dh_i/dt = - sum_j 2 w_j F^h_ij Psi_ij
    dq_i/dt = - sum_j 2 w_j F^q_ij Psi_ij - g h_i sum_j w_j (Z_j - Z_i) Psi_ij

Consistent, mass conservative, but its lake-at-rest error is of the order of the particle spacing:
it is what a study measures the price of balance against. At second order the fluxes see the
midpoint states where both particles are wet (:func:`jaxsph.schemes._pairs.reconstructed`).
"""

from __future__ import annotations

from ..space.weights import KernelGradients
from ._pairs import Fields, physical_flux
from ._scheme import Scheme
from .pairwise import PairTerms, pairwise


def naive_pair(L: Fields, R: Fields, g, flux, midpoints=None) -> PairTerms:
    """One stencil row's naive terms (a pair function of :mod:`jaxsph.schemes.pairwise`): the
    physical flux, and the pointwise source folded into the momentum term seen from each end,
    ``T_ij = F^q_ij + g/2 h_i (Z_j - Z_i)``, so that ``-2 sum_j w_j T_ij Psi_ij`` is the module
    docstring's momentum line."""
    Lr, Rr = (L, R) if midpoints is None else midpoints
    f_h, f_q, speed = physical_flux(Lr.h, Lr.u, Rr.h, Rr.u, g, flux)
    half_g = 0.5 * g
    return PairTerms(f_h, f_q + half_g * L.h * (R.Z - L.Z), f_q + half_g * R.h * (L.Z - R.Z), speed)


#: the naive tendency (see the module docstring)
naive = pairwise(naive_pair)


NAIVE = Scheme("naive", naive, KernelGradients(),
               "physical HLL + pointwise source; not well balanced (error O(dx))",
               orders=(1, 2), blocks=True, claims=("positive", "mass"))
