"""The quadruped under the balance catalogue's disturbances, on MuJoCo's C plant.

The same groups as the planar robots' catalogue (:mod:`mppi_jax.stress`), in 3D:

- model error (:data:`MODEL_ERRORS`): the trunk's and the legs' masses +-20 %, inertias
  +20 %, joint damping and dry friction the model does not have, ground friction 0.5 and
  1.0, a 1 kg payload on the trunk; the trunk sent 3 cm forward (:data:`REACH`), within
  1 cm and 0.02 rad at the end;
- sensing and actuation (:data:`SENSING`): joint-angle and velocity noise, a tick of delay,
  motors at 70 % of the modelled limits; the same goal and tolerance;
- pushes on the trunk during a hold (:data:`PUSH_DIRECTIONS`, 20 ms at 1 s): the largest
  recovered impulse per horizontal direction by bisection (:func:`push_search`), beside
  the ankle strategy's bound of the four feet at that state
  (:func:`mppi_jax.robots.quadruped.margins.ankle_bound`).

Success is :func:`mppi_jax.robots.quadruped.pose_metrics`' with the catalogue's slip bound
(1 mm): every foot keeps load at every tick, nothing but the feet touches, every tick
clean, and the goal within tolerance at the end. A push can also be judged by whether the
robot stands (``criterion="stands"``): the same without the load at every tick, but every
foot back where it stood (within the slip bound), so a foot that comes off for a moment
and lands where it was passes and one that steps does not.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import numpy as np

from mppi_jax.robots.quadruped.episode import pose_metrics, run_quadruped
from mppi_jax.robots.quadruped.margins import ankle_bound
from mppi_jax.sim import disturb
from mppi_jax.stress import bisect_push

__all__ = [
    "MODEL_ERRORS",
    "SENSING",
    "PUSH_DIRECTIONS",
    "REACH",
    "PUSH_AT",
    "PUSH_FOR",
    "RECOVER",
    "SLIP",
    "Unit",
    "catalogue",
    "run_disturbed",
    "push_trial",
    "push_search",
    "run_unit",
]

_err = disturb.ModelError
_LEGS = [f"{leg}_{part}" for leg in ("FL", "RL", "RR", "FR") for part in ("hip", "thigh", "calf")]

#: Model errors of the plant: ``{name: ModelError}``.
MODEL_ERRORS = {
    "trunk mass -20%": _err(mass_scale={"trunk": 0.8}),
    "trunk mass +20%": _err(mass_scale={"trunk": 1.2}),
    "leg masses -20%": _err(mass_scale=dict.fromkeys(_LEGS, 0.8)),
    "leg masses +20%": _err(mass_scale=dict.fromkeys(_LEGS, 1.2)),
    "inertia +20%": _err(inertia_scale={"*": 1.2}),
    "joint damping 0.5": _err(damping=0.5),
    "joint friction 0.5 N m": _err(frictionloss=0.5),
    "ground mu 0.5": _err(ground_friction=0.5),
    "ground mu 1.0": _err(ground_friction=1.0),
    "payload 1 kg": _err(payload=1.0),
}
#: Sensing and actuation: ``{name: (Sensing or None, ModelError or None)}``.
SENSING = {
    "q noise 2 mrad": (disturb.Sensing(q_noise=0.002), None),
    "qd noise 0.05 rad/s": (disturb.Sensing(qd_noise=0.05), None),
    "delay 1 tick": (disturb.Sensing(delay=1), None),
    "torque 70%": (None, _err(torque_scale=0.7)),
}
#: Horizontal push directions on the trunk: ``{name: (x, y)}``.
PUSH_DIRECTIONS = {"fwd": (1.0, 0.0), "back": (-1.0, 0.0), "left": (0.0, 1.0), "right": (0.0, -1.0)}
#: The model and sensing cases' goal: the trunk this far from the stance [m].
REACH = (0.03, 0.0, 0.0)
#: A push's start [s], length [s] and the time given to recover after it [s].
PUSH_AT, PUSH_FOR, RECOVER = 1.0, 0.02, 3.0
#: The catalogue's slip bound [m].
SLIP = 1e-3
#: The model and sensing cases' length [s].
DURATION = 4.0


class Unit(NamedTuple):
    """One piece of the catalogue: a disturbed episode, or a push direction's search.

    Attributes:
      group: ``"model"``, ``"sensing"`` or ``"push"``.
      case: the case's name (a key of :data:`MODEL_ERRORS`, :data:`SENSING` or
        :data:`PUSH_DIRECTIONS`).
      seed: the controller's PRNG seed (and the sensing noise's).
      criterion: a push's success: ``"strict"`` (every foot loaded at every tick) or
        ``"stands"`` (see the module's docstring).
      push_for: a push's length [s] (the same impulse over a longer time is a smaller force).
    """

    group: str
    case: str
    seed: int
    criterion: str = "strict"
    push_for: float = PUSH_FOR


def catalogue(seeds, criteria=("strict",), push_for=PUSH_FOR) -> list[Unit]:
    """Every unit of the catalogue for ``seeds`` (pushes once per criterion, ``push_for`` long)."""
    units = []
    for seed in seeds:
        units += [Unit("model", name, int(seed)) for name in MODEL_ERRORS]
        units += [Unit("sensing", name, int(seed)) for name in SENSING]
        units += [
            Unit("push", name, int(seed), c, float(push_for))
            for name in PUSH_DIRECTIONS
            for c in criteria
        ]
    return units


def _foot_moved(log) -> float:
    """How far the farthest foot site ended from where it began, horizontally [m]."""
    return float(np.max(np.linalg.norm(log.foot[-1, :, :2] - log.foot[0, :, :2], axis=-1)))


def run_disturbed(ctrl, group: str, case: str, seed: int) -> dict:
    """A model-error or sensing case: the trunk to :data:`REACH` under it; the row."""
    robot = ctrl.robot
    if group == "model":
        sensing, error = None, MODEL_ERRORS[case]
    elif group == "sensing":
        sensing, error = SENSING[case]
    else:
        raise ValueError(f"group={group!r} must be 'model' or 'sensing'.")
    if sensing is not None:
        sensing = sensing._replace(seed=seed)
    params = ctrl.make_params(goal=np.asarray(robot.q0[:3]) + np.asarray(REACH))
    log = run_quadruped(
        ctrl,
        params,
        duration=DURATION,
        key=jax.random.key(seed),
        error=error,
        sensing=sensing,
    )
    m = pose_metrics(log, slip_tol=SLIP)
    return {"group": group, "case": case, "seed": seed, **m}


def push_trial(
    ctrl, direction, impulse: float, seed: int, criterion: str = "strict", duration=PUSH_FOR
):
    """A push of ``impulse`` [N s] along ``direction`` over ``duration`` [s] in the hold.

    Returns:
      ``(recovered, why not, metrics)``.
    """
    if criterion not in ("strict", "stands"):
        raise ValueError(f"criterion={criterion!r} must be 'strict' or 'stands'.")
    u = np.asarray(direction, float) / np.linalg.norm(direction)
    push = disturb.Push(PUSH_AT, (impulse * u[0], impulse * u[1], 0.0), duration)
    log = run_quadruped(
        ctrl,
        ctrl.make_params(),
        duration=PUSH_AT + RECOVER,
        key=jax.random.key(seed),
        pushes=(push,),
    )
    m = pose_metrics(log, slip_tol=SLIP)
    m["foot_moved"] = _foot_moved(log)
    m["unloaded_ticks"] = int(np.sum(np.any(log.fz <= 0.0, axis=1)))
    if criterion == "strict":
        good = m["success"]
    else:
        good = bool(
            m["within_since"] is not None
            and m["max_slip"] < SLIP
            and m["foot_moved"] < SLIP
            and m["other_contacts"] == 0
            and m["clean"]
        )
    why = ""
    if not good:
        if m["other_contacts"]:
            why = "fell (the trunk or a leg touched the floor)"
        elif m["within_since"] is None:
            why = f"{m['final_position_error'] * 1e3:.1f} mm off at the end"
        elif m["max_slip"] >= SLIP or m["foot_moved"] >= SLIP:
            why = f"a foot slid {max(m['max_slip'], m['foot_moved']) * 1e3:.2f} mm"
        elif criterion == "strict" and m["min_fz_down"] <= 0.0:
            why = f"a foot unloaded ({m['unloaded_ticks']} ticks)"
        else:
            why = "a tick not clean"
    return good, why, m


def push_search(
    ctrl, name: str, seed: int, criterion: str = "strict", iters: int = 6, duration=PUSH_FOR
) -> dict:
    """The largest recovered push along :data:`PUSH_DIRECTIONS` ``[name]``, by bisection.

    The bound is the ankle strategy's of the four feet at the state the push meets (the
    undisturbed episode's at :data:`PUSH_AT`); the search spans ``[0, 1.5 x bound]``.
    """
    direction = PUSH_DIRECTIONS[name]
    log = run_quadruped(ctrl, ctrl.make_params(), duration=PUSH_AT, key=jax.random.key(seed))
    bound = ankle_bound(ctrl.robot, log.q[-1], direction)
    tried = []

    def ok(j):
        good, why, m = push_trial(ctrl, direction, j, seed, criterion, duration)
        tried.append({"impulse": j, "recovered": good, "why": why, "min_fz": m["min_fz_down"]})
        return good, why

    search = bisect_push(ok, 1.5 * bound, iters)
    return {
        "group": "push",
        "case": name,
        "seed": seed,
        "criterion": criterion,
        "push_for": duration,
        **search,
        "ankle_bound": bound,
        "fraction": search["impulse"] / bound,
        "tried": tried,
    }


def run_unit(ctrl, unit: Unit) -> dict:
    """Runs one :class:`Unit` with ``ctrl``; its row."""
    if unit.group == "push":
        return push_search(ctrl, unit.case, unit.seed, unit.criterion, duration=unit.push_for)
    return run_disturbed(ctrl, unit.group, unit.case, unit.seed)
