"""Ensembles: many members of one problem advanced by a single compiled rollout.

A member is a pair (initial state, parameters); members differ in either or both. The run is
``jax.vmap`` of :func:`jaxsph.stepping.rollout.rollout` over the members, so every member takes
the same number of steps:

* with ``dt`` given, every member takes that fixed step;
* with ``dt=None``, every step is one shared CFL step, the smallest of the members' own
  ``CFL / max_i rate_i`` (the minimum of an ``all_gather`` over the member axis, so that
  gradients flow through it as through a single run's CFL step), so that all members stay at the
  same time and the ensemble's frames line up.

Where JAX sees more than one device (on a CPU host: ``--xla_force_host_platform_device_count=D``
in ``XLA_FLAGS`` before JAX starts; see :func:`host_devices`), the members are split evenly over
the devices: a ``jax.shard_map`` over a one-axis mesh gives each device its members, which it
advances with ``vmap``, so that a host with two cores runs two halves of the ensemble side by
side; the shared CFL step is the minimum over the members of each device, then over the devices.
The member count must then be a multiple of the device count; otherwise everything runs on the
first device. The split gives the same values, bit for bit, as one device, and the same
gradients to round-off (``tests/stepping/test_ensembles.py``). Before, the split was left to
XLA's automatic partitioning of the ``vmap`` (sharded inputs): the same values, but slower
(measured: ``docs/lab-notes.md``).

The compiled driver is cached on the model's value (:class:`jaxsph.model.Model` compares by
value) and the run's static choices, so a second ensemble of the same shape does not compile.
"""

from __future__ import annotations

from functools import partial
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from .._compat import backends_started
from .._compile import jit
from .._errors import JaxsphError
from ..model import Model, Params, State
from .rollout import Rollout, check_save_steps, check_steps, rollout

#: name of the vmapped member axis (the axis the shared CFL step is reduced over)
MEMBER_AXIS = "members"
#: name of the mesh axis the members are split over where there are several devices
DEVICE_AXIS = "devices"


def stack(members: Sequence):
    """One pytree with a leading member axis from a list of equal-shaped pytrees (states or
    :class:`~jaxsph.model.Params`)."""
    members = list(members)
    if not members:
        raise JaxsphError("an ensemble needs at least one member")
    return jax.tree_util.tree_map(lambda *leaves: jnp.stack([jnp.asarray(v) for v in leaves]), *members)


def host_devices(count: int) -> None:
    """Ask JAX for ``count`` CPU devices (one per core to use for ensemble members): JAX's own
    setting ``jax_num_cpu_devices``, which only acts before JAX has started its CPU backend (i.e.
    before the first array is made), like :func:`jaxsph.enable_x64` a choice the program makes
    once. Refused, in one line, once the backend runs with another count.

    XLA's CPU client gives its one thread pool, shared by all its devices, at least ``count``
    threads, whatever ``NPROC`` asks: in a process with two host devices even a single run gets
    two threads."""
    count = int(count)
    if count < 1:
        raise JaxsphError(f"host device count must be at least 1, got {count}")
    if backends_started():
        have = len(jax.devices("cpu"))
        if have != count:
            raise JaxsphError(f"JAX's CPU backend already runs with {have} device(s); call "
                              f"host_devices({count}) before any JAX array is made")
        return
    jax.config.update("jax_num_cpu_devices", count)


def _members(model: Model, states: State, params: Params):
    """Number of members, the member axis of states and of parameters (0 or ``None``: shared),
    and the states as arrays of the model's dtype."""
    if not (isinstance(states, tuple) and len(states) == 2):
        raise JaxsphError("ensemble states must be a State (h, q)")
    states = State(*(jnp.asarray(v, model.dtype) for v in states))
    state_batched = np.ndim(states.h) == 2
    params_batched = np.ndim(params.topography) == 2
    if np.ndim(states.h) not in (1, 2) or np.ndim(states.q) != np.ndim(states.h):
        raise JaxsphError(f"ensemble states must be (h, q) arrays of shape (N,) or (members, N), "
                          f"got {np.shape(states.h)} and {np.shape(states.q)}")
    if not (state_batched or params_batched):
        raise JaxsphError("an ensemble needs a member axis: give states of shape (members, N) "
                          "or parameters stacked over members (jaxsph.stack_members)")
    sizes = set()
    if state_batched:
        sizes.add(np.shape(states.h)[0])
        if np.shape(states.q) != np.shape(states.h) or np.shape(states.h)[1] != model.n:
            raise JaxsphError(f"ensemble states must have shape (members, {model.n}), got "
                              f"{np.shape(states.h)} and {np.shape(states.q)}")
    if not params_batched and np.ndim(params.kernel_width) != 0:
        raise JaxsphError("stack every parameter over the members (jaxsph.stack_members), not the "
                          f"kernel width alone (its shape is {np.shape(params.kernel_width)})")
    if params_batched:
        for leaf in jax.tree_util.tree_leaves(params):
            if np.ndim(leaf) < 1:
                raise JaxsphError("stacked ensemble parameters need the member axis on every leaf "
                                  "(kernel width included); build them with jaxsph.stack_members")
            sizes.add(np.shape(leaf)[0])
    if len(sizes) != 1:
        raise JaxsphError(f"ensemble members disagree in number: leading axes {sorted(sizes)}")
    members = sizes.pop()
    if members < 1:
        raise JaxsphError("an ensemble needs at least one member")
    return members, (0 if state_batched else None), (0 if params_batched else None), states


@partial(jit, static_argnames=("model", "n_steps", "integrator", "fixed_dt", "cfl",
                                   "save_every", "max_dt", "state_axis", "param_axis", "mesh"))
def _run(model, n_steps, integrator, fixed_dt, cfl, save_every, max_dt, state_axis, param_axis,
         mesh, states, params, dt):
    """The members' rollouts: ``vmap`` over the members, and with a ``mesh`` inside a
    ``shard_map`` that gives each device its share of them (the shared CFL step is then the
    minimum over the members of every device)."""
    axes = MEMBER_AXIS if mesh is None else (MEMBER_AXIS, DEVICE_AXIS)

    def member(state, member_params, dt):
        return rollout(model, state, member_params, n_steps, integrator=integrator,
                       dt=dt if fixed_dt else None, cfl=cfl, save_every=save_every, max_dt=max_dt,
                       axis_name=None if fixed_dt else axes)

    def members(states, params, dt):
        return jax.vmap(member, in_axes=(state_axis, param_axis, None), axis_name=MEMBER_AXIS)(states, params, dt)

    if mesh is None:
        return members(states, params, dt)
    # check_vma=False: the rollout's carries start as constants and come back varying over the
    # devices, which shard_map's type check would refuse (values are unaffected)
    return jax.shard_map(members, mesh=mesh, in_specs=(_spec(state_axis), _spec(param_axis), PartitionSpec()),
                         out_specs=PartitionSpec(DEVICE_AXIS), check_vma=False)(states, params, dt)


def _spec(axis):
    """How an input is laid out over the devices: split along its member axis, or copied."""
    return PartitionSpec(DEVICE_AXIS) if axis == 0 else PartitionSpec()


def _mesh(members: int, devices):
    """A one-axis mesh over ``devices``, or ``None`` where the members stay on one device."""
    if len(devices) < 2 or members % len(devices):
        return None
    return Mesh(np.asarray(devices), (DEVICE_AXIS,))


def _place(tree, axis, mesh):
    """Put ``tree`` on the mesh's devices: split along the member axis, or copied to each."""
    if mesh is None:
        return tree
    return jax.device_put(tree, NamedSharding(mesh, _spec(axis)))


def ensemble_rollout(model: Model, states: State, params: Params, n_steps: int, *,
                     integrator: str = "euler", dt=None, cfl: float = 0.9, save_every: int = 0,
                     max_dt=None, devices=None) -> Rollout:
    """Advance every member ``n_steps`` steps; returns a
    :class:`~jaxsph.stepping.rollout.Rollout` whose leaves carry the member axis first (one
    status per member).

    ``states``: one :class:`~jaxsph.model.State` shared by all members, or one with arrays of
    shape ``(members, N)``. ``params``: one :class:`~jaxsph.model.Params`, or parameters stacked
    over the members (:func:`stack`). ``dt``: a fixed step, or ``None`` for the shared CFL step.
    ``devices``: where to split the members (default: all of JAX's devices of the default kind).
    """
    n_steps = check_steps(n_steps)
    members, state_axis, param_axis, states = _members(model, states, params)
    mesh = _mesh(members, list(jax.devices() if devices is None else devices))
    states = _place(states, state_axis, mesh)
    params = _place(params, param_axis, mesh)
    fixed_dt = dt is not None
    return _run(model, n_steps, integrator, fixed_dt, float(cfl), check_save_steps(save_every),
                None if max_dt is None else float(max_dt), state_axis, param_axis, mesh, states, params,
                jnp.asarray(dt if fixed_dt else 0.0, model.dtype))
