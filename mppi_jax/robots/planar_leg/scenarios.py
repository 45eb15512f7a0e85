"""The planar legs' named tasks: goals and paths relative to the stance, by name.

The one list of task names (the CLI's ``--task``, the sweeps' ``task``). Each names the
kind of :class:`mppi_jax.types.Task` it runs (``"goal"``: :func:`~.tasks.goal_task`,
``"track"``: :func:`~.tracking.tracking_task`), a default duration, and the parameters it
gives that task's ``make_params``, from the base's stance position.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

__all__ = ["Scenario", "SCENARIOS", "scenario", "scenario_params"]


class Scenario(NamedTuple):
    """A named task of the planar legs.

    Attributes:
      name: its name.
      kind: ``"goal"`` or ``"track"``: the task it runs.
      duration: its default duration [s].
      help: one line for the CLI.
      params: ``params(stance (2,), goal) -> dict``: the task's ``make_params`` keywords
        (``goal``: the ``custom`` task's goal, else ``None``).
    """

    name: str
    kind: str
    duration: float
    help: str
    params: Callable


def _goal(offset):
    return lambda st, goal: {"goal": np.asarray(st, float) + offset}


def _custom(st, goal):
    if goal is None:
        raise ValueError("task 'custom' needs a goal (x, z): --goal X Z.")
    return {"goal": np.asarray(goal, float)}


#: The circle: 2 cm radius at 0.5 Hz, through the stance, its centre 2 cm in front of it.
CIRCLE = {"radius": 0.02, "frequency": 0.5}
#: The step goals: a 2 cm square down and forward of the stance, back at the stance, 2 s each.
STEPS = {
    "offsets": ((0.02, 0.0), (0.02, -0.02), (0.0, -0.02), (0.0, 0.0)),
    "times": (0.0, 2.0, 4.0, 6.0),
}

SCENARIOS = {
    s.name: s
    for s in (
        Scenario(
            "reach", "goal", 3.0, "Task 1: the stance base + (0.03, -0.03) m", _goal((0.03, -0.03))
        ),
        Scenario("hold", "goal", 3.0, "hold the stance", _goal((0.0, 0.0))),
        Scenario(
            "unreachable-up",
            "goal",
            4.0,
            "Task 2: (stance x, 0.85 m), above the stretched leg",
            lambda st, goal: {"goal": np.array([st[0], 0.85])},
        ),
        Scenario(
            "unreachable-forward",
            "goal",
            6.0,
            "Task 2: (stance x + 0.6, 0.60 m), far ahead",
            lambda st, goal: {"goal": np.array([st[0] + 0.6, 0.60])},
        ),
        Scenario("custom", "goal", 3.0, "the goal given (--goal X Z)", _custom),
        Scenario(
            "track-circle",
            "track",
            6.0,
            "track a circle of 2 cm radius at 0.5 Hz through the stance, in front of it",
            lambda st, goal: {"points": [np.asarray(st, float)], **CIRCLE},
        ),
        Scenario(
            "track-steps",
            "track",
            8.0,
            "track step goals: a 2 cm square in front of and below the stance, 2 s each",
            lambda st, goal: {
                "points": np.asarray(st, float) + np.asarray(STEPS["offsets"]),
                "times": STEPS["times"],
            },
        ),
    )
}


def scenario(name: str) -> Scenario:
    """The named task ``name``.

    Raises:
      ValueError: for an unknown name (listing the known ones).
    """
    if name not in SCENARIOS:
        raise ValueError(f"unknown task {name!r}: choose one of {list(SCENARIOS)}.")
    return SCENARIOS[name]


def scenario_params(name: str, stance, goal=None) -> dict:
    """The ``make_params`` keywords of the named task from the base's stance ``(x, z)``."""
    return scenario(name).params(np.asarray(stance, float), goal)
