"""The quadruped's closed loop on the MJX plant: whole episodes as one program, batched.

The plant is ``mjx.step`` on ``robot.model`` (the same MjModel as the C plant of
:func:`.run_quadruped`: its soft contacts, elliptic cone, solver and implicit integrator, in
the robot's float type), Eq 4 at every 1 ms substep with the C plant's NaN guard. The log
is :class:`.QuadrupedLog`'s, measured as the C plant's is: each foot's normal force from
MJX's constraint forces of its contacts with the floor, its slip as the sliding of the
foot's material point at the contact (``mjx.jac`` at the point a radius below the site),
restarted whenever the foot is not carrying load.

The task parameters are fixed within an episode (a batch sweeps goals, seeds, gains); a
contact schedule, which restarts MPPI's mean on the host, needs the C plant.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from mppi_jax.plant import PlantParams, eq4, make_plant_params, to_ctrl
from mppi_jax.robots.quadruped.episode import DOWN_FZ, QuadrupedLog, foot_geoms, foot_radii
from mppi_jax.sim.log import num_substeps, num_ticks
from mppi_jax.sim.mjx_plant import batch_plant, compiled_episode, contact_forces, contacts_of

__all__ = ["quadruped_episode_fn", "run_quadruped_mjx", "run_quadruped_mjx_batch"]


def _foot_forces(robot, d: mjx.Data, feet, ground):
    """Per foot its normal force [N] and how many other floor contacts are active."""
    c = contacts_of(d)
    ncon = int(c.dist.shape[0])
    dtype = d.qpos.dtype
    if ncon == 0:
        return jnp.zeros(len(feet), dtype), jnp.zeros((), jnp.int32)
    g1, g2 = c.geom[:, 0], c.geom[:, 1]
    gr1, gr2 = jnp.isin(g1, ground), jnp.isin(g2, ground)
    other_g = jnp.where(gr1, g2, g1)
    sign = jnp.where(gr1, 1.0, jnp.where(gr2, -1.0, 0.0)).astype(dtype)
    active = (c.dist < c.includemargin) & (sign != 0)
    f = contact_forces(robot.model, d, ncon)
    # The normal force on the foot: the contact force of geom1 on geom2 along the normal.
    fn = jnp.sum(f * c.frame[:, 0, :], axis=-1) * sign * active
    of_foot = jnp.stack([jnp.isin(other_g, g) for g in feet])  # (n_feet, ncon)
    per_foot = jnp.sum(jnp.where(of_foot, fn, 0.0), axis=1)
    return per_foot, jnp.sum(active & ~jnp.any(of_foot, axis=0)).astype(jnp.int32)


def quadruped_episode_fn(controller, n_ticks: int, substeps: int):
    """The (un-jitted) episode ``(params, plant, key, q0, radius) -> {field: (n, ...)}``.

    ``radius`` is :func:`.foot_radii`'s; the controller's state is initialised inside
    (``controller.init`` at ``q0`` with ``key``). The dict holds the per-tick fields of
    :class:`.QuadrupedLog` that the plant produces.
    """
    robot = controller.robot
    model = robot.model
    dtype = robot.dtype
    feet = [jnp.asarray(sorted(g)) for g in foot_geoms(robot)]
    ground = jnp.asarray(np.flatnonzero(robot.mj_model.geom_bodyid == 0))
    sites = [int(s) for s in robot.contact_sites]
    bodies = [int(robot.mj_model.site_bodyid[s]) for s in sites]
    h = float(robot.mj_model.opt.timestep)
    nf = len(sites)

    def sliding(d, radius):
        """Per foot the velocity of its material point at the contact, in the plane."""
        z = jnp.asarray([0.0, 0.0, 1.0], dtype)
        out = []
        for i, (s, b) in enumerate(zip(sites, bodies)):
            jacp, _ = mjx.jac(model, d, d.site_xpos[s] - radius[i] * z, b)
            out.append((jacp.T @ d.qvel)[:2])
        return jnp.stack(out)

    def episode(params, plant: PlantParams, key, q0, radius):
        q0 = q0.astype(dtype)
        radius = radius.astype(dtype)
        cstate = controller.init(params, q0, key)
        plant = PlantParams(jnp.asarray(plant.kp, dtype), jnp.asarray(plant.kd, dtype))
        d0 = mjx.forward(
            model,
            robot.data0.replace(
                qpos=q0, qvel=jnp.zeros(robot.nv, dtype), ctrl=jnp.zeros(robot.nu, dtype)
            ),
        )

        def tick(carry, _):
            d, cs, last_tau, slid, was_down = carry
            q, qd = d.qpos, d.qvel
            out, cs = controller.step(params, cs, q, qd)

            def substep(c2, _):
                d, last, ok, slid = c2
                tau = eq4(robot, out.tau_star, out.q_des, d.qpos, d.qvel, plant)
                fin = jnp.all(jnp.isfinite(tau))
                tau = jnp.where(fin, tau, last)
                d = mjx.step(model, d.replace(ctrl=to_ctrl(robot, tau)))
                slid = slid + h * sliding(d, radius)
                return (d, tau, ok & fin, slid), tau

            (d, last_tau, ok, slid), taus = jax.lax.scan(
                substep, (d, last_tau, out.ok, slid), jnp.arange(substeps)
            )
            fz, other = _foot_forces(robot, d, feet, ground)
            down = fz > DOWN_FZ
            slid = jnp.where((down & was_down)[:, None], slid, 0.0)
            row = {
                "q": q,
                "qd": qd,
                "tau": taus[0],
                "reference": out.reference,
                "fz": fz,
                "foot": jnp.stack([d.site_xpos[s] for s in sites]),
                "slip": jnp.linalg.norm(slid, axis=-1),
                "other_contacts": other,
                "ok": ok,
            }
            return (d, cs, last_tau, slid, down), row

        carry0 = (
            d0,
            cstate,
            jnp.zeros(robot.nu, dtype),
            jnp.zeros((nf, 2), dtype),
            jnp.ones(nf, bool),
        )
        _, rows = jax.lax.scan(tick, carry0, None, length=n_ticks)
        return rows

    return episode


def _run(controller, params, plant, key, q0, batch, duration, on_compile=None):
    robot = controller.robot
    dt = float(controller.config.dt)
    n = num_ticks(dt, duration)
    sub = num_substeps(robot, dt)
    q_init = np.array(robot.q0 if q0 is None else q0, dtype=float)
    if q_init.shape != (robot.nq,) or not np.all(np.isfinite(q_init)):
        raise ValueError(f"q0 must be finite with shape ({robot.nq},); got {q0!r}.")
    radius = jnp.asarray(foot_radii(robot), robot.dtype)
    args = (params, plant, key, jnp.asarray(q_init, robot.dtype), radius)
    fn, _ = compiled_episode(
        controller, n, sub, args, batch=batch, on_compile=on_compile, make=quadruped_episode_fn
    )
    t0 = time.perf_counter()
    rows = jax.block_until_ready(fn(*args))
    wall = time.perf_counter() - t0
    rows = {k: np.asarray(v) for k, v in jax.device_get(rows).items()}
    task = params.task
    cdt = np.dtype(robot.dtype)

    def log(rows, task):
        position = np.asarray(jax.vmap(controller.task.observe)(rows["q"].astype(cdt)), float)
        per_tick = lambda x: np.broadcast_to(np.asarray(x, float), (n, *np.shape(x)))  # noqa: E731
        return QuadrupedLog(
            t=np.arange(n) * dt,
            position=position,
            goal=per_tick(task.goal_pos),
            goal_quat=per_tick(task.goal_quat),
            contact=per_tick(task.contact),
            compute_time=np.full(n, wall / n),
            **{
                k: (v.astype(float) if k not in ("ok", "other_contacts") else v)
                for k, v in rows.items()
            },
        )

    if batch is None:
        return log(rows, task)
    task = jax.tree.map(np.asarray, task)
    return [
        log({k: v[b] for k, v in rows.items()}, jax.tree.map(lambda x, b=b: x[b], task))
        for b in range(batch)
    ]


def run_quadruped_mjx(
    controller, params, plant=None, *, duration=3.0, q0=None, key=None, on_compile=None
) -> QuadrupedLog:
    """One closed-loop episode of the quadruped on the MJX plant (compiled once, cached).

    ``compute_time`` is the episode's wall time (controller and plant together, compile
    excluded) over its ticks.

    Args:
      controller: a quadruped's :class:`mppi_jax.Controller`.
      params: its parameters (fixed through the episode).
      plant: the Eq 4 gains (default :func:`mppi_jax.plant.make_plant_params`'s).
      duration: simulated time [s].
      q0: initial position ``(nq,)`` (default the stance keyframe), at rest.
      key: the controller's PRNG key (default ``jax.random.key(0)``).
      on_compile: called with None before a compile and with its wall time [s] after it.

    Returns:
      The :class:`.QuadrupedLog`.

    Raises:
      ValueError: on a bad duration or q0, before anything compiles.
    """
    plant = make_plant_params(controller.robot) if plant is None else plant
    key = jax.random.key(0) if key is None else key
    return _run(controller, params, plant, key, q0, None, duration, on_compile)


def run_quadruped_mjx_batch(
    controller, params_batch, keys, plant=None, *, duration=3.0, q0=None, on_compile=None
) -> list[QuadrupedLog]:
    """A batch of quadruped episodes on the MJX plant at once (vmapped; one compile).

    Args:
      controller: a quadruped's :class:`mppi_jax.Controller`.
      params_batch: parameters with a leading batch axis ``B`` on every leaf
        (:func:`mppi_jax.sim.mjx_plant.stack_params` of a list).
      keys: ``(B,)`` PRNG keys, one per episode.
      plant: Eq 4 gains with a leading batch axis, or one set for all.
      duration: simulated time [s].
      q0: initial position shared by the episodes (default the stance keyframe).
      on_compile: as :func:`run_quadruped_mjx`'s.

    Returns:
      One :class:`.QuadrupedLog` per episode; ``compute_time`` is the batch's wall time
      over the number of ticks.

    Raises:
      ValueError: if the batch sizes differ, or on a bad duration or q0.
    """
    B, plant = batch_plant(controller, params_batch, keys, plant)
    return _run(controller, params_batch, plant, jnp.asarray(keys), q0, B, duration, on_compile)
