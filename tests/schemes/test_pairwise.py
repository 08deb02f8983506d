"""Schemes written pair by pair (:mod:`jaxsph.schemes.pairwise`): ``naive`` in that form gives its
module docstring's formula to round-off, and a pair function's claim can fail.

``hydrostatic`` and ``fv`` in pairwise form were compared with the full-level code they replaced
on 9dbf16d (4 scenes x orders 1, 2 x lattice and 30 % jitter, random states): bit for bit; their
exactness tests (lakes at rest, conservation) run on the pairwise form.
"""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from conftest import EPS
from jaxsph.schemes import Scheme, pairwise, reconstruction_terms
from jaxsph.schemes._pairs import fields, physical_flux, rows
from jaxsph.space.operators import pair_sum
from jaxsph.space.weights import KernelGradients


def naive_by_its_docstring(problem, state):
    """``dq_i/dt = -sum_j 2 w_j F^q_ij Psi_ij - g h_i sum_j w_j (Z_j - Z_i) Psi_ij``, summed as
    two pair sums (the form ``naive`` had before it was written pair by pair)."""
    model = problem.model
    frozen = model.freeze(problem.params)
    h, q = model.extend(state)
    f = fields(h, q, frozen.topography, model.g)
    op, K, n = frozen.operator, frozen.operator.offsets, frozen.operator.n
    mom, dz_l, dz_r = [], [], []
    for L, R in rows(f, K, n):
        mom.append(physical_flux(L.h, L.u, R.h, R.u, model.g, model.flux)[1])
        dz_l.append(R.Z - L.Z)
        dz_r.append(L.Z - R.Z)
    return -2.0 * pair_sum(op, mom, mom) - model.g * f.h[K:K + n] * pair_sum(op, dz_l, dz_r)


@pytest.mark.parametrize("scene, jitter", [("bump-transcritical", 0.0), ("lake-emerged", 0.3), ("thacker", 0.3)])
def test_naive_pairwise_is_its_formula_to_round_off(scene, jitter):
    p = jaxsph.setup(scene, 60, scheme="naive", jitter=jitter, seed=1)
    rng = np.random.default_rng(0)
    state = jaxsph.State(jnp.asarray(np.asarray(p.state0.h) + 0.1 * rng.random(60)),
                         jnp.asarray(0.3 * rng.standard_normal(60)))
    dq = np.asarray(p.tendency(state).dq)
    reference = np.asarray(naive_by_its_docstring(p, state))
    scale = np.max(np.abs(reference))
    assert np.max(np.abs(dq - reference)) <= 8 * EPS * scale  # measured: at most 1.5 eps * scale


def _mean_bed_pair(L, R, g, flux, midpoints=None):
    """Hydrostatic reconstruction on the mean of the two beds: any common pair bed balances a wet
    pair at rest (equal ``h*``), but at a shoreline the dry bank's bed above the lake is
    averaged away and water flows onto it."""
    z_pair = 0.5 * (L.Z + R.Z)
    return reconstruction_terms(L, R, jnp.maximum(L.H - z_pair, 0.0), jnp.maximum(R.H - z_pair, 0.0), g, flux)


def test_a_pair_function_that_breaks_the_lake_is_caught():
    """The pair bed taken as the mean of the beds moves the emerged lake at its shoreline;
    hydrostatic's ``max`` keeps it exact (the check can fail)."""
    broken = Scheme("mean-bed", pairwise(_mean_bed_pair), KernelGradients(), "a broken pair bed")
    at_rest = jaxsph.setup("lake-emerged", 40, scheme=broken).tendency()
    assert np.max(np.abs(np.asarray(at_rest.dq))) > 1e-3  # measured: 9.0e-3 m^2/s^2
    kept = jaxsph.setup("lake-emerged", 40, scheme="hydrostatic").tendency()
    assert np.all(np.asarray(kept.dq) == 0) and np.all(np.asarray(kept.dh) == 0)
