"""The low-level law between the controller and the plant (the seed's Eq 4), written once.

Every plant substep applies ``tau = clip(tau* + Kp (q_des - q) - Kd qd)`` on the actuated
joints, with the measured ``q``, ``qd`` of that substep and the controller's last ``tau*``,
``q_des``. The gains are the plant side's own parameters (:class:`PlantParams`): the
controller never reads them. :func:`eq4` takes NumPy arrays (the MuJoCo C plant's host
loop, where a jax call per substep would cost more than the law) or jax arrays (the MJX
plant, traced); the arithmetic is the same.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mppi_jax.robot import Robot

__all__ = [
    "PlantParams",
    "KP",
    "KD",
    "KP_PER_LIMIT",
    "KD_TIME",
    "make_plant_params",
    "eq4",
    "clip_torque",
    "to_ctrl",
]

#: The default Eq 4 gains of a 3-joint leg (hip, knee, ankle) [N m/rad], [N m s/rad]: those
#: of :data:`KP_PER_LIMIT` and :data:`KD_TIME` on the shipped legs (80, 80, 40 N m motors).
KP = (30.0, 30.0, 15.0)
KD = (1.0, 1.0, 0.5)
#: Any robot's default proportional gain per N m of its motor's torque limit [1/rad]: a
#: position error of 1 / 0.375 = 2.7 rad would saturate the motor, so the feedforward
#: ``tau*`` does the work and the gain only holds the joint near ``q_des``.
KP_PER_LIMIT = 0.375
#: Any robot's default damping gain per unit of its proportional gain [s]: ``Kd = Kp x`` this.
KD_TIME = 1.0 / 30.0


class PlantParams(NamedTuple):
    """The gains of Eq 4, one per actuator.

    Attributes:
      kp: proportional gains ``(nu,)`` [N m/rad] (>= 0).
      kd: damping gains ``(nu,)`` [N m s/rad] (>= 0).
    """

    kp: np.ndarray
    kd: np.ndarray


def make_plant_params(robot: Robot, kp=None, kd=None) -> PlantParams:
    """Validated Eq 4 gains: a number for every joint or one per actuator.

    The defaults scale with each motor's torque limit (:data:`KP_PER_LIMIT`,
    :data:`KD_TIME`): :data:`KP` and :data:`KD` on the shipped legs.

    Raises:
      ValueError: naming a gain that is negative, not finite, or of the wrong length; or, for
        the defaults, a motor without a finite torque limit (pass the gains).
    """
    limit = np.abs(robot.tau_limits).min(axis=1)
    out = {}
    for name, v, per in (("kp", kp, KP_PER_LIMIT), ("kd", kd, KP_PER_LIMIT * KD_TIME)):
        if v is None:
            if not np.all(np.isfinite(limit) & (limit > 0)):
                raise ValueError(
                    f"{name}: the default scales with the motors' torque limits, and "
                    f"{robot.tau_limits.tolist()} has one that is not finite and nonzero: "
                    f"pass {name} (a number or one per actuator), or set ctrlrange."
                )
            v = per * limit
        if isinstance(v, (bool, np.bool_)):
            raise ValueError(f"{name}={v!r} must be a number or {robot.nu} numbers, not a bool.")
        a = np.asarray(v, dtype=float)
        if a.ndim == 0:
            a = np.full(robot.nu, float(a))
        if a.shape != (robot.nu,) or not np.all(np.isfinite(a)) or np.any(a < 0):
            raise ValueError(
                f"{name}={v!r} must be a finite number >= 0 or {robot.nu} of them (one per "
                "actuator)."
            )
        out[name] = a
    return PlantParams(kp=out["kp"], kd=out["kd"])


def clip_torque(robot: Robot, tau):
    """Saturates ``(nu,)`` torques at the actuator limits (NumPy in, NumPy out; jax likewise)."""
    xp = jnp if isinstance(tau, jax.Array) else np
    lim = robot.tau_limits.astype(tau.dtype)
    return xp.clip(tau, lim[:, 0], lim[:, 1])


def to_ctrl(robot: Robot, tau):
    """The actuator inputs ``ctrl`` ``(nu,)`` that put the joint torques ``tau`` on the joints.

    ``ctrl = tau / (gear x gain)`` (``Robot.ctrl_per_torque``), what every closed loop writes
    to the plant's ``ctrl``; torques are clipped to the limits first (:func:`clip_torque`), so
    the ctrl stays in its range. NumPy in, NumPy out; jax likewise.
    """
    xp = jnp if isinstance(tau, jax.Array) else np
    return clip_torque(robot, tau) * xp.asarray(robot.ctrl_per_torque, dtype=tau.dtype)


def eq4(robot: Robot, tau_star, q_des, q, qd, gains: PlantParams):
    """Eq 4 on the actuated joints: ``clip(tau* + Kp (q_des - q) - Kd qd)``.

    Args:
      robot: the robot (its actuated joints and torque limits).
      tau_star: the controller's feedforward torque ``(nu,)`` [N m].
      q_des: desired positions, full ``(nq,)`` (the actuated joints' entries are used).
      q: measured positions ``(nq,)``.
      qd: measured velocities ``(nv,)``.
      gains: the :class:`PlantParams`.

    Returns:
      The saturated command ``(nu,)``, NumPy if every input is NumPy, else a jax array.
    """
    pos = np.asarray(robot.actuated_qpos)
    vel = np.asarray(robot.actuated_dofs)
    tau = tau_star + gains.kp * (q_des[pos] - q[pos]) - gains.kd * qd[vel]
    return clip_torque(robot, tau)
