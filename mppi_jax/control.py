"""The low-level law of the seed's Eq 4: ``tau = tau* + Kp (q_des - q) - Kd qd``, saturated."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from mppi_jax.robot import Robot

__all__ = ["pd_feedforward", "clip_torque"]


def clip_torque(robot: Robot, tau: jax.Array) -> jax.Array:
    """Saturates ``(nu,)`` torques at the actuator limits."""
    lim = jnp.asarray(robot.tau_limits, tau.dtype)
    return jnp.clip(tau, lim[:, 0], lim[:, 1])


def pd_feedforward(
    robot: Robot,
    tau_star: jax.Array,
    q_des: jax.Array,
    q: jax.Array,
    qd: jax.Array,
    kp: jax.Array,
    kd: jax.Array,
) -> jax.Array:
    """Eq 4 on the actuated joints: ``clip(tau* + Kp (q_des - q) - Kd qd)``.

    Args:
      robot: the robot (gives the actuated dofs and the torque limits).
      tau_star: feedforward torque from MPPI, ``(nu,)`` [N m].
      q_des: desired positions, full ``(nq,)`` (only the actuated joints are used).
      q: measured positions ``(nq,)``.
      qd: measured velocities ``(nv,)``.
      kp: proportional gains, scalar or ``(nu,)`` [N m/rad].
      kd: damping gains, scalar or ``(nu,)`` [N m s/rad].

    Returns:
      The saturated torque command ``(nu,)``.
    """
    act = np.asarray(robot.actuated_dofs)
    # Hinges and slides only (checked at load), so position and velocity indices coincide.
    tau = tau_star + kp * (q_des[act] - q[act]) - kd * qd[act]
    return clip_torque(robot, tau)
