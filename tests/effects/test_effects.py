"""Effects a scene declares : friction and rain enter the compiled program only
when declared, keep the lake at rest exact, stay finite and never reverse the flow on thin
films, close the water budget, receive stage times, and are differentiable.

The default run checks each claim on one case of each option: the lake at rest with Manning
friction on the three jittered lakes; every friction law and every integrator and both dtypes
on thin films; the water budget with wb (Euler) and fv (SSP-RK3); stage times with ssprk2. ``--full``
adds the lattice lakes, every friction law at rest with Euler and SSP-RK3, the float32 lake,
the remaining thin-film and budget cases, and stage times with euler and ssprk3.

Tolerances: exactness claims (lake at rest) are bit for bit; budgets are relative to the
largest volume involved, in units of float64 eps (2.2e-16) times a modest factor.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from conftest import EPS, FULL, full_cases, run_steps, share_model
from conftest import LAKES, run_lakes
from jaxsph.effects import Term
from jaxsph.schemes import Tendency

LAWS = [jaxsph.Manning(0.033), jaxsph.Chezy(30.0), jaxsph.DarcyWeisbach(0.05)]


def with_effects(scene, *effects, **changes):
    base = jaxsph.get_scene(scene)
    return dataclasses.replace(base, name=f"{base.name}+effects", effects=tuple(effects), **changes)


def lowered_step_text(problem):
    frozen = problem.model.freeze(problem.params)
    fn = jax.jit(lambda s, t: jaxsph.step(problem.model, frozen, s, t).state)
    return fn.lower(problem.state0, 0.0).as_text(debug_info=True)


def operation_count(text):
    """StableHLO operations in a lowered module (lines with ``= stablehlo.`` or ``= "stablehlo``)."""
    return sum(1 for line in text.splitlines() if "stablehlo." in line and "=" in line)


def test_undeclared_effects_are_not_in_the_compiled_step():
    plain = jaxsph.setup("dam-stoker", 50)
    wet = jaxsph.setup(with_effects("dam-stoker", jaxsph.Manning(0.03), jaxsph.Rain(1e-5)), 50)
    text_plain, text_wet = lowered_step_text(plain), lowered_step_text(wet)
    for scope in ("manning_friction", "rain"):
        assert scope not in text_plain
        assert scope in text_wet
    assert operation_count(text_wet) > operation_count(text_plain)


def test_a_scene_without_effects_lowers_to_the_same_program_as_before_effects_existed():
    """No effect declared: the model's tendency is the scheme's, op for op (nothing multiplied by 0)."""
    p = jaxsph.setup("dam-stoker", 50)
    frozen = p.model.freeze(p.params)
    via_model = jax.jit(lambda s: p.model.tendency(s, frozen, 0.0)[:3]).lower(p.state0).as_text()

    def scheme_only(s):
        h_ext, q_ext = p.model.extend(s)
        f = jaxsph.schemes.fields(h_ext, q_ext, frozen.topography, p.model.g)
        return p.model.scheme.tendency(f, frozen.operator, p.model.g, p.model.flux)[:3]

    assert operation_count(via_model) == operation_count(jax.jit(scheme_only).lower(p.state0).as_text())


@pytest.mark.parametrize("jitter", [pytest.param(0.0, marks=FULL), 0.4])  # the lattice: --full
def test_lake_at_rest_stays_exact_with_manning_friction(jitter):
    """The three lakes on one particle set, one compiled rollout (:func:`conftest.share_model`)."""
    problems = share_model({scene: jaxsph.setup(with_effects(scene, jaxsph.Manning(0.033)), 100,
                                                jitter=jitter, seed=1) for scene in LAKES})
    for scene, (h, q) in run_lakes(problems, 10_000).items():
        np.testing.assert_array_equal(h, np.asarray(problems[scene].state0.h), err_msg=scene)
        np.testing.assert_array_equal(q, 0.0, err_msg=scene)


@pytest.mark.parametrize("law, integrator", full_cases(
    [(law, i) for i in ("euler", "ssprk3") for law in LAWS],
    []),  # --full (the default run: Manning at rest above, every law on thin films below)
    ids=lambda v: getattr(v, "name", v))
def test_lake_at_rest_stays_exact_with_every_friction_law(law, integrator):
    p = jaxsph.setup(with_effects("lake-emerged", law), 100, jitter=0.4, seed=2)
    h, q, _ = run_steps(p, 2_000, integrator=integrator)
    np.testing.assert_array_equal(h, np.asarray(p.state0.h))
    np.testing.assert_array_equal(q, 0.0)


@FULL  # float32 (the default run: float64 above; float32 friction on thin films below)
def test_lake_at_rest_stays_exact_with_friction_in_float32():
    p = jaxsph.setup(with_effects("lake-emerged", jaxsph.Manning(0.033)), 100, jitter=0.4, seed=2,
                     dtype="float32")
    h, q, _ = run_steps(p, 2_000)
    assert h.dtype == np.float32
    np.testing.assert_array_equal(h, np.asarray(p.state0.h))
    np.testing.assert_array_equal(q, 0.0)


def uniform_stream(law, n=40, dtype="float64"):
    """A flat periodic channel; from a uniform state the pair sums vanish and friction acts alone."""
    def initial(x, Z, dtype=np.float64):
        return np.full(x.shape, 1.0, dtype), np.zeros(x.shape, dtype)

    scene = jaxsph.Scene("stream", "uniform stream", (0.0, 10.0), lambda x: np.zeros_like(x),
                         initial, jaxsph.Periodic(), jaxsph.Periodic(), "unsteady", 1.0,
                         effects=(law,))
    return jaxsph.setup(scene, n, dtype=dtype)


FILM_CASES = [(law, integrator, dtype) for dtype in ("float64", "float32")
              for integrator in ("euler", "ssprk2", "ssprk3") for law in LAWS]
#: every law, every integrator and both dtypes at least once (the rest: --full)
FILM_DEFAULT = [(LAWS[0], "euler", "float64"), (LAWS[1], "ssprk2", "float32"),
                (LAWS[2], "ssprk3", "float64")]


@pytest.mark.parametrize("law, integrator, dtype", full_cases(FILM_CASES, FILM_DEFAULT),
                         ids=lambda v: getattr(v, "name", v))
def test_friction_on_thin_films_is_finite_and_never_reverses_the_flow(law, integrator, dtype):
    p = uniform_stream(law, dtype=dtype)
    fixed = jax.jit(lambda s, dt: p.rollout(1, state=s, integrator=integrator, dt=dt).state)
    cfl = jax.jit(lambda s: p.rollout(1, state=s, integrator=integrator).state)
    for depth in [1e-10, 1e-4]:
        for speed in [10.0, -10.0]:
            start = jaxsph.State(jnp.full(p.model.n, depth, p.model.dtype),
                                 jnp.full(p.model.n, depth * speed, p.model.dtype))
            for new in [cfl(start), fixed(start, 1e-3), fixed(start, 1.0)]:
                q0, q1 = np.asarray(start.q), np.asarray(new.q)
                assert np.all(np.isfinite(q1)) and np.all(np.isfinite(np.asarray(new.h)))
                assert np.all(np.sign(q1) == np.sign(q0))
                assert np.all(np.abs(q1) <= np.abs(q0))
                if depth == 1e-4:  # friction really acts: |u| = 10 m/s on 0.1 mm of water
                    assert np.all(np.abs(q1) < 0.99 * np.abs(q0))
                    # RK stages combine convexly with U^n, so one step keeps at least b_1 = 1/2
                    # (RK2) or 1/3 (RK3) of q^n however stiff the friction; Euler damps fully
                    floor = {"euler": 0.0, "ssprk2": 0.5, "ssprk3": 1.0 / 3.0}[integrator]
                    assert np.all(np.abs(q1) >= floor * np.abs(q0) * (1 - 1e-6))


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32])
@pytest.mark.parametrize("integrator", ["euler", "ssprk2", "ssprk3"])
def test_semi_implicit_update_with_enormous_damping(dtype, integrator):
    """Friction alone, ``dt k`` from 1e-3 to 1e30: the sign is kept (unless the result underflows
    to 0) and ``|q|`` never grows, exactly in floating point; Euler gives ``q / (1 + dt k)`` to
    an ulp."""
    method = jaxsph.stepping.integrators.get_integrator(integrator)
    q = jnp.asarray([1e-9, -1e-9, 3.0, -3.0], dtype)
    state = jaxsph.State(jnp.ones(4, dtype), q)
    for a in [1e-3, 1.0, 1e6, 1e10, 1e14, 1e17, 1e30]:
        k = Tendency(jnp.zeros(4, dtype), jnp.zeros(4, dtype), jnp.zeros(4, dtype), jnp.full(4, a, dtype))
        q_new = method(lambda s, t: k, state, k, 0.0, jnp.asarray(1.0, dtype)).q
        assert q_new.dtype == dtype
        # where q / (1 + dt k) underflows (below the smallest normal number) it is flushed to 0
        underflow = np.abs(np.asarray(q)) / (1 + a) < float(jnp.finfo(dtype).tiny)
        assert np.all((np.sign(q_new) == np.sign(q)) | (underflow & (q_new == 0)))
        assert np.all(np.abs(q_new) <= np.abs(q))
        if integrator == "euler":
            np.testing.assert_allclose(q_new, q / (1 + a), rtol=2 * float(jnp.finfo(dtype).eps))


def test_friction_slows_the_dam_break_front():
    free = jaxsph.simulate("dam-ritter", 200)
    rough = jaxsph.simulate("dam-ritter-manning", 200)
    front = [r.x[r.h > 1e-6].max() for r in (free, rough)]
    assert front[1] < front[0] - 0.5
    assert rough.exact() is None and free.exact() is not None


@pytest.mark.parametrize("scheme, integrator", full_cases(
    [(s, i) for i in ("euler", "ssprk3") for s in ("wb", "hydrostatic", "fv", "poster", "naive")],
    [("wb", "euler"), ("fv", "ssprk3")]))  # both integrators; the other schemes: --full
def test_rain_plane_water_budget_closes(scheme, integrator):
    p = jaxsph.setup("rain-plane", 200, scheme=scheme)
    budget = jaxsph.water_budget(p, 1500, integrator=integrator)
    assert budget.outflow > 0.1 * budget.sources > 0  # water really left through the outlet
    assert budget.relative_imbalance <= 1e-10
    rate, length = p.scene.notes["rain_rate"], 100.0
    assert budget.sources == pytest.approx(rate * length * budget.t, rel=1e3 * EPS)


def test_water_budget_counts_a_users_effect_and_catches_unbudgeted_water():
    """The budget is not an identity: a declared user effect is counted, a hidden source is not."""
    scene = with_effects("rain-plane", *jaxsph.get_scene("rain-plane").effects, LeakyRain())
    assert jaxsph.water_budget(jaxsph.setup(scene, 100), 300).relative_imbalance <= 1e-10

    p = jaxsph.setup("rain-plane", 100)
    model = p.model
    declared = model.tendency

    def with_hidden_source(state, frozen, t=0.0):
        k = declared(state, frozen, t)
        return k._replace(dh=k.dh + 1e-6)

    object.__setattr__(model, "tendency", with_hidden_source)  # a bypass of the effect system
    try:
        assert jaxsph.water_budget(p, 300).relative_imbalance > 1e-3
    finally:
        object.__delattr__(model, "tendency")


@dataclasses.dataclass(frozen=True)
class LeakyRain:
    """A second, per-particle rain (a test effect defined outside jaxsph)."""

    name = "test_rain"

    def parameters(self, x, dtype):
        return np.linspace(0.0, 1e-5, x.size)

    def term(self, t, state, fields, rate):
        return Term(dh=rate)


@pytest.mark.parametrize("integrator, exact_for_linear", [pytest.param("euler", False, marks=FULL),
                                                          ("ssprk2", True),
                                                          pytest.param("ssprk3", True, marks=FULL)])
def test_stage_times_reach_the_right_hand_side(integrator, exact_for_linear):
    """Rain ``R t``: ``int_0^T R t dt = R T^2 / 2``; RK2/RK3 integrate it exactly when their stages
    see their own times, Euler (first order) does not."""
    rate, dt, steps = 1e-5, 0.05, 200  # dt below the CFL limit (about 0.1 here)
    scene = with_effects("lake-immersed", jaxsph.Rain(rate, schedule=lambda t: t))
    p = jaxsph.setup(scene, 60)
    budget = jaxsph.water_budget(p, steps, integrator=integrator, dt=dt)
    T = dt * steps
    exact = rate * 25.0 * T * T / 2
    error = abs(budget.sources - exact) / exact
    if exact_for_linear:
        assert error <= 1e3 * EPS
    else:
        assert error > 1e-3
    assert budget.relative_imbalance <= 1e-10


def test_per_particle_and_functional_rain():
    scene = with_effects("lake-immersed", jaxsph.Rain(lambda x: 1e-5 * (x > 12.5)))
    p = jaxsph.setup(scene, 50)
    rate = np.asarray(p.params.effects[0])
    assert rate.shape == (50,) and rate[:25].max() == 0 and rate[25:].min() == 1e-5
    k = p.tendency()
    np.testing.assert_array_equal(np.asarray(k.dh), rate)  # lake at rest: rain is all that acts
    p2 = jaxsph.setup(with_effects("lake-immersed", jaxsph.Rain(list(rate))), 50)
    np.testing.assert_array_equal(np.asarray(p2.params.effects[0]), rate)


@pytest.mark.parametrize("bad, message", [
    (lambda: jaxsph.Manning(-0.01), "non-negative"),
    (lambda: jaxsph.Manning(float("nan")), "non-negative"),
    (lambda: jaxsph.Chezy(0.0), "positive"),
    (lambda: jaxsph.Rain(-1e-5), "non-negative"),
    (lambda: jaxsph.Rain([[1.0]]), "one value per particle"),
    (lambda: with_effects("dam-stoker", jaxsph.Manning(0.01), jaxsph.Manning(0.02)), "unique"),
    (lambda: with_effects("dam-stoker", "manning"), "not an effect"),
    (lambda: jaxsph.setup(with_effects("dam-stoker", jaxsph.Rain([1.0, 2.0])), 50), "2 values for 50"),
])
def test_bad_effects_are_refused_with_a_message(bad, message):
    with pytest.raises(jaxsph.JaxsphError, match=message):
        bad()


def _if_schedule(t):  # a Python if on the traced time
    if t < 600.0:
        return 1.0
    return 0.0


@pytest.mark.parametrize("effect, message", [
    (jaxsph.Rain(1e-5, schedule=_if_schedule), r"must be traceable by JAX.*jnp\.where"),
    (jaxsph.Rain(1e-5, schedule=lambda t: jnp.ones(3) * t), r"real number or one factor per particle \(50\), got float64 of shape \(3,\)"),
    (jaxsph.Rain(1e-5, schedule=lambda t: t * 1j), "got complex"),
    (jaxsph.Rain(lambda x: np.ones(3)), r"rain rate\(x\) returned shape \(3,\) for 50 particles"),
    (jaxsph.Rain(lambda x: x.missing), r"rain rate\(x\) failed: AttributeError"),
    (jaxsph.Chezy(1e-300), r"Chezy coefficient C = 1e-300 is out of range in float64"),
    (jaxsph.Manning(1e200), r"Manning coefficient n = 1e\+200 is out of range"),
])
def test_effects_that_cannot_run_are_refused_at_setup(effect, message):
    """issue 33: these gave a TracerBoolConversionError, a broadcasting traceback, or (Chezy
    with ``C^2 = 0``) a NaN in step 1 reported as "the scheme itself broke down"."""
    with pytest.raises(jaxsph.JaxsphError, match=message):
        jaxsph.setup(with_effects("dam-stoker", effect), 50)


def test_a_friction_coefficient_is_checked_in_the_problems_dtype():
    assert float(jaxsph.setup(with_effects("dam-stoker", jaxsph.Chezy(1e-140)), 50).params.effects[0]) == 1e-140
    with pytest.raises(jaxsph.JaxsphError, match="out of range in float32"):
        jaxsph.setup(with_effects("dam-stoker", jaxsph.Chezy(1e-15)), 50, dtype="float32")


def _dry_slope(x, Z, dtype):
    return np.zeros_like(x, dtype=dtype), np.zeros_like(x, dtype=dtype)


def test_rain_on_a_dry_bed_needs_a_step_cap():
    """issue 33: without ``max_dt`` the CFL rate of a dry, still bed is 0 and the whole run was
    one step (all the rain piled up where it fell). Every driver refuses it; with a cap, or on
    a wet bed, it runs."""
    scene = dataclasses.replace(jaxsph.get_scene("rain-plane"), max_dt=None, t_final=20.0)
    p = jaxsph.setup(scene, 40)
    for call in (lambda: jaxsph.run(p), lambda: p.rollout(5), lambda: jaxsph.water_budget(p, 5)):
        with pytest.raises(jaxsph.JaxsphError, match=r"dry and still.*rain\(R=5e-05\) adds water.*max_dt"):
            call()
    r = jaxsph.run(p, max_dt=1.0)
    assert r.steps >= 20 and r.h.max() > 0
    assert p.rollout(3, dt=0.5).state.h.max() > 0  # a fixed step is a cap too


def test_a_negative_rain_schedule_is_refused_before_the_run():
    """issue 33: it gave "the depth became negative ... lower the CFL number"."""
    scene = with_effects("rain-plane", jaxsph.Rain(5e-5, schedule=lambda t: jnp.where(t < 5.0, 1.0, -0.5)),
                         t_final=20.0)
    with pytest.raises(jaxsph.JaxsphError, match=r"rain schedule\(t\) is -0.5 at t = 5: the factor must be"):
        jaxsph.simulate(scene, 40)
    ok = with_effects("rain-plane", jaxsph.Rain(5e-5, schedule=lambda t: jnp.where(t < 5.0, 1.0, 0.0)), t_final=20.0)
    assert jaxsph.simulate(ok, 40).h.max() > 0


def test_params_without_effect_entries_use_the_declared_coefficients():
    p = jaxsph.setup("macdonald-sub", 60)
    assert float(p.params.effects[0]) == 0.033
    old_style = jaxsph.Params(p.params.topography, p.params.kernel_width)
    a = p.rollout(20, params=old_style, dt=0.5).state.q
    b = p.rollout(20, dt=0.5).state.q
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(jaxsph.JaxsphError, match=r"declares 1 effect\(s\)"):
        p.rollout(2, params=p.params._replace(effects=(1.0, 2.0)), dt=0.5)


def test_gradient_wrt_manning_coefficient_matches_finite_differences():
    """macdonald-sub, fixed step, 200 steps; central differences with step 1e-6 in ``n``."""
    p = jaxsph.setup("macdonald-sub", 100)
    w = jnp.asarray(p.w)
    h_exact = jnp.asarray(p.scene.exact(p.x, np.asarray(p.params.topography), 0.0)[0])

    @jax.jit
    def loss(n):
        out = p.rollout(200, params=p.params._replace(effects=(n,)), dt=0.5)
        return jnp.sum(w * ((out.state.h - h_exact) ** 2 + (out.state.q - 2.0) ** 2))

    n0 = p.params.effects[0] * 1.2  # away from the scene's value, where the loss is not minimal
    ad = float(jax.grad(loss)(n0))
    step = 1e-6
    fd = float((loss(n0 + step) - loss(n0 - step)) / (2 * step))
    assert ad != 0
    assert abs(ad - fd) <= 1e-6 * abs(fd)
    total = jax.grad(lambda params: loss(params.effects[0]))(p.params._replace(effects=(n0,)))
    assert float(total.effects[0]) == pytest.approx(ad, rel=1e-12)
