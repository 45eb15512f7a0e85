"""The closed loop on an MJX plant: a whole episode one jitted ``lax.scan``, batchable.

The plant is ``mjx.step`` on ``robot.model`` (built from the same MjModel as the C plant: the
same soft contacts, solver and integrator, in the robot's float type), stepped at the
model's timestep with Eq 4 at every substep and the C plant's NaN guard. Contact forces come
from MJX's constraint forces of the foot-floor contacts.

One cache of compiled episode programs serves :func:`run_mjx`, :func:`run_mjx_batch` and the
sweeps (:func:`compiled_episode`): a program per controller, episode length, argument shapes
and device layout.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from mppi_jax.plant import PlantParams, eq4, make_plant_params, to_ctrl
from mppi_jax.robot import Robot
from mppi_jax.sim import disturb
from mppi_jax.sim.log import (
    FZ_EPS,
    EpisodeLog,
    contact_geoms,
    finish_log,
    initial_q,
    num_substeps,
    num_ticks,
    start_quantities,
)

__all__ = [
    "Pushes",
    "push_arrays",
    "episode_fn",
    "compiled_episode",
    "compile_count",
    "run_mjx",
    "run_mjx_batch",
    "stack_params",
    "batch_plant",
    "contacts_of",
    "contact_forces",
]

try:  # MJX's contact force of one contact; not in its public namespace.
    from mujoco.mjx._src.support import contact_force as _contact_force
except ImportError:  # pragma: no cover - depends on the MJX version
    _contact_force = None


def contacts_of(d: mjx.Data):
    """The contacts of an MJX data (where this MJX version keeps them)."""
    impl = getattr(d, "_impl", None)
    return impl.contact if impl is not None and hasattr(impl, "contact") else d.contact


def contact_forces(m: mjx.Model, d: mjx.Data, ncon: int) -> jax.Array:
    """World-frame contact forces ``(ncon, 3)`` (force of geom1 on geom2, along +normal)."""
    if _contact_force is None:  # pragma: no cover - depends on the MJX version
        raise RuntimeError(
            "this MJX version has no mujoco.mjx._src.support.contact_force; the MJX plant "
            "cannot measure contact forces."
        )
    return jnp.stack([_contact_force(m, d, i, to_world_frame=True)[:3] for i in range(ncon)])


def _measure(robot: Robot, foot_g, ground_g, d: mjx.Data, start_arr):
    """Per-step contact and foot quantities of an MJX data after ``mjx.step``."""
    m = robot.model
    c = contacts_of(d)
    ncon = int(c.dist.shape[0])
    dtype = d.qpos.dtype
    sid = int(robot.contact_sites[0])
    foot_x0, sole_z0 = start_arr[0], start_arr[1:3]
    R = d.site_xmat[sid].reshape(3, 3)
    pts_z = d.site_xpos[sid][2] + jnp.asarray(robot.sole, dtype) * R[2, 0]
    slip = d.site_xpos[sid][0] - foot_x0
    lift = jnp.max(pts_z - sole_z0)
    if ncon == 0:
        z = jnp.zeros((), dtype)
        return z, z, jnp.full((), jnp.nan, dtype), jnp.zeros((), jnp.int32), slip, lift
    g1, g2 = c.geom[:, 0], c.geom[:, 1]
    foot1 = jnp.isin(g1, jnp.asarray(foot_g))
    foot2 = jnp.isin(g2, jnp.asarray(foot_g))
    gr1 = jnp.isin(g1, jnp.asarray(ground_g))
    gr2 = jnp.isin(g2, jnp.asarray(ground_g))
    sign = jnp.where(foot2 & gr1, 1.0, jnp.where(foot1 & gr2, -1.0, 0.0)).astype(dtype)
    active = (c.dist < c.includemargin) & (sign != 0)
    f = contact_forces(m, d, ncon) * (sign * active)[:, None]
    fz = jnp.sum(f[:, 2])
    fx = jnp.sum(f[:, 0])
    zmp = jnp.where(fz > FZ_EPS, jnp.sum(c.pos[:, 0] * f[:, 2]) / jnp.maximum(fz, FZ_EPS), jnp.nan)
    return fz, fx, zmp, jnp.sum(active).astype(jnp.int32), slip, lift


class Pushes(NamedTuple):
    """Pushes of an MJX episode as arrays (``P`` pushes; a batch adds a leading axis).

    Attributes:
      first, end: the ticks ``first <= k < end`` on which each push's force acts ``(P,)``.
      body: the pushed body's id ``(P,)``.
      force: the world force [N] on the body's centre of mass ``(P, 3)``.
    """

    first: np.ndarray
    end: np.ndarray
    body: np.ndarray
    force: np.ndarray


def push_arrays(robot: Robot, pushes: list, dt: float) -> Pushes:
    """A batch's :class:`Pushes`: one list of :class:`mppi_jax.sim.disturb.Push` es per episode.

    ``B`` lists; the shorter ones are padded with pushes of no force.

    Raises:
      ValueError: as :func:`mppi_jax.sim.disturb.push_plan`, or for an empty batch.
    """
    if not pushes:
        raise ValueError("push_arrays needs one list of pushes per episode (got none).")
    plans = [disturb.push_plan(robot, p, dt) for p in pushes]
    P = max(1, max(len(p) for p in plans))
    out = Pushes(
        np.zeros((len(plans), P), np.int32),
        np.zeros((len(plans), P), np.int32),
        np.zeros((len(plans), P), np.int32),
        np.zeros((len(plans), P, 3)),
    )
    for i, plan in enumerate(plans):
        for j, (k0, k1, body, force) in enumerate(plan):
            out.first[i, j], out.end[i, j], out.body[i, j] = k0, k1, body
            out.force[i, j] = force
    return out


def episode_fn(controller, n_ticks: int, substeps: int):
    """The (un-jitted) episode ``(params, plant, key, q0, start[, push]) -> {field: (n, ...)}``.

    ``start`` is :meth:`mppi_jax.sim.log.Start.array`'s; the controller's state is
    initialised inside (``controller.init`` at ``q0`` with ``key``). ``push`` (optional,
    :class:`Pushes`) sets ``xfrc_applied`` tick by tick, as
    :func:`mppi_jax.sim.disturb.push_on_tick` does on the C plant. The dict has the
    per-tick fields of :class:`EpisodeLog` that the plant and the controller produce.
    """
    robot = controller.robot
    model = robot.model
    foot_g, ground_g = contact_geoms(robot)
    dtype = robot.dtype

    nbody = int(model.nbody)

    def applied(push, k):
        """``xfrc_applied`` of tick ``k``: the pushes whose window holds it."""
        on = ((push.first <= k) & (k < push.end)).astype(dtype)
        x = jnp.zeros((nbody, 6), dtype)
        return x.at[push.body, :3].add(push.force.astype(dtype) * on[:, None])

    def episode(params, plant: PlantParams, key, q0, start_arr, push=None):
        q0 = q0.astype(dtype)
        cstate = controller.init(params, q0, key)
        plant = PlantParams(jnp.asarray(plant.kp, dtype), jnp.asarray(plant.kd, dtype))
        d0 = robot.data0.replace(
            qpos=q0, qvel=jnp.zeros(robot.nv, dtype), ctrl=jnp.zeros(robot.nu, dtype)
        )

        def tick(carry, k):
            d, cs, last_tau = carry
            q, qd = d.qpos, d.qvel
            out, cs = controller.step(params, cs, q, qd)
            if push is not None:  # (static: an episode without pushes is as it was)
                d = d.replace(xfrc_applied=applied(push, k))

            def substep(c2, _):
                d, last, ok = c2
                tau = eq4(robot, out.tau_star, out.q_des, d.qpos, d.qvel, plant)
                fin = jnp.all(jnp.isfinite(tau))
                tau = jnp.where(fin, tau, last)
                d = mjx.step(model, d.replace(ctrl=to_ctrl(robot, tau)))
                meas = _measure(robot, foot_g, ground_g, d, start_arr)
                return (d, tau, ok & fin), (tau, meas)

            (d, last_tau, ok), (taus, meas) = jax.lax.scan(
                substep, (d, last_tau, out.ok), jnp.arange(substeps)
            )
            fz, fx, zmp, nc, slip, lift = (x[0] for x in meas)
            row = {
                "q": q,
                "qd": qd,
                "tau": taus[0],
                "tau_star": out.tau_star,
                "reference": out.reference,
                "zmp": zmp,
                "normal_force": fz,
                "tangential_force": fx,
                "foot_slip": slip,
                "foot_lift": lift,
                "n_contacts": nc,
                "ok": ok,
                "pred_zmp": out.pred_zmp,
                "ess": out.ess,
                "best_cost": out.best_cost,
                "mean_cost": out.mean_cost,
            }
            return (d, cs, last_tau), row

        carry0 = (d0, cstate, jnp.zeros(robot.nu, dtype))
        _, rows = jax.lax.scan(tick, carry0, jnp.arange(n_ticks))
        return rows

    return episode


_COMPILED: dict = {}
_COMPILES = {"n": 0}


def compile_count() -> int:
    """How many episode programs this process has compiled (for tests)."""
    return _COMPILES["n"]


def _signature(args) -> str:
    leaves, tree = jax.tree.flatten(args)
    return str(tree) + str([(jnp.shape(x), str(jnp.result_type(x))) for x in leaves])


def compiled_episode(
    controller,
    n_ticks: int,
    substeps: int,
    args,
    *,
    batch=None,
    mesh=None,
    on_compile=None,
    make=episode_fn,
):
    """The compiled episode program for ``args`` (cached), and its compile time [s].

    Args:
      controller: the controller.
      n_ticks: the episode's length in control ticks.
      substeps: plant steps per tick.
      args: example ``(params, plant, key, q0, start[, push])`` (values or
        ``ShapeDtypeStruct``): with ``batch``, all but ``q0`` and ``start`` have a leading
        batch axis.
      batch: ``None`` for one episode, else the batch size ``B`` (vmapped episodes).
      mesh: a 1-D ``jax.sharding.Mesh`` to shard the batch over (``q0`` and ``start``
        replicated); ``None``: wherever JAX puts it.
      on_compile: on a cache miss, called with None before the compile and with its wall
        time [s] after it (not called on a hit).
      make: the episode's builder ``make(controller, n_ticks, substeps)`` (default
        :func:`episode_fn`; a robot family may bring its own, with its own measurements).

    Returns:
      ``(program, compile_s)``; ``compile_s`` is 0 on a cache hit.
    """
    # By identity (a controller holds arrays); the entry keeps the controller alive, so its
    # id cannot be reused while the entry exists.
    key = (id(controller), make, n_ticks, substeps, batch, mesh, _signature(args))
    hit = _COMPILED.get(key)
    if hit is not None:
        return hit[0], 0.0
    fn = make(controller, n_ticks, substeps)
    kw = {}
    if batch is not None:
        extra = (0,) * (len(args) - 5)  # a push, batched like the parameters
        fn = jax.vmap(fn, in_axes=(0, 0, 0, None, None, *extra))
        if mesh is not None:
            spec = jax.sharding.PartitionSpec(mesh.axis_names[0])
            b = jax.sharding.NamedSharding(mesh, spec)
            r = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec())
            kw = {"in_shardings": (b, b, b, r, r, *(b for _ in extra)), "out_shardings": b}
    if on_compile is not None:
        on_compile(None)
    t0 = time.perf_counter()
    program = jax.jit(fn, **kw).lower(*args).compile()
    dt = time.perf_counter() - t0
    _COMPILES["n"] += 1
    _COMPILED[key] = (program, controller)
    if on_compile is not None:
        on_compile(dt)
    return program, dt


def stack_params(params: list):
    """A batch of parameter pytrees (``ControllerParams``, ``PlantParams``) stacked leafwise."""
    return jax.tree.map(lambda *x: jnp.stack([jnp.asarray(v) for v in x]), *params)


def _to_host(rows: dict) -> dict:
    rows = jax.device_get(rows)
    return {
        k: np.asarray(v, dtype=float) if np.issubdtype(np.asarray(v).dtype, np.floating) else v
        for k, v in rows.items()
    }


def _run(
    controller, params, plant, key, q0, batch, duration, on_compile=None, push=None
) -> EpisodeLog:
    robot = controller.robot
    dt = float(controller.config.dt)
    n = num_ticks(dt, duration)
    sub = num_substeps(robot, dt)
    q_init = initial_q(robot, q0)
    start = start_quantities(robot, q_init)
    q0_arr = jnp.asarray(q_init, robot.dtype)
    args = (params, plant, key, q0_arr, jnp.asarray(start.array(robot.dtype)))
    if push is not None:
        args = (*args, jax.tree.map(jnp.asarray, push))
    fn, _ = compiled_episode(controller, n, sub, args, batch=batch, on_compile=on_compile)
    t0 = time.perf_counter()
    rows = jax.block_until_ready(fn(*args))
    wall = time.perf_counter() - t0
    rows = _to_host(rows)
    lead = rows["zmp"].shape
    rows["compute_time"] = np.full(lead, wall / n)
    rows["tick_time"] = np.full(lead, wall / n)
    return finish_log(rows, controller.task, start, dt)


def run_mjx(
    controller,
    params,
    plant: PlantParams | None = None,
    *,
    duration=3.0,
    q0=None,
    key=None,
    on_compile=None,
) -> EpisodeLog:
    """Runs one closed-loop episode on the MJX plant (compiled once per shape, cached).

    ``compute_time`` and ``tick_time`` are the episode's wall time (controller and plant
    together, compilation excluded) divided by the number of ticks.

    Args:
      controller: a :class:`mppi_jax.controller.Controller`.
      params: its :class:`mppi_jax.controller.ControllerParams`.
      plant: the Eq 4 gains (default :func:`mppi_jax.plant.make_plant_params`'s).
      duration: simulated time [s].
      q0: initial position ``(nq,)``; default the stance keyframe. Zero velocity.
      key: PRNG key of the controller (default ``jax.random.key(0)``).
      on_compile: called with None before the episode's compile and with its wall time [s]
        after it; not called when the program is already compiled (cached).

    Returns:
      The :class:`EpisodeLog`. The episode is one program: a Ctrl-C during it raises a plain
      ``KeyboardInterrupt`` (once the program returns) and nothing of it is kept.

    Raises:
      ValueError: on a bad duration (not > 0, or shorter than a tick) or q0 (its shape, a
        non-finite entry, the foot inside the floor), before anything compiles.
    """
    plant = make_plant_params(controller.robot) if plant is None else plant
    key = jax.random.key(0) if key is None else key
    return _run(controller, params, plant, key, q0, None, duration, on_compile)


def run_mjx_batch(
    controller,
    params_batch,
    keys,
    plant=None,
    *,
    duration=3.0,
    q0=None,
    pushes=None,
    on_compile=None,
) -> EpisodeLog:
    """Runs a batch of MJX episodes at once: the episode vmapped over ``(params, plant, key)``.

    Args:
      controller: a :class:`mppi_jax.controller.Controller`.
      params_batch: :class:`mppi_jax.controller.ControllerParams` with a leading batch axis
        ``B`` on every leaf (:func:`stack_params`).
      keys: ``(B,)`` PRNG keys, one per episode.
      plant: :class:`mppi_jax.plant.PlantParams` with a leading batch axis, or one set for
        every episode (default :func:`mppi_jax.plant.make_plant_params`'s).
      duration: simulated time [s].
      q0: initial position ``(nq,)`` shared by all episodes; default the stance keyframe.
      pushes: ``B`` lists of :class:`mppi_jax.sim.disturb.Push` es, one per episode
        (``None``: no pushes; a batch with pushes compiles its own program).
      on_compile: as :func:`run_mjx`'s.

    Returns:
      An :class:`EpisodeLog` whose fields have a leading batch axis ``(B, n, ...)``;
      ``compute_time`` is the batch's wall time over the number of ticks.

    Raises:
      ValueError: if the batch sizes differ, or on a bad push
        (:func:`mppi_jax.sim.disturb.push_plan`).
    """
    B, plant = batch_plant(controller, params_batch, keys, plant)
    push = None
    if pushes is not None:
        if len(pushes) != B:
            raise ValueError(f"got {len(pushes)} push lists for a batch of {B} episodes.")
        push = push_arrays(controller.robot, pushes, float(controller.config.dt))
    keys = jnp.asarray(keys)
    return _run(controller, params_batch, plant, keys, q0, B, duration, on_compile, push)


def batch_plant(controller, params_batch, keys, plant=None):
    """A batch's size ``B`` and its Eq 4 gains with the batch axis (one set repeated).

    Raises:
      ValueError: if ``keys`` and the parameters' batch axis differ in size.
    """
    B = int(jax.tree.leaves(params_batch)[0].shape[0])
    if len(keys) != B:
        raise ValueError(f"got {len(keys)} keys for a batch of {B} parameter sets.")
    plant = make_plant_params(controller.robot) if plant is None else plant
    if np.ndim(plant.kp) == 1:
        plant = stack_params([plant] * B)
    return B, plant
