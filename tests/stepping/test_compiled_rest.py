"""Lake at rest inside the compiled loops: every exact scheme x every integrator stays bit for bit
(with ``--full``; the default run compiles one integrator per scheme, see the rollout test).

Eager stepping runs one XLA operation at a time and rounds every product; inside ``jit``
(``lax.scan`` of ``Problem.rollout``, ``lax.while_loop`` of ``jaxsph.run``) XLA fuses the step,
and its CPU backend contracts ``a * b + c`` into fused multiply-adds. A momentum pair term
written as ``F^q - P(h_i)`` then subtracts a rounded ``P`` from a flux whose ``P`` was fused into
``q u + P``, leaving the product's rounding error: before 40278f0 ``hydrostatic`` reached
max|q| = 2.4e-17 (lake-emerged) and 1.2e-15 (the cliff) here with SSP-RK2/3 (these tests fail
there). The pair terms are now written so that a state at rest gives exact zeros however the
products are contracted (:func:`jaxsph.schemes._pairs._pair_fluxes`); these tests run the compiled
programs themselves, one per integrator as a user compiles them (fusion depends on the program).

Lakes: ``lake-emerged`` (dry crest, wet/dry pairs) and a lake over a 1 m cliff (a bed step of
one metre inside the lake), on the lattice and with 40 % jitter. Exactness: ``q == 0`` and
``h`` equal to the initial depth bit for bit at every particle (so ``H = h + Z`` is unchanged
bit for bit where wet, and the dry bed stays dry).
"""

import functools

import jax
import numpy as np
import pytest

import jaxsph
from conftest import share_model
from jaxsph.scenes import exact_rest_depth

EXACT_SCHEMES = ["wb", "hydrostatic", "fv", "hydrodynamic"]
INTEGRATORS = ["euler", "ssprk2", "ssprk3"]
N = 200
STEPS = 200
SEED = 0
CLIFF_LEVEL = 1.25


def cliff(x):
    """A 1 m cliff at ``x = 12.5``: bed 0 to the left, 1 m to the right."""
    return np.where(np.asarray(x, dtype=np.float64) < 12.5, 0.0, 1.0)


def still_over_cliff(x, Z, dtype=np.float64):
    return exact_rest_depth(Z, CLIFF_LEVEL, dtype), np.zeros_like(np.asarray(Z, dtype=dtype))


CLIFF = jaxsph.Scene("lake-cliff", "lake at rest over a 1 m cliff, H = 1.25", (0.0, 25.0), cliff,
                     still_over_cliff, jaxsph.Wall(), jaxsph.Wall(), "rest", 1.0,
                     notes={"level": CLIFF_LEVEL})
@functools.lru_cache(maxsize=None)
def lakes(scheme, jitter):
    """Both lakes on one particle set, sharing one model and so one compiled program per driver
    and integrator (walls mirror the bed, so nothing in the model depends on the scene's
    topography; only the state and ``Params.topography`` differ)."""
    return share_model({"lake-emerged": jaxsph.setup("lake-emerged", N, scheme=scheme, jitter=jitter, seed=SEED),
                        "lake-cliff": jaxsph.setup(CLIFF, N, scheme=scheme, jitter=jitter, seed=SEED)})


def rest_errors(p, h, q, where):
    """``[]`` if ``q == 0`` and ``h == h0`` bit for bit, else one line naming the miss."""
    h0 = np.asarray(p.state0.h)
    if np.all(q == 0.0) and np.array_equal(h, h0):
        return []
    return [f"{where}: max|q| = {np.max(np.abs(q)):.3e}, max|h - h0| = {np.max(np.abs(h - h0)):.3e}"]


def test_the_lakes_start_exactly_at_rest():
    for lake, p in lakes("wb", 0.4).items():
        h, z = np.asarray(p.state0.h), np.asarray(p.params.topography)
        level = p.scene.notes["level"]
        wet = h > 0
        assert np.all(h[wet] + z[wet] == level) and np.all(z[~wet] >= level), lake
        assert np.all(np.asarray(p.state0.q) == 0.0), lake
    assert (np.asarray(lakes("wb", 0.4)["lake-emerged"].state0.h) == 0).any()  # a dry crest
    z = np.asarray(lakes("wb", 0.4)["lake-cliff"].params.topography)
    assert z.min() == 0.0 and z.max() == 1.0  # both sides of the cliff are under water


#: the integrator of each scheme's program in the default run, every integrator once across the
#: schemes; ``hydrostatic`` (the scheme that once missed, with SSP-RK2 and SSP-RK3) also with XLA's
#: default options
DEFAULT_RUN = {"wb": "ssprk2", "hydrostatic": "ssprk3", "fv": "ssprk3", "hydrodynamic": "euler"}


def option_sets(scheme, integrator, full):
    """The (label, compile options) pairs the rollout test compiles for ``scheme`` and
    ``integrator``: see its docstring."""
    sets = []
    if full or DEFAULT_RUN[scheme] == integrator:
        sets.append(("COMPILER_OPTIONS", jaxsph.COMPILER_OPTIONS))
    if full or (scheme, integrator) == ("hydrostatic", "ssprk3"):
        sets.append(("default options", {}))
    return sets


@pytest.mark.parametrize("jitter", [0.4])  # the lattice is covered by test_lake_at_rest.py
@pytest.mark.parametrize("scheme", EXACT_SCHEMES)
def test_rollout_under_jit_stays_bit_for_bit_at_rest(scheme, jitter, request):
    """``Problem.rollout`` (a ``lax.scan``) under ``jit``, one program per integrator (as a user
    compiles it; a program holding all three fuses differently), compiled with the options of
    jaxsph's own programs (``jaxsph.COMPILER_OPTIONS``: 512-bit vectors, which change how the
    loops are vectorised) and with XLA's default options.

    The default run compiles one program per scheme with jaxsph's options, every integrator
    once across the schemes (:data:`DEFAULT_RUN`: ``wb`` SSP-RK2, ``hydrostatic`` and ``fv``
    SSP-RK3, the program that fuses most, ``hydrodynamic`` Euler), and ``hydrostatic``'s SSP-RK3
    (where it once missed) with XLA's default options too; ``--full`` compiles every integrator
    with both option sets for every scheme (until 2026-12-21 the default run compiled SSP-RK3
    with both option sets for every scheme and Euler and SSP-RK2 for ``wb``: 84 s of the default
    tier's worker time in this file)."""
    problems = lakes(scheme, jitter)
    misses = []
    full = request.config.getoption("--full")
    for name in INTEGRATORS:
        for label, options in option_sets(scheme, name, full):
            rollout = jax.jit(lambda state, params: problems["lake-emerged"].rollout(
                STEPS, state, params, integrator=name).state, compiler_options=options)
            for lake, p in problems.items():
                out = rollout(p.state0, p.params)
                misses += rest_errors(p, np.asarray(out.h), np.asarray(out.q), f"{lake}, rollout, {name}, {label}")
    assert not misses, "; ".join(misses)


@pytest.mark.parametrize("scheme", ["hydrostatic", "fv"])  # the two whose driver once missed
def test_forward_driver_stays_bit_for_bit_at_rest(scheme):
    """``jaxsph.run`` (the forward ``lax.while_loop`` driver) to ``t = 2`` s, 40 % jitter, with
    the three-stage integrator (the costliest program to compile; Euler's driver is covered by
    the lake-at-rest tests)."""
    misses = []
    for lake, p in lakes(scheme, 0.4).items():
        for name in ["ssprk3"]:
            out = jaxsph.run(p, integrator=name, t_final=2.0)
            assert out.steps >= 10
            misses += rest_errors(p, out.h, out.q, f"{lake}, run, {name}")
    assert not misses, "; ".join(misses)
