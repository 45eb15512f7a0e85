"""Robot families: per-family defaults and tasks, and one builder over all of them.

A family (one subpackage) knows a kind of robot: its base coordinates, its defaults
(horizon, noise, weights, governor on or off), its tasks and their names. The controller
and the dynamics know nothing of families; a new kind of robot is a new subpackage and an
entry in :data:`FAMILIES`.

:func:`build` is what the command line, the sweeps and the tests use: a robot by model name,
a named task, and a controller with the family's defaults, cached so that repeated builds
compile once.
"""

from __future__ import annotations

import functools
from types import ModuleType
from typing import NamedTuple

from mppi_jax.controller import Controller
from mppi_jax.robot import MODELS, Robot, load_robot
from mppi_jax.robots import planar_leg

__all__ = ["FAMILIES", "Setup", "family_of", "build", "task_names", "planar_leg"]

#: The robot families, by name.
FAMILIES: dict[str, ModuleType] = {planar_leg.NAME: planar_leg}


def family_of(robot: Robot) -> ModuleType:
    """The family of ``robot``.

    Raises:
      ValueError: if no family takes it (each family's reason is named).
    """
    why = {}
    for name, fam in FAMILIES.items():
        reasons = fam.accepts(robot)
        if not reasons:
            return fam
        why[name] = "; ".join(reasons)
    raise ValueError(f"{robot.name}: no robot family takes this model: {why}.")


def task_names(family: ModuleType = planar_leg) -> tuple[str, ...]:
    """The named tasks of a family."""
    return tuple(family.SCENARIOS)


class Setup(NamedTuple):
    """What :func:`build` returns.

    Attributes:
      robot: the robot.
      family: its family module.
      controller: the controller (its ``task`` the named task's kind).
    """

    robot: Robot
    family: ModuleType
    controller: Controller


@functools.lru_cache(maxsize=8)
def _robot(model: str) -> Robot:
    return load_robot(model)


@functools.lru_cache(maxsize=64)
def _setup(model, kind, samples, horizon, weighting, zmp, joint_stops, governor) -> Setup:
    robot = _robot(model) if model in MODELS else load_robot(model)
    fam = family_of(robot)
    options = {"zmp": zmp}
    if kind == "goal":
        options["governor"] = governor
    task = fam.make_task(robot, kind, **options)
    controller = fam.make_controller(
        robot,
        task,
        num_samples=samples,
        horizon=horizon,
        weighting=weighting,
        joint_stops=joint_stops,
    )
    return Setup(robot=robot, family=fam, controller=controller)


def build(
    model: str = "planar_leg",
    task: str = "reach",
    *,
    samples: int = 100,
    horizon: int | None = None,
    weighting: str = "trajectory",
    zmp: str = "smooth",
    joint_stops: str = "branch",
    governor: bool | None = None,
) -> Setup:
    """A robot, and its controller for a named task, with its family's defaults (cached).

    Named tasks of one kind share a controller (e.g. ``reach`` and ``unreachable-up`` are
    both base goals): only their parameters differ.

    Args:
      model: a shipped model's name or an MJCF path.
      task: a named task of the robot's family (``task_names()``).
      samples: MPPI samples ``N``.
      horizon: MPPI horizon ``T`` (``None``: the family's default for the model).
      weighting: ``ControllerConfig.weighting``.
      zmp: the ZMP term, ``"smooth"`` or ``"indicator"``.
      joint_stops: ``ControllerConfig.joint_stops``.
      governor: the goal task's reference governor (``None``: the family's default).

    Returns:
      The :class:`Setup`.

    Raises:
      ValueError: for an unknown task, or a model no family takes.
    """
    robot = _robot(model) if model in MODELS else load_robot(model)
    fam = family_of(robot)
    kind = fam.scenario(task).kind
    # The family's defaults given explicitly (a replayed run's, a sweep's) are the same
    # controller as None: one cache entry, one compile.
    if type(horizon) is int and horizon == fam.default_horizon(robot):
        horizon = None
    if kind != "goal" or (governor is not None and bool(governor) == fam.default_governor(robot)):
        governor = None
    return _setup(model, kind, samples, horizon, weighting, zmp, joint_stops, governor)
