"""The planar-biped family: a floating base on x-z slides with a free pitch, two flat feet.

The shipped ``planar_biped`` (two of the free-pitch leg's legs under one base) belongs to
it, as does any planar model whose feet are named as :mod:`.biped` says. What the family
holds: a robot per contact set (:mod:`.biped`), the task of each (:mod:`.tasks`: a base goal,
a foot unloaded, a lifted foot's target) and the closed loop that switches between them
(:mod:`.episode`). Its defaults are the planar-leg family's (horizon, rollout step, noise,
temperature, observer, weights and settings, all from the model), and the biped's own terms'.

Example::

    biped = planar_biped.load_biped()
    phases = planar_biped.lift_phases(biped, "l")   # stand on the left foot, lift the right
    log = planar_biped.run_biped(biped, phases, seed=0)
    planar_biped.biped_metrics(log, biped, phases)["success"]
"""

from __future__ import annotations

from mppi_jax.robot import Robot
from mppi_jax.robots.planar_biped.biped import BOTH, Biped, feet_of, joint_inertia, load_biped
from mppi_jax.robots.planar_biped.defaults import default_sigma, make_controller
from mppi_jax.robots.planar_biped.episode import (
    BipedLog,
    Phase,
    biped_metrics,
    controllers,
    goal_phases,
    lift_phases,
    run_biped,
)
from mppi_jax.robots.planar_biped.tasks import BipedParams, biped_task, default_weights
from mppi_jax.robots.planar_leg.base import why_not_planar_leg

__all__ = [
    "NAME",
    "MODELS",
    "BOTH",
    "Biped",
    "BipedLog",
    "BipedParams",
    "Phase",
    "accepts",
    "biped_metrics",
    "biped_task",
    "controllers",
    "default_sigma",
    "default_weights",
    "feet_of",
    "joint_inertia",
    "goal_phases",
    "lift_phases",
    "load_biped",
    "make_controller",
    "run_biped",
]

#: The family's name.
NAME = "planar_biped"
#: The shipped models of the family.
MODELS = ("planar_biped",)


def accepts(robot: Robot) -> list[str]:
    """Why ``robot`` is not of this family (empty if it is): a planar base and two feet."""
    why = why_not_planar_leg(robot)
    feet = feet_of(robot.mj_model)
    if len(feet) != 2:
        why.append(f"a biped has two feet (sites foot_<s>, heel_<s>, toe_<s>); found {feet}")
    return why
