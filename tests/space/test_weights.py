"""Pair-weight families, and the finite-volume-particle weights in particular.

Tolerances: zeroth moments relative to ``sum_j w_j |Psi_ij|`` (the size of each term), 1e-13
(acceptance; measured 3e-15 to 1e-14); weights against an independent NumPy quadrature 1e-12
relative to the largest weight.

The default run checks the zeroth moment on one kernel and jitter, every family's symmetry, the
quadrature, the derivative in the kernel width, the defaults, sph and fv in a dry dam break,
and each family once in the lake at rest (each balanced scheme once). ``--full`` adds the other kernels and
jitters, the periodic and lattice moments, the momentum of a flat dam break, the convergence
study on jittered particles (bump-subcritical, N = 100 and 200, fvpm against sph) and the rest
of the scheme x family products.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from conftest import EPS, FULL, full_cases, run_steps
from jaxsph.space import neighbours
from jaxsph._errors import JaxsphError
from jaxsph.space.boundaries import Periodic, Wall
from jaxsph.space.kernels import KERNELS
from conftest import zeroth_moment
from jaxsph.space.operators import abs_pair_sum, first_moment
from jaxsph.space.particles import jittered, lattice
from jaxsph.schemes import SCHEMES
from jaxsph.space.weights import WEIGHTS, FiniteVolumeParticles, KernelGradients, Voronoi


def fvpm_operator(parts, kernel="wendland-c2", ratio=1.3, left=Wall(), right=Wall()):
    family = FiniteVolumeParticles()
    kern = KERNELS[kernel]
    width = ratio * parts.mean_spacing
    nb = neighbours.build(parts, left, right, radius=family.reach(kern, width))
    # one compiled program (op by op, its few dozen operations compile one by one per size)
    return nb, jax.jit(lambda w: family.operator(nb, kern, w, jnp.float64))(width)


def relative_zeroth_moment(op):
    ones = [jnp.ones(op.right_weighted.shape[1])] * op.offsets
    return np.abs(np.asarray(zeroth_moment(op))) / np.asarray(abs_pair_sum(op, ones))


@pytest.mark.parametrize("kernel, jitter", full_cases(
    [(k, j) for k in KERNELS for j in (0.0, 0.3, 0.45)],
    [("cubic-spline", 0.45)]))  # one kernel, the largest jitter; the rest: --full
def test_fvpm_zeroth_moment_vanishes(kernel, jitter):
    parts = jittered(120, (0.0, 3.0), jitter, seed=3)
    _, op = fvpm_operator(parts, kernel)
    assert relative_zeroth_moment(op).max() <= 1e-13
    # kernel gradients on the same particles do not have it (the poster's loss of consistency)
    if jitter:
        family = KernelGradients()
        width = 1.3 * parts.mean_spacing
        nb = neighbours.build(parts, Wall(), Wall(), radius=family.reach(KERNELS[kernel], width))
        assert relative_zeroth_moment(family.operator(nb, KERNELS[kernel], width, jnp.float64)).max() > 1e-2


@FULL  # periodic ends (the default run: walls above)
def test_fvpm_zeroth_moment_vanishes_periodic():
    _, op = fvpm_operator(jittered(80, (0.0, 1.0), 0.45, seed=1), left=Periodic(), right=Periodic())
    assert relative_zeroth_moment(op).max() <= 1e-13


@pytest.mark.parametrize("family", list(WEIGHTS.values()), ids=list(WEIGHTS))
def test_every_family_is_antisymmetric(family):
    """``w_i w_j Psi_ij`` seen from either end of a pair is the same number up to round-off."""
    parts = jittered(60, (0.0, 1.0), 0.4, seed=2)
    kern, width = KERNELS["wendland-c2"], 1.3 / 60
    reach = family.reach(kern, width)
    nb = (neighbours.build(parts, Wall(), Wall(), offsets=1) if reach is None
          else neighbours.build(parts, Wall(), Wall(), radius=reach))
    op = jax.jit(lambda w: family.operator(nb, kern, w, jnp.float64))(width)
    K, n = nb.offsets, nb.n
    vol = np.concatenate([np.asarray(op.volumes)[nb.left_source], np.asarray(op.volumes),
                          np.asarray(op.volumes)[nb.right_source]])
    seen_by_left = vol[None, : n + K] * np.asarray(op.right_weighted)
    seen_by_right = np.stack([vol[k : k + n + K] for k in range(1, K + 1)]) * np.asarray(op.left_weighted)
    np.testing.assert_allclose(seen_by_left, seen_by_right, rtol=4 * EPS, atol=0)
    assert np.all(np.asarray(op.right_weighted) >= 0)


def _reference_fvpm(x_ext, kernel, width, n_lo, n_hi, nodes=24):
    """Independent NumPy quadrature of beta_ij and w_i for the particles n_lo <= i < n_hi."""
    R = kernel.support(width)
    cuts = np.unique(np.clip(np.concatenate([x_ext, x_ext - R, x_ext + R]
                                            + [x_ext + s * c * width for c in kernel.knots for s in (-1, 1)]),
                             x_ext[0], x_ext[-1]))
    t, om = np.polynomial.legendre.leggauss(nodes)
    xq = (0.5 * (cuts[1:] + cuts[:-1]))[:, None] + 0.5 * np.diff(cuts)[:, None] * t
    wq = (0.5 * np.diff(cuts)[:, None] * om).ravel()
    xq = xq.ravel()
    r = xq[:, None] - x_ext[None, :]
    W = np.asarray(kernel.value(jnp.asarray(np.abs(r)), width))
    dW = np.sign(r) * np.asarray(kernel.derivative(jnp.asarray(np.abs(r)), width))
    S, dS = W.sum(1, keepdims=True), dW.sum(1, keepdims=True)
    psi, dpsi = W / S, (dW * S - W * dS) / S**2
    beta = np.einsum("q,qi,qj->ij", wq, psi, dpsi)
    beta = beta - beta.T
    return beta[n_lo:n_hi], (wq[:, None] * psi).sum(0)[n_lo:n_hi]


def test_fvpm_matches_an_independent_quadrature():
    parts = jittered(40, (0.0, 1.0), 0.35, seed=9)
    nb, op = fvpm_operator(parts, "cubic-spline")
    K, n = nb.offsets, nb.n
    beta_ref, vol_ref = _reference_fvpm(nb.x, KERNELS["cubic-spline"], 1.3 / 40, K, K + n)
    np.testing.assert_allclose(np.asarray(op.volumes), vol_ref, rtol=1e-12, atol=0)
    assert abs(float(np.sum(op.volumes)) - 1.0) <= 8 * EPS  # mirror ghosts: the volumes tile [a, b]
    vol = np.asarray(op.volumes)
    scale = np.abs(beta_ref).max()
    for k in range(1, K + 1):
        for p in range(n):  # pair (interior p, p + k) in extended indices (K + p, K + p + k)
            ours = 2 * vol[p] * float(op.right_weighted[k - 1, K + p])
            assert abs(ours - beta_ref[p, K + p + k]) <= 1e-12 * scale


@FULL  # the lattice (the default run: the quadrature above on jittered particles)
def test_fvpm_first_moment_is_one_on_the_lattice():
    nb, op = fvpm_operator(lattice(100, (0.0, 1.0)))
    np.testing.assert_allclose(np.asarray(first_moment(op, nb, jnp.float64)), 1.0, rtol=0, atol=64 * EPS)
    np.testing.assert_allclose(np.asarray(op.volumes), 0.01, rtol=0, atol=16 * EPS * 0.01)


def test_fvpm_differentiable_in_kernel_width():
    parts = jittered(50, (0.0, 1.0), 0.3, seed=0)
    family, kern = FiniteVolumeParticles(), KERNELS["wendland-c2"]
    nb = neighbours.build(parts, Wall(), Wall(), radius=family.reach(kern, 1.5 / 50))

    def size(width):
        op = family.operator(nb, kern, width, jnp.float64)
        return jnp.sum(op.right_weighted**2) + jnp.sum(op.volumes**3)

    size = jax.jit(size)
    l, step = 1.3 / 50, 1e-6 / 50
    ad = float(jax.grad(size)(l))
    fd = (float(size(l + step)) - float(size(l - step))) / (2 * step)
    assert abs(ad - fd) <= 1e-6 * abs(fd)


def test_default_weights_follow_the_particle_set():
    assert jaxsph.setup("dam-stoker", 50).model.weights.name == "sph"
    assert jaxsph.setup("dam-stoker", 50, jitter=0.3).model.weights.name == "fvpm"
    assert jaxsph.setup("dam-stoker", 50, jitter=0.3, scheme="fv").model.weights.name == "fv"
    assert jaxsph.setup("dam-stoker", 50, jitter=0.3, weights="sph").model.weights.name == "sph"
    assert jaxsph.setup("dam-stoker", 50, weights=Voronoi()).model.neighbourhood.offsets == 1
    p = jaxsph.setup("dam-stoker", 50, jitter=0.3, correction="none")
    assert p.model.weights == KernelGradients("none")
    r = jaxsph.simulate("dam-stoker", 60, jitter=0.3, t_final=0.5)
    assert r.weights == "fvpm"
    np.testing.assert_array_equal(r.w, jaxsph.setup("dam-stoker", 60, jitter=0.3).w)
    assert not np.array_equal(r.w, jittered(60, (0.0, 10.0), 0.3).w)  # fvpm volumes, not Voronoi


@pytest.mark.parametrize("options, words", [
    (dict(weights="magic"), "unknown weights"),
    (dict(weights="fvpm", correction="none"), "correction"),
    (dict(weights="fv", correction="none"), "correction"),
])
def test_bad_weight_choices_are_refused(options, words):
    with pytest.raises(JaxsphError, match=words):
        jaxsph.setup("dam-stoker", 50, **options)


def test_weight_values_and_corrections_are_respected_or_refused():
    assert jaxsph.setup("dam-stoker", 40, weights=KernelGradients("none")).model.weights == KernelGradients("none")
    with pytest.raises(JaxsphError, match="contradicts"):
        jaxsph.setup("dam-stoker", 40, weights=KernelGradients("m1"), correction="none")
    with pytest.raises(JaxsphError, match="kernel-gradient"):
        jaxsph.setup("dam-stoker", 40, scheme="fv", correction="none")
    with pytest.raises(JaxsphError, match="nodes"):
        FiniteVolumeParticles("a")


def test_fvpm_refuses_a_gap_no_kernel_covers():
    x = np.sort(np.random.default_rng(1).uniform(0, 10, 30))  # largest gap 1.75 > 2R = 0.87
    with pytest.raises(JaxsphError, match="gap"):
        jaxsph.setup("dam-stoker", particles=jaxsph.from_positions(x, (0.0, 10.0)))
    # kernel gradients vanish beyond R: the same gap would cut the channel in two
    with pytest.raises(JaxsphError, match="does not reach the neighbouring particles"):
        jaxsph.setup("dam-stoker", particles=jaxsph.from_positions(x, (0.0, 10.0)), weights="sph")
    jaxsph.setup("dam-stoker", particles=jaxsph.from_positions(x, (0.0, 10.0)), weights="fv")


def test_fvpm_refuses_a_kernel_wider_than_its_neighbourhood():
    p = jaxsph.setup("dam-stoker", 50, weights="fvpm", jitter=0.2)
    with pytest.raises(JaxsphError, match="wider than the neighbourhood"):
        p.model.operator(1.5 * p.params.kernel_width)


@pytest.mark.parametrize("weights", [pytest.param("fvpm", marks=FULL), pytest.param("sph", marks=FULL)])
def test_momentum_of_a_flat_dam_break_with_walls(weights):
    """Before the waves reach the walls, d/dt sum_i w_i q_i = g (h_L^2 - h_R^2) / 2 exactly (the
    wall forces), if the pair sums conserve momentum: they do with fvpm (S_i = 0), not with sph on
    jittered particles."""
    p = jaxsph.setup("dam-stoker", 200, jitter=0.3, seed=4, weights=weights)
    n_steps = 60
    h, q, t = run_steps(p, n_steps)
    assert t < 10.0  # the rarefaction head (0.22 m/s) has not reached the wall at 0
    expected = 0.5 * 9.81 * (0.005**2 - 0.001**2) * t
    error = abs(float(np.sum(p.w * q)) - expected)
    scale = 0.5 * 9.81 * 0.005**2 * t
    if weights == "fvpm":
        assert error <= 1e-12 * scale
    else:
        assert error > 1e-6 * scale


@pytest.fixture(scope="module")
def jittered_bump_errors():
    errors = {}
    for weights in ("fvpm", "sph"):
        for n in (100, 200):
            errors[weights, n] = jaxsph.simulate("bump-subcritical", n, jitter=0.3, seed=0,
                                                 weights=weights).l1_error()
    return errors


@FULL  # a convergence study, four runs to steady state (the default run: the zeroth moment above)
def test_wb_converges_on_jittered_particles_with_fvpm(jittered_bump_errors):
    e = jittered_bump_errors
    assert np.log2(e["fvpm", 100] / e["fvpm", 200]) >= 0.8
    assert e["fvpm", 200] < 4e-3


@FULL  # the defect itself (S_i != 0) is checked by default in test_fvpm_zeroth_moment_vanishes
def test_wb_does_not_converge_on_jittered_particles_with_kernel_gradients(jittered_bump_errors):
    e = jittered_bump_errors
    assert e["sph", 200] > e["sph", 100] > 10 * e["fvpm", 100]


#: sph and fv once (fvpm on jittered particles: the lake below and the defaults above; the rest: --full)
FAMILY_DEFAULT = [("hydrostatic", "sph"), ("poster", "fv")]


@pytest.mark.parametrize("scheme, weights", full_cases([(s, w) for s in SCHEMES for w in WEIGHTS], FAMILY_DEFAULT))
def test_every_scheme_runs_with_every_family(scheme, weights):
    """A dry dam break on jittered particles: finite, non-negative, mass to round-off."""
    p = jaxsph.setup("dam-ritter", 80, scheme=scheme, weights=weights, jitter=0.3, seed=1)
    assert p.model.weights.name == weights
    h, q, _ = run_steps(p, 100)
    assert np.all(np.isfinite(h)) and np.all(np.isfinite(q)) and h.min() >= 0.0
    m0 = float(np.sum(p.w * np.asarray(p.state0.h)))
    assert abs(float(np.sum(p.w * h)) - m0) <= 1e-13 * m0


@pytest.mark.parametrize("scheme, weights", full_cases(
    [(s, w) for s in ("wb", "hydrostatic", "hydrodynamic") for w in WEIGHTS],
    [("wb", "sph"), ("hydrostatic", "fvpm"), ("hydrodynamic", "fv")]))  # each family and scheme once
def test_balanced_schemes_stay_exact_with_every_family(scheme, weights):
    p = jaxsph.setup("lake-emerged", 80, scheme=scheme, weights=weights, jitter=0.4, seed=2)
    h, q, _ = run_steps(p, 1000)
    np.testing.assert_array_equal(h, np.asarray(p.state0.h))
    np.testing.assert_array_equal(q, 0.0)
