"""Inflow boundaries deliver the discharge they prescribe (issue 33).

The number of conditions an inflow imposes follows the characteristics at the edge particle:
both depth and discharge while the edge is dry or supercritical towards the interior, the
discharge alone (depth from the interior) while it is subcritical. ``Inflow(q)`` without a depth
imposes the critical depth ``(q^2/g)^(1/3)`` where a depth is needed.

Runs: flat 10 m channel, first order, N <= 100, a wall at the far end (nothing leaves), so the
water in the channel is what the inflow delivered; tolerance 3 % of ``|q| t``.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from jaxsph import Inflow, Scene, Wall

G = 9.81
L = 10.0


def dry_channel(left, right, t_final):
    def initial(x, Z, dtype):
        return np.zeros(np.shape(x), dtype), np.zeros(np.shape(x), dtype)

    return Scene(name="inflow-test", description="dry flat channel fed by an inflow",
                 domain=(0.0, L), topography=lambda x: 0 * x, initial=initial,
                 left=left, right=right, kind="unsteady", t_final=t_final)


def delivered(scene, n):
    """Water in the channel at the end of the run (lattice: dx = L / n)."""
    r = jaxsph.simulate(scene, n)
    assert r.t == pytest.approx(scene.t_final)
    assert np.all(np.isfinite(np.asarray(r.h))) and np.all(np.isfinite(np.asarray(r.q)))
    return float(np.sum(np.asarray(r.h))) * L / n


@pytest.mark.parametrize("end", ["left", "right"])
def test_inflow_without_depth_fills_a_dry_channel(end):
    """Finding 1: ``Inflow(1.0)`` onto a dry bed took the ghost depth from the dry edge (0) and
    delivered nothing; now it enters at the critical depth and delivers ``q t`` (the right end's
    inflow into the domain is ``q < 0``)."""
    q, t = 1.0, 5.0
    left, right = (Inflow(q), Wall()) if end == "left" else (Wall(), Inflow(-q))
    mass = delivered(dry_channel(left, right, t), 50)
    assert mass == pytest.approx(q * t, rel=0.03), mass


@pytest.mark.parametrize("end", ["left", "right"])
def test_supercritical_inflow_keeps_delivering_after_the_box_fills(end):
    """Finding 2: ``Inflow(10, depth=0.5)`` (Froude 9) into a closed box: once the bore reflected
    by the far wall reaches the inflow the edge is subcritical, and imposing the supercritical
    state against deep still water delivered 60 m^2 of the prescribed 200 m^2 in 20 s; now the
    inflow imposes the discharge alone there."""
    q, h_in, t = 10.0, 0.5, 20.0
    left, right = (Inflow(q, depth=h_in), Wall()) if end == "left" else (Wall(), Inflow(-q, depth=h_in))
    mass = delivered(dry_channel(left, right, t), 100)
    assert mass == pytest.approx(q * t, rel=0.03), mass


def test_inflow_ghost_switches_on_the_edge_froude_number():
    """The ghost state from sub- and supercritical, dry and reversed edge states (``ghost(h_src,
    q_src, h_edge, q_edge, g)``; the discharge is never mirrored, so the right end's inflow is
    negative)."""
    h_src, q_src = jnp.array([1.0, 1.2, 1.4]), jnp.zeros(3)
    h_c = (2.5**2 / G) ** (1 / 3)
    sub, dry = (1.0, 0.5), (0.0, 0.0)
    sup = (0.5, 2.5)  # Froude 2.5 / 0.5 / sqrt(g 0.5) = 2.3
    assert not 2.5**2 >= G * 1.0**3 and 2.5**2 >= G * 0.5**3
    cases = [  # boundary, edge (h, q), expected ghost depth
        (Inflow(2.5, depth=0.7), sub, h_src),  # one characteristic enters: q alone
        (Inflow(2.5, depth=0.7), sup, 0.7),  # two enter: both
        (Inflow(2.5, depth=0.7), dry, 0.7),
        (Inflow(-2.5, depth=0.7), (0.5, -2.5), 0.7),  # a right end, supercritical into the domain
        (Inflow(2.5), sub, h_src),
        (Inflow(2.5), sup, h_c),
        (Inflow(2.5), dry, h_c),
        (Inflow(-2.5), dry, h_c),
        (Inflow(-2.5), (0.5, -2.5), h_c),
        (Inflow(2.5), (0.5, -2.5), h_src),  # supercritical out of the domain: not an inflow edge
        (Inflow(0.0), dry, h_src),  # no discharge: nothing changes
    ]
    for bc, (h_edge, q_edge), expected in cases:
        h, q = bc.ghost(h_src, q_src, h_edge, q_edge, G)
        np.testing.assert_allclose(h, np.broadcast_to(expected, (3,)), rtol=1e-15,
                                   err_msg=f"{bc!r} at edge {(h_edge, q_edge)}")
        np.testing.assert_array_equal(q, bc.discharge)
    assert math.isclose(h_c, 0.8604, rel_tol=1e-4)


def test_inflow_ghost_traces_and_has_finite_gradients():
    """Traced edge states (jit) and derivatives through the ghost depth: finite on both branches."""
    h_src = jnp.array([0.8, 0.9, 1.0])

    def total(h_src, h_edge, q_edge, bc):
        h, q = bc.ghost(h_src, jnp.zeros_like(h_src), h_edge, q_edge, G)
        return jnp.sum(h * h) + jnp.sum(q)

    for bc in (Inflow(2.5), Inflow(2.5, depth=0.7), Inflow(0.0)):
        for h_edge, q_edge in ((1.0, 0.5), (0.5, 2.5), (0.0, 0.0)):
            grads = jax.jit(jax.grad(total, argnums=(0, 1, 2)), static_argnums=3)(
                h_src, jnp.asarray(h_edge), jnp.asarray(q_edge), bc)
            for g in grads:
                assert np.all(np.isfinite(np.asarray(g))), (bc, h_edge, q_edge, grads)
