"""User-facing entry points: :func:`setup` a problem, :func:`run` it, :func:`simulate` a scene.

``setup`` turns a scene and discretisation choices into a :class:`~jaxsph.problem.Problem`: the
static :class:`~jaxsph.model.Model`, the initial :class:`~jaxsph.model.State` and the
differentiable :class:`~jaxsph.model.Params`. ``run`` and ``simulate`` run it forward and return a
:class:`~jaxsph.result.Result`.
"""

from __future__ import annotations

import math
import os
import sys
import time

import jax.numpy as jnp
import numpy as np

from ._defaults import DEFAULT_CFL, DEFAULT_PARTICLES, DEFAULT_RATIO
from ._errors import JaxsphError, real_number
from .effects import check_run, check_step_cap, initial_parameters
from .model import Params, State, check_order, get_dtype, make_model
from .problem import Problem, check_params, check_state
from .result import Result
from .scenes import Scene, call_user_code, get_scene
from .schemes import DEFAULT_SCHEME, get_scheme
from .schemes.blocks import check_block
from .schemes.fluxes import DEFAULT_FLUX
from .space.kernels import DEFAULT_KERNEL, get_kernel
from .space.particles import ParticleSet, check_count, check_seed, jittered, lattice
from .space.reconstruction import DEFAULT_LIMITER
from .space.weights import CORRECTIONS, FiniteVolumeParticles, KernelGradients, get_weights
from .stepping import DEFAULT_MAX_STEPS, check_cfl, integrate, warm_up
from .stepping.integrators import get_integrator, resolve_integrator
from .stepping.status import Status

MAX_FRAMES = 100_000  # saved frames per run (save_every): far more than any plot or gauge needs



def _call_scene(scene: Scene, callback: str, *args):
    """Call a scene's callback; its own errors become one-line :class:`JaxsphError` messages."""
    return call_user_code(f"scene {scene.name!r}: {callback}()", getattr(scene, callback), *args)


def _real(scene: Scene, what: str, value) -> np.ndarray:
    """A callback's array, refused unless its values are real numbers (complex values would
    lose their imaginary part, strings and objects fail deep inside NumPy)."""
    array = np.asarray(value)
    if array.dtype.kind not in "biuf":
        raise JaxsphError(f"scene {scene.name!r}: {what} must be real numbers, got {array.dtype} values")
    return array


def _scene_arrays(scene: Scene, particles: ParticleSet, dtype):
    """Topography and initial state at the particles, checked for shape and finiteness."""
    n = particles.n
    z = _real(scene, "topography(x)", _call_scene(scene, "topography", particles.x)).astype(np.float64)
    if z.shape != (n,):
        raise JaxsphError(f"scene {scene.name!r}: topography(x) returned shape {z.shape} for {n} particles")
    state = _call_scene(scene, "initial", particles.x, z.astype(dtype), np.dtype(dtype).type)
    if not (isinstance(state, (tuple, list)) and len(state) == 2):
        raise JaxsphError(f"scene {scene.name!r}: initial(x, Z, dtype) must return (h, q)")
    h0, q0 = (_real(scene, f"initial(x, Z, dtype)'s {name}", v) for name, v in zip("hq", state))
    for name, v in (("h", h0), ("q", q0)):
        if v.shape != (n,):
            raise JaxsphError(f"scene {scene.name!r}: initial(x, Z, dtype) returned {name} of shape "
                              f"{v.shape} for {n} particles")
    return z, h0, q0


def physical_memory() -> int:
    """Bytes of physical memory of this machine (``SC_PAGE_SIZE * SC_PHYS_PAGES``)."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def bytes_per_particle(family, kernel, ratio: float) -> float:
    """An upper estimate of a run's peak memory per interior particle, in bytes (float64).

    With ``K`` stencil rows:

    * kernel gradients (and Voronoi weights, K = 1): ``150 B + 150 B`` per row;
    * fvpm adds its quadrature, which holds ``pieces x nodes x (2K + 2)`` values per particle for
      each of the ``K`` rows (``pieces = 1 + 2 (1 + knots)`` per particle), taken as
      ``3.5 x 8 B x pieces x nodes x K (2K + 2)``.

    The constants lie above the peak resident size measured on the CPU (dam-stoker, a few Euler
    steps; measured: ``docs/lab-notes.md``). ``K`` is taken as ``ceil(reach / dx)``, one row
    more than the lattice needs (a jittered set may need it), so the estimate runs high.
    """
    reach = family.reach(kernel, float(ratio))  # in units of dx
    rows = 1 if reach is None else max(1, math.ceil(reach))
    estimate = 150.0 + 150.0 * rows
    if isinstance(family, FiniteVolumeParticles):
        pieces = 1 + 2 * (1 + len(kernel.knots))
        estimate += 28.0 * pieces * family.nodes * rows * (2 * rows + 2)
    return estimate


def _planned_weights(scheme, weights, jitter: float, particles: ParticleSet | None):
    """The weight family :func:`jaxsph.model.default_weights` will pick, known before any
    particle is placed (kernel gradients become fvpm off the lattice)."""
    if weights is not None:
        return get_weights(weights)
    family = get_scheme(scheme).weights
    off_lattice = jitter != 0 if particles is None else particles.spacing is None
    if isinstance(family, KernelGradients) and off_lattice:
        return get_weights("fvpm")
    return family


def check_memory(n: int, family, kernel, ratio: float) -> None:
    """Refuse a particle count whose estimated footprint (:func:`bytes_per_particle`) exceeds
    the machine's physical memory, before anything is allocated."""
    need = n * bytes_per_particle(family, get_kernel(kernel), ratio)
    have = physical_memory()
    if need > have:
        raise JaxsphError(
            f"{n} particles do not fit in memory: a run with {family.name} weights needs about "
            f"{need / 2**30:.3g} GiB ({bytes_per_particle(family, get_kernel(kernel), ratio):.0f} "
            f"B per particle), this machine has {have / 2**30:.3g} GiB")


def make_particles(scene: Scene, n_particles: int, jitter: float = 0.0, seed: int = 0) -> ParticleSet:
    if jitter == 0:
        return lattice(n_particles, scene.domain)
    return jittered(n_particles, scene.domain, jitter=jitter, seed=seed)


def setup(scene="dam-stoker", n_particles: int = DEFAULT_PARTICLES, *, scheme=DEFAULT_SCHEME,
          kernel=DEFAULT_KERNEL, ratio: float = DEFAULT_RATIO, jitter: float = 0.0, seed: int = 0,
          flux=DEFAULT_FLUX, correction="m1", max_ratio: float | None = None, dtype="float64",
          particles: ParticleSet | None = None, weights=None, order=1,
          limiter=DEFAULT_LIMITER, block="auto") -> Problem:
    """Discretise ``scene`` on ``n_particles`` interior particles.

    ``ratio = l / dx`` sets the kernel width ``l`` (``dx = L / N``); the neighbourhood is built
    for ``max_ratio`` (default ``ratio``), the widest kernel the problem will be asked to use.
    ``weights`` picks the pair-weight family ("sph", "fv", "fvpm" or a family value, see
    :mod:`jaxsph.space.weights`); by default the scheme's own on a lattice and "fvpm" in place of
    kernel gradients on any other particle set. ``order=2`` reconstructs the pair states to the
    pair midpoints with ``limiter`` ("minmod" or "vanalbada"; :mod:`jaxsph.space.reconstruction`),
    for the schemes that have a second order (wb, hydrostatic, fv, naive). ``block`` ("auto",
    ``None`` or a number of particles) evaluates a first-order scheme block by block over the
    particles, which keeps its intermediate arrays in the caches on large sets (``"auto"``:
    nearly equal blocks of at most 16 384 from 250 000 interior particles on;
    :mod:`jaxsph.schemes.blocks`).
    """
    scene = get_scene(scene)
    scheme_value = get_scheme(scheme)
    reconstruction = check_order(scheme_value, order, limiter)
    get_kernel(kernel)
    dtype = get_dtype(dtype)
    if correction not in CORRECTIONS:
        raise JaxsphError(f"unknown correction {correction!r}; choose one of: {', '.join(CORRECTIONS)}")
    if weights is not None:
        get_weights(weights)
    ratio = real_number(ratio, "kernel ratio l/dx", above=0)
    max_ratio = ratio if max_ratio is None else real_number(max_ratio, "max_ratio", above=0)
    if max_ratio < ratio:
        raise JaxsphError(f"max_ratio ({max_ratio}) must be at least ratio ({ratio})")
    seed = check_seed(seed)
    if particles is None:
        n_particles = check_count(n_particles)
    else:
        if not isinstance(particles, ParticleSet):
            raise JaxsphError(f"particles must be a jaxsph ParticleSet, got {type(particles).__name__}")
        if tuple(particles.domain) != tuple(float(v) for v in scene.domain):
            raise JaxsphError(f"the particles cover {particles.domain}, not the scene's domain "
                              f"{tuple(float(v) for v in scene.domain)}")
        n_particles = particles.n
    check_block(block, n_particles, reconstruction.order, scheme_value, flux=flux)
    check_memory(n_particles, _planned_weights(scheme, weights, jitter, particles), kernel, max_ratio)
    if particles is None:
        particles = make_particles(scene, n_particles, jitter, seed)
    dx = particles.mean_spacing
    model = make_model(particles, scheme, scene.left, scene.right, kernel=kernel,
                       max_width=max_ratio * dx, flux=flux, weights=weights, correction=correction,
                       topography_fn=lambda x: _real(scene, "topography(x)", _call_scene(scene, "topography", x)),
                       g=scene.g, dtype=dtype,
                       effects=scene.effects, order=order, limiter=limiter, block=block)
    z, h0, q0 = _scene_arrays(scene, particles, dtype)
    state0 = State(jnp.asarray(h0, dtype), jnp.asarray(q0, dtype))
    params = Params(topography=jnp.asarray(z, dtype), kernel_width=jnp.asarray(ratio * dx, dtype),
                    effects=initial_parameters(model.effects, particles.x, dtype))
    check_params(params, particles.n, model.scheme.datum_free)
    model.check_width(params.kernel_width)
    return Problem(scene, model, state0, params, ratio)


def check_steady_tol(steady_tol) -> None:
    """``None`` (no steady-state stop) or a positive, finite residual tolerance: ``inf`` would
    call the initial state steady, ``0`` or less can never be reached."""
    if steady_tol is None:
        return
    value = _as_float("steady_tol", steady_tol)
    if not (math.isfinite(value) and value > 0):
        raise JaxsphError(f"steady_tol must be positive and finite, got {steady_tol!r}")


def check_save_every(save_every, t_final, n: int) -> None:
    """``None`` (no frames) or a positive, finite interval giving at most :data:`MAX_FRAMES`
    frames (``floor(t_final / save_every) + 1``) that fit in memory (``2 n`` float64 values
    per frame, kept twice: the frames and the stacked history)."""
    if save_every is None:
        return
    value = _as_float("save_every", save_every)
    if not (math.isfinite(value) and value > 0):
        raise JaxsphError(f"save_every must be positive and finite (seconds), got {save_every!r}")
    t_final = float(t_final)
    if not (math.isfinite(t_final) and t_final > 0):
        return  # the solver refuses such a final time
    count = t_final / value  # inf for a subnormal interval
    frames = math.floor(count) + 1 if math.isfinite(count) else math.inf
    frame_bytes = 2 * 2 * 8 * n
    if frames > MAX_FRAMES:
        raise JaxsphError(f"save_every = {save_every!r} asks for {frames:.3g} frames up to t = "
                          f"{t_final:g}, more than {MAX_FRAMES}: use save_every >= "
                          f"{t_final / (MAX_FRAMES - 1):.3g}")
    if frames * frame_bytes > physical_memory():
        raise JaxsphError(f"save_every = {save_every!r}: {frames} frames of {n} particles need "
                          f"{frames * frame_bytes / 2**30:.3g} GiB, this machine has "
                          f"{physical_memory() / 2**30:.3g} GiB")


def _as_float(name: str, value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise JaxsphError(f"{name} must be a number, got {value!r}") from None


def run(problem: Problem, *, integrator=None, t_final=None, cfl=DEFAULT_CFL,
        dt=None, steady_tol=None, save_every=None, progress=False, chunk_steps=2000,
        max_dt=None, max_steps=DEFAULT_MAX_STEPS) -> Result:
    """Run a :class:`Problem` forward (see :func:`simulate`); ``max_dt`` defaults to the scene's,
    ``integrator`` to Euler at first order and SSP-RK3 at second
    (:func:`jaxsph.stepping.integrators.default_integrator`).

    A run stopped after it started, by Ctrl-C or by an error (a negative depth, say), raises as
    usual; the exception then carries the part it had done as ``partial_result``, a
    :class:`Result` with ``complete=False`` (the frames saved so far and the state of the last
    complete chunk of steps)."""
    scene = problem.scene
    integrator = resolve_integrator(integrator, problem.model.order)
    check_cfl(cfl)
    if t_final is None:
        t_final = scene.t_final
        if scene.kind == "steady" and steady_tol is None:
            steady_tol = scene.steady_tol
    if max_dt is None:
        max_dt = scene.max_dt
    check_steady_tol(steady_tol)
    check_save_every(save_every, t_final, problem.model.n)
    check_state(problem.state0, problem.model.n, problem.model.dtype)
    check_step_cap(problem.model.effects, problem.state0.h, dt, max_dt)
    check_run(problem.model.effects, t_final, problem.model.dtype)
    if progress:  # a long wait with nothing on screen looks like a hang
        print(f"{scene.name}: compiling the step program ...", file=sys.stderr, flush=True)
    compile_start = time.perf_counter()
    warm_up(problem.model, problem.state0, problem.params, integrator=integrator, dt=dt)
    compile_time = time.perf_counter() - compile_start
    try:
        out = integrate(problem.model, problem.state0, problem.params, float(t_final),
                        integrator=integrator, cfl=cfl, dt=dt, steady_tol=steady_tol,
                        save_every=save_every, chunk_steps=chunk_steps, progress=progress,
                        label=scene.name, max_dt=max_dt, max_steps=max_steps)
    except (KeyboardInterrupt, JaxsphError) as stop:
        done = getattr(stop, "integration", None)
        if done is not None:  # the run had started: keep what it did for the caller
            try:
                stop.partial_result = _result(problem, done, integrator, compile_time, save_every,
                                              complete=False)
            except Exception:  # keeping it must not hide why the run stopped
                pass
        raise
    return _result(problem, out, integrator, compile_time, save_every)


def _result(problem: Problem, out, integrator, compile_time: float, save_every,
            complete: bool = True) -> Result:
    """The :class:`Result` of a forward run's :class:`~jaxsph.stepping.driver.Integration`
    (``complete=False``: of the part of a run done before it was interrupted or failed; its
    frames are those saved before then, ``h``, ``q`` and ``t`` the state it had reached)."""
    scene, model = problem.scene, problem.model
    hist_h = np.stack([f.h for f in out.frames]) if save_every else np.zeros((0, model.n))
    hist_q = np.stack([f.q for f in out.frames]) if save_every else np.zeros((0, model.n))
    return Result(
        scene=scene.name, scheme=model.scheme.name,
        integrator=get_integrator(integrator).name,
        kernel=model.kernel.name, weights=model.weights.name, ratio=problem.ratio,
        order=model.order, limiter=getattr(model.reconstruction.limiter, "name", None),
        jitter=model.particles.jitter, x=np.asarray(model.particles.x), w=problem.w,
        h=np.asarray(out.state.h, dtype=np.float64), q=np.asarray(out.state.q, dtype=np.float64),
        Z=np.asarray(problem.params.topography, dtype=np.float64), t=out.t, steps=out.steps,
        residual=out.residual, converged=out.converged, wall_time=out.wall_time,
        compile_time=compile_time, times=out.times if save_every else np.zeros(0),
        history_h=hist_h, history_q=hist_q, scene_def=scene,
        share=None if model.scheme.share is None else problem.share(out.state),
        status=Status(*(np.asarray(v) for v in out.status)), rejected=out.rejected,
        kernel_path=model.kernel_path.reason, complete=complete,
    )


def simulate(scene="dam-stoker", n_particles: int = DEFAULT_PARTICLES, *, scheme=DEFAULT_SCHEME,
             integrator=None, kernel=DEFAULT_KERNEL, ratio: float = DEFAULT_RATIO,
             jitter: float = 0.0, seed: int = 0, t_final: float | None = None,
             cfl: float = DEFAULT_CFL, dt: float | None = None, flux=DEFAULT_FLUX, correction="m1",
             steady_tol: float | None = None, save_every: float | None = None,
             progress: bool = False, dtype="float64", max_dt: float | None = None,
             weights=None, max_steps: int = DEFAULT_MAX_STEPS, order=1,
             limiter=DEFAULT_LIMITER, block="auto") -> Result:
    """Simulate a named scene and return a :class:`Result`.

    Steady scenes run until the residual (see :mod:`jaxsph.stepping.step`) falls below the scene's
    tolerance (``steady_tol`` overrides it) or until their maximum time; giving ``t_final``
    runs to exactly that time instead. Other scenes stop at their reference time unless
    ``t_final`` is given. ``save_every`` (seconds) keeps frames in ``history_h/q``.
    ``max_dt`` caps the CFL step (default: the scene's ``max_dt``, if any). ``weights`` picks
    the pair-weight family (see :func:`setup`). A run that would take more than ``max_steps``
    steps is refused (see :func:`jaxsph.stepping.driver.integrate`); ``Result.status`` holds what
    the run's status found (:mod:`jaxsph.stepping.status`). ``block``: see :func:`setup`.
    ``integrator`` (default ``None``): Euler at first order, SSP-RK3 at second order; explicit
    Euler at second order runs but warns (:class:`~jaxsph.JaxsphWarning`) that it is first order
    in time.
    """
    problem = setup(scene, n_particles, scheme=scheme, kernel=kernel, ratio=ratio, jitter=jitter,
                    seed=seed, flux=flux, correction=correction, dtype=dtype, weights=weights,
                    order=order, limiter=limiter, block=block)
    return run(problem, integrator=integrator, t_final=t_final, cfl=cfl, dt=dt,
               steady_tol=steady_tol, save_every=save_every, progress=progress, max_dt=max_dt,
               max_steps=max_steps)


__all__ = ["Problem", "Result", "setup", "simulate", "run", "check_state", "check_params"]
