"""The planar-leg family's goal task: the seed's Task 1 and Task 2, and the cost they share.

The cost of a rollout step (its terms by name; the weights in ``defaults.WEIGHTS``):

- tracking: the base goal error (pseudo-Huber beyond ``goal_delta``, so an unreachable goal
  cannot outweigh the balance terms), the error from a goal-seeking base velocity
  ``v* = -k (p - goal)`` with its norm capped (over a 25 ms horizon a torque changes the
  base velocity far more than its position: without it the samples are barely ranked);
  on a free-pitch base also the torso pitch, its rate, and the centre of mass's horizontal
  acceleration asked to follow ``v*``;
- balance and contact validity: the ZMP outside the sole (the poster's Eq 2, smooth or its
  literal indicator; the smooth one also with a steep part beyond the sole's own edge,
  where the model's contact force is one the ground cannot give), on a free-pitch base
  the capture point (of the stance's pendulum) outside the sole, the normal force below a
  floor, the friction cone, joint limits, the press of a joint on its stop;
- terminal: the tracking terms again at the horizon's end.

A free-pitch base's goal-seeking velocity is also bounded so as not to carry the capture
point past the sole shrunk by ``capture_margin`` (``costs.capture_velocity_bounds``).

The reference governor (:mod:`mppi_jax.robots.planar_leg.governor`) is the task's own state:
every tick the goal is projected onto what the leg can hold with its foot where it stands,
and the cost tracks that point. The task's ``evaluate`` holds the success criteria of the
seed's tasks, used by the CLI summary, the sweeps and the tests.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mppi_jax import costs
from mppi_jax import linalg as la
from mppi_jax.contact import support_interval, support_interval_distance
from mppi_jax.dynamics import com_and_frames
from mppi_jax.robot import Robot
from mppi_jax.robots.planar_leg import defaults
from mppi_jax.robots.planar_leg.base import PlanarBase, base_state, base_xz, planar_base
from mppi_jax.robots.planar_leg.governor import (
    GOVERNOR_PARAMS,
    GovernorParams,
    make_governor,
)
from mppi_jax.robots.planar_leg.reach import SUPPORT_MARGIN, closest_reachable
from mppi_jax.sim.metrics import contact_metrics, time_to_within
from mppi_jax.task import check_array, check_scalar, check_weights, weighted_sum
from mppi_jax.types import Task

__all__ = [
    "REACH_TOL",
    "REACH_TIME",
    "SLIP_TOL",
    "SETTLE_TOL",
    "REACHABLE_TOL",
    "FALL_FRACTION",
    "TRACK_TERMS",
    "CostSettings",
    "GoalParams",
    "make_settings",
    "leg_cost",
    "goal_task",
    "closest_point",
    "goal_metrics",
    "noise_from_left",
]

#: A reachable goal: the base within this of it [m] ...
REACH_TOL = 5e-3
#: ... within this time [s] and from then on.
REACH_TIME = 3.0
#: Total foot slip allowed [m].
SLIP_TOL = 1e-3
#: An unreachable goal: every tick of the last second within this of the closest point the
#: leg can hold [m].
SETTLE_TOL = 1e-2
#: A goal whose closest holdable point is farther than this from it is unreachable [m].
REACHABLE_TOL = 1e-3
#: The robot has fallen when its base is lower than this fraction of its start height.
FALL_FRACTION = 0.5
#: The cost terms that track the goal (and count again at the horizon's end).
TRACK_TERMS = ("goal", "velocity", "accel", "pitch", "pitch_rate")

#: The settings that may be ``inf`` (a cap or a length that is then off).
_INF_OK = ("goal_delta", "max_speed", "max_speed_x")


class CostSettings(NamedTuple):
    """The shapes of the cost terms (traced scalars; see ``defaults.SETTINGS``)."""

    goal_delta: jax.Array
    approach_gain: jax.Array
    max_speed: jax.Array
    max_speed_x: jax.Array
    pitch_gain: jax.Array
    accel_gain: jax.Array
    accel_deadband: jax.Array
    fz_min: jax.Array
    mu: jax.Array
    zmp_margin: jax.Array
    capture_margin: jax.Array
    limit_margin: jax.Array
    stop_margin: jax.Array
    noise_floor: jax.Array
    noise_length: jax.Array


assert CostSettings._fields == tuple(defaults.SETTINGS)


class GoalParams(NamedTuple):
    """The goal task's traced parameters.

    Attributes:
      goal: the base goal, world ``(x, z)`` [m].
      weights: one weight per cost term (``defaults.WEIGHTS``).
      cost: the shapes of the terms (:class:`CostSettings`).
      governor: the reference governor's (:class:`GovernorParams`; unused without it).
    """

    goal: jax.Array
    weights: dict
    cost: CostSettings
    governor: GovernorParams


def make_settings(robot: Robot, settings=None) -> CostSettings:
    """Validated :class:`CostSettings`: the family's defaults overridden by ``settings``.

    Raises:
      ValueError: on an unknown name or a value that is not a finite number >= 0 in the
        robot's float type (caps may be ``inf``).
    """
    settings = dict(settings or {})
    unknown = sorted(set(settings) - set(defaults.SETTINGS))
    if unknown:
        raise ValueError(
            f"unknown cost settings {unknown}: the settings are {sorted(defaults.SETTINGS)}."
        )
    merged = {**defaults.default_settings(robot), **settings}
    dt = robot.dtype
    return CostSettings(
        **{
            n: jnp.asarray(check_scalar(n, v, dt, allow_inf=n in _INF_OK))
            for n, v in merged.items()
        }
    )


def _governor_params(robot: Robot, given=None) -> GovernorParams:
    given = dict(given or {})
    unknown = sorted(set(given) - set(GOVERNOR_PARAMS))
    if unknown:
        raise ValueError(
            f"unknown governor parameters {unknown}: they are {sorted(GOVERNOR_PARAMS)}."
        )
    merged = {**GOVERNOR_PARAMS, **given}
    return GovernorParams(
        **{
            n: jnp.asarray(check_scalar(n, v, robot.dtype, allow_inf=n == "ref_speed"))
            for n, v in merged.items()
        }
    )


def leg_cost(robot: Robot, base: PlanarBase, *, zmp: str = "smooth", feedforward: bool = False):
    """The family's ``(stage_cost, terminal_cost)`` over a reference of base goals.

    Args:
      robot: the robot.
      base: its base.
      zmp: ``"smooth"`` (the distance variant) or ``"indicator"`` (the poster's Eq 2).
      feedforward: the reference rows are ``(x, z, vx, vz)``: a moving goal and its
        velocity, added to the goal-seeking velocity (whose caps then bound the feedback
        part only); without, the rows are ``(x, z)``.

    Returns:
      The two functions of :class:`mppi_jax.types.Task`; the params they take need
      ``weights`` and ``cost`` (:class:`CostSettings`) fields.
    """
    if zmp not in costs.ZMP_PENALTIES:
        raise ValueError(f"zmp={zmp!r}: choose one of {list(costs.ZMP_PENALTIES)}.")
    zmp_term = costs.zmp_smooth if zmp == "smooth" else costs.zmp_indicator
    free = base.free_pitch
    m = robot.mj_model
    # Joint ranges per dof applied to q: hinges and slides only (nq == nv, planar_base checks).
    q_lo, q_hi = robot.dof_range[:, 0], robot.dof_range[:, 1]
    total_mass = float(np.sum(m.body_mass))
    # The capture point's pendulum: the stance's (a nominal omega, not the CoM's height of
    # the moment, which a sample could lower to pull its capture point in).
    omega = float(defaults.pendulum(robot)[2]) if free else None

    def track_terms(params, ref, s):
        c = params.cost
        p, v, pitch, pitch_rate = base_state(base, s.x.q, s.x.qd)
        goal = ref[:2]
        out = {}
        if free:
            # Keep the goal-seeking velocity from carrying the capture point past the sole
            # shrunk by the capture margin (world x; the planar foot's x axis is +-world x).
            p0, R0 = s.frames[0]
            heel, toe = support_interval(robot, s.frames)  # the sole, or the soles' span
            e0 = p0[0] + R0[0, 0] * (heel + c.capture_margin)
            e1 = p0[0] + R0[0, 0] * (toe - c.capture_margin)
            v_lo, v_hi = costs.capture_velocity_bounds(
                s.dyn.com, jnp.minimum(e0, e1), jnp.maximum(e0, e1), p0[2], omega=omega
            )
            if feedforward:
                fb = costs.goal_velocity(
                    p, goal, c.approach_gain, c.max_speed, -c.max_speed_x, c.max_speed_x
                )
                v_star = costs.clip_horizontal(ref[2:4] + fb, v_lo, v_hi)
            else:
                v_lo = jnp.maximum(v_lo, -c.max_speed_x)
                v_hi = jnp.minimum(v_hi, c.max_speed_x)
                v_star = costs.goal_velocity(p, goal, c.approach_gain, c.max_speed, v_lo, v_hi)
        else:
            v_star = costs.goal_velocity(p, goal, c.approach_gain, c.max_speed)
            if feedforward:
                v_star = ref[2:4] + v_star
        out["goal"] = costs.goal_error(p, goal, c.goal_delta)
        out["velocity"] = la.small_sum(jnp.square(v - v_star))
        if free:
            a_com = la.matmul(R0[:1], s.contact.force)[0] / total_mass  # world x row only
            out["accel"] = costs.accel_error(
                a_com, s.dyn.com_vel[0], v_star[0], c.accel_gain, c.accel_deadband
            )
            out["pitch"] = jnp.square(pitch)
            out["pitch_rate"] = jnp.square(pitch_rate + c.pitch_gain * pitch)
        return out

    def stage_cost(params, ref, s):
        c = params.cost
        out = track_terms(params, ref, s)
        if free:
            p0, R0 = s.frames[0]
            xi = costs.capture_point(s.dyn.com, s.dyn.com_vel, p0[2], omega=omega)
            xi_local = R0[0, 0] * (xi - p0[0])  # along the foot's x axis
            out["capture"] = costs.zmp_smooth(
                support_interval_distance(robot, s.frames, xi_local), c.capture_margin
            )
        cq = s.contact
        out["zmp"] = zmp_term(cq.support_distance, c.zmp_margin)
        if zmp == "smooth":
            # Beyond the sole itself the model's contact force is one the ground cannot
            # give (the plant's foot rolls): a constraint, not a preference.
            out["zmp_edge"] = costs.zmp_smooth(cq.support_distance)
        out["unilateral"] = costs.unilateral(cq.normal_force, c.fz_min)
        out["friction"] = costs.friction_cone(cq.friction_ratio, c.mu)
        out["limits"] = costs.joint_limits(s.x.q, q_lo, q_hi, c.limit_margin)
        out["effort"] = costs.effort(s.u)
        if s.stop_side is not None:
            out["stop_press"] = costs.stop_press(s.u, s.stop_side, c.stop_margin)
        return out

    def terminal_cost(params, ref, s, stage):
        track = {n: stage[n] for n in TRACK_TERMS if n in stage}
        return {"terminal": weighted_sum(track, params.weights)}

    return stage_cost, terminal_cost


@functools.lru_cache(maxsize=256)
def _closest(robot: Robot, base: PlanarBase, goal: tuple[float, float]) -> np.ndarray:
    return np.asarray(
        closest_reachable(
            robot,
            base,
            np.asarray(goal),
            margin=SUPPORT_MARGIN,
            joint_margin=defaults.SETTINGS["limit_margin"],
        )[0],
        float,
    )


def closest_point(robot: Robot, goal) -> np.ndarray:
    """The closest base position to ``goal`` the leg can hold with its foot in place.

    With the margins the family's controller keeps: the ZMP :data:`SUPPORT_MARGIN` inside the
    sole, the joints the goal task's default ``limit_margin`` inside their ranges (a pose
    with a joint on its stop, the ankle say, is one the cost steers away from); cached per
    goal (host, MuJoCo C quantities).
    """
    g = tuple(float(v) for v in np.asarray(goal, float))
    return _closest(robot, planar_base(robot), g)


def goal_metrics(log, robot: Robot, goal) -> dict:
    """The goal task's metrics and success of one episode (see :func:`goal_task`)."""
    goal = np.asarray(goal, float)
    t = np.asarray(log.t, float)
    pos = np.asarray(log.position, float)  # the task's observe: the base (x, z)
    err = np.linalg.norm(pos - goal, axis=-1)
    closest = closest_point(robot, goal)
    dist_c = np.linalg.norm(pos - closest, axis=-1)
    last = t > t[-1] - 1.0
    z0 = pos[0, 1]
    fell = bool(
        np.nanmin(np.where(np.isfinite(pos[:, 1]), pos[:, 1], -np.inf)) < FALL_FRACTION * z0
    )
    cm = contact_metrics(log)
    reachable = float(np.linalg.norm(closest - goal)) < REACHABLE_TOL
    t5 = time_to_within(t, err, REACH_TOL)
    sound = (
        cm["contact_kept"]
        and cm["total_slip"] < SLIP_TOL
        and cm["zmp_inside"]
        and not cm["any_nan"]
        and cm["all_ok"]
    )
    if reachable:
        converge = t5
        success = sound and t5 is not None and t5 <= REACH_TIME
    else:
        converge = time_to_within(t, dist_c, SETTLE_TOL)
        success = sound and not fell and bool(np.all(dist_c[last] < SETTLE_TOL))
    return {
        "criteria": "reach" if reachable else "unreachable",
        "success": bool(success),
        "final_error": float(err[-1]),
        "max_error_last_second": float(np.max(err[last])),
        "time_to_5mm": t5,
        "time_to_converge": converge,
        "final_x": float(pos[-1, 0]),
        "final_z": float(pos[-1, 1]),
        "closest_x": float(closest[0]),
        "closest_z": float(closest[1]),
        "final_dist_closest": float(dist_c[-1]),
        "max_dist_closest_last_second": float(np.max(dist_c[last])),
        "fell": fell,
    }


def noise_from_left(c: CostSettings, left: jax.Array) -> jax.Array:
    """The noise factor for ``left``, a capture point's distance from its target [m].

    ``left / noise_length`` clipped to ``[noise_floor, 1]``: the goal task's, and the biped's.
    """
    floor = jnp.clip(c.noise_floor, 1e-3, 1.0)
    return jnp.clip(left / jnp.maximum(c.noise_length, 1e-9), floor, 1.0)


def goal_task(
    robot: Robot,
    *,
    zmp: str = "smooth",
    governor: bool | None = None,
    governor_iters: int = 2,
) -> Task:
    """The base-goal task of a planar leg (the seed's Task 1 and Task 2).

    Args:
      robot: a planar leg (:func:`mppi_jax.robots.planar_leg.base.planar_base`).
      zmp: ``"smooth"`` or ``"indicator"`` (the poster's literal Eq 2).
      governor: the reference governor on or off (``None``: the family's default, on where
        the base pitch is held).
      governor_iters: its Gauss-Newton iterations per tick (static).

    Returns:
      The :class:`mppi_jax.types.Task`. Its ``make_params(goal, weights=None, settings=None,
      governor=None)`` takes the goal ``(x, z)`` [m] and overrides of the defaults by name;
      its reference rows are the goal ``(x, z)`` (the governor's projection, when on).
    """
    base = planar_base(robot)
    stage_cost, terminal_cost = leg_cost(robot, base, zmp=zmp)
    use_gov = defaults.default_governor(robot) if governor is None else bool(governor)
    gov = make_governor(robot, base, governor_iters) if use_gov else None
    dtype = robot.dtype
    weights0 = defaults.default_weights(robot)

    def init(params: GoalParams, q):
        return gov.init(q) if gov is not None else ()

    def plan(params: GoalParams, state, x0, horizon):
        goal = params.goal
        if gov is not None:
            goal, state = gov.update(
                params.governor, state, goal, x0.q, horizon.dt, params.cost.limit_margin
            )
        return jnp.broadcast_to(goal, (horizon.steps, 2)), state

    def make_params(goal, weights=None, settings=None, governor=None) -> GoalParams:
        g = check_array("goal", goal, (2,), dtype, "a finite base position (x, z) in metres")
        return GoalParams(
            goal=jnp.asarray(g, dtype),
            weights=check_weights(weights, weights0, dtype),
            cost=make_settings(robot, settings),
            governor=_governor_params(robot, governor),
        )

    def evaluate(log, params: GoalParams) -> dict:
        return goal_metrics(log, robot, np.asarray(params.goal, float))

    omega = float(defaults.pendulum(robot)[2])

    def noise_scale(params: GoalParams, ref, x0):
        # What is left to do: the base's capture point (position plus velocity / omega, in x
        # and z) from this tick's target. At rest near it the noise drops to the floor; a
        # push moves the velocity, and the noise is whole again at once.
        c = params.cost
        p, v, _, _ = base_state(base, x0.q, x0.qd)
        left = jnp.sqrt(la.small_sum(jnp.square(p + v / omega - ref[0])))
        if base.free_pitch:
            # Nor more than the room the centre of pressure has: the CoM's ground point from
            # the nearer edge of the sole shrunk by the ZMP margin (the noise spans a CoP
            # shift of noise_length; with the CoM near an edge a whole noise would rank the
            # samples by which of them its CoP scatter leaves on the sole).
            com, frames = com_and_frames(robot, x0.q)
            p0, R0 = frames[0]
            inside = -support_interval_distance(robot, frames, R0[0, 0] * (com[0] - p0[0]))
            left = jnp.minimum(left, jnp.maximum(inside - c.zmp_margin, 0.0))
        return noise_from_left(c, left)

    return Task(
        name="goal" + ("+governor" if gov is not None else ""),
        init=init,
        plan=plan,
        stage_cost=stage_cost,
        terminal_cost=terminal_cost,
        make_params=make_params,
        evaluate=evaluate,
        observe=lambda q: base_xz(base, q),
        noise_scale=noise_scale,
    )
