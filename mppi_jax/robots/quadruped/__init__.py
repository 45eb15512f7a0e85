"""The quadruped family: a trunk on a free joint, four point feet, whole-body MPPI in 3D.

The shipped ``quadruped`` (12 joints: hip abduction, hip and knee per leg) belongs to it,
as does any model with a free root joint and sites ``foot_FL``, ``foot_RL``, ``foot_RR``,
``foot_FR`` at its feet' centres. What the family holds: the robot with its point feet
(:mod:`.model`), the pose task (:mod:`.tasks`: a trunk pose goal on the feet in contact,
a foot unloaded, lifted to a target and put back), the defaults (:mod:`.defaults`), the
closed loop on the C plant (:mod:`.episode`) and on the MJX plant, batched
(:mod:`.mjx_episode`), the schedule of a foot lifted and put
back (:mod:`.lift`), the margins its noise and the physics set (:mod:`.margins`) and the
balance catalogue's disturbances in 3D (:mod:`.stress`).

Example::

    robot = quadruped.load_quadruped()
    task = quadruped.pose_task(robot)
    ctrl = quadruped.make_controller(robot, task)
    params = ctrl.make_params(goal=robot.q0[:3] + [0.03, 0, 0], rpy=(0, 0, 0.15))
    log = quadruped.run_quadruped(ctrl, params, duration=3.0)
    quadruped.pose_metrics(log)["success"]
"""

from __future__ import annotations

from mppi_jax.robot import Robot
from mppi_jax.robots.quadruped.defaults import default_config, make_controller
from mppi_jax.robots.quadruped.episode import QuadrupedLog, pose_metrics, run_quadruped
from mppi_jax.robots.quadruped.lift import Phase, lift_schedule, shift_for
from mppi_jax.robots.quadruped.mjx_episode import run_quadruped_mjx, run_quadruped_mjx_batch
from mppi_jax.robots.quadruped.model import (
    LEGS,
    feet_of,
    load_quadruped,
    orientation_error,
    rpy_to_quat,
    trunk_pose,
    trunk_velocity,
    why_not_quadruped,
)
from mppi_jax.robots.quadruped.tasks import (
    FAR_POSES,
    POSES,
    WEIGHTS,
    PoseParams,
    goal_quat,
    pose_task,
)

__all__ = [
    "NAME",
    "MODELS",
    "LEGS",
    "POSES",
    "FAR_POSES",
    "WEIGHTS",
    "Phase",
    "PoseParams",
    "QuadrupedLog",
    "accepts",
    "default_config",
    "feet_of",
    "goal_quat",
    "lift_schedule",
    "load_quadruped",
    "make_controller",
    "orientation_error",
    "pose_metrics",
    "pose_task",
    "rpy_to_quat",
    "run_quadruped",
    "run_quadruped_mjx",
    "run_quadruped_mjx_batch",
    "shift_for",
    "trunk_pose",
    "trunk_velocity",
]

#: The family's name.
NAME = "quadruped"
#: The shipped models of the family.
MODELS = ("quadruped",)


def accepts(robot: Robot) -> list[str]:
    """Why ``robot`` is not of this family (empty if it is)."""
    return why_not_quadruped(robot)
