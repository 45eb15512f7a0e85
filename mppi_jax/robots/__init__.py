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
from pathlib import Path
from types import ModuleType
from typing import NamedTuple

from mppi_jax.controller import Controller
from mppi_jax.prepare import prepare_model
from mppi_jax.robot import MODELS, Robot, load_robot, model_path
from mppi_jax.robots import planar_biped, planar_leg, quadruped

__all__ = [
    "FAMILIES",
    "Setup",
    "family_of",
    "build",
    "load",
    "model_label",
    "task_names",
    "planar_biped",
    "planar_leg",
    "quadruped",
]

#: The robot families, by name (asked in this order: a biped is also a planar base).
FAMILIES: dict[str, ModuleType] = {
    planar_biped.NAME: planar_biped,
    planar_leg.NAME: planar_leg,
    quadruped.NAME: quadruped,
}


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
    if model in planar_biped.MODELS:  # both feet down
        return planar_biped.load_biped(model).double
    if model in quadruped.MODELS:  # four point feet
        return quadruped.load_quadruped(model)
    return load_robot(model)


@functools.lru_cache(maxsize=8)
def _prepared(path: str, mtime: float) -> Robot:
    return load_robot(prepare_model(path))


def load(model: str) -> Robot:
    """The robot of a shipped model's name or of an MJCF file (cached).

    A file goes through :func:`mppi_jax.prepare_model` first: what it lacks (contact and
    support sites, a stance keyframe, a plant step that divides the control period) is
    inferred from the model (``mppi-leg check-model FILE`` says what). The cache is keyed
    by the file's path and modification time.

    Raises:
      FileNotFoundError: if ``model`` is neither a shipped model nor a file.
      ValueError: as :func:`mppi_jax.prepare_model` and :func:`mppi_jax.load_robot`.
    """
    if model in MODELS:
        return _robot(model)
    path = model_path(model)  # raises FileNotFoundError naming the choices
    return _prepared(str(path.resolve()), path.stat().st_mtime)


def model_label(model: str) -> str:
    """A short name for ``model``: a shipped model's own, a file's stem."""
    return model if model in MODELS else Path(model).stem


@functools.lru_cache(maxsize=64)
def _setup(model, kind, samples, horizon, weighting, zmp, joint_stops, governor) -> Setup:
    robot = load(model)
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
      model: a shipped model's name or an MJCF path (made ready as :func:`load` does).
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
    robot = load(model)
    fam = family_of(robot)
    if fam is quadruped:
        raise ValueError(
            f"{model}: the quadruped's tasks (a trunk pose goal, a foot lifted) run through "
            "mppi_jax.robots.quadruped (pose_task, make_controller, run_quadruped; "
            "benchmarks/quadruped.py), not a named task of the planar families."
        )
    if fam is planar_biped:
        raise ValueError(
            f"{model}: the biped's episodes change their contact set between ticks and run "
            "through mppi_jax.robots.planar_biped.run_biped (mppi-leg biped), not a named "
            "task of one controller."
        )
    kind = fam.scenario(task).kind
    # The family's defaults given explicitly (a replayed run's, a sweep's) are the same
    # controller as None: one cache entry, one compile.
    if type(horizon) is int and horizon == fam.default_horizon(robot):
        horizon = None
    if kind != "goal" or (governor is not None and bool(governor) == fam.default_governor(robot)):
        governor = None
    return _setup(model, kind, samples, horizon, weighting, zmp, joint_stops, governor)
