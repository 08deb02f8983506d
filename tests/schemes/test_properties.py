"""Property-based tests (hypothesis, derandomized, bounded): statements that must hold for
*every* admissible input, checked on inputs drawn at random.

* Lake at rest: for the balanced schemes the state is unchanged bit for bit after a few CFL
  steps (``q`` stays exactly 0, ``h`` and so ``H = h + Z`` exactly as at the start where wet,
  dry stays dry), for random topographies (smooth sums of bumps, piecewise-constant steps,
  both; partly emerged where the level lies below the highest bed) and random kernel widths.
* Positivity: one step under the CFL rule keeps ``h >= 0`` from random admissible states (exact
  zeros, films of 1e-12 to 1e-6 m, bounded velocities) for every scheme and integrator
  (quick tier: Euler for every scheme, SSP-RK2 for poster and fv, SSP-RK3 for fv; the rest and
  wb with ``fvpm`` weights with ``--full``).
* Mass: with walls at both ends ``sum_i w_i h_i`` changes by round-off only over several steps.

The shrunk counterexamples of failures found (and mended) are kept as explicit examples; see
the comment above ``KNOWN_FAILURES``.

Cost: a particle set fixes the compiled program (its neighbourhood is static), so each test
builds its models once, on a fixed number of particles, and hypothesis draws the topography,
the level, the state, the kernel width and the CFL number as *values* into them. The particle
sets are, per scheme, a 45 %-jittered set with its own seed (the lattice is covered by
tests/test_lake_at_rest.py).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st

import jaxsph
from jaxsph.stepping import cfl_attempt
from conftest import EPS, FULL
from jaxsph.model import Params, State, make_model
from jaxsph.scenes import exact_rest_depth

N = 24
DOMAIN = (0.0, 1.0)
DX = (DOMAIN[1] - DOMAIN[0]) / N
MIN_RATIO, MAX_RATIO = 1.0, 1.4  # kernel width l = ratio * dx, drawn in this range
G = 9.81
BALANCED = ("wb", "hydrostatic", "fv", "hydrodynamic")
LAYOUTS = ("lattice", "jittered")


def _settings(examples, shrink=True):
    phases = [Phase.explicit, Phase.reuse, Phase.generate] + ([Phase.shrink] if shrink else [])
    return settings(derandomize=True, max_examples=examples, deadline=None, database=None,
                    phases=phases, suppress_health_check=[HealthCheck.too_slow])


def particle_set(layout: str, scheme: str):
    """The lattice, or a 45 %-jittered set whose seed depends on the scheme (so the schemes see
    different disordered sets at no extra compilation)."""
    if layout == "lattice":
        return jaxsph.lattice(N, DOMAIN)
    return jaxsph.jittered(N, DOMAIN, jitter=0.45, seed=1 + sorted(jaxsph.SCHEMES).index(scheme))


@functools.cache
def model(scheme: str, layout: str, weights=None):
    """Walls at both ends, default weights (``sph`` on the lattice, ``fvpm`` when jittered)."""
    return make_model(particle_set(layout, scheme), scheme, jaxsph.Wall(), jaxsph.Wall(),
                      max_width=MAX_RATIO * DX, weights=weights)


@functools.cache
def lake_rollout(scheme: str, layout: str, n_steps: int):
    """Jitted ``(state, params) -> state`` after ``n_steps`` CFL steps (Euler)."""
    m = model(scheme, layout)
    return jax.jit(lambda state, params: jaxsph.rollout(m, state, params, n_steps).state)


@functools.cache
def one_step(scheme: str, integrator: str, weights: str):
    """Jitted ``(state, params, cfl) -> (state, volumes)`` after one CFL step on the jittered
    set, as the drivers take it (:func:`jaxsph.stepping.cfl_attempt`: attempts are retried with a
    shorter step until every stage obeys the CFL condition); ``volumes`` are the weight
    family's at the given kernel width (for masses)."""
    m = model(scheme, "jittered", weights)

    @jax.jit
    def advance(state, params, cfl):
        frozen = m.freeze(params)

        def attempt(carry):
            _, shrink, _ = carry
            a = cfl_attempt(m, frozen, state, 0.0, shrink, integrator=integrator, cfl=cfl)
            return a.out.state, a.shrink, a.accepted

        start = (state, jnp.ones((), jnp.float64), jnp.asarray(False))
        new, _, _ = jax.lax.while_loop(lambda c: ~c[2], attempt, start)
        return new, frozen.operator.volumes

    return advance


# -- strategies ---------------------------------------------------------------------------

def _unit(lo=0.0, hi=1.0):
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def topographies(draw, x):
    """``Z(x) >= 0``: a sum of Gaussian bumps, a piecewise-constant step profile, or both."""
    kind = draw(st.sampled_from(["smooth", "steps", "both"]))
    z = np.full_like(x, draw(_unit(0.0, 0.2)))
    if kind in ("smooth", "both"):
        for _ in range(draw(st.integers(1, 3))):
            a, c, s = draw(_unit(0.0, 0.6)), draw(_unit()), draw(_unit(0.05, 0.3))
            z = z + a * np.exp(-(((x - c) / s) ** 2))
    if kind in ("steps", "both"):
        for _ in range(draw(st.integers(1, 3))):
            edge, jump = draw(_unit(0.05, 0.95)), draw(_unit(-0.3, 0.3))
            z = z + np.where(x >= edge, jump, 0.0)
        z = z - min(0.0, float(z.min()))  # keep min Z >= 0 (scheme poster needs it)
    return z


GRID = 2.0**-30  # lake beds and levels on this grid: h = level - Z and h + Z are then exact


@st.composite
def lakes(draw, x):
    """``(Z, level)``; the level lies between 20 % of the bed's range above its lowest point
    (partly emerged) and 50 % above its highest point (fully wet).

    Both are rounded to multiples of ``2^-30`` (values below 4 then carry at most 32
    significant bits), so that a depth with ``fl(h + Z) == level`` exists at every wet
    particle. For arbitrary float64 beds it need not: where ``Z`` has one bit below the last
    bit of ``level`` (and ``h`` lies in ``level``'s binade), every ``h + Z`` is a rounding tie,
    and ``exact_rest_depth`` then misses the level by an ulp (1840 of 20 000 random beds).
    """
    z = np.round(draw(topographies(x)) / GRID) * GRID
    lo, hi = float(z.min()), float(z.max())
    span = max(hi - lo, 0.1)
    return z, round((lo + draw(_unit(0.2, 1.5)) * span) / GRID) * GRID


@st.composite
def admissible_states(draw, x, u_max=3.0):
    """``(h, q, Z)``: each particle dry (``h = q = 0``), a film (``h`` in ``[1e-12, 1e-6]``) or
    wet (``h`` in ``[1e-3, 1]``), velocity ``|u| <= u_max`` where not dry."""
    kinds = draw(st.lists(st.sampled_from(["dry", "film", "wet"]), min_size=N, max_size=N))
    films = 10.0 ** np.array(draw(st.lists(_unit(-12, -6), min_size=N, max_size=N)))
    wet = np.array(draw(st.lists(_unit(1e-3, 1.0), min_size=N, max_size=N)))
    u = np.array(draw(st.lists(_unit(-u_max, u_max), min_size=N, max_size=N)))
    kinds = np.array(kinds)
    h = np.where(kinds == "dry", 0.0, np.where(kinds == "film", films, wet))
    return h, h * u, draw(topographies(x))


def ratios():
    return _unit(MIN_RATIO, MAX_RATIO)


def params_for(z, ratio):
    return Params(topography=jnp.asarray(z, jnp.float64), kernel_width=jnp.asarray(ratio * DX, jnp.float64))


def state_for(h, q):
    return State(jnp.asarray(h, jnp.float64), jnp.asarray(q, jnp.float64))


# -- lake at rest -------------------------------------------------------------------------

LAKE_STEPS = 5


@pytest.mark.parametrize("layout", ["jittered"])  # the lattice: tests/test_lake_at_rest.py (CI time)
@pytest.mark.parametrize("scheme", BALANCED)
def test_lake_at_rest_is_exact(scheme, layout):
    m = model(scheme, layout)
    x = m.particles.x
    run = lake_rollout(scheme, layout, LAKE_STEPS)

    @_settings(12)
    @given(lake=lakes(x), ratio=ratios())
    def check(lake, ratio):
        z, level = lake
        h0 = exact_rest_depth(z, level)
        wet = h0 > 0
        assert np.all(h0[wet] + z[wet] == level) and np.all(z[~wet] >= level)
        out = run(state_for(h0, np.zeros(N)), params_for(z, ratio))
        h, q = np.asarray(out.h), np.asarray(out.q)
        np.testing.assert_array_equal(q, 0.0)
        np.testing.assert_array_equal(h, h0)  # so H = h + Z == level exactly where wet
        np.testing.assert_array_equal(h[~wet], 0.0)

    check()


# -- positivity ---------------------------------------------------------------------------

INTEGRATORS = ("euler", "ssprk2", "ssprk3")


def _receding():
    """Counterexample found by this test (shrunk): a dry particle at the left wall beside one
    wet particle moving away from it (h = 0.3125 m, u = 3 m/s), flat bed."""
    h, q = np.zeros(N), np.zeros(N)
    h[1], q[1] = 0.3125, 0.9375
    return h, q, np.zeros(N)


def _receding_right_of_dry():
    """Counterexample found by this test (shrunk) for fv: one wet particle (h = 1/64 m)
    moving left at 1 m/s, dry elsewhere, flat bed; the dry particle to its right gets h < 0."""
    h, q = np.zeros(N), np.zeros(N)
    h[5], q[5] = 0.015625, -0.015625
    return h, q, np.zeros(N)


def _receding_film():
    """Counterexample found by this test for fv with ssprk3: a film h_13 = 1e-6 m moving left
    at 1 m/s, dry elsewhere, flat bed."""
    h, q = np.zeros(N), np.zeros(N)
    h[13], q[13] = 1e-6, -1e-6
    return h, q, np.zeros(N)


def _film_below_a_step():
    """Counterexample found by this test (shrunk): one film h_7 = 1e-6 m, everything else dry,
    at rest, on a step Z = 0 | 0.25 m between particles 5 and 6."""
    h = np.zeros(N)
    h[7] = 1e-6
    return h, np.zeros(N), np.where(np.arange(N) >= 6, 0.25, 0.0)


# Mended (once xfail here, counterexamples kept below as explicit examples):
# * a dry particle beside a receding wet one got h = -3e-20 .. -8e-18 m after one step
#   (round-off of a non-negative update; every CFL, most schemes, Euler included):
#   jaxsph.stepping.integrators.drop_round_off sets such values to 0;
# * the multi-stage integrators at a wet/dry front: the film below a step gave h_6 = -7.6e2 m
#   (poster, ssprk3), -2.8 m (poster, ssprk2), h_7 = -6.8e-4 and -2.2e-3 m (naive, ssprk2 /
#   ssprk3) in a step whose later stages broke the CFL condition: jaxsph.stepping.cfl_attempt
#   retries such a step with a shorter one.
KNOWN_FAILURES: dict = {}
# every scheme with its own weights (kernel gradients for the SPH schemes), and the default
# scheme with the default weights off the lattice
CASES = [(s, i, "own") for s in jaxsph.SCHEMES for i in INTEGRATORS] + [("wb", "euler", "fvpm")]


def _key(case):
    return case[:2] if case[2] == "own" else case


def _default_run(case):
    """The quick tier: Euler for every scheme (whose one-step programs the mass test applies
    too), SSP-RK2 for poster and fv (the schemes whose counterexamples above came from the
    multi-stage integrators) and SSP-RK3 for fv; the rest, and wb with ``fvpm`` weights, with
    ``--full`` (a second case of the same property)."""
    scheme, integrator, weights = case
    if weights != "own":
        return False
    return integrator == "euler" or (integrator, scheme) in (("ssprk2", "poster"), ("ssprk2", "fv"), ("ssprk3", "fv"))


CASES = [pytest.param(*c, marks=([pytest.mark.xfail(strict=True, reason=KNOWN_FAILURES[_key(c)])]
                                 if _key(c) in KNOWN_FAILURES else []) + ([] if _default_run(c) else [FULL]))
         for c in CASES]


@pytest.mark.parametrize("scheme, integrator, weights", CASES)
def test_one_cfl_step_keeps_depth_non_negative(scheme, integrator, weights):
    """From any admissible state, one step with ``dt = CFL / max rate``, ``CFL <= 1``, gives
    ``h >= 0`` everywhere (and finite values): 45 %-jittered particles, the scheme's own weight
    family (kernel gradients for the SPH schemes) and, for wb with Euler, ``fvpm``."""
    family = jaxsph.get_scheme(scheme).weights.name if weights == "own" else weights
    advance = one_step(scheme, integrator, family)
    x = model(scheme, "jittered", family).particles.x

    # a known failure is not shrunk (the counterexamples above were)
    @_settings(15, shrink=_key((scheme, integrator, weights)) not in KNOWN_FAILURES)
    @given(state=admissible_states(x), ratio=ratios(), cfl=_unit(0.05, 1.0))
    @example(state=_receding(), ratio=1.0, cfl=0.9)
    @example(state=_receding_right_of_dry(), ratio=1.0, cfl=1.0)
    @example(state=_receding_film(), ratio=1.0, cfl=0.5)
    @example(state=_film_below_a_step(), ratio=1.0, cfl=1.0)
    def check(state, ratio, cfl):
        h, q, z = state
        out, _ = advance(state_for(h, q), params_for(z, ratio), jnp.asarray(cfl, jnp.float64))
        h1, q1 = np.asarray(out.h), np.asarray(out.q)
        assert np.all(np.isfinite(h1)) and np.all(np.isfinite(q1))
        assert h1.min() >= 0.0, f"h < 0 at particle {int(np.argmin(h1))}: {h1.min():.3e}"

    check()


# -- mass ---------------------------------------------------------------------------------

MASS_STEPS = 5
MASS_CASES = [(s, jaxsph.get_scheme(s).weights.name) for s in jaxsph.SCHEMES] + [("wb", "fvpm")]


@pytest.mark.parametrize("scheme, weights", [pytest.param(*c, marks=FULL) if c == ("wb", "fvpm") else c
                                             for c in MASS_CASES])  # wb with fvpm weights: --full
def test_mass_is_conserved_with_walls(scheme, weights):
    """Walls at both ends, several Euler CFL steps from a random admissible state (the one-step
    programs of the positivity test, applied in turn): ``|sum w h (after) - sum w h (before)|
    <= 4 * steps * N * eps * L * max h``, since each step rounds every ``h_i`` once and the
    pair sums cancel only up to round-off."""
    advance = one_step(scheme, "euler", weights)
    x = model(scheme, "jittered", weights).particles.x
    length = DOMAIN[1] - DOMAIN[0]

    @_settings(10)
    @given(state=admissible_states(x), ratio=ratios(), cfl=_unit(0.05, 1.0))
    def check(state, ratio, cfl):
        h, q, z = state
        params, s = params_for(z, ratio), state_for(h, q)
        for _ in range(MASS_STEPS):
            s, volumes = advance(s, params, jnp.asarray(cfl, jnp.float64))
        volumes = np.asarray(volumes)
        m0, m1 = float(np.sum(volumes * h)), float(np.sum(volumes * np.asarray(s.h)))
        bound = 4 * MASS_STEPS * N * EPS * length * float(h.max())
        assert abs(m1 - m0) <= bound, (m0, m1, bound)

    check()
