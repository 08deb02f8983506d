"""Identical problems share compiled drivers: a model is equal to another built from equal
particles, neighbourhood and configuration (``Model.__eq__``), so JAX's caches keyed on the
static model hit on a second ``setup`` instead of tracing and compiling again.

What is traced and compiled is read from JAX's public monitoring events (``jax.monitoring``), one
per trace and one per backend compilation (a hit of the persistent compilation cache included),
each naming its function."""

import importlib

import jax
import numpy as np
import pytest

import jaxsph
from jaxsph import stepping as solver
from conftest import COMPILE_EVENT, TRACE_EVENT, compile_events


def functions(seen) -> set:
    """The functions traced or compiled among the events ``seen`` (``jit(f)`` and ``f``: ``f``)."""
    return {name[4:-1] if name.startswith("jit(") else name for _, name in seen}


def test_the_events_name_what_is_compiled():
    """The events these tests count are fired, with the function's name, for a new program."""
    with compile_events() as seen:
        jax.jit(lambda x: x * 3.5)(np.arange(7.0))
    assert {event for event, _ in seen} == {TRACE_EVENT, COMPILE_EVENT}
    assert functions(seen) == {"<lambda>"}


@pytest.mark.parametrize("jitter", [0.0, 0.2])
def test_second_setup_of_an_identical_problem_does_not_recompile(jitter):
    first = jaxsph.setup("dam-stoker", 120, jitter=jitter, seed=3)
    before = jaxsph.run(first, t_final=0.2)
    second = jaxsph.setup("dam-stoker", 120, jitter=jitter, seed=3)
    assert second.model is not first.model and second.model == first.model
    with compile_events() as seen:
        after = jaxsph.run(second, t_final=0.2)
    assert seen == [], f"the second run traced or compiled again: {seen}"
    np.testing.assert_array_equal(after.h, before.h)


def test_track_depth_compiles_once_per_model():
    """Once per model and integrator: another CFL number, final time or ``max_dt`` value is an
    argument of the same program."""
    problem = jaxsph.setup("dam-ritter", 80)
    solver.track_depth(problem.model, problem.state0, problem.params, 0.05)
    solver.track_depth(problem.model, problem.state0, problem.params, 0.05, max_dt=1e-3)
    again = jaxsph.setup("dam-ritter", 80)
    with compile_events() as seen:
        solver.track_depth(again.model, again.state0, again.params, 0.05)
        slower = solver.track_depth(again.model, again.state0, again.params, 0.04, cfl=0.45)
        capped = solver.track_depth(again.model, again.state0, again.params, 0.05, max_dt=5e-4)
    assert seen == []
    assert float(slower.t) == 0.04 and float(capped.t) == 0.05
    assert int(capped.steps) >= 100  # 0.05 s in steps of at most 5e-4 s


@pytest.mark.parametrize("change", [
    dict(n_particles=121), dict(scheme="fv"), dict(jitter=0.2, seed=4), dict(ratio=1.5),
    dict(order=2), dict(flux="rusanov"), dict(kernel="cubic-spline"),
])
def test_models_that_differ_are_not_equal(change):
    base = dict(n_particles=120, jitter=0.2, seed=3)
    first = jaxsph.setup("dam-stoker", **base)
    other = jaxsph.setup("dam-stoker", **{**base, **change})
    assert other.model != first.model


def test_scenes_that_differ_only_in_topography_beyond_the_domain_are_not_equal():
    """The ghost topography is part of the model (open boundaries read it)."""
    a = jaxsph.setup("bump-subcritical", 60)
    b = jaxsph.setup("lake-immersed", 60)
    assert a.model != b.model


def test_eager_rollouts_and_tendencies_compile_once():
    """``Problem.rollout`` and ``Problem.tendency`` called outside ``jit`` reuse one program per
    model and options: a second call with another CFL number or a fixed step of another length
    neither traces nor compiles again. A weakly typed state (``jnp.full`` of a Python float) or a
    kernel width given as a Python float reuses the program too (only the cast to the model's
    dtype is compiled), and gives what that program gives for the same values."""
    problem = jaxsph.setup("thacker", 40)
    first = problem.rollout(5, cfl=0.5)
    fixed = problem.rollout(5, dt=1e-3)
    problem.tendency()
    with compile_events() as seen:
        again = problem.rollout(5, cfl=0.5)
        other_cfl = problem.rollout(5, cfl=0.4)
        problem.rollout(5, dt=2e-3)
        problem.tendency(t=0.5)
    assert seen == [], f"an eager call traced or compiled again: {seen}"
    np.testing.assert_array_equal(again.state.h, first.state.h)
    assert float(other_cfl.t) < float(first.t)
    weak = jaxsph.State(problem.state0.h, jax.numpy.full(40, 0.0))
    assert weak.q.weak_type
    width = problem.params._replace(kernel_width=float(problem.params.kernel_width))
    with compile_events() as seen:
        weak_run = problem.rollout(5, state=weak, params=width, dt=1e-3)
        problem.tendency(weak, width)
    programs = {importlib.import_module("jaxsph.stepping.rollout")._rollout_program.__name__,
                importlib.import_module("jaxsph.problem")._compiled_tendency.__name__}
    assert programs == {"_rollout_program", "_compiled_tendency"}
    assert not programs & functions(seen), f"a weakly typed input compiled the program again: {seen}"
    np.testing.assert_array_equal(weak_run.state.h, fixed.state.h)


@pytest.mark.parametrize("scheme, integrator, n", [("wb", "euler", 60), ("fv", "ssprk3", 48),
                                                   ("hydrodynamic", "ssprk2", 36)])
def test_a_sweep_of_final_times_and_cfl_numbers_compiles_one_program(scheme, integrator, n):
    """5 final times x 3 CFL numbers through ``simulate``: one forward program (the stepping
    loop ``_advance``) per (scheme, integrator, N), and no program compiled twice; the final
    time and the CFL number are arguments of that program, not constants in it. (JAX's
    in-memory caches are cleared first, so that a program an earlier test compiled counts too; a
    hit of the persistent cache is an event as well.)"""
    jax.clear_caches()
    with compile_events() as seen:
        results = {(t, cfl): jaxsph.simulate("dam-stoker", n, scheme=scheme, integrator=integrator,
                                             t_final=t, cfl=cfl)
                   for t in (1.0, 1.5, 2.0, 2.5, 3.0) for cfl in (0.3, 0.6, 0.9)}
    compiled = [name for event, name in seen if event == COMPILE_EVENT]
    assert compiled.count("jit(_advance)") == 1, compiled
    assert len(compiled) == len(set(compiled)), f"a program compiled twice in the sweep: {compiled}"
    for (t, cfl), r in results.items():  # each run reached its own final time with its own step
        assert r.t == pytest.approx(t, rel=1e-12)
    assert results[(3.0, 0.3)].steps > results[(3.0, 0.9)].steps


def test_steady_tolerances_and_save_intervals_reuse_the_program():
    """The steady tolerance and the save interval are arguments too (or host-side stops)."""
    jaxsph.simulate("bump-subcritical", 40, t_final=0.05)
    with compile_events() as seen:
        for t_final in (0.05, 0.1):
            for tol in (1e-3, 1e-6):
                r = jaxsph.simulate("bump-subcritical", 40, t_final=t_final, steady_tol=tol,
                                    save_every=t_final / 2)
                assert len(r.times) == 3
    assert "jit(_advance)" not in [name for event, name in seen if event == COMPILE_EVENT], seen
