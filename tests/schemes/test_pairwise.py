"""Schemes written pair by pair (:mod:`jaxsph.schemes.pairwise`): ``naive`` in that form gives its
module docstring's formula to round-off, and a pair function's claim can fail.

``hydrostatic`` and ``fv`` in pairwise form were compared with the full-level code they replaced
on 9dbf16d (4 scenes x orders 1, 2 x lattice and 30 % jitter, random states): bit for bit; their
exactness tests (lakes at rest, conservation) run on the pairwise form.

Per-particle quantities (``pairwise(pair, per_particle)``): hydrostatic with its surface read
from ``per_particle`` is hydrostatic bit for bit at both orders, ``per_particle`` runs once per
evaluation, a wrong length is refused in one line, and a rollout gradient goes through it.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from conftest import EPS, FULL
from jaxsph.schemes import Scheme, pairwise, reconstruction_terms
from jaxsph.schemes.hydrostatic import hydrostatic_pair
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


# -- per-particle quantities (pairwise(pair, per_particle)) ------------------------------------

def _surface(f, op, g):
    """The free surface ``H``, as a per-particle quantity."""
    return f.H


def _surface_pair(L, R, g, flux, midpoints, H_l, H_r):
    """hydrostatic's pair function with each particle's surface read from ``per_particle``."""
    return hydrostatic_pair(L._replace(H=H_l), R._replace(H=H_r), g, flux, midpoints)


SURFACE = Scheme("surface", pairwise(_surface_pair, _surface), KernelGradients(), "hydrostatic, H per particle",
                 orders=(1, 2))


def _random_state(p, seed=0):
    rng = np.random.default_rng(seed)
    return jaxsph.State(jnp.asarray(np.asarray(p.state0.h) * (1 + 0.2 * rng.random(p.model.n))),
                        jnp.asarray(0.1 * rng.standard_normal(p.model.n) * (np.asarray(p.state0.h) > 0)))


@pytest.mark.parametrize("order", [1, 2])
def test_a_per_particle_surface_is_hydrostatic_bit_for_bit(order):
    """The surface from ``per_particle`` instead of the fields: hydrostatic's tendency exactly, at
    rest and at a moved state, on a jittered emerged lake (wet/dry), at both orders."""
    mine, ref = (jaxsph.setup("lake-emerged", 60, scheme=s, jitter=0.3, seed=2, order=order)
                 for s in (SURFACE, "hydrostatic"))
    for state in (None, _random_state(ref)):
        a, b = mine.tendency(state), ref.tendency(state)
        for name in ("dh", "dq", "rate"):
            assert np.array_equal(np.asarray(getattr(a, name)), np.asarray(getattr(b, name))), name
    assert np.all(np.asarray(mine.tendency().dq) == 0)  # the lake at rest stays exact


def test_per_particle_runs_once_per_evaluation():
    """One Python call of ``per_particle`` per traced tendency, not one per stencil row."""
    calls = []

    def counted(f, op, g):
        calls.append(op.offsets)
        return f.H

    scheme = Scheme("counted", pairwise(_surface_pair, counted), KernelGradients(), "counted")
    p = jaxsph.setup("lake-emerged", 60, scheme=scheme, jitter=0.3)
    frozen = p.model.freeze(p.params)
    jax.make_jaxpr(lambda s: p.model.tendency(s, frozen))(p.state0)
    assert len(calls) == 1 and calls[0] > 1  # several rows, one call
    assert p.model.scheme.tendency.per_particle is counted and p.model.scheme.tendency.pair is _surface_pair


def test_a_per_particle_of_the_wrong_length_is_refused():
    """Interior values only (no ghosts): one JaxsphError line saying what length is wanted."""
    def interior(f, op, g):
        return f.H[op.offsets : op.offsets + op.n]

    scheme = Scheme("short", pairwise(_surface_pair, interior), KernelGradients(), "wrong length")
    p = jaxsph.setup("lake-emerged", 60, scheme=scheme)
    with pytest.raises(jaxsph.JaxsphError, match=r"per_particle 'interior' returned an array of shape "
                       r"\(60,\); .*extended set \(ghosts included\): length \d+") as err:
        p.tendency()
    assert "\n" not in str(err.value)


@FULL  # 40-100 s of compiling two order-2 gradients; the per-particle values: the tests above
def test_a_per_particle_scheme_has_a_finite_rollout_gradient():
    """``jax.grad`` of a rollout loss with respect to topography, at order 2 (SSP-RK2): finite,
    and equal to hydrostatic's."""
    def gradient(scheme):
        p = jaxsph.setup("lake-emerged", 40, scheme=scheme, jitter=0.3, order=2)
        start = _random_state(p, seed=3)

        def loss(z):
            out = p.rollout(3, state=start, params=p.params._replace(topography=z), dt=1e-3, integrator="ssprk2")
            return jnp.sum(out.state.h ** 2 + out.state.q ** 2)

        return np.asarray(jax.jit(jax.grad(loss))(p.params.topography))

    mine, ref = gradient(SURFACE), gradient("hydrostatic")
    assert np.all(np.isfinite(mine)) and np.max(np.abs(mine)) > 0
    np.testing.assert_allclose(mine, ref, rtol=0, atol=8 * EPS * np.max(np.abs(ref)))
