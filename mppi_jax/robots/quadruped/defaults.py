"""The quadruped family's controller defaults.

- The horizon looks 0.1 s ahead (the issue's least): ``T = 10`` model steps of 10 ms
  (``rollout_dt``; each correction held over two control periods), so a tick costs ten
  Eq 3 evaluations per sample.
- The noise is the library's: 5 % of each torque limit per control period
  (:data:`mppi_jax.controller.SIGMA`), scaled for the 10 ms step as the controller does.
- The temperature is 0.2 of the sample costs' spread (the library's default is 0.5). With
  twelve joints most of a sample's torque noise goes into the feet's internal forces and
  into motions the cost only sees as noise, so the costs of the samples differ mostly by
  chance; weighing the better ones harder (0.2) is what made the trunk settle: on the
  +3 cm forward goal, seed 0, 0.5 left it 1.5 cm off after 3 s, 0.2 within 3 mm from
  0.4 s on. A measured choice (benchmarks/quadruped_pose.py reports the whole goal set).
- A disturbance observer of 0.25 s (``observer_time``), as the legs have: the plant's feet
  are spheres that roll and sink a millimetre into a soft floor, the model's are points
  held still; the observer takes out the steady part of that difference.
- One of the ``N`` samples is no correction at all (``zero_samples=1``): the holding
  torque alone. With twelve joints the warm-started mean drifts (a sum of noisy updates)
  to corrections that cost more than none while every sample around it costs more still
  (on three feet the trunk then walks off its triangle: ``docs/quadruped.md``). The zero
  sample's weight pulls the mean back exactly when it is the best.
- The reference governor keeps the CoM out of the samples' reach of the feet's edge: the
  parameters' ``com_margin`` defaults to the task's (its ``zmp_margin`` plus the approach's
  table-cart shift) plus the farthest a tick's noise throws the ZMP
  (:func:`.margins.noise_margin`, for the parameters' own ``sigma``, ``N`` and ``T``: 5.2 cm
  at the defaults, 8.3 cm in all). With the task's alone (3.1 cm) the goals out of reach
  forward and sideways tipped the robot over at the governor's edge.
- Joint stops are off in the rollouts (``joint_stops="off"``): the pose task keeps the
  joints inside their ranges by a cost, and the held-joint branch would compile the whole
  rollout twice.
"""

from __future__ import annotations

from mppi_jax.controller import SIGMA, Controller, ControllerConfig, ControllerParams
from mppi_jax.controller import make_controller as _make_controller
from mppi_jax.robot import Robot
from mppi_jax.robots.quadruped.margins import noise_margin
from mppi_jax.types import Task

__all__ = [
    "HORIZON",
    "ROLLOUT_DT",
    "TEMPERATURE",
    "OBSERVER_TIME",
    "ZERO_SAMPLES",
    "default_config",
    "make_controller",
]

#: Rollout steps.
HORIZON = 10
#: The rollouts' model step [s].
ROLLOUT_DT = 0.01
#: MPPI's relative temperature.
TEMPERATURE = 0.2
#: The disturbance observer's time constant [s].
OBSERVER_TIME = 0.25
#: Samples that are no correction at all (the holding torque alone).
ZERO_SAMPLES = 1


def default_config(robot: Robot, **overrides) -> ControllerConfig:
    """The family's :class:`ControllerConfig`; keyword arguments override its fields."""
    cfg = {
        "num_samples": 128,
        "horizon": HORIZON,
        "dt": 0.005,
        "rollout_dt": ROLLOUT_DT,
        "joint_stops": "off",
        "observer_time": OBSERVER_TIME,
        "zero_samples": ZERO_SAMPLES,
    }
    cfg.update({k: v for k, v in overrides.items() if v is not None})
    return ControllerConfig(**cfg)


def make_controller(robot: Robot, task: Task, **config) -> Controller:
    """A controller of the quadruped for ``task`` with the family's defaults.

    Its ``make_params`` is the controller's, but for the pose task's ``com_margin``: left
    out, it is the task's default plus :func:`.margins.noise_margin` of the parameters'
    ``sigma`` (see the module's text); given, it is used as it is.
    """
    ctrl = _make_controller(
        robot, task, default_config(robot, **config), sigma=SIGMA, temperature=TEMPERATURE
    )
    if task.name != "pose":
        return ctrl
    make = ctrl.make_params

    def make_params(*, com_margin=None, **kw) -> ControllerParams:
        params = make(com_margin=com_margin, **kw)
        if com_margin is not None:
            return params
        extra = noise_margin(robot, params.sigma, ctrl.config)
        margin = float(params.task.com_margin) + extra
        return make(com_margin=margin, **kw)

    return ctrl._replace(make_params=make_params)
