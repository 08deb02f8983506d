"""Scheme ``naive``: the consistent baseline that is not well balanced.

HLL (or Rusanov) on the physical system ``(h, q)`` and a pointwise source::

    dh_i/dt = - sum_j 2 w_j F^h_ij Psi_ij
    dq_i/dt = - sum_j 2 w_j F^q_ij Psi_ij - g h_i sum_j w_j (Z_j - Z_i) Psi_ij

Consistent, mass conservative, but its lake-at-rest error is of the order of the particle spacing:
it is what a study measures the price of balance against. At second order the fluxes see the
midpoint states where both particles are wet (:func:`jaxsph.schemes._pairs.reconstructed`).
"""

from __future__ import annotations

from .._stored import stored_then
from ..space.operators import PairOperator, pair_sum
from ..space.weights import KernelGradients
from ._pairs import Fields, Tendency, cfl_rate, physical_flux, reconstructed, rows
from ._scheme import Scheme


def naive(f: Fields, op: PairOperator, g, flux, pairs=None) -> Tendency:
    """The naive tendency (see the module docstring)."""
    K, n = op.offsets, op.n
    mass, mom, dz_l, dz_r, lam = [], [], [], [], []
    pair_rows = rows(f, K, n)
    for (L, R), rec in zip(pair_rows, pairs or [None] * len(pair_rows)):
        Lr, Rr = reconstructed(rec, L, R)
        f_h, f_q, speed = physical_flux(Lr.h, Lr.u, Rr.h, Rr.u, g, flux)
        mass.append(f_h)
        mom.append(f_q)
        dz_l.append(R.Z - L.Z)
        dz_r.append(L.Z - R.Z)
        lam.append(speed)

    def sums(terms):
        mass, mom, dz_l, dz_r, lam = terms
        source = -g * f.h[K : K + n] * pair_sum(op, dz_l, dz_r)
        return Tendency(
            -2.0 * pair_sum(op, mass, mass), -2.0 * pair_sum(op, mom, mom) + source, cfl_rate(op, lam)
        )

    return stored_then(sums, (mass, mom, dz_l, dz_r, lam), f.h)


NAIVE = Scheme("naive", naive, KernelGradients(),
               "physical HLL + pointwise source; not well balanced (error O(dx))",
               orders=(1, 2), blocks=True)
