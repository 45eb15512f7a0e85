"""The planar-leg family: a floating base on x-z slides (pitch held or free), one flat foot.

Both shipped legs (``planar_leg``: the base on a rail, its pitch held, the poster's system;
``planar_leg_free``: the base pitch free) belong to it, as does any model with the same
base. What the family holds: its base coordinates (:mod:`.base`), its defaults
(:mod:`.defaults`), its tasks (:mod:`.tasks`: a base goal; :mod:`.tracking`: a moving base
reference; :mod:`.scenarios`: the named ones), the reference governor (:mod:`.governor`) and
the independent reference of the unreachable goals (:mod:`.reach`).

Example::

    robot = mppi_jax.load_robot("planar_leg_free")
    task = planar_leg.goal_task(robot)
    controller = planar_leg.make_controller(robot, task)   # the family's defaults
    params = controller.make_params(goal=(0.03, 0.70))
"""

from __future__ import annotations

from mppi_jax.controller import Controller
from mppi_jax.controller import make_controller as _make_controller
from mppi_jax.robot import Robot
from mppi_jax.robots.planar_leg import defaults, scenarios
from mppi_jax.robots.planar_leg.base import (
    PlanarBase,
    base_state,
    base_xz,
    planar_base,
    why_not_planar_leg,
)
from mppi_jax.robots.planar_leg.defaults import (
    default_config,
    default_governor,
    default_horizon,
    default_observer_time,
    default_rollout_dt,
    default_settings,
    default_sigma,
    default_temperature,
    default_weights,
)
from mppi_jax.robots.planar_leg.reach import SUPPORT_MARGIN, closest_reachable, static_feasible
from mppi_jax.robots.planar_leg.scenarios import SCENARIOS, scenario, scenario_params
from mppi_jax.robots.planar_leg.tasks import closest_point, goal_task
from mppi_jax.robots.planar_leg.tracking import tracking_task
from mppi_jax.types import Task

__all__ = [
    "NAME",
    "MODELS",
    "PlanarBase",
    "SCENARIOS",
    "SUPPORT_MARGIN",
    "accepts",
    "base_state",
    "base_xz",
    "closest_point",
    "closest_reachable",
    "default_config",
    "default_governor",
    "default_horizon",
    "default_observer_time",
    "default_rollout_dt",
    "default_temperature",
    "default_settings",
    "default_sigma",
    "default_weights",
    "defaults",
    "goal_task",
    "make_controller",
    "make_task",
    "planar_base",
    "scenario",
    "scenario_params",
    "scenarios",
    "static_feasible",
    "stance",
    "tracking_task",
    "why_not_planar_leg",
]

#: The family's name.
NAME = "planar_leg"
#: The shipped models of the family.
MODELS = ("planar_leg", "planar_leg_free")


def accepts(robot: Robot) -> list[str]:
    """Why ``robot`` is not of this family (empty if it is)."""
    return why_not_planar_leg(robot)


def stance(robot: Robot):
    """The base's world ``(x, z)`` at the robot's stance keyframe [m]."""
    return base_xz(planar_base(robot), robot.q0)


def make_task(robot: Robot, kind: str = "goal", **options) -> Task:
    """The family's task of ``kind`` (``"goal"`` or ``"track"``), with its ``options``.

    Raises:
      ValueError: for an unknown kind.
    """
    if kind == "goal":
        return goal_task(robot, **options)
    if kind == "track":
        options.pop("governor", None)  # the tracking task has none
        options.pop("governor_iters", None)
        return tracking_task(robot, **options)
    raise ValueError(f"unknown task kind {kind!r}: choose 'goal' or 'track'.")


def make_controller(robot: Robot, task: Task, **config) -> Controller:
    """:func:`mppi_jax.make_controller` with the family's defaults for ``robot``.

    Its horizon, rollout step and disturbance observer (:func:`default_config`; ``config``
    overrides any field),
    its noise (:func:`default_sigma`) and its temperature (:func:`default_temperature`).
    """
    return _make_controller(
        robot,
        task,
        default_config(robot, **config),
        sigma=default_sigma(robot),
        temperature=default_temperature(robot),
    )
