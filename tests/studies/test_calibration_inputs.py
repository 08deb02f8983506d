"""``jaxsph.calibrate`` names the real cause of a fit that cannot work (issue 33): inputs that
used to end in "the loss or its gradient is not finite ... lower the step" (or in a fit that
silently stood still) are refused up front, before the start is built or anything compiles,
and a fit that walks out of the model's range says so.

The up-front cases pass a start (``initial``) that fails the test if it is ever called: each
refusal comes before the first candidate state, hence before any program is traced.
"""

import re
import warnings

import jax.numpy as jnp
import numpy as np
import optax
import pytest

import jaxsph
from jaxsph.studies.fits import bridging_width

N = 50


@pytest.fixture(scope="module")
def stoker():
    return jaxsph.setup("dam-stoker", N)


@pytest.fixture(scope="module")
def manning():
    return jaxsph.setup("dam-stoker-manning", N)


def never_started(params, problem):
    raise AssertionError("calibrate built a starting state before refusing its input")


def refused(problem, fit, observations=None, **options):
    """``calibrate`` of one small problem, expected to raise before it starts."""
    observations = [jaxsph.FinalState(1.0, np.zeros(N))] if observations is None else observations
    options = dict(iterations=1, progress=False, initial=never_started) | options
    return jaxsph.calibrate(problem, fit, observations, **options)


def staged(*moves):
    """An optax transformation whose ``k``-th update moves the scaled values by ``moves[k]``,
    whatever the gradient (a fit that walks where the test sends it)."""
    moves = jnp.asarray(moves, jnp.float64)
    return optax.GradientTransformation(lambda v: jnp.zeros((), jnp.int32),
                                        lambda g, k, v=None: (moves[k], k + 1))


@pytest.fixture(scope="module")
def walked_out(stoker):
    """One fit (one compiled program) that leaves the model's range twice: the first update
    raises the depth by 1 m (100 scaled units), after which the fixed dt = 0.25 s (CFL number
    0.45 at the start) is far above the CFL limit; the second narrows the kernel, whose box lets
    it go below the bridging limit (lower=0.01), by one dx from l = 1.3 dx to 0.3 dx. Returns
    the warnings and the error."""
    fits = [jaxsph.KernelWidth(lower=0.01), jaxsph.InitialDepth()]
    first, second = np.zeros(1 + N), np.zeros(1 + N)
    first[1:], second[0] = 100.0, -1.0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(jaxsph.JaxsphError) as error:
            jaxsph.calibrate(stoker, fits, [jaxsph.FinalState(1.0, np.zeros(N))], iterations=2, dt=0.25,
                             optimizer=staged(first, second), checkpoint=False, progress=False)
    return [w for w in caught if issubclass(w.category, jaxsph.JaxsphWarning)], str(error.value)


# -- 1. observations that observe nothing, 5. gauge positions --------------------------------


@pytest.mark.parametrize("positions, message", [
    ([], "Gauges observes no positions"),  # was: the loss is not finite (mean of nothing)
    ([np.nan], "gauge positions must be finite"),  # was: the loss is not finite
    ([3.0, np.inf], "gauge positions must be finite"),
    ([[3.0], [5.0]], "gauge positions must be a list of numbers"),
    ([100.0], "gauge positions must lie between"),  # was refused, but only while tracing the loss
])
def test_bad_gauge_positions_are_refused_up_front(stoker, positions, message):
    gauges = jaxsph.Gauges(positions, [1.0], np.zeros((1, np.size(positions))))
    with pytest.raises(jaxsph.JaxsphError, match=message):
        refused(stoker, [jaxsph.Topography()], [gauges])
    with pytest.raises(jaxsph.JaxsphError, match=message):  # and with a fixed step
        refused(stoker, [jaxsph.Topography()], [gauges], dt=0.25)


def test_unknown_quantity_is_refused_up_front(stoker):
    with pytest.raises(jaxsph.JaxsphError, match="unknown observed quantity 'u'"):
        refused(stoker, [jaxsph.Topography()], [jaxsph.FinalState(1.0, np.zeros(N), quantity="u")])


# -- 3. non-finite starting values, 4. scales ------------------------------------------------


@pytest.mark.parametrize("fit, message", [
    (jaxsph.Bump(initial=(np.nan, 10.0, 1.5)), r"Bump\(initial\) must be finite"),
    (jaxsph.Bump(initial=(0.1, 10.0)), r"Bump\(initial\) needs three numbers"),  # was a bare ValueError
    (jaxsph.KernelWidth(initial=np.nan), r"KernelWidth\(initial\) must be finite"),
    (jaxsph.KernelWidth(initial=np.inf), r"KernelWidth\(initial\) must be finite"),
    (jaxsph.KernelWidth(lower=np.nan), r"KernelWidth\(lower\) must be finite"),
    (jaxsph.Topography(scale=0.0), r"Topography\(scale\) of 'topography' must be positive and finite"),
    (jaxsph.Topography(scale=-0.01), r"Topography\(scale\) .* must be positive"),
    (jaxsph.InitialDepth(scale=np.nan), r"InitialDepth\(scale\) .* must be positive and finite"),
    (jaxsph.Bump(scale=(0.0, 0.5, 0.5)), r"Bump\(scale\) .* must be positive and finite"),
    (jaxsph.Topography(lower=np.nan), r"topography: its bounds \(lower, upper\) contain NaN"),
])
def test_bad_starting_values_and_scales_are_refused(stoker, fit, message):
    with pytest.raises(jaxsph.JaxsphError, match=message):
        refused(stoker, [fit])


@pytest.mark.parametrize("fit, message", [
    (jaxsph.EffectCoefficient(0, initial=np.nan), r"EffectCoefficient\(initial\) must be finite"),
    (jaxsph.EffectCoefficient(0, initial=np.inf), r"EffectCoefficient\(initial\) must be finite"),
    (jaxsph.EffectCoefficient(0, scale=0.0), r"EffectCoefficient\(scale\) .* must be positive"),
])
def test_bad_effect_coefficient_is_refused(manning, fit, message):
    with pytest.raises(jaxsph.JaxsphError, match=message):
        refused(manning, [fit])


# -- 6. the kernel width and its bridging limit ----------------------------------------------


def test_bridging_limit_is_where_the_kernel_stops_reaching_the_neighbour(stoker):
    limit = bridging_width(stoker)
    assert limit == pytest.approx(0.5 * stoker.dx)  # Wendland C2 (support 2 l) on a lattice
    low, _ = jaxsph.KernelWidth().bounds(stoker)
    assert limit < low < 1.01 * limit


@pytest.mark.parametrize("options", [{}, {"dt": 0.25}])
@pytest.mark.parametrize("lower", [None, 0.01])
def test_initial_kernel_width_below_the_bridging_limit_is_refused(stoker, options, lower):
    """Before: the default box said 'outside its bounds', a box below the limit 'kernel does not
    reach' (with dt left out) or 'the loss is not finite ... lower the step' (with dt)."""
    width = jaxsph.KernelWidth(initial=0.5 * bridging_width(stoker), lower=lower)
    with pytest.raises(jaxsph.JaxsphError, match=r"KernelWidth\(initial=0\.05\) is at or below the "
                                                 r"bridging limit l = 0\.1 m \(l/dx = 0\.5\)"):
        refused(stoker, [width], **options)


def test_a_fit_that_walks_below_the_bridging_limit_says_so(walked_out):
    """Before: 'the loss or its gradient is not finite (loss nan, |grad| 0.0); lower the step (cfl
    or dt) or tighten the bounds'."""
    _, error = walked_out
    assert re.fullmatch(r"calibration: after the last update: the fit moved the kernel width l = 0\.06 m "
                        r"to or below the bridging limit l = 0\.1 m \(l/dx = 0\.5\), where .*", error), error


# -- 7. a fixed step above the CFL limit -----------------------------------------------------


def test_fixed_step_above_the_cfl_limit_is_refused(stoker):
    """Before: the fit ran on dt = 1 s (CFL number 1.8) without a word."""
    rate = float(np.max(stoker.tendency().rate))
    with pytest.raises(jaxsph.JaxsphError, match=rf"dt = 1 s is above the CFL limit of the starting "
                                                 rf"state .* largest admissible dt is {1 / rate:.6g} s"):
        jaxsph.calibrate(stoker, [jaxsph.Topography()], [jaxsph.FinalState(1.0, np.zeros(N))],
                         iterations=1, dt=1.0, progress=False)
    with pytest.raises(jaxsph.JaxsphError, match=r"CFL number must lie in \(0, 1\]"):  # cfl=2: the same
        refused(stoker, [jaxsph.Topography()], cfl=2.0)
    with pytest.raises(jaxsph.JaxsphError, match="cfl must be a number"):  # was a TypeError
        refused(stoker, [jaxsph.Topography()], cfl="abc")


def test_a_fit_that_leaves_the_cfl_limit_warns(walked_out):
    """Before: no warning (the status notes CFL_ABOVE_ONE, which is not fatal)."""
    caught, _ = walked_out
    assert len(caught) == 1, [str(w.message) for w in caught]  # once per fit
    assert re.match(r"calibration iteration 1: the fixed step dt = 0\.25 s is above the CFL limit at "
                    r"these values \(CFL number up to \d", str(caught[0].message)), str(caught[0].message)
