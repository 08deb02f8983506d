"""Schemes ``hydrostatic`` and ``fv``: Audusse's hydrostatic reconstruction, per pair.

In each pair both states are brought to the pair's bed ``Z* = max(Z_i, Z_j)``:
``h*_k = max(0, H_k - Z*)``, velocity kept, and the physical flux of ``(h*, h* u)`` enters the mass
line and the momentum line in difference form::

    dh_i/dt = - sum_j 2 w_j F^h_ij Psi_ij
    dq_i/dt = - sum_j 2 w_j (F^q_ij - P(h*_i) - q_i u_i) Psi_ij

which equals ``F^q + g/2 (h_i^2 - h*_i^2) - (q_i^2/h_i + g h_i^2/2)``, written so that a pair at
rest gives an exact zero. Well balanced (lakes at rest, wet/dry included, on any particle set
whose weights are antisymmetric), mass conservative. At second order the reconstruction sees the
midpoint states and adds the centred term ``g/2 (h_i + h_i,ij)(H_i,ij - H_i)`` (Audusse et al.
2004, section 4).

``fv`` is the same pair terms with nearest-neighbour finite-volume weights on the Voronoi cells:
first-order finite volumes with hydrostatic reconstruction, the reference a practitioner would
pick instead.

Reference: E. Audusse, F. Bouchut, M.-O. Bristeau, R. Klein, B. Perthame, "A fast and stable
well-balanced scheme with hydrostatic reconstruction for shallow water flows", SIAM J. Sci.
Comput. 25 (2004).
"""

from __future__ import annotations

from ..space.weights import KernelGradients, Voronoi
from ._pairs import Fields, hydrostatic_depths, hydrostatic_inputs, pair_terms
from ._scheme import Scheme
from .pairwise import PairTerms, pairwise, reconstruction_terms


def hydrostatic_pair(L: Fields, R: Fields, g, flux, midpoints=None) -> PairTerms:
    """One stencil row's hydrostatic-reconstruction terms (see the module docstring; a pair
    function of :mod:`jaxsph.schemes.pairwise`)."""
    if midpoints is None:
        return reconstruction_terms(L, R, *hydrostatic_depths(L, R), g, flux)
    # Audusse et al. (2004) section 4: the centred term g/2 (h_i + h_i,ij)(H_i,ij - H_i)
    Lr, Rr = midpoints
    f_h, t_l, t_r, speed = pair_terms(hydrostatic_inputs(Lr, Rr, g), g, flux)
    t_l = t_l + 0.5 * g * (L.h + Lr.h) * (Lr.H - L.H)
    t_r = t_r + 0.5 * g * (R.h + Rr.h) * (Rr.H - R.H)
    return PairTerms(f_h, t_l - L.q * L.u, t_r - R.q * R.u, speed)


#: the hydrostatic-reconstruction tendency (see the module docstring)
hydrostatic = pairwise(hydrostatic_pair)
#: what hydrostatic and fv claim
CLAIMS = frozenset(("lake-at-rest", "wet-dry-lake", "positive", "mass"))


HYDROSTATIC = Scheme("hydrostatic", hydrostatic, KernelGradients(),
                     "Audusse hydrostatic reconstruction per pair; well balanced, mass conservative",
                     orders=(1, 2), blocks=True, claims=CLAIMS)
FV = Scheme("fv", hydrostatic, Voronoi(),
            "first-order finite volumes + hydrostatic reconstruction on the Voronoi cells",
            orders=(1, 2), blocks=True, claims=CLAIMS)
