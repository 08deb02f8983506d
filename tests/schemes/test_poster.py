"""The poster's source discretisation, faithfully: what it balances and where it fails.

On the uniform lattice ``S_i = sum_j w_j Psi_ij`` is exactly zero and ``Xbar_i`` exists
wherever X varies, so the scheme balances the immersed lake up to round-off. Wherever X is
locally constant (a flat bottom) ``Xbar_i`` is 0/0; the guard sets ``Xbar_i = X_i`` and the
momentum residual is then exactly ``-g H^2 X^2 S_i``, which is not zero on disordered
particles with kernel-gradient weights; with the finite-volume-particle weights (``S_i = 0``
on any particle set, the default off the lattice) it is zero again. The tests below pin that
behaviour down.
"""

import numpy as np

import jaxsph
from conftest import EPS, run_steps
from conftest import zeroth_moment


def test_poster_balances_immersed_lake_on_lattice():
    p = jaxsph.setup("lake-immersed", 100, scheme="poster")
    h, q, _ = run_steps(p, 10_000)
    level = p.scene.notes["level"]
    H = h + np.asarray(p.params.topography)
    q_scale = level * np.sqrt(p.scene.g * level)
    # round-off only: tens of ulps of the problem's scales after 10 000 steps
    assert np.max(np.abs(H - level)) <= 64 * EPS * level
    assert np.max(np.abs(q)) <= 64 * EPS * q_scale


def test_poster_flat_region_residual_is_minus_g_H2_S_on_jittered_particles():
    p = jaxsph.setup("lake-immersed", 100, scheme="poster", jitter=0.4, seed=1, weights="sph")
    frozen = p.model.freeze(p.params)
    k = p.model.tendency(p.state0, frozen)
    S = np.asarray(zeroth_moment(frozen.operator))
    z = np.asarray(p.params.topography)
    level, g = p.scene.notes["level"], p.scene.g
    # flat, fully wet and far enough from the bump that every neighbour has Z = 0
    radius = p.model.neighbourhood.radius
    flat = (p.x < 8 - radius) | (p.x > 12 + radius)
    assert np.all(z[flat] == 0)
    expected = -g * level**2 * S[flat]
    scale = g * level**2 * np.max(np.abs(S))
    np.testing.assert_allclose(np.asarray(k.dq)[flat], expected, rtol=0, atol=64 * EPS * scale)
    # ... and S is far from zero there, so the lake starts moving
    assert np.max(np.abs(S[flat])) > 1e-3
    np.testing.assert_array_equal(np.asarray(k.dh), 0.0)


def test_poster_is_not_balanced_on_jittered_particles():
    p = jaxsph.setup("lake-immersed", 100, scheme="poster", jitter=0.4, seed=1, weights="sph")
    h, q, _ = run_steps(p, 2000)
    assert np.max(np.abs(q)) > 1e-3


def test_poster_balances_immersed_lake_on_jittered_particles_with_fvpm_weights():
    """Measured after 10 000 steps: max|H - H0| 1e-15, max|q| 3e-15 (kernel gradients: 0.2, 0.5)."""
    p = jaxsph.setup("lake-immersed", 100, scheme="poster", jitter=0.4, seed=1)
    assert p.model.weights.name == "fvpm"
    h, q, _ = run_steps(p, 10_000)
    level = p.scene.notes["level"]
    H = h + np.asarray(p.params.topography)
    assert np.max(np.abs(H - level)) <= 64 * EPS * level
    assert np.max(np.abs(q)) <= 64 * EPS * level * np.sqrt(p.scene.g * level)


def test_poster_on_lattice_flat_region_is_exactly_at_rest():
    """On the lattice S_i = 0 exactly, so flat wet regions (X = 1) give an exact zero."""
    p = jaxsph.setup("lake-immersed", 100, scheme="poster")
    frozen = p.model.freeze(p.params)
    S = np.asarray(zeroth_moment(frozen.operator))
    np.testing.assert_array_equal(S, 0.0)
    k = p.model.tendency(p.state0, frozen)
    radius = p.model.neighbourhood.radius
    flat = (p.x < 8 - radius) | (p.x > 12 + radius)
    np.testing.assert_array_equal(np.asarray(k.dq)[flat], 0.0)


def test_poster_wet_dry_shoreline_is_not_balanced():
    """Documented: at the emerged crest the guard/upwinding of the poster leaves a residual."""
    p = jaxsph.setup("lake-emerged", 100, scheme="poster")
    h, q, _ = run_steps(p, 2000)
    assert np.max(np.abs(q)) > 1e-4
    assert np.all(np.isfinite(h)) and h.min() >= 0
