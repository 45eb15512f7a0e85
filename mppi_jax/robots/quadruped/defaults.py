"""The quadruped family's controller defaults.

- The horizon looks 0.1 s ahead (the issue's least): ``T = 10`` model steps of 10 ms
  (``rollout_dt``; each correction held over two control periods), so a tick costs ten
  Eq 3 evaluations per sample.
- The noise is the library's: 5 % of each torque limit per control period
  (:data:`mppi_jax.controller.SIGMA`), scaled for the 10 ms step as the controller does.
- Joint stops are off in the rollouts (``joint_stops="off"``): the pose task keeps the
  joints inside their ranges by a cost, and the held-joint branch would compile the whole
  rollout twice.
"""

from __future__ import annotations

from mppi_jax.controller import SIGMA, TEMPERATURE, Controller, ControllerConfig
from mppi_jax.controller import make_controller as _make_controller
from mppi_jax.robot import Robot
from mppi_jax.types import Task

__all__ = ["HORIZON", "ROLLOUT_DT", "default_config", "make_controller"]

#: Rollout steps.
HORIZON = 10
#: The rollouts' model step [s].
ROLLOUT_DT = 0.01


def default_config(robot: Robot, **overrides) -> ControllerConfig:
    """The family's :class:`ControllerConfig`; keyword arguments override its fields."""
    cfg = {
        "num_samples": 128,
        "horizon": HORIZON,
        "dt": 0.005,
        "rollout_dt": ROLLOUT_DT,
        "joint_stops": "off",
    }
    cfg.update({k: v for k, v in overrides.items() if v is not None})
    return ControllerConfig(**cfg)


def make_controller(robot: Robot, task: Task, **config) -> Controller:
    """A controller of the quadruped for ``task`` with the family's defaults."""
    return _make_controller(
        robot, task, default_config(robot, **config), sigma=SIGMA, temperature=TEMPERATURE
    )
