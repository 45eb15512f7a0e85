"""The quadruped's disturbances: the 3D ankle bound, the sensor's quaternions, the loop's checks.

The closed-loop pushes and model error on the MuJoCo plant are slow tests in
``test_quadruped.py`` (they share its compiled controller).
"""

from __future__ import annotations

import jax
import mujoco
import numpy as np
import pytest

from mppi_jax.robots import quadruped as qp
from mppi_jax.robots.quadruped import stress as qs
from mppi_jax.robots.quadruped.episode import foot_radii
from mppi_jax.robots.quadruped.margins import ankle_bound
from mppi_jax.sim import disturb
from mppi_jax.support import support_region_from_points


@pytest.fixture(scope="module")
def robot64():
    with jax.enable_x64(True):
        return qp.load_quadruped()


def _pendulum(robot, q):
    """Mass, CoM, ground points and omega from MuJoCo C, written out here."""
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    mass = m.body_mass.sum()
    com = (m.body_mass[:, None] * d.xipos).sum(axis=0) / mass
    r = foot_radii(robot)
    feet = np.array([d.site_xpos[s] for s in robot.contact_sites])
    feet[:, 2] -= r
    omega = np.sqrt(9.81 / (com[2] - feet[:, 2].mean()))
    return mass, com, feet, omega


def _march(feet_xy, com_xy, u):
    """The distance from com_xy along u to the feet's hull, by bisection on inside-ness."""
    region = support_region_from_points(feet_xy)
    lo, hi = 0.0, 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        inside = np.all(region.normals @ (com_xy + mid * u) <= region.offsets)
        lo, hi = (mid, hi) if inside else (lo, mid)
    return lo


def test_ankle_bound_is_the_pendulum_at_the_polygon_edge(robot64):
    """Along the axes on four feet: M omega times the CoM's distance to the front, back or
    side feet; in eight directions, on four feet and on each three: to the edge found by
    marching along the ray (MuJoCo's masses and sites, written out here)."""
    q = robot64.q0
    mass, com, feet, omega = _pendulum(robot64, q)
    xy = feet[:, :2]
    axes = {
        (1.0, 0.0): xy[:, 0].max() - com[0],
        (-1.0, 0.0): com[0] - xy[:, 0].min(),
        (0.0, 1.0): xy[:, 1].max() - com[1],
        (0.0, -1.0): com[1] - xy[:, 1].min(),
    }
    for u, dist in axes.items():
        np.testing.assert_allclose(ankle_bound(robot64, q, u), mass * omega * dist, rtol=1e-9)
    for lifted in (None, 0, 1, 2, 3):
        mask = np.ones(4)
        if lifted is not None:
            mask[lifted] = 0.0
        for a in np.arange(8) * np.pi / 4 + 0.1:
            u = np.array([np.cos(a), np.sin(a)])
            try:
                got = ankle_bound(robot64, q, 3.0 * u, mask)
            except ValueError as err:  # the CoM outside a triangle of three
                assert "outside" in str(err) and lifted is not None
                continue
            want = mass * omega * _march(xy[mask > 0], com[:2], u)
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


def test_ankle_bound_errors(robot64):
    with pytest.raises(ValueError, match="direction"):
        ankle_bound(robot64, robot64.q0, (0.0, 0.0))
    with pytest.raises(ValueError, match="direction"):
        ankle_bound(robot64, robot64.q0, (np.nan, 1.0))
    with pytest.raises(ValueError, match="three feet"):
        ankle_bound(robot64, robot64.q0, (1.0, 0.0), (1, 0, 1, 0))


def test_sensor_noise_keeps_the_trunk_quaternion_unit(robot64):
    """Noise on the base's coordinates leaves the free joint's quaternion a unit one; joint
    noise falls on the actuated joints only; the delay shows the state of a tick before."""
    q0, qd0 = np.array(robot64.q0, float), np.zeros(robot64.nv)
    sense = disturb.sensor(robot64, disturb.Sensing(base_noise=0.05, seed=3))
    for k in range(5):
        q, _ = sense(k, q0, qd0)
        assert abs(np.linalg.norm(q[3:7]) - 1.0) < 1e-12
        np.testing.assert_array_equal(q[7:], q0[7:])  # no joint noise asked
    sense = disturb.sensor(robot64, disturb.Sensing(q_noise=0.01, seed=3))
    q, _ = sense(0, q0, qd0)
    np.testing.assert_array_equal(q[:7], q0[:7])
    assert 0.0 < np.abs(q[7:] - q0[7:]).max() < 0.06
    sense = disturb.sensor(robot64, disturb.Sensing(delay=1))
    first, _ = sense(0, q0, qd0)
    q1 = q0.copy()
    q1[0] += 0.01
    seen, _ = sense(1, q1, qd0)
    np.testing.assert_array_equal(seen, q0)


def test_loop_rejects_bad_disturbances(robot64):
    """Checked before anything compiles or runs: both a model error and a plant model, a
    push before the second tick, a body the model lacks."""
    robot = qp.load_quadruped()
    ctrl = qp.make_controller(robot, qp.pose_task(robot), num_samples=8)
    params = ctrl.make_params()
    with pytest.raises(ValueError, match="not both"):
        qp.run_quadruped(
            ctrl, params, error=disturb.ModelError(payload=1.0), plant_model=robot.mj_model
        )
    with pytest.raises(ValueError, match="at least one tick"):
        qp.run_quadruped(ctrl, params, pushes=(disturb.Push(0.0, (1.0, 0.0, 0.0)),))
    with pytest.raises(ValueError, match="no such body"):
        qp.run_quadruped(ctrl, params, pushes=(disturb.Push(0.5, (1.0, 0, 0), body="tail"),))
    with pytest.raises(ValueError, match="no body"):
        qp.run_quadruped(ctrl, params, error=disturb.ModelError(mass_scale={"base": 0.8}))


def test_catalogue_units():
    units = qs.catalogue([0, 1], ("strict", "stands"), 0.1)
    per_seed = len(qs.MODEL_ERRORS) + len(qs.SENSING) + 2 * len(qs.PUSH_DIRECTIONS)
    assert len(units) == 2 * per_seed
    assert {u.push_for for u in units if u.group == "push"} == {0.1}
    with pytest.raises(ValueError, match="criterion"):
        qs.push_trial(None, (1.0, 0.0), 1.0, 0, "lenient")
