"""Scheme ``poster``: a faithful reconstruction of the poster's source discretisation.

The mass line and the flux part are ``wb``'s on the flat system (without the pair datum), the
source is the poster's::

    dh_i/dt = - sum_j 2 w_j X_ij F^H_ij Psi_ij
    dq_i/dt = - sum_j 2 w_j X_ij F^Hu_ij Psi_ij + s_i
    s_i     = g sum_j w_j (hZ)_ij Psi_ij - 2 g Xbar_i H_i sum_j w_j (Z_ij - Ztilde_i) Psi_ij
    (hZ)_ij = X_ij (1 - X_ij) H_ij^2,  Z_ij = (1 - X_ij) H_ij,  Ztilde_i = (1 - X_i) H_i
    Xbar_i  = sum_j w_j X_ij^2 Psi_ij / (2 sum_j w_j (X_ij - X_i) Psi_ij)

with ``X_ij`` and ``H_ij`` upwind in ``F^H``. It is well balanced and conservative where ``Xbar_i``
exists. Guard (documented behaviour): where the denominator of ``Xbar_i`` is at round-off level,
``|den| <= POSTER_GUARD * sum_j w_j |Psi_ij|`` (``X`` locally constant, e.g. every flat-bottom
region), ``Xbar_i := X_i``. There the scheme leaves the residual ``-g H^2 X^2 S_i`` with
``S_i = sum_j w_j Psi_ij``: zero on the lattice, not on disordered particles. ``X = h / H`` needs
``H > 0``, so the scheme is not datum-free: it needs ``min Z >= 0``.

Not evaluated in blocks: its flat wet regions on the lattice are exactly at rest only where XLA
fuses its pair terms into its sums over the whole set (stored or blocked, ``dq`` is of order
``1e-17`` there; ``tests/schemes/test_poster.py``).

Reference: the poster (an SPH-FV hybrid after Vila's SPH-ALE, Vila 1999).
"""

from __future__ import annotations

import jax.numpy as jnp

from ..space.operators import PairOperator, abs_pair_sum, pair_sum
from ..space.weights import KernelGradients
from ._pairs import Fields, Tendency, cfl_rate, flat_flux, rows, upwind
from ._scheme import Scheme

#: relative size of the poster's ``Xbar`` denominator below which it counts as zero
POSTER_GUARD = 1e-12


def poster(f: Fields, op: PairOperator, g, flux) -> Tendency:
    """The poster's tendency (see the module docstring)."""
    K, n = op.offsets, op.n
    mass, mom, hz, dz_l, dz_r, x2, dx_l, dx_r, ones, lam = ([] for _ in range(10))
    for L, R in rows(f, K, n):
        f_h, f_hu, speed = flat_flux(L, R, g, flux)
        x = upwind(f_h, L.X, R.X)
        big_h = upwind(f_h, L.H, R.H)
        z_pair = (1.0 - x) * big_h
        mass.append(x * f_h)
        mom.append(x * f_hu)
        hz.append(x * (1.0 - x) * big_h * big_h)
        dz_l.append(z_pair - (1.0 - L.X) * L.H)
        dz_r.append(z_pair - (1.0 - R.X) * R.H)
        x2.append(x * x)
        dx_l.append(x - L.X)
        dx_r.append(x - R.X)
        ones.append(jnp.ones_like(x))
        lam.append(speed)
    X_i = f.X[K : K + n]
    H_i = f.H[K : K + n]
    numerator = pair_sum(op, x2, x2)
    denominator = 2.0 * pair_sum(op, dx_l, dx_r)
    scale = abs_pair_sum(op, ones)
    x_bar = jnp.where(
        jnp.abs(denominator) > POSTER_GUARD * scale,
        numerator / jnp.where(jnp.abs(denominator) > POSTER_GUARD * scale, denominator, 1.0),
        X_i,
    )
    source = g * pair_sum(op, hz, hz) - 2.0 * g * x_bar * H_i * pair_sum(op, dz_l, dz_r)
    return Tendency(
        -2.0 * pair_sum(op, mass, mass), -2.0 * pair_sum(op, mom, mom) + source, cfl_rate(op, lam)
    )


POSTER = Scheme("poster", poster, KernelGradients(),
                "the poster's source term; balanced where Xbar exists (lattice), not on disordered particles",
                datum_free=False, orders=(1,), claims=("positive", "mass"))
