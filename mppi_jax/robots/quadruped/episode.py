"""The quadruped's closed loop on MuJoCo's C plant, its log and its metrics.

Every controller tick (200 Hz) the measured state goes to ``controller.step``; every plant
substep (1 ms) sends Eq 4 (:func:`mppi_jax.plant.eq4`). A ``schedule`` may hand the
controller new task parameters at chosen ticks (a new goal, a foot unloaded, lifted, put
back): they are traced values, so nothing compiles anew. The log keeps, per tick, the
trunk's pose, each foot's normal force in the plant (MuJoCo's contact forces), its position
and its slip: how far its point of contact slid along the ground since it was last set
down (rolling is not sliding; a lifted foot's slip restarts when it lands).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import NamedTuple

import jax
import mujoco
import numpy as np

from mppi_jax.plant import PlantParams, eq4, make_plant_params, to_ctrl
from mppi_jax.sim import disturb
from mppi_jax.sim.log import num_substeps, num_ticks

__all__ = [
    "QuadrupedLog",
    "run_quadruped",
    "pose_metrics",
    "foot_geoms",
    "foot_radii",
    "foot_forces",
    "DOWN_FZ",
]

#: A foot carrying more than this [N] in the plant counts as down.
DOWN_FZ = 1.0


class QuadrupedLog(NamedTuple):
    """One episode, per tick (host NumPy).

    Attributes:
      t: time [s] ``(n,)``.
      q, qd: the plant's state at the tick ``(n, nq)``, ``(n, nv)``.
      tau: Eq 4's torque of the tick's first substep ``(n, nu)``.
      position: the task's observed quantity (trunk position and rotation vector) ``(n, 6)``.
      goal: the task's goal position ``(n, 3)`` and orientation ``goal_quat`` ``(n, 4)``.
      goal_quat: see ``goal``.
      reference: the pose the controller tracked, the goal after the reference governor
        (position and quaternion) ``(n, 7)``.
      contact: the task's contact mask of the tick ``(n, 4)``.
      fz: each foot's normal force in the plant [N] ``(n, 4)``.
      foot: each foot site's world position ``(n, 4, 3)``.
      slip: how far each foot has slid along the ground since it was last set down [m]
        ``(n, 4)``: the integral of the velocity of its material point at the contact (a
        sphere rolling moves its centre but does not slide); 0 while lifted.
      other_contacts: contacts with the floor of anything but the feet ``(n,)``.
      ok: the tick's command was clean ``(n,)``.
      compute_time: the controller's wall time per tick [s] ``(n,)``.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    position: np.ndarray
    goal: np.ndarray
    goal_quat: np.ndarray
    reference: np.ndarray
    contact: np.ndarray
    fz: np.ndarray
    foot: np.ndarray
    slip: np.ndarray
    other_contacts: np.ndarray
    ok: np.ndarray
    compute_time: np.ndarray


def foot_geoms(robot) -> list[set[int]]:
    """Per contact site, the geom ids of its body (the foot)."""
    m = robot.mj_model
    return [
        set(np.flatnonzero(m.geom_bodyid == int(m.site_bodyid[s])).tolist())
        for s in robot.contact_sites
    ]


def foot_radii(robot) -> np.ndarray:
    """Per contact site the radius of its foot's sphere (0 where there is none on the site).

    How far below the site a spherical foot touches flat ground.
    """
    m = robot.mj_model
    out = np.zeros(len(robot.contact_sites))
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    sphere = int(mujoco.mjtGeom.mjGEOM_SPHERE)
    for i, (s, geoms) in enumerate(zip(robot.contact_sites, foot_geoms(robot))):
        for g in geoms:
            if int(m.geom_type[g]) == sphere and np.allclose(
                d.geom_xpos[g], d.site_xpos[int(s)], atol=1e-9
            ):
                out[i] = float(m.geom_size[g][0])
    return out


def foot_forces(m, d, feet, ground, buf):
    """Per foot the normal force on it [N], and how many other bodies touch the floor.

    ``feet``: per foot its geom ids (:func:`foot_geoms`); ``ground``: the floor's geom ids;
    ``buf``: a ``(6,)`` scratch array for ``mj_contactForce``.
    """
    fz = np.zeros(len(feet))
    other = 0
    for i in range(d.ncon):
        c = d.contact[i]
        g1, g2 = int(c.geom[0]), int(c.geom[1])
        if g1 in ground:
            g, sign = g2, 1.0  # the force on geom2 is along +normal
        elif g2 in ground:
            g, sign = g1, -1.0
        else:
            continue
        hit = [k for k, f in enumerate(feet) if g in f]
        if not hit:
            other += 1
            continue
        mujoco.mj_contactForce(m, d, i, buf)
        fz[hit[0]] += sign * float((c.frame.reshape(3, 3).T @ buf[:3])[2])
    return fz, other


def run_quadruped(
    controller,
    params,
    plant: PlantParams | None = None,
    *,
    duration: float = 3.0,
    q0=None,
    key=None,
    schedule: Callable | None = None,
    plant_model: mujoco.MjModel | None = None,
    pushes=(),
    error: disturb.ModelError | None = None,
    sensing: disturb.Sensing | None = None,
) -> QuadrupedLog:
    """Runs the quadruped's controller in closed loop on the MuJoCo C plant.

    The controller is compiled (one warm-up call, not logged) before the loop.

    Args:
      controller: a :class:`mppi_jax.Controller` of a quadruped (:func:`.pose_task`).
      params: its parameters.
      plant: the Eq 4 gains (default :func:`mppi_jax.plant.make_plant_params`'s).
      duration: simulated time [s].
      q0: initial position ``(nq,)`` (default the stance keyframe), at rest.
      key: the controller's PRNG key (default ``jax.random.key(0)``).
      schedule: ``schedule(k, t, data, params) -> params or None`` before tick ``k``: new
        parameters from that tick on (same structure: no recompile). Where they change the
        contact mask, MPPI's mean restarts from zero (its corrections were about the old
        contact set's holding torque).
      plant_model: the plant's own ``MjModel`` (default the robot's).
      pushes: :class:`mppi_jax.sim.disturb.Push` es on the plant (times from the start).
      error: a :class:`mppi_jax.sim.disturb.ModelError`: the plant is the robot's model with
        it applied (instead of ``plant_model``).
      sensing: a :class:`mppi_jax.sim.disturb.Sensing`: what the controller measures.

    Returns:
      The :class:`QuadrupedLog`.

    Raises:
      ValueError: on a bad duration or q0; on both ``error`` and ``plant_model``; on a bad
        push, model error or sensing (as :mod:`mppi_jax.sim.disturb` says).
    """
    robot, task = controller.robot, controller.task
    if error is not None and plant_model is not None:
        raise ValueError("give the plant's model error or its plant_model, not both.")
    m = robot.mj_model if plant_model is None else plant_model
    if error is not None:
        m = disturb.plant_model(robot, error)
    dt = float(controller.config.dt)
    n = num_ticks(dt, duration)
    sub = num_substeps(robot, dt)
    plant = make_plant_params(robot) if plant is None else plant
    q_init = np.array(robot.q0 if q0 is None else q0, dtype=float)
    if q_init.shape != (robot.nq,) or not np.all(np.isfinite(q_init)):
        raise ValueError(f"q0 must be finite with shape ({robot.nq},); got {q0!r}.")
    key = jax.random.key(0) if key is None else key
    plan = disturb.push_plan(robot, pushes, dt)
    sense = None if sensing is None else disturb.sensor(robot, sensing)
    cdt = np.dtype(robot.dtype)
    feet = foot_geoms(robot)
    ground = set(np.flatnonzero(m.geom_bodyid == 0).tolist())
    sites = [int(s) for s in robot.contact_sites]
    nf = len(sites)
    h = float(m.opt.timestep)

    d = mujoco.MjData(m)
    d.qpos[:] = q_init
    mujoco.mj_forward(m, d)
    state = controller.init(params, q_init.astype(cdt), key)
    jax.block_until_ready(
        controller.step(params, state, q_init.astype(cdt), np.zeros(robot.nv, cdt))
    )

    rows = {
        "q": np.zeros((n, robot.nq)),
        "qd": np.zeros((n, robot.nv)),
        "tau": np.zeros((n, robot.nu)),
        "goal": np.zeros((n, 3)),
        "goal_quat": np.zeros((n, 4)),
        "reference": np.zeros((n, 7)),
        "contact": np.zeros((n, nf)),
        "fz": np.zeros((n, nf)),
        "foot": np.zeros((n, nf, 3)),
        "slip": np.zeros((n, nf)),
        "other_contacts": np.zeros(n, dtype=np.int32),
        "ok": np.zeros(n, dtype=bool),
        "compute_time": np.zeros(n),
    }
    buf = np.zeros(6)
    radius = foot_radii(robot)
    slid = np.zeros((nf, 2))  # each foot's sliding since it was set down [m]
    was_down = np.ones(nf, dtype=bool)
    vel = np.zeros(6)
    for k in range(n):
        if schedule is not None:
            new = schedule(k, k * dt, d, params)
            if new is not None:
                if not np.array_equal(
                    np.asarray(new.task.contact), np.asarray(params.task.contact)
                ):
                    # The corrections are about the holding torque of the old contact set;
                    # on a new one they start again from zero.
                    state = state._replace(mppi=state.mppi._replace(mean=0.0 * state.mppi.mean))
                params = new
        q, qd = d.qpos.copy(), d.qvel.copy()
        qm, qdm = (q, qd) if sense is None else sense(k, q, qd)
        t0 = time.perf_counter()
        out, state = controller.step(params, state, qm.astype(cdt), qdm.astype(cdt))
        jax.block_until_ready((out, state))
        rows["compute_time"][k] = time.perf_counter() - t0
        tau_star = np.asarray(out.tau_star, dtype=float)
        q_des = np.asarray(out.q_des, dtype=float)
        ok = bool(out.ok)
        if plan:
            disturb.apply_pushes(d, plan, k)
        for s in range(sub):
            tau = eq4(robot, tau_star, q_des, d.qpos, d.qvel, plant)
            if not np.all(np.isfinite(tau)):
                tau, ok = np.zeros(robot.nu), False
            d.ctrl[:] = to_ctrl(robot, tau)
            mujoco.mj_step(m, d)
            if s == 0:
                rows["tau"][k] = tau
            for i, sid in enumerate(sites):
                # The velocity of the foot's material point at the contact, r below its
                # centre: v + w x (-r z). A rolling sphere's centre moves; this does not.
                mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_SITE, sid, vel, 0)
                w, v = vel[:3], vel[3:]
                slid[i] += h * (v[:2] + radius[i] * np.array([-w[1], w[0]]))
        fz, other = foot_forces(m, d, feet, ground, buf)
        pos = np.array([d.site_xpos[s] for s in sites])
        down = fz > DOWN_FZ
        slid[~down | ~was_down] = 0.0  # lifted, or just set down: slip counts from here
        was_down = down
        rows["slip"][k] = np.linalg.norm(slid, axis=1)
        rows["q"][k], rows["qd"][k] = q, qd
        rows["goal"][k] = np.asarray(params.task.goal_pos, dtype=float)
        rows["goal_quat"][k] = np.asarray(params.task.goal_quat, dtype=float)
        rows["reference"][k] = np.asarray(out.reference, dtype=float)
        rows["contact"][k] = np.asarray(params.task.contact, dtype=float)
        rows["fz"][k], rows["foot"][k] = fz, pos
        rows["other_contacts"][k] = other
        rows["ok"][k] = ok
    position = np.asarray(jax.vmap(task.observe)(rows["q"].astype(cdt)), dtype=float)
    return QuadrupedLog(t=np.arange(n) * dt, position=position, **rows)


def _angle(quat, goal) -> np.ndarray:
    """The angle between orientations, per row [rad]."""
    dot = np.abs(np.sum(quat * goal, axis=-1)) / (
        np.linalg.norm(quat, axis=-1) * np.linalg.norm(goal, axis=-1)
    )
    return 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))


def pose_metrics(
    log: QuadrupedLog,
    params=None,
    *,
    pos_tol=0.01,
    angle_tol=0.02,
    slip_tol=0.002,
    settle=None,
    track="goal",
) -> dict:
    """How an episode went: final errors, when they came within tolerance, slip, forces.

    Args:
      log: the episode.
      params: unused (the goal is in the log); kept for :class:`mppi_jax.types.Task`'s
        ``evaluate`` signature.
      pos_tol: the position tolerance [m] (1 cm).
      angle_tol: the orientation tolerance [rad] (0.02).
      slip_tol: the slip allowed [m].
      settle: the time [s] by which the pose must be within tolerance (None: at the end).
      track: what the trunk must come within tolerance of: ``"goal"``, or ``"reference"``
        (the governor's final reference: for a goal out of reach, the closest the feet
        can hold).

    Returns:
      ``success`` (within tolerance at the end and from ``settle`` on, no slip beyond
      ``slip_tol``, every foot down carrying > 0 N, nothing but the feet touching, clean
      ticks), and the numbers behind it; ``reference_gap`` and ``reference_angle_gap``:
      how far the final reference stopped short of the goal [m], [rad].

    Raises:
      ValueError: on an unknown ``track``.
    """
    if track not in ("goal", "reference"):
        raise ValueError(f"track={track!r} must be 'goal' or 'reference'.")
    ref = log.reference[-1]
    target, target_quat = (log.goal, log.goal_quat) if track == "goal" else (ref[:3], ref[3:])
    pos_err = np.linalg.norm(log.q[:, 0:3] - target, axis=-1)
    ang_err = _angle(log.q[:, 3:7], np.broadcast_to(target_quat, log.goal_quat.shape))
    within = (pos_err < pos_tol) & (ang_err < angle_tol)
    since = None
    if within[-1]:
        out = np.flatnonzero(~within)
        since = float(log.t[out[-1] + 1]) if out.size else 0.0
    down = log.contact > 0.5
    fz_down = np.where(down, log.fz, np.inf)
    ok_settle = since is not None and (settle is None or since <= settle)
    result = {
        "final_position_error": float(pos_err[-1]),
        "final_angle_error": float(ang_err[-1]),
        "reference_gap": float(np.linalg.norm(ref[:3] - log.goal[-1])),
        "reference_angle_gap": float(_angle(ref[3:], log.goal_quat[-1])),
        "within_since": since,
        "max_slip": float(log.slip.max()),
        "min_fz_down": float(fz_down.min()),
        "other_contacts": int(log.other_contacts.max()),
        "clean": bool(log.ok.all()),
        "tick_median_ms": float(np.median(log.compute_time) * 1e3),
    }
    result["success"] = bool(
        ok_settle
        and result["max_slip"] < slip_tol
        and result["min_fz_down"] > 0.0
        and result["other_contacts"] == 0
        and result["clean"]
    )
    return result
