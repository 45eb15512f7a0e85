"""Tracking a moving base reference (the second task, added beside the goal task).

The path itself against hand-computed values; then, in closed loop on MuJoCo's C plant with
the models' defaults, the named tasks ``track-circle`` (2 cm radius at 0.5 Hz) and
``track-steps`` (a 2 cm square of step goals, 2 s each) on both legs, judged by the tracking
task's own criteria (from 1 s after the start of each step: RMS error below 1 cm, maximum
below 2 cm; contact kept, no slip, the plant's CoP inside the sole). What they measured over
seeds 0 to 2: ``benchmarks/RESULTS.md``.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import MODELS

from mppi_jax import Horizon, State, robots, sim
from mppi_jax.robots.planar_leg import tracking


def test_path_at():
    robot = robots.build("planar_leg", "track-circle").robot
    task = tracking.tracking_task(robot)
    p = task.make_params(
        points=[(0.0, 0.6), (0.02, 0.6), (0.02, 0.58)],
        times=(0.0, 1.0, 2.5),
        radius=0.01,
        frequency=0.5,
    ).path
    assert p.points.shape == (tracking.MAX_POINTS, 2) and np.isinf(p.times[-1])
    t = np.array([0.0, 0.5, 1.0, 2.0, 2.5, 4.0])
    host = tracking.PathParams(*(np.asarray(x, float) for x in p))
    pos, vel = tracking.path_at(host, t)
    w = np.pi  # 0.5 Hz
    seg = np.array([[0.0, 0.6], [0.0, 0.6], [0.02, 0.6], [0.02, 0.6], [0.02, 0.58], [0.02, 0.58]])
    circle = 0.01 * np.stack([1 - np.cos(w * t), np.sin(w * t)], axis=1)
    np.testing.assert_allclose(pos, seg + circle, atol=1e-6)
    # The velocity is the derivative of the circle (the steps have none).
    h = 1e-6
    fd = (tracking.path_at(host, t + h)[0] - tracking.path_at(host, t - h)[0]) / (2 * h)
    smooth = ~np.isin(t, [1.0, 2.5])
    np.testing.assert_allclose(vel[smooth], fd[smooth], atol=1e-5)
    # jax in, jax out, the same numbers.
    pj, vj = tracking.path_at(p, jnp.asarray(t, jnp.float32))
    assert isinstance(pj, jax.Array)
    np.testing.assert_allclose(pj, pos, atol=1e-6)
    np.testing.assert_allclose(vj, vel, atol=1e-6)


def test_plan_and_state():
    """The reference row k is the path where rollout step k ends; the state is the time."""
    robot = robots.build("planar_leg", "track-circle").robot
    task = tracking.tracking_task(robot)
    params = task.make_params(points=[(0.0, 0.6)], radius=0.02, frequency=0.5)
    t0 = task.init(params, robot.q0)
    x0 = State(jnp.asarray(robot.q0, jnp.float32), jnp.zeros(robot.nv))
    ref, t1 = task.plan(params, t0, x0, Horizon(steps=4, dt=0.005))
    assert ref.shape == (4, 4) and int(t1) == 1
    p, v = tracking.path_at(params.path, 0.005 * jnp.arange(1, 5, dtype=jnp.float32))
    np.testing.assert_allclose(ref, np.concatenate([p, v], axis=1), atol=1e-7)


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(points=[(0.0, 0.6)] * 5), "1 to 4 base goals"),
        (dict(points=[(0.0, np.nan)]), "finite in float32"),
        (dict(points=[(0.0, 0.6), (0.1, 0.6)], times=(0.5, 1.0)), "the first 0"),
        (dict(points=[(0.0, 0.6), (0.1, 0.6)], times=(0.0, -1.0)), "non-decreasing"),
        (dict(points=[(0.0, 0.6)], radius=-0.01), "radius=-0.01"),
        (dict(points=[(0.0, 0.6)], frequency=float("inf")), "frequency=inf"),
    ],
)
def test_bad_path(kw, match):
    robot = robots.build("planar_leg", "track-circle").robot
    with pytest.raises(ValueError, match=match):
        tracking.tracking_task(robot).make_params(**kw)


@functools.cache
def _episode(name, task, seed=0):
    robot, fam, controller = robots.build(name, task)
    params = controller.make_params(**fam.scenario_params(task, fam.stance(robot)))
    duration = fam.scenario(task).duration
    log = sim.run_mujoco(controller, params, duration=duration, key=jax.random.key(seed))
    return robot, controller, params, log, sim.summarize(log, robot, controller.task, params.task)


@pytest.mark.slow
@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("task", ["track-circle", "track-steps"])
def test_tracking_closed_loop(name, task):
    robot, controller, params, log, s = _episode(name, task)
    assert s["criteria"] == "track" and s["success"], s
    assert s["track_rms"] < tracking.TRACK_RMS_TOL and s["track_max"] < tracking.TRACK_MAX_TOL
    assert s["contact_kept"] and s["total_slip"] < 1e-3 and s["zmp_inside"] and s["all_ok"]
    # The logged reference is the path one rollout step ahead of each tick (but at a step,
    # where float32 rounding of the time decides the side).
    host = tracking.PathParams(*(np.asarray(x, float) for x in params.task.path))
    t_ahead = log.t + (controller.config.rollout_dt or controller.config.dt)
    ahead, _ = tracking.path_at(host, t_ahead)
    clear = np.min(np.abs(t_ahead[:, None] - host.times[None, :]), axis=1) > 1e-4
    np.testing.assert_allclose(log.reference[clear, :2], ahead[clear], atol=1e-5)
    # The error the task scores is the logged position against the path.
    p_now, _ = tracking.path_at(host, log.t)
    err = np.linalg.norm(log.position - p_now, axis=1)
    assert err[-1] == pytest.approx(s["final_error"])
    if task == "track-circle":  # it goes round: x spans the circle's 4 cm
        x = log.position[log.t > 1.0, 0] - log.position[0, 0]
        assert x.min() < 0.005 and x.max() > 0.035
