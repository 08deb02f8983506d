"""Shared test set-up: float64 everywhere (the tests switch JAX's x64 mode on; importing jaxsph
does not) and helpers."""

import contextlib
import dataclasses
import os
from pathlib import Path

import jax
import numpy as np
import pytest

import jaxsph

jaxsph.enable_x64()

# Many tests compile the same programs (the same scene, scheme and size in different tests and
# in both xdist workers). JAX's persistent compilation cache, shared by the workers through one
# folder, compiles each once (tests/test_second_order.py and test_weights.py on 2 cores: 5 min
# 16 s without, 3 min 46 s with a cold cache).
# JAXSPH_TEST_COMPILATION_CACHE overrides the folder; "off" disables it.
_CACHE = os.environ.get("JAXSPH_TEST_COMPILATION_CACHE",
                        str(Path(__file__).resolve().parent.parent / ".pytest_cache" / "jax-compilation"))
if _CACHE != "off":
    jax.config.update("jax_compilation_cache_dir", _CACHE)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
# the command line runs that tests start as subprocesses use the same folder (or none), not the
# user's own cache (jaxsph._cache); a test that checks the cache's choice sets its own value
os.environ.setdefault("JAXSPH_CACHE_DIR", _CACHE)

EPS = float(np.finfo(np.float64).eps)

#: JAX's public monitoring events (``jax.monitoring``) for one trace and one backend compilation
#: (a hit of the persistent compilation cache included); each names its function
TRACE_EVENT = "/jax/core/compile/jaxpr_trace_duration"
COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"


@contextlib.contextmanager
def compile_events():
    """Collect the ``(event, function name)`` of every trace and backend compilation inside the
    block (an empty list: nothing was traced or compiled)."""
    seen = []

    def listener(name, duration, **kwargs):
        if name in (TRACE_EVENT, COMPILE_EVENT):
            seen.append((name, kwargs.get("fun_name")))

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield seen
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)

# Two tiers. The default run (the README's test command, what CI runs) checks every claim on
# at least one case of each option it names (scheme, integrator, dtype, weight family, kernel,
# limiter); ``--full`` adds the remaining cases of the larger cross products and the executed
# notebooks and studies. Compilation dominates the suite (one XLA program per scheme, size,
# integrator and option), so each extra case costs seconds whether or not it finds anything
# new. Mark such a case with ``FULL`` (``pytest.param(..., marks=FULL)``); :func:`full_cases`
# marks all but the chosen ones of a list.
FULL = pytest.mark.full


def pytest_addoption(parser):
    parser.addoption("--full", action="store_true",
                     help="also run the cases marked 'full' (the whole cross products, notebooks, studies)")


def pytest_configure(config):
    config.addinivalue_line("markers", "full: a further case of a claim that the default run checks "
                                       "on other cases; runs with --full")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--full"):
        return
    full = {id(item) for item in items if item.get_closest_marker("full") is not None}
    if full:
        config.hook.pytest_deselected(items=[item for item in items if id(item) in full])
        items[:] = [item for item in items if id(item) not in full]


# A worker process that dies while running a test (a segmentation fault inside XLA's CPU compiler,
# seen about once in four full runs on 2 cores, in a different test each time; README, Tests)
# is replaced by pytest-xdist, which runs the rest of that test file, the
# crashed test first, in the new worker. The first crash of a test is reported as a rerun (letter
# "R", listed at the end of the run with the crash message) and its verdict is the rerun's; a
# test that crashes its worker a second time fails. A failed assertion is never rerun.
_CRASHED: dict[str, str] = {}


@pytest.hookimpl(optionalhook=True)
def pytest_handlecrashitem(crashitem, report, sched):
    if crashitem in _CRASHED or not hasattr(sched, "workqueue"):  # rerun only where xdist requeues it
        return
    _CRASHED[crashitem] = str(report.longrepr)
    report.outcome = "rerun"


def pytest_report_teststatus(report):
    if report.outcome == "rerun":
        return "rerun", "R", ("RERUN", {"yellow": True})


def pytest_terminal_summary(terminalreporter):
    if _CRASHED:
        terminalreporter.section("tests rerun after their worker crashed", sep="=", yellow=True)
        for nodeid, why in _CRASHED.items():
            terminalreporter.line(f"RERUN {nodeid}: {why}")


def full_cases(cases, default):
    """``cases`` (tuples of parameters) as ``pytest.param``s, each outside ``default`` marked
    :data:`FULL`."""
    default = set(default)
    assert default <= set(cases), default - set(cases)
    return [pytest.param(*c, marks=() if c in default else FULL) for c in cases]


def require_full(request, why):
    """Skip the calling test unless ``--full`` was given (for a case picked inside a test)."""
    if not request.config.getoption("--full"):
        pytest.skip(f"runs with --full: {why}")


@pytest.fixture(autouse=True, scope="session")
def _float64():
    assert jax.config.read("jax_enable_x64"), "tests run in float64"
    yield


def run_steps(problem, n_steps, **options):
    """Rollout of a problem from its initial state, compiled (``Problem.rollout`` on concrete
    inputs runs one program per model and options); NumPy arrays back."""
    out = problem.rollout(n_steps, **options)
    return np.asarray(out.state.h), np.asarray(out.state.q), float(out.t)


def share_model(problems: dict) -> dict:
    """Problems on one particle set with walls (or any ends that mirror or copy the bed), given
    the first one's model, so that they share its compiled programs: nothing in such a model
    depends on the scene's topography; only the state and ``Params.topography`` differ."""
    model = next(iter(problems.values())).model
    assert not (model.left.uses_scene_topography or model.right.uses_scene_topography)
    for p in problems.values():  # the models differ at most in the (unused) ghost topography
        assert dataclasses.replace(p.model, ghost_topography=model.ghost_topography) == model
    return {name: dataclasses.replace(p, model=model) for name, p in problems.items()}


def zeroth_moment(op):
    """``S_i = sum_j w_j Psi_ij`` (0 for a consistent gradient; the poster's defect)."""
    from jaxsph.space.operators import pair_sum

    ones = [jax.numpy.ones(op.right_weighted.shape[1], op.right_weighted.dtype)] * op.offsets
    return pair_sum(op, ones, ones)


#: the built-in lakes at rest
LAKES = ["lake-immersed", "lake-emerged", "lake-step"]


def run_lakes(problems, n_steps, **options):
    """``run_steps`` of every lake through one jitted rollout: ``{scene: (h, q)}``."""
    rollout = jax.jit(lambda s, p: next(iter(problems.values())).rollout(n_steps, s, p, **options).state)
    return {scene: tuple(np.asarray(v) for v in rollout(p.state0, p.params)) for scene, p in problems.items()}
