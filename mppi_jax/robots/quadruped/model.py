"""The quadruped's robot: a trunk on a free joint, point feet, and the trunk's pose.

A quadruped of this family has a free joint at its root (the trunk: world position and a
unit quaternion) and one contact site per foot, a point foot (three force rows), named
``foot_<leg>`` for the legs of :data:`LEGS` it has. :func:`load_quadruped` loads it with
those sites as point feet; the support polygon is the feet in contact
(:func:`mppi_jax.contact.feet_polygon_distance`).
"""

from __future__ import annotations

import mujoco
import numpy as np

from mppi_jax.dynamics.manifold import quat_conj, quat_log, quat_mul, quat_rotate
from mppi_jax.robot import Robot, load_robot, model_path

__all__ = [
    "LEGS",
    "feet_of",
    "load_quadruped",
    "why_not_quadruped",
    "trunk_pose",
    "trunk_velocity",
    "rpy_to_quat",
    "orientation_error",
]

#: Leg names, front left first, in the order the shipped model has them.
LEGS = ("FL", "RL", "RR", "FR")


def feet_of(m: mujoco.MjModel) -> tuple[str, ...]:
    """The ``foot_<leg>`` sites the model has, in the order of :data:`LEGS`."""
    names = {m.site(i).name for i in range(m.nsite)}
    return tuple(f"foot_{leg}" for leg in LEGS if f"foot_{leg}" in names)


def why_not_quadruped(robot: Robot) -> list[str]:
    """Why ``robot`` is not a quadruped of this family (empty if it is)."""
    m = robot.mj_model
    why = []
    if not (m.njnt and int(m.jnt_type[0]) == int(mujoco.mjtJoint.mjJNT_FREE)):
        why.append("the root joint must be a free joint (the trunk)")
    if not robot.point_feet or len(robot.contact_sites) != 4:
        why.append("it needs four point feet (load_quadruped: sites foot_FL, foot_RL, ...)")
    return why


def load_quadruped(path="quadruped", *, linalg: str = "lapack", jcdot: str = "analytic") -> Robot:
    """Loads a quadruped with its four ``foot_<leg>`` sites as point feet.

    Args:
      path: ``"quadruped"`` (the shipped model), an MJCF path or a compiled ``MjModel``.
      linalg: how Eq 3's solves run (:func:`mppi_jax.load_robot`); ``"lapack"`` by default:
        at 18 dofs and 12 contact rows the written-out factorisations compile slowly.
      jcdot: :func:`mppi_jax.load_robot`'s.

    Raises:
      ValueError: if the model lacks a foot site (naming the ones it has), or as
        :func:`mppi_jax.load_robot`.
    """
    m = path if isinstance(path, mujoco.MjModel) else None
    if m is None:
        m = mujoco.MjModel.from_xml_path(str(model_path(str(path))))
    feet = feet_of(m)
    if len(feet) != 4:
        have = [m.site(i).name for i in range(m.nsite)]
        raise ValueError(
            f"a quadruped needs the sites {[f'foot_{leg}' for leg in LEGS]} at its feet' "
            f"centres; the model has {have}."
        )
    return load_robot(m, contact_sites=feet, support_sites=None, linalg=linalg, jcdot=jcdot)


def trunk_pose(q):
    """The trunk's world position ``(3,)`` and unit quaternion ``(4,)`` from ``q``."""
    return q[0:3], q[3:7]


def trunk_velocity(q, qd):
    """The trunk's world linear ``(3,)`` and world angular ``(3,)`` velocity.

    MuJoCo's free joint has the linear velocity in the world and the angular one in the
    trunk's frame; the latter is rotated into the world here.
    """
    return qd[0:3], quat_rotate(q[3:7], qd[3:6])


def rpy_to_quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """The unit quaternion ``(w, x, y, z)`` of ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (host)."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def orientation_error(quat, goal_quat):
    """The world rotation vector from ``goal_quat`` to ``quat`` [rad]: ``log(q g^-1)``.

    Its norm is the angle between the two orientations (in ``[0, pi]``); it is the SO(3)
    error, not a difference of Euler angles.
    """
    return quat_log(quat_mul(quat, quat_conj(goal_quat)))
