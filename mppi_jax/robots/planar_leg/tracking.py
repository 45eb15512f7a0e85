"""Tracking a moving base reference: a circle, a sequence of step goals, or both.

The task adds only what is new: a reference that moves with time (its own state counts the
ticks) and its own success criteria. Its cost is
the goal task's (:func:`mppi_jax.robots.planar_leg.tasks.leg_cost`), with the reference's
velocity fed forward into the goal-seeking velocity; the controller is untouched. The time
is the number of ticks since the task's ``init`` times the control period.

The path (traced: a new path never recompiles) is a piecewise-constant goal plus a circle::

    p(t) = points[i(t)] + radius (1 - cos(w t), sin(w t)),   w = 2 pi frequency,

with ``i(t)`` the last segment whose start ``times[i] <= t``: a circle through the point,
centred ``radius`` ahead of it (towards +x, the toe of the shipped legs), starting upwards;
a step sequence is the points, their start times and no radius.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mppi_jax.robot import Robot
from mppi_jax.robots.planar_leg import defaults
from mppi_jax.robots.planar_leg.base import base_xz, planar_base
from mppi_jax.robots.planar_leg.tasks import SLIP_TOL, leg_cost, make_settings
from mppi_jax.sim.metrics import contact_metrics
from mppi_jax.task import check_array, check_scalar, check_weights
from mppi_jax.types import Task

__all__ = [
    "MAX_POINTS",
    "SETTLE_AFTER",
    "TRACK_RMS_TOL",
    "TRACK_MAX_TOL",
    "PathParams",
    "TrackParams",
    "path_at",
    "tracking_task",
    "tracking_metrics",
]

#: The number of step goals a path holds (static: the shape of ``PathParams.points``).
MAX_POINTS = 4
#: Ticks within this time [s] after the start of the episode or of a step are not scored
#: (the base is on its way to the new goal).
SETTLE_AFTER = 1.0
#: Success: over the scored ticks, the RMS of the tracking error below this [m] (half the
#: radius of the named circle task: the base follows the path's shape, not a point) ...
TRACK_RMS_TOL = 1e-2
#: ... and its maximum below this [m].
TRACK_MAX_TOL = 2e-2


class PathParams(NamedTuple):
    """A base path (traced).

    Attributes:
      points: the goal of each segment, world ``(x, z)`` ``(MAX_POINTS, 2)`` [m].
      times: the start time of each segment ``(MAX_POINTS,)`` [s], ``times[0] == 0``,
        non-decreasing; ``inf`` for unused segments.
      radius: the circle's radius [m] (0: none).
      frequency: its frequency [Hz].
    """

    points: jax.Array
    times: jax.Array
    radius: jax.Array
    frequency: jax.Array


class TrackParams(NamedTuple):
    """The tracking task's traced parameters.

    The path, and the goal task's weights and cost settings (``defaults.WEIGHTS``,
    ``defaults.SETTINGS``).
    """

    path: PathParams
    weights: dict
    cost: object


def path_at(path: PathParams, t):
    """The reference position and velocity ``(..., 2)`` each at times ``t`` ``(...)`` [s].

    NumPy in, NumPy out (host metrics); jax arrays in, jax arrays out (traced).
    """
    xp = jnp if any(isinstance(x, jax.Array) for x in (t, *path)) else np
    t = xp.asarray(t)[..., None]
    pts, times = path.points, path.times
    p = xp.broadcast_to(pts[0], t.shape[:-1] + (2,))
    for i in range(1, pts.shape[0]):
        # Piecewise constant, as sums of steps: no gather of a segment index.
        p = p + xp.where(t >= times[i], pts[i] - pts[i - 1], 0.0)
    w = 2.0 * math.pi * path.frequency
    c, s = xp.cos(w * t[..., 0]), xp.sin(w * t[..., 0])
    p = p + path.radius * xp.stack([1.0 - c, s], axis=-1)
    v = path.radius * w * xp.stack([s, c], axis=-1)
    return p, v


def _path(robot: Robot, points, times, radius, frequency) -> PathParams:
    dt = robot.dtype
    pts = check_array("points", points, (-1, 2), dt, "base goals (x, z) [m]").astype(float)
    if not 1 <= len(pts) <= MAX_POINTS:
        raise ValueError(
            f"points has shape {pts.shape}; give 1 to {MAX_POINTS} base goals (x, z) [m]."
        )
    ts = np.zeros(1) if times is None else np.asarray(times, dtype=float)
    if (
        ts.shape != (len(pts),)
        or ts[0] != 0
        or np.any(np.diff(ts) < 0)
        or not np.all(np.isfinite(ts))
    ):
        raise ValueError(
            f"times={ts.tolist()} must be one finite start time per point [s], the first 0, "
            "non-decreasing."
        )
    pad = MAX_POINTS - len(pts)
    pts = np.concatenate([pts, np.repeat(pts[-1:], pad, axis=0)])
    ts = np.concatenate([ts, np.full(pad, np.inf)])
    return PathParams(
        points=jnp.asarray(pts, dt),
        times=jnp.asarray(ts, dt),
        radius=jnp.asarray(check_scalar("radius", radius, dt)),
        frequency=jnp.asarray(check_scalar("frequency", frequency, dt)),
    )


def tracking_metrics(log, robot: Robot, path: PathParams) -> dict:
    """The tracking task's metrics and success of one episode (see :func:`tracking_task`)."""
    host = PathParams(*(np.asarray(x, float) for x in path))
    t = np.asarray(log.t, float)
    pos = np.asarray(log.position, float)  # the task's observe: the base (x, z)
    ref, _ = path_at(host, t)
    err = np.linalg.norm(pos - ref, axis=-1)
    starts = host.times[np.isfinite(host.times)]
    latest = starts[np.searchsorted(starts, t, side="right") - 1]
    scored = t - latest >= SETTLE_AFTER
    cm = contact_metrics(log)
    rms = float(np.sqrt(np.mean(np.square(err[scored])))) if scored.any() else None
    worst = float(np.max(err[scored])) if scored.any() else None
    success = (
        rms is not None
        and rms < TRACK_RMS_TOL
        and worst < TRACK_MAX_TOL
        and cm["contact_kept"]
        and cm["total_slip"] < SLIP_TOL
        and cm["zmp_inside"]
        and not cm["any_nan"]
        and cm["all_ok"]
    )
    return {
        "criteria": "track",
        "success": bool(success),
        "final_error": float(err[-1]),
        "final_x": float(pos[-1, 0]),
        "final_z": float(pos[-1, 1]),
        "track_rms": rms,
        "track_max": worst,
        "track_scored_s": float(np.sum(scored) * (t[1] - t[0])) if len(t) > 1 else 0.0,
    }


def tracking_task(robot: Robot, *, zmp: str = "smooth") -> Task:
    """The base-path tracking task of a planar leg.

    Args:
      robot: a planar leg.
      zmp: ``"smooth"`` or ``"indicator"`` (as :func:`~mppi_jax.robots.planar_leg.goal_task`).

    Returns:
      The :class:`mppi_jax.types.Task`. Its ``make_params(points, times=None, radius=0.0,
      frequency=0.0, weights=None, settings=None)`` takes the path (:class:`PathParams`)
      and overrides of the goal task's weights and settings; its reference rows are
      ``(x, z, vx, vz)`` of the path at the time each rollout step ends; its state is the
      number of ticks since ``init`` (the time is that times the control period). ``evaluate``
      scores the ticks from :data:`SETTLE_AFTER` after each step on: success is an RMS
      error below :data:`TRACK_RMS_TOL` and a maximum below :data:`TRACK_MAX_TOL`, with the
      contact criteria of the goal task.
    """
    base = planar_base(robot)
    stage_cost, terminal_cost = leg_cost(robot, base, zmp=zmp, feedforward=True)
    dtype = robot.dtype
    weights0 = defaults.default_weights(robot)

    def init(params: TrackParams, q):
        return jnp.zeros((), jnp.int32)

    def plan(params: TrackParams, tick, x0, horizon):
        # The time from a tick count, not a running float sum (which drifts in float32).
        k = jnp.arange(1, horizon.steps + 1)
        if horizon.step is None or horizon.step == horizon.dt:
            ends = (tick + k).astype(dtype) * horizon.dt
        else:
            ends = tick.astype(dtype) * horizon.dt + k.astype(dtype) * horizon.step
        p, v = path_at(params.path, ends)
        return jnp.concatenate([p, v], axis=-1), tick + 1

    def make_params(points, times=None, radius=0.0, frequency=0.0, weights=None, settings=None):
        return TrackParams(
            path=_path(robot, points, times, radius, frequency),
            weights=check_weights(weights, weights0, dtype),
            cost=make_settings(robot, settings),
        )

    def evaluate(log, params: TrackParams) -> dict:
        return tracking_metrics(log, robot, params.path)

    return Task(
        name="track",
        init=init,
        plan=plan,
        stage_cost=stage_cost,
        terminal_cost=terminal_cost,
        make_params=make_params,
        evaluate=evaluate,
        observe=lambda q: base_xz(base, q),
    )
