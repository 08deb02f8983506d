"""Scenes that need effects or move shorelines: MacDonald channels (Manning friction), Thacker's
bowl, rain on a plane, dam breaks with friction; and a user's own scene run from a file.

Tolerances: mass in Thacker's bowl is conserved to 1e-12 relative (acceptance); the exact
solutions' own checks (quadrature, the PDE residual of Thacker's formula) are in units of the
problem's scales times eps or of the finite-difference step used to check them.

The default run checks MacDonald's transcritical channel against its exact depth and Thacker's
bowl over five periods with wb; ``--full`` adds the MacDonald convergence studies (N = 200 to
800) and the five periods with every other scheme.
"""

import math
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest

import jaxsph
from conftest import FULL, full_cases
from jaxsph.scenes import exact
from jaxsph.cli import main
from jaxsph.stepping import track_depth

G = 9.81


@FULL  # a convergence study (the default run: macdonald-trans near its exact depth below)
@pytest.mark.parametrize("scene", ["macdonald-sub", "macdonald-super"])
def test_macdonald_converges_to_its_exact_depth(scene):
    """First order from N = 200 on (measured, datum-free wb: sub 5.1e-3, 2.6e-3, 1.3e-3; super
    2.7e-2, 1.5e-2, 8.1e-3, orders 0.82 and 0.89; at N = 100 -> 200 super is still pre-asymptotic,
    0.72). The wb of earlier versions was 5-10 times more accurate here only because the shifted
    datum (Z up to tens of metres) scaled its numerical diffusion by X = h/H."""
    errors = []
    for n in [200, 400, 800]:
        r = jaxsph.simulate(scene, n)
        assert r.converged
        errors.append(r.l1_error())
    assert errors[0] > errors[1] > errors[2]
    orders = [math.log2(a / b) for a, b in zip(errors, errors[1:])]
    assert min(orders) >= 0.8, (errors, orders)


def test_macdonald_transcritical_reaches_a_steady_state_near_the_exact_one():
    """Measured L1: 7.2e-3, 3.7e-3, 1.9e-3 at N = 200, 400, 800 (hydrostatic at 200: 7.7e-3)."""
    r = jaxsph.simulate("macdonald-trans", 400)
    assert r.converged and r.l1_error() < 5e-3


@pytest.mark.parametrize("scene", ["macdonald-sub", "macdonald-super", "macdonald-trans"])
def test_macdonald_topography_solves_its_ode(scene):
    """``Z(1000) - Z(x)`` against the integrand, by central differences of Z (step 1e-3 m: error
    ~1e-7 of ``Z'``), and the quadrature against one twice as fine (round-off level)."""
    sc = jaxsph.get_scene(scene)
    q, n = sc.notes["discharge"], sc.notes["manning"]
    x = np.linspace(5.0, 995.0, 199)
    depth = lambda s: sc.exact(s, None, 0.0)[0]  # noqa: E731
    step_ = 1e-3
    dz = (sc.topography(x + step_) - sc.topography(x - step_)) / (2 * step_)
    dh = (depth(x + step_) - depth(x - step_)) / (2 * step_)
    h = depth(x)
    expected = -(1 - q * q / (G * h**3)) * dh - n * n * q * q / h ** (10 / 3)
    np.testing.assert_allclose(dz, expected, rtol=0, atol=1e-7)
    assert sc.topography(np.linspace(0, 1000, 501)).min() >= 0
    assert float(sc.topography(np.array([1000.0]))[0]) == pytest.approx(sc.notes["datum_shift"], abs=1e-13)


def test_thacker_formula_solves_the_shallow_water_equations():
    """Residuals of ``h_t + (h u)_x = 0`` and ``u_t + u u_x + g (h + Z)_x = 0`` where wet, by central
    differences (step 1e-5: truncation ~1e-9)."""
    h0, a, xc = 0.5, 1.0, 2.0
    x = np.linspace(1.0, 3.0, 41)
    for t in [0.3, 0.9, 1.7]:
        e = 1e-5
        h = lambda xx, tt: exact.thacker(xx, tt, h0, a, xc, G)[0]  # noqa: E731
        q = lambda xx, tt: exact.thacker(xx, tt, h0, a, xc, G)[1]  # noqa: E731
        wet = h(x, t) > 0.05
        mass = (h(x, t + e) - h(x, t - e)) / (2 * e) + (q(x + e, t) - q(x - e, t)) / (2 * e)
        u = lambda tt: q(x, tt) / np.maximum(h(x, tt), 1e-3)  # noqa: E731  (checked where wet)
        eta = lambda xx: h(xx, t) + h0 * ((xx - xc) / a) ** 2  # noqa: E731
        momentum = (u(t + e) - u(t - e)) / (2 * e) + G * (eta(x + e) - eta(x - e)) / (2 * e)
        assert np.max(np.abs(mass[wet])) < 1e-8 and np.max(np.abs(momentum[wet])) < 1e-7


@pytest.mark.parametrize("scheme", full_cases([(s,) for s in jaxsph.SCHEMES], [("wb",)]))  # the rest: --full
def test_thacker_keeps_mass_and_positivity_over_five_periods(scheme):
    p = jaxsph.setup("thacker", 400, scheme=scheme)
    s, t, steps, h_min = track_depth(p.model, p.state0, p.params, 5 * p.scene.t_final)[:4]
    assert float(t) == pytest.approx(5 * p.scene.t_final, rel=1e-14)
    assert float(h_min) >= 0.0 and np.all(np.isfinite(np.asarray(s.q)))
    m0, m1 = (float(np.sum(p.w * np.asarray(h))) for h in (p.state0.h, s.h))
    assert abs(m1 - m0) <= 1e-12 * m0


def test_thacker_one_period_is_close_to_exact():
    r = jaxsph.simulate("thacker", 200, scheme="fv")
    assert r.t == pytest.approx(r.scene_spec.t_final)
    assert r.l1_error() < 2e-2  # first order with a moving shoreline: about 9e-3 at N = 200


def test_supercritical_inflow_imposes_depth_and_discharge():
    bc = jaxsph.Inflow(2.5, depth=0.7)
    h, q = bc.ghost(jnp.ones(3), jnp.zeros(3), 0.7, 2.5, G)  # a supercritical edge (Fr 1.36)
    np.testing.assert_array_equal(h, 0.7)
    np.testing.assert_array_equal(q, 2.5)
    h, q = bc.ghost(jnp.ones(3), jnp.zeros(3), 1.0, 0.0, G)  # subcritical: only q is imposed
    np.testing.assert_array_equal(h, 1.0)
    np.testing.assert_array_equal(q, 2.5)
    h, q = jaxsph.Inflow(2.5).ghost(jnp.ones(3), jnp.zeros(3), 1.0, 0.0, G)
    np.testing.assert_array_equal(h, 1.0)
    with pytest.raises(jaxsph.JaxsphError, match="inflow depth"):
        jaxsph.space.boundaries.check_pair(jaxsph.Inflow(1.0, depth=-1.0), jaxsph.Wall())


def test_gauges_report_time_series():
    r = jaxsph.simulate("dam-ritter-manning", 100, save_every=1.0)
    positions, times, h, q = r.gauges()
    assert tuple(positions) == (6.0, 8.0)
    assert h.shape == q.shape == (times.size, 2) and times[-1] == 6.0
    assert h[0, 0] == 0 and h[-1, 0] > 0  # the front passed the first gauge
    with pytest.raises(jaxsph.JaxsphError, match="save_every"):
        jaxsph.simulate("dam-ritter-manning", 50).gauges()


@pytest.mark.parametrize("bad, message", [
    (dict(kind="moving"), "unknown kind"),
    (dict(g=0.0), "gravity"),
    (dict(domain=(1.0, 0.0)), "domain"),
    (dict(gauges=(11.0,)), "gauges"),
    (dict(t_final=-1.0), "t_final"),
])
def test_bad_scenes_are_refused(bad, message):
    import dataclasses

    with pytest.raises(jaxsph.JaxsphError, match=message):
        dataclasses.replace(jaxsph.get_scene("dam-stoker"), **bad)


USER_SCENE = '''
import numpy as np
import jaxsph

def bed(x):
    return 0.1 * np.exp(-((x - 5.0) ** 2))

def start(x, Z, dtype):
    h = np.where(x < 3.0, 0.4, 0.2) - Z
    return h.astype(dtype), np.zeros_like(h, dtype=dtype)

my_dam = jaxsph.Scene(
    name="my-dam", description="a dam break over a hill with friction",
    domain=(0.0, 10.0), topography=bed, initial=start,
    left=jaxsph.Wall(), right=jaxsph.Transmissive(),
    effects=(jaxsph.Manning(0.02),), kind="unsteady", t_final=1.0, gauges=(7.0,),
)

def lake():
    from jaxsph.scenes import exact_rest_depth  # h with fl(h + Z) == 0.3 exactly

    def still(x, Z, dtype=np.float64):
        return exact_rest_depth(Z, 0.3, dtype), np.zeros_like(x, dtype=dtype)

    return jaxsph.Scene("my-lake", "a lake", (0.0, 10.0), bed, still, jaxsph.Wall(),
                        jaxsph.Wall(), "rest", 1.0, exact=lambda x, Z, t: still(x, Z))

not_a_scene = 3
'''


def test_run_a_scene_from_a_users_file(tmp_path, capsys):
    path = tmp_path / "my_scenes.py"
    path.write_text(textwrap.dedent(USER_SCENE))
    out = tmp_path / "dam.npz"
    assert main(["run", f"{path}:my_dam", "--particles", "50", "--out", str(out), "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "my-dam" in text and "manning(n=0.02)" in text
    data = np.load(out)
    assert float(data["t"]) == 1.0 and str(data["effects"]) == "manning(n=0.02)"
    assert main(["run", f"{path}:lake", "--particles", "40", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "my-lake" in text
    # fl(h + Z) == 0.3 cannot be met at every particle of this bed (a rounding tie at one of
    # them), so the lake is at rest to a few ulps of its depth, not bit for bit
    l1 = float(text.split("exact solution:")[1])
    assert l1 <= 4 * np.finfo(float).eps * 0.3


@pytest.mark.parametrize("target, message", [
    ("{path}:nowhere", "defines no 'nowhere'"),
    ("{path}:not_a_scene", "not_a_scene is a value of type int, not a jaxsph.Scene"),
    ("{path}", "defines 1 scenes"),  # my_dam only: lake is a function
    ("{missing}:my_dam", "not found"),
])
def test_scene_file_errors_are_one_line(tmp_path, capsys, target, message):
    path = tmp_path / "my_scenes.py"
    path.write_text(textwrap.dedent(USER_SCENE))
    spec = target.format(path=path, missing=tmp_path / "nope.py")
    code = main(["run", spec, "--particles", "40", "--quiet"])
    err = capsys.readouterr().err.strip()
    if message == "defines 1 scenes":  # one scene in the file: it is taken
        assert code == 0
        return
    assert code == 2 and len(err.splitlines()) == 1 and message in err


def test_a_broken_scene_file_is_reported_in_one_line(tmp_path, capsys):
    path = tmp_path / "broken.py"
    path.write_text("import numpy as np\nraise ValueError('oops')\n")
    assert main(["run", f"{path}:x", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "ValueError: oops" in err


@pytest.mark.parametrize("code", [0, 3])
def test_a_scene_file_that_exits_is_reported_in_one_line(tmp_path, capsys, code):
    """issue 33: ``sys.exit(0)`` in a scene file made ``jaxsph run`` print nothing and exit 0
    (``sys.exit(3)``: exit 3, silently)."""
    path = tmp_path / "leaves.py"
    path.write_text(f"import sys\nsys.exit({code})\n")
    assert main(["run", f"{path}:x", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"called sys.exit({code})" in err


def test_list_shows_each_scenes_effects(capsys):
    assert main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    row = {line.split()[0]: line for line in lines if line.startswith("  ") and len(line.split()) > 2}
    assert "manning(n=0.033)" in row["macdonald-sub"]
    assert "rain(R=5e-05), manning(n=0.033)" in row["rain-plane"]
    assert row["dam-stoker"].split()[2] == "-"
    assert any(line.startswith("effects:") and "jaxsph.DarcyWeisbach(f)" in line for line in lines)


BAD_CALLBACKS = '''
import numpy as np
import jaxsph

def flat(x):
    return np.zeros_like(x)

def still(x, Z, dtype):
    return np.ones(x.size, dtype), np.zeros(x.size, dtype)

short = jaxsph.Scene("short", "initial of the wrong size", (0.0, 1.0), flat,
                     lambda x, Z, dtype: (np.ones(7), np.zeros(7)),
                     jaxsph.Wall(), jaxsph.Wall(), "unsteady", 1.0)
single = jaxsph.Scene("single", "initial returns one array", (0.0, 1.0), flat,
                      lambda x, Z, dtype: np.ones(x.size), jaxsph.Wall(), jaxsph.Wall(), "unsteady", 1.0)
broken_bed = jaxsph.Scene("broken-bed", "topography raises", (0.0, 1.0), lambda x: 1 / 0,
                          still, jaxsph.Wall(), jaxsph.Wall(), "unsteady", 1.0)
'''


@pytest.mark.parametrize("name, message", [
    ("short", "initial(x, Z, dtype) returned h of shape (7,) for 40 particles"),
    ("single", "must return (h, q)"),
    ("broken_bed", "topography() failed: ZeroDivisionError"),
])
def test_errors_in_a_users_callbacks_are_one_line(tmp_path, capsys, name, message):
    path = tmp_path / "bad_callbacks.py"
    path.write_text(textwrap.dedent(BAD_CALLBACKS))
    assert main(["run", f"{path}:{name}", "--particles", "40", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err


BAD_EXACT = '''
import dataclasses
import numpy as np
import jaxsph

def flat(x):
    return np.zeros_like(x)

def still(x, Z, dtype):
    return np.ones(x.size, dtype), np.zeros(x.size, dtype)

base = jaxsph.Scene("lake", "a lake with a bad exact()", (0.0, 1.0), flat, still,
                    jaxsph.Wall(), jaxsph.Wall(), "unsteady", 0.05)
short = dataclasses.replace(base, exact=lambda x, Z, t: (np.ones(7), np.zeros(7)))
raises = dataclasses.replace(base, exact=lambda x, Z, t: 1 / 0)
nan = dataclasses.replace(base, exact=lambda x, Z, t: (np.full(x.size, np.nan), np.zeros(x.size)))
'''


@pytest.mark.parametrize("name, message", [
    ("short", "exact() must return (h, q) with one value per particle (40)"),
    ("raises", "exact() failed: ZeroDivisionError"),
    ("nan", "exact() returned NaN or infinite values"),
])
def test_a_bad_exact_solution_is_one_line_after_the_outputs_are_written(tmp_path, capsys, name, message):
    """issue 33: a wrong-length or raising ``exact`` gave a traceback before ``--out`` was
    written (the run was lost); one returning NaN printed ``L1 ... nan`` and exit 0."""
    path = tmp_path / "bad_exact.py"
    path.write_text(textwrap.dedent(BAD_EXACT))
    out = tmp_path / "kept.npz"
    assert main(["run", f"{path}:{name}", "--particles", "40", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert np.load(out)["h"].shape == (40,)


def test_rollout_uses_the_scenes_step_cap():
    """rain-plane starts dry: without its max_dt the first CFL step would be unbounded."""
    p = jaxsph.setup("rain-plane", 50)
    out = p.rollout(20)
    assert float(out.t) == pytest.approx(20.0) and np.all(np.isfinite(np.asarray(out.state.h)))


@pytest.mark.parametrize("options, message", [
    (dict(max_dt=0.0), "max_dt"), (dict(max_dt=-1.0), "max_dt"), (dict(max_dt=float("inf")), "max_dt"),
    (dict(cfl=5.0), "CFL"), (dict(cfl=0.0), "CFL"), (dict(dt=float("nan")), "time step"),
])
def test_bad_step_settings_are_refused_by_budgets_and_rollouts(options, message):
    p = jaxsph.setup("rain-plane", 30)
    with pytest.raises(jaxsph.JaxsphError, match=message):
        jaxsph.water_budget(p, 10, **options)
    if "dt" not in options:
        with pytest.raises(jaxsph.JaxsphError, match=message):
            p.rollout(10, **options)


def test_misshapen_effect_parameters_are_refused():
    p = jaxsph.setup("rain-plane", 50)
    bad = p.params._replace(effects=(jnp.ones(7) * 1e-5, p.params.effects[1]))
    with pytest.raises(jaxsph.JaxsphError, match="expected"):
        p.rollout(5, params=bad)


@pytest.mark.parametrize("make, message", [
    (lambda: jaxsph.Rain("abc"), "rain rate must be"),
    (lambda: jaxsph.Scene("s", "", (0.0, 1.0, 2.0), np.zeros_like, None, jaxsph.Wall(), jaxsph.Wall(),
                          "rest", 1.0), "domain must be two numbers"),
    (lambda: jaxsph.Scene("s", "", (0.0, 1.0), np.zeros_like, None, jaxsph.Wall(), jaxsph.Wall(),
                          "rest", 1.0, g="x"), "domain must be two numbers"),
])
def test_malformed_values_get_messages(make, message):
    with pytest.raises(jaxsph.JaxsphError, match=message):
        make()


def test_negative_topography_at_open_boundary_ghosts_is_refused():
    """rain-plane's bed at 10 particles: the outflow ghosts lie 5-15 m past the outlet, below 0,
    which only the poster's scheme (global X = h/H) cannot take."""
    with pytest.raises(jaxsph.JaxsphError, match="negative .* at the right ghost"):
        jaxsph.setup("rain-plane", 10, scheme="poster")
    jaxsph.setup("rain-plane", 20, scheme="poster")
    jaxsph.setup("rain-plane", 10)  # the datum-free schemes do not mind


@pytest.mark.parametrize("n", range(20, 30))
def test_float32_problems_build_at_any_particle_count(n):
    """A width rounded through float32 must not trip the neighbourhood capacity check."""
    p = jaxsph.setup("thacker", n, dtype="float32")
    p.model.freeze(p.params)
