"""Kernels, particle sets, neighbourhoods, pair weights and fluxes.

``--full`` adds the first moment at a second kernel ratio and the check that a wider
neighbourhood capacity changes no result."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from conftest import EPS, FULL
from jaxsph.space import neighbours
from jaxsph.space.boundaries import Periodic, Wall
from jaxsph.schemes.fluxes import hll, rusanov, wave_speeds
from jaxsph.space.kernels import KERNELS
from conftest import zeroth_moment
from jaxsph.space.operators import first_moment
from jaxsph.space.weights import KernelGradients
from jaxsph.space.particles import from_positions, jittered, lattice


@pytest.mark.parametrize("name", list(KERNELS))
def test_kernel_normalised_and_derivative_consistent(name):
    k = KERNELS[name]
    l = 0.7
    r = np.linspace(0, k.kappa * l, 200_001)
    w = np.asarray(k.value(jnp.asarray(r), l))
    assert abs(2 * np.trapezoid(w, r) - 1) < 1e-9
    assert float(k.value(k.kappa * l * 1.0001, l)) == 0.0
    dw = np.asarray(k.derivative(jnp.asarray(r), l))
    auto = np.asarray(jax.vmap(jax.grad(lambda x: k.value(x, l)))(jnp.asarray(r)))
    np.testing.assert_allclose(dw, auto, rtol=0, atol=1e3 * EPS / l**2)
    assert np.all(dw <= 0)
    # differentiable in the width: d/dl of int W = 0
    total = lambda ll: 2 * jnp.trapezoid(k.value(jnp.asarray(r) * ll / l, ll), jnp.asarray(r) * ll / l)  # noqa: E731
    assert abs(float(jax.grad(total)(l))) < 1e-8


@pytest.mark.parametrize("ratio, m1", [(1.3, 1.00998), pytest.param(2.0, 0.99609, marks=FULL)])
def test_first_moment_on_lattice_matches_design_and_correction_removes_it(ratio, m1):
    parts = lattice(100, (0.0, 1.0))
    nb = neighbours.build(parts, Wall(), Wall(), radius=2 * ratio * 0.01)
    raw = KernelGradients("none").operator(nb, KERNELS["wendland-c2"], ratio * 0.01, jnp.float64)
    np.testing.assert_allclose(np.asarray(first_moment(raw, nb, jnp.float64)), m1, atol=5e-6)
    corrected = KernelGradients("m1").operator(nb, KERNELS["wendland-c2"], ratio * 0.01, jnp.float64)
    np.testing.assert_allclose(np.asarray(first_moment(corrected, nb, jnp.float64)), 1.0, atol=8 * EPS)
    # S_i = sum_j w_j Psi_ij is exactly zero on the lattice, ghosts included
    np.testing.assert_array_equal(np.asarray(zeroth_moment(corrected)), 0.0)


def test_zeroth_moment_nonzero_on_jittered_particles():
    parts = jittered(100, (0.0, 1.0), 0.4, seed=0)
    nb = neighbours.build(parts, Wall(), Wall(), radius=0.026)
    op = KernelGradients("m1").operator(nb, KERNELS["wendland-c2"], 0.013, jnp.float64)
    assert np.max(np.abs(np.asarray(zeroth_moment(op)))) > 1.0


def test_particle_sets():
    p = lattice(10, (0.0, 2.0))
    np.testing.assert_allclose(p.x, 0.1 + 0.2 * np.arange(10))
    assert p.spacing == 0.2 and np.all(p.w == 0.2)
    j1, j2 = jittered(50, (0, 1), 0.4, seed=7), jittered(50, (0, 1), 0.4, seed=7)
    np.testing.assert_array_equal(j1.x, j2.x)
    assert np.all(np.abs(j1.x - lattice(50, (0, 1)).x) <= 0.4 / 50 + 1e-15)
    assert abs(j1.w.sum() - 1.0) < 1e-14 and np.all(j1.w > 0)


@pytest.mark.parametrize("call, message", [
    (lambda: jittered(10, (0, 1), -0.1), "non-negative"),
    (lambda: jittered(10, (0, 1), 0.5), "below 0.5"),
    (lambda: lattice(1, (0, 1)), "at least 2"),
    (lambda: from_positions([0.1, 0.5, 0.3], (0, 1)), "sorted"),
    (lambda: from_positions([0.1, np.nan], (0, 1)), "NaN"),
    (lambda: from_positions([0.0, 0.5], (0, 1)), "inside"),
])
def test_particle_errors(call, message):
    with pytest.raises(jaxsph.JaxsphError, match=message):
        call()


@pytest.mark.parametrize("bc", [Wall(), Periodic()])
@pytest.mark.parametrize("jitter", [0.0, 0.4])
def test_neighbourhood_covers_support(bc, jitter):
    parts = jittered(40, (0.0, 1.0), jitter, seed=1) if jitter else lattice(40, (0.0, 1.0))
    radius = 0.08
    nb = neighbours.build(parts, bc, bc, radius=radius)
    K, n = nb.offsets, nb.n
    x = nb.x
    assert np.all(np.diff(x) > 0)
    for i in range(K, K + n):
        close = np.nonzero(np.abs(x - x[i]) < radius)[0]
        assert close.min() >= i - K and close.max() <= i + K
    if isinstance(bc, Wall):
        np.testing.assert_allclose(x[:K], -parts.x[nb.left_source])
    else:
        np.testing.assert_allclose(x[:K], parts.x[nb.left_source] - 1.0)


def test_neighbourhood_errors():
    parts = lattice(5, (0.0, 1.0))
    with pytest.raises(jaxsph.JaxsphError, match="too few particles"):
        neighbours.build(parts, Wall(), Wall(), radius=2.0)
    with pytest.raises(jaxsph.JaxsphError, match="shorter than the particle spacing"):
        neighbours.build(parts, Wall(), Wall(), radius=0.05)
    with pytest.raises(jaxsph.JaxsphError, match="periodic at both ends"):
        neighbours.build(parts, Wall(), Periodic(), radius=0.3)


def test_kernel_support_wider_than_neighbourhood_is_refused():
    p = jaxsph.setup("dam-stoker", 50, ratio=1.3)
    wide = p.params._replace(kernel_width=p.params.kernel_width * 1.2)
    with pytest.raises(jaxsph.JaxsphError, match="wider than the neighbourhood"):
        p.rollout(5, params=wide)
    # inside jit/grad the check cannot raise: the rollout's status carries it to the caller
    status = jax.jit(lambda pr: p.rollout(5, params=pr).status)(wide)
    assert int(status.flags) & jaxsph.stepping.status.KERNEL_OVER_CAPACITY and int(status.step) == 0
    with pytest.raises(jaxsph.JaxsphError, match="kernel over capacity"):
        status.raise_if_failed()
    assert int(jax.jit(lambda pr: p.rollout(5, params=pr).status.flags)(p.params)) == 0
    # a problem built with room to spare accepts it
    q = jaxsph.setup("dam-stoker", 50, ratio=1.3, max_ratio=1.6)
    assert np.all(np.isfinite(np.asarray(q.rollout(5, params=wide).state.h)))


@FULL  # a second capacity of the same run (the default run: the refusal above)
def test_wider_capacity_does_not_change_results():
    a = jaxsph.setup("bump-subcritical", 60, jitter=0.3)
    b = jaxsph.setup("bump-subcritical", 60, jitter=0.3, max_ratio=2.5)
    assert b.model.neighbourhood.offsets > a.model.neighbourhood.offsets
    ha = np.asarray(a.rollout(100).state.h)
    hb = np.asarray(b.rollout(100).state.h)
    # the extra rows hold exact zeros; only the compiler's operation grouping (FMA
    # contraction) may differ between the two graphs: a few ulps after 100 steps
    np.testing.assert_allclose(ha, hb, rtol=64 * EPS, atol=0)


@pytest.mark.parametrize("flux", [hll, rusanov])
def test_fluxes_exact_on_equal_states(flux):
    rng = np.random.default_rng(0)
    H, u = rng.uniform(0.1, 3, 50), rng.uniform(-5, 5, 50)
    c = np.sqrt(9.81 * rng.uniform(0.05, 3, 50))
    phi = (jnp.asarray(H), jnp.asarray(H * u))
    f = (jnp.asarray(H * u), jnp.asarray(H * u * u + 0.5 * 9.81 * H * H))
    s_l, s_r = wave_speeds(jnp.asarray(u), jnp.asarray(c), jnp.asarray(u), jnp.asarray(c))
    out = flux(phi, phi, f, f, s_l, s_r)
    for a, b in zip(out, f):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_hll_is_upwind_for_supercritical_flow():
    phi_l, phi_r = (jnp.asarray(1.0), jnp.asarray(5.0)), (jnp.asarray(0.8), jnp.asarray(4.5))
    f_l = (phi_l[1], phi_l[1] ** 2 / phi_l[0] + 0.5 * 9.81 * phi_l[0] ** 2)
    f_r = (phi_r[1], phi_r[1] ** 2 / phi_r[0] + 0.5 * 9.81 * phi_r[0] ** 2)
    u_l, u_r = 5.0, 4.5 / 0.8
    s_l, s_r = wave_speeds(u_l, np.sqrt(9.81), u_r, np.sqrt(9.81 * 0.8))
    assert float(s_l) == 0.0
    out = hll(phi_l, phi_r, f_l, f_r, s_l, s_r)
    np.testing.assert_array_equal(np.asarray(out[0]), np.asarray(f_l[0]))
    np.testing.assert_array_equal(np.asarray(out[1]), np.asarray(f_l[1]))


@pytest.mark.parametrize("index", [[2, 1, 0], [0, 1, 2], [7, 8, 9], [9], [3, 1, 2], [4, 2, 0]],
                         ids=["mirror", "copy", "tail", "one", "unordered", "strided"])
def test_ghost_sources_taken_by_slices_equal_gathers(index):
    """``neighbours.take``: slices where the sources run by +-1, a gather otherwise; the same
    values either way, and the same gradients (a slice transposes to a pad, a gather to a
    scatter-add)."""
    v = jnp.arange(10.0) ** 2
    index = np.asarray(index)
    np.testing.assert_array_equal(neighbours.take(v, index), v[index])
    weights = jnp.arange(1.0, index.size + 1)
    grad = jax.grad(lambda v: jnp.sum(weights * neighbours.take(v, index)))(v)
    np.testing.assert_array_equal(grad, jax.grad(lambda v: jnp.sum(weights * v[index]))(v))
    sliced = "gather" not in str(jax.make_jaxpr(lambda v: neighbours.take(v, index))(v))
    assert sliced == (index.size == 1 or np.all(np.abs(np.diff(index)) == 1) and len(set(np.diff(index))) == 1)


def test_ghost_sources_are_slices_for_walls_and_periodic_ends():
    """The sources the neighbourhoods build (walls mirror, periodic ends copy) are runs, so no
    step of a rollout gathers."""
    for bc in ("dam-stoker", "simple-wave", "bump-subcritical"):
        p = jaxsph.setup(bc, 30, jitter=0.3, seed=1)
        nb = p.model.neighbourhood
        for index in (nb.left_source, nb.right_source):
            assert index.size == 1 or len(set(np.diff(index))) == 1 and abs(int(np.diff(index)[0])) == 1, (bc, index)
