"""Shared test set-up: float64 everywhere (the tests switch JAX's x64 mode on; importing jaxsph
does not) and helpers."""

import jax
import numpy as np
import pytest

import jaxsph

jaxsph.enable_x64()

EPS = float(np.finfo(np.float64).eps)


@pytest.fixture(autouse=True, scope="session")
def _float64():
    assert jax.config.read("jax_enable_x64"), "tests run in float64"
    yield


def run_steps(problem, n_steps, **options):
    """Jitted rollout of a problem from its initial state; NumPy arrays back."""
    out = jax.jit(lambda s, p: problem.rollout(n_steps, s, p, **options))(problem.state0, problem.params)
    return np.asarray(out.state.h), np.asarray(out.state.q), float(out.t)
