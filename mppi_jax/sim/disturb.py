"""What the world does that the controller's model does not know: pushes, model error, sensing.

The pieces plug into :func:`mppi_jax.sim.run_mujoco` and change nothing else:

- :class:`Push` and :func:`push_on_tick`: an impulse on a body, spread over a few ticks as a
  constant force (``MjData.xfrc_applied``), passed as the loop's ``on_tick``;
- :class:`ModelError` and :func:`plant_model`: a copy of the robot's MuJoCo model with
  masses, inertias, joint damping and friction, ground friction, a payload or the motors'
  strength changed, passed as the loop's ``plant_model`` (the controller keeps its own);
- :class:`Sensing` and :func:`sensor`: noise on the measured joint angles and velocities and
  a delay of whole ticks, passed as the loop's ``sense``.

Everything is host-side NumPy and MuJoCo C; the controller is untouched, so a disturbed
episode compiles nothing new.
"""

from __future__ import annotations

import collections
from collections.abc import Callable, Mapping
from typing import NamedTuple

import mujoco
import numpy as np

from mppi_jax.robot import Robot

__all__ = [
    "Push",
    "push_plan",
    "apply_pushes",
    "push_on_tick",
    "chain_on_tick",
    "ModelError",
    "plant_model",
    "Sensing",
    "sensor",
    "base_body",
]


def base_body(robot: Robot) -> int:
    """The id of the floating base's body: the body of the robot's first joint."""
    m = robot.mj_model
    return int(m.jnt_bodyid[0])


class Push(NamedTuple):
    """An impulse on a body, applied as a constant force over ``duration``.

    Attributes:
      time: when the push starts [s] (at least one tick in: the first tick runs undisturbed).
      impulse: world ``(x, y, z)`` impulse [N s] at the body's centre of mass (a planar robot
        uses x and z).
      duration: how long the force acts [s] (rounded to whole ticks, at least one).
      body: the body's name (``None``: the floating base).
    """

    time: float
    impulse: tuple
    duration: float = 0.02
    body: str | None = None


def push_plan(robot: Robot, pushes, dt: float) -> list[tuple[int, int, int, np.ndarray]]:
    """Each push as ``(first tick, end tick, body id, world force (3,))``, validated.

    The force acts on ticks ``first <= k < end``: ``impulse / (ticks x dt)`` (so the total
    impulse is exactly ``impulse`` whatever the rounding of the window).

    Raises:
      ValueError: on a push before the second tick, a non-finite impulse, a non-positive
        duration, or a body the model does not have.
    """
    m = robot.mj_model
    plan = []
    for p in pushes:
        given = np.asarray(p.impulse, float).ravel()
        if given.size not in (2, 3) or not np.all(np.isfinite(given)):
            raise ValueError(
                f"Push.impulse={p.impulse!r} must be (x, z) or (x, y, z), finite [N s]."
            )
        imp = given if given.size == 3 else np.array([given[0], 0.0, given[1]])
        if not (np.isfinite(p.duration) and p.duration > 0):
            raise ValueError(f"Push.duration={p.duration!r} must be > 0 [s].")
        k0 = int(round(p.time / dt))
        if k0 < 1:
            raise ValueError(f"Push.time={p.time!r} must be at least one tick ({dt} s).")
        ticks = max(1, int(round(p.duration / dt)))
        if p.body is None:
            body = base_body(robot)
        else:
            body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, p.body)
            if body < 0:
                raise ValueError(f"Push.body={p.body!r}: the model has no such body.")
        plan.append((k0, k0 + ticks, int(body), imp / (ticks * dt)))
    return plan


def apply_pushes(data: mujoco.MjData, plan, k: int) -> None:
    """Sets ``data.xfrc_applied`` for tick ``k`` from ``plan`` (:func:`push_plan`).

    The forces of the pushes whose window holds ``k``; zero elsewhere.
    """
    data.xfrc_applied[:] = 0.0
    for first, end, body, force in plan:
        if first <= k < end:
            data.xfrc_applied[body, :3] += force


def push_on_tick(robot: Robot, pushes, dt: float) -> Callable:
    """An ``on_tick`` for :func:`mppi_jax.sim.run_mujoco` that applies ``pushes``.

    After tick ``k`` it sets ``xfrc_applied`` for tick ``k + 1``: each push's force
    (:func:`push_plan`) on every tick of its window, zero outside it.

    Raises:
      ValueError: as :func:`push_plan`.
    """
    plan = push_plan(robot, pushes, dt)

    def on_tick(k, data, out, state, row):
        apply_pushes(data, plan, k + 1)
        return None

    return on_tick


def chain_on_tick(*hooks) -> Callable:
    """One ``on_tick`` calling each of ``hooks`` (``None`` skipped) in turn.

    The last non-``None`` parameters any of them returns are used.
    """
    hooks = [h for h in hooks if h is not None]

    def on_tick(k, data, out, state, row):
        new = None
        for h in hooks:
            r = h(k, data, out, state, row)
            if r is not None:
                new = r
        return new

    return on_tick


class ModelError(NamedTuple):
    """How the plant differs from the controller's model (all default to "not at all").

    Attributes:
      mass_scale: ``{body name: factor}`` on mass and inertia (``"*"``: every body).
      inertia_scale: ``{body name: factor}`` on the rotational inertia only.
      damping: joint damping the model does not have [N m s/rad], every actuated joint.
      frictionloss: dry joint friction the model does not have [N m], every actuated joint.
      ground_friction: the sliding friction of every foot-ground pair (``None``: as modelled).
      payload: a point mass [kg] added at the base body's centre of mass.
      torque_scale: the plant's motors reach only this fraction of the modelled limits.
    """

    mass_scale: Mapping[str, float] = {}
    inertia_scale: Mapping[str, float] = {}
    damping: float = 0.0
    frictionloss: float = 0.0
    ground_friction: float | None = None
    payload: float = 0.0
    torque_scale: float = 1.0


def _body(m, name: str) -> int:
    i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
    if i < 0:
        names = [m.body(j).name for j in range(m.nbody)]
        raise ValueError(f"ModelError: no body {name!r}; the model has {names}.")
    return i


def plant_model(robot: Robot, error: ModelError) -> mujoco.MjModel:
    """A copy of ``robot.mj_model`` with ``error`` applied (the robot's own is untouched).

    Raises:
      ValueError: naming a body the model lacks, or a factor or amount out of range.
    """
    m = robot.mj_model.__copy__()
    for name, val in (
        ("damping", error.damping),
        ("frictionloss", error.frictionloss),
        ("payload", error.payload),
    ):
        if not (np.isfinite(val) and val >= 0):
            raise ValueError(f"ModelError.{name}={val!r} must be a finite number >= 0.")
    if not (np.isfinite(error.torque_scale) and 0 < error.torque_scale <= 1):
        raise ValueError(f"ModelError.torque_scale={error.torque_scale!r} must be in (0, 1].")
    for field, scales in (("mass_scale", error.mass_scale), ("inertia_scale", error.inertia_scale)):
        for name, s in scales.items():
            if not (np.isfinite(s) and s > 0):
                raise ValueError(f"ModelError.{field}[{name!r}]={s!r} must be > 0.")
            ids = range(1, m.nbody) if name == "*" else [_body(m, name)]
            for i in ids:
                if field == "mass_scale":
                    m.body_mass[i] *= s
                m.body_inertia[i] *= s
    if error.payload > 0:
        b = base_body(robot)
        m.body_mass[b] += error.payload  # a point mass at the body's CoM: no inertia added
    dofs = np.asarray(robot.actuated_dofs)
    m.dof_damping[dofs] += error.damping
    m.dof_frictionloss[dofs] += error.frictionloss
    if error.ground_friction is not None:
        f = error.ground_friction
        if not (np.isfinite(f) and f > 0):
            raise ValueError(f"ModelError.ground_friction={f!r} must be > 0.")
        m.geom_friction[:, 0] = f  # the pair's friction is the larger of its two geoms'
    if error.torque_scale < 1:
        for i in range(m.nu):
            m.actuator_ctrllimited[i] = 1
            lo, hi = robot.tau_limits[i] * error.torque_scale
            gain = float(m.actuator_gear[i, 0] * m.actuator_gainprm[i, 0])
            m.actuator_ctrlrange[i] = (lo / gain, hi / gain)
    d = mujoco.MjData(m)
    mujoco.mj_setConst(m, d)
    return m


class Sensing(NamedTuple):
    """What the controller's measurement of ``(q, qd)`` suffers.

    Attributes:
      q_noise: std of white noise on the actuated joint angles [rad].
      qd_noise: std of white noise on the actuated joint velocities [rad/s].
      base_noise: std of white noise on the base coordinates and their rates.
      delay: whole ticks between the plant's state and what the controller sees.
      seed: the noise's NumPy seed.
    """

    q_noise: float = 0.0
    qd_noise: float = 0.0
    base_noise: float = 0.0
    delay: int = 0
    seed: int = 0


def sensor(robot: Robot, sensing: Sensing) -> Callable:
    """A ``sense(k, q, qd) -> (q, qd)`` for :func:`mppi_jax.sim.run_mujoco`.

    The first ``delay`` ticks see the initial state (a sensor that has not updated yet).

    Raises:
      ValueError: on a negative or non-finite noise, or a delay that is not an int >= 0.
    """
    for name in ("q_noise", "qd_noise", "base_noise"):
        v = getattr(sensing, name)
        if not (np.isfinite(v) and v >= 0):
            raise ValueError(f"Sensing.{name}={v!r} must be a finite number >= 0.")
    if isinstance(sensing.delay, bool) or not isinstance(sensing.delay, (int, np.integer)):
        raise ValueError(f"Sensing.delay={sensing.delay!r} must be an int >= 0 (ticks).")
    if sensing.delay < 0:
        raise ValueError(f"Sensing.delay={sensing.delay!r} must be >= 0 (ticks).")
    m = robot.mj_model
    rng = np.random.default_rng(sensing.seed)
    act_q = np.asarray([m.jnt_qposadr[m.dof_jntid[v]] for v in robot.actuated_dofs])
    act_v = np.asarray(robot.actuated_dofs)
    std_q = np.full(robot.nq, sensing.base_noise)
    std_q[act_q] = sensing.q_noise
    std_v = np.full(robot.nv, sensing.base_noise)
    std_v[act_v] = sensing.qd_noise
    # Quaternions of free and ball joints stay unit quaternions under the base's noise.
    free, ball = int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_BALL)
    quats = [
        int(m.jnt_qposadr[j]) + (3 if int(m.jnt_type[j]) == free else 0)
        for j in range(m.njnt)
        if int(m.jnt_type[j]) in (free, ball)
    ]
    buf = collections.deque(maxlen=sensing.delay + 1)

    def sense(k, q, qd):
        buf.append((q.copy(), qd.copy()))
        q_seen, qd_seen = buf[0]
        q_out = q_seen + rng.normal(0.0, 1.0, robot.nq) * std_q
        for a in quats:
            q_out[a : a + 4] /= np.linalg.norm(q_out[a : a + 4])
        return q_out, qd_seen + rng.normal(0.0, 1.0, robot.nv) * std_v

    return sense
