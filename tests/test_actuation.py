"""Actuation for any joint motor: the controller speaks joint torques, the plant gets
``ctrl = torque / (gear x gain)``; checked against MuJoCo's own transmission."""

import math
from pathlib import Path

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import mppi_jax as mj
from mppi_jax.plant import clip_torque, to_ctrl

MODELS = Path(__file__).resolve().parents[1] / "models"

#: The shipped leg's motors, written as models from elsewhere write them: a gear of 200 on
#: the hip, a general actuator with gain 0.5 and gear 100 on the knee, a reversed ankle.
GEARED = {
    '<motor name="hip" joint="hip" ctrlrange="-80 80"/>': (
        '<motor name="hip" joint="hip" gear="200" ctrlrange="-0.4 0.4"/>'
    ),
    '<motor name="knee" joint="knee" ctrlrange="-80 80"/>': (
        '<general name="knee" joint="knee" gear="100" gainprm="0.5" ctrlrange="-1.6 1.6"/>'
    ),
    '<motor name="ankle" joint="ankle" ctrlrange="-40 40"/>': (
        '<motor name="ankle" joint="ankle" gear="-20" ctrlrange="-2 2" forcelimited="true" '
        'forcerange="-1.5 1.5"/>'
    ),
}


@pytest.fixture(scope="module")
def geared(tmp_path_factory):
    xml = (MODELS / "planar_leg_free.xml").read_text()
    for a, b in GEARED.items():
        assert a in xml
        xml = xml.replace(a, b)
    path = tmp_path_factory.mktemp("geared") / "geared_leg.xml"
    path.write_text(xml)
    return mj.load_robot(path), mj.load_robot("planar_leg_free")


def test_limits_and_selection_are_in_joint_torques(geared):
    robot, plain = geared
    np.testing.assert_array_equal(robot.B, plain.B)  # 0/1: tau is the joint torque
    assert set(np.unique(robot.B)) == {0.0, 1.0}
    # hip 200 x 0.4, knee 100 x 0.5 x 1.6, ankle -20 x (the force range 1.5 within ctrl 2)
    np.testing.assert_allclose(robot.tau_limits, [[-80, 80], [-80, 80], [-30, 30]])
    np.testing.assert_allclose(robot.ctrl_per_torque, [1 / 200, 1 / 50, -1 / 20])


def test_the_same_torque_reaches_the_joint(geared):
    """MuJoCo's transmission of ``to_ctrl(tau)`` puts ``tau`` on each actuated joint."""
    robot, _ = geared
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = robot.q0
    dofs = list(robot.actuated_dofs)
    for tau in (np.array([12.5, -40.0, 7.0]), np.array([-79.0, 79.0, -29.0])):
        for ctrl in (to_ctrl(robot, tau), np.asarray(to_ctrl(robot, jnp.asarray(tau)))):
            d.ctrl[:] = ctrl
            mujoco.mj_forward(m, d)
            np.testing.assert_allclose(d.qfrc_actuator[dofs], tau, rtol=1e-6, atol=1e-9)
            assert np.all(np.abs(ctrl) <= np.abs(m.actuator_ctrlrange[:, 1]) + 1e-12)
    # Beyond the limits: clipped to them first, so the ctrl stays in its range.
    big = np.array([500.0, -500.0, 500.0])
    d.ctrl[:] = to_ctrl(robot, big)
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.qfrc_actuator[dofs], clip_torque(robot, big), rtol=1e-6)


def test_the_geared_leg_has_the_plain_ones_model(geared):
    """The model the controller uses is the same (joint torques): the gear is not in it."""
    robot, plain = geared
    q, qd = robot.q0, np.full(robot.nv, 0.1)
    tau = np.array([5.0, -3.0, 2.0])
    a = mj.contact_dynamics(robot, jnp.asarray(q), jnp.asarray(qd), jnp.asarray(tau))
    b = mj.contact_dynamics(plain, jnp.asarray(q), jnp.asarray(qd), jnp.asarray(tau))
    np.testing.assert_allclose(a.qdd, b.qdd, rtol=1e-5, atol=1e-5)


def test_a_motor_without_torque_is_refused(tmp_path):
    xml = (MODELS / "planar_leg_free.xml").read_text()
    xml = xml.replace(
        '<motor name="hip" joint="hip" ctrlrange="-80 80"/>',
        '<motor name="hip" joint="hip" gear="0" ctrlrange="-80 80"/>',
    )
    path = tmp_path / "zero_gear.xml"
    path.write_text(xml)
    with pytest.raises(ValueError, match="hip: gear 0 x gain 1 is 0"):
        mj.load_robot(path)


@pytest.mark.slow
def test_closed_loop_on_a_geared_plant(geared):
    """The MuJoCo C loop writes ``to_ctrl``: the geared leg holds its stance as the plain one
    does with 16 samples (both within 9 mm over 0.5 s; with torques written as ctrl, its hip
    would get 200 times the command and the leg would fall at once)."""
    from mppi_jax.robots import planar_leg

    robot, _ = geared
    task = planar_leg.goal_task(robot)
    ctrl = planar_leg.make_controller(robot, task, num_samples=16)
    params = ctrl.make_params(goal=planar_leg.stance(robot))
    log = mj.sim.run_mujoco(ctrl, params, duration=0.5)
    err = np.linalg.norm(log.position - np.asarray(planar_leg.stance(robot)), axis=1)
    assert np.max(err) < 2e-2 and np.all(log.normal_force > 0), np.max(err)
    assert np.all(np.abs(log.tau) <= robot.tau_limits[:, 1] + 1e-9)


def test_slide_refs_keep_world_positions(tmp_path):
    """A base whose slides have a ``ref`` (the body sits at its XML position when the slide
    reads ``ref``): the same world positions, stance and goals as without."""
    from mppi_jax.robots import planar_leg

    xml = (MODELS / "planar_leg_free.xml").read_text()
    for a, b in (
        ('name="base_x" type="slide"', 'name="base_x" type="slide" ref="0.25"'),
        ('name="base_z" type="slide"', 'name="base_z" type="slide" ref="-0.1"'),
        ('qpos="0 0 0 -0.5 1.0 -0.5"', 'qpos="0.25 -0.1 0 -0.5 1.0 -0.5"'),
    ):
        assert a in xml
        xml = xml.replace(a, b)
    path = tmp_path / "ref_leg.xml"
    path.write_text(xml)
    robot, plain = mj.load_robot(path), mj.load_robot("planar_leg_free")
    np.testing.assert_allclose(planar_leg.stance(robot), planar_leg.stance(plain), atol=1e-9)
    m = robot.mj_model
    d = mujoco.MjData(m)
    base = planar_leg.planar_base(robot)
    body = int(m.jnt_bodyid[m.dof_jntid[base.x]])
    for dx, dz in ((0.0, 0.0), (0.03, -0.02)):
        d.qpos[:] = robot.q0
        d.qpos[base.x] += dx
        d.qpos[base.z] += dz
        mujoco.mj_kinematics(m, d)
        np.testing.assert_allclose(
            planar_leg.base_xz(base, d.qpos), d.xpos[body][[0, 2]], atol=1e-12
        )


def _mirrored_axes(tmp_path):
    """The free-pitch leg written with every hinge about -y (as dm_control's planar models
    are), the keyframe's angles and the joint ranges negated: the same robot."""
    xml = (MODELS / "planar_leg_free.xml").read_text()
    n = xml.count('type="hinge" axis="0 1 0"')
    assert n == 4
    xml = xml.replace('type="hinge" axis="0 1 0"', 'type="hinge" axis="0 -1 0"')
    for lo, hi in (("-2.0", "1.2"), ("0.2", "2.6"), ("-1.0", "1.0")):  # hip, knee, ankle
        a = f'range="{lo} {hi}"'
        assert xml.count(a) == 1
        xml = xml.replace(a, f'range="{-float(hi):g} {-float(lo):g}"')
    a = 'qpos="0 0 0 -0.5 1.0 -0.5"'
    assert a in xml
    xml = xml.replace(a, 'qpos="0 0 0 0.5 -1.0 0.5"')
    path = tmp_path / "mirrored_leg.xml"
    path.write_text(xml)
    return mj.load_robot(path)


def test_hinges_about_minus_y(tmp_path):
    """Hinges about -y: the base pitch, the flat foot, the holdable points and the governor's
    reference are those of the same leg written about +y."""
    from mppi_jax.robots import planar_leg

    robot, plain = _mirrored_axes(tmp_path), mj.load_robot("planar_leg_free")
    assert robot.terms == "planar"  # the closed forms take the signs
    # The same dynamics in mirrored coordinates: q' = S q, M' = S M S, h' = S h.
    S = np.diag([1.0, 1.0, -1.0, -1.0, -1.0, -1.0])
    q, qd = np.array(plain.q0) + [0.01, -0.02, 0.1, 0.2, -0.1, 0.05], np.linspace(-1, 1, 6)
    t = mj.rigid_body_terms(plain, jnp.asarray(q), jnp.asarray(qd))
    tm = mj.rigid_body_terms(robot, jnp.asarray(S @ q), jnp.asarray(S @ qd))
    np.testing.assert_allclose(tm.M, S @ np.asarray(t.M) @ S, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(tm.h, S @ np.asarray(t.h), rtol=1e-5, atol=1e-4)
    base = planar_leg.planar_base(robot)
    assert base.free_pitch and base.pitch_sign == -1.0
    np.testing.assert_allclose(planar_leg.stance(robot), planar_leg.stance(plain), atol=1e-9)
    # The flat-foot ankle: the same world pose as the +y leg's for the same world angles.
    flat, flat0 = (
        planar_leg.base.flat_ankle(robot, base),
        planar_leg.base.flat_ankle(plain, planar_leg.planar_base(plain)),
    )
    assert flat(0.4, -0.8) == pytest.approx(-flat0(-0.4, 0.8))
    # The base pitch the cost sees is the world pitch about +y.
    q = np.array(robot.q0, float)
    q[base.pitch] = 0.1  # about -y: the world pitch is -0.1
    _, _, pitch, _ = planar_leg.base.base_state(base, jnp.asarray(q), jnp.zeros(robot.nv))
    assert float(pitch) == pytest.approx(-0.1)
    # Holdable points and the governor's projection: as on the +y leg.
    goal = np.asarray(planar_leg.stance(plain)) + [0.0, 0.2]  # above the reach
    np.testing.assert_allclose(
        planar_leg.closest_point(robot, goal), planar_leg.closest_point(plain, goal), atol=1e-4
    )
    outs = []
    for r in (robot, plain):
        task = planar_leg.goal_task(r)
        params = task.make_params(goal=goal)
        ref, _ = task.plan(
            params,
            task.init(params, r.q0),
            mj.State(jnp.asarray(r.q0), jnp.zeros(r.nv)),
            mj.types.Horizon(steps=2, dt=0.005, step=0.005),
        )
        outs.append(np.asarray(ref[0]))
    np.testing.assert_allclose(outs[0], outs[1], atol=1e-4)


@pytest.mark.slow
def test_minus_y_leg_reaches_task1(tmp_path):
    """The -y leg with the family's defaults on MuJoCo's C plant: Task 1 within 5 mm."""
    from mppi_jax.robots import planar_leg

    robot = _mirrored_axes(tmp_path)
    task = planar_leg.goal_task(robot)
    ctrl = planar_leg.make_controller(robot, task)
    params = ctrl.make_params(**planar_leg.scenario_params("reach", planar_leg.stance(robot)))
    log = mj.sim.run_mujoco(ctrl, params, duration=3.0)
    s = mj.sim.summarize(log, robot, task, params.task)
    assert s["success"] and s["final_error"] < 5e-3 and s["contact_kept"], s


def test_ranges_in_degrees(tmp_path):
    """``<compiler angle="degree"/>``: MuJoCo compiles the ranges to radians, and the robot
    is the one written in radians."""
    xml = (MODELS / "planar_leg_free.xml").read_text()
    xml = xml.replace('<compiler angle="radian"', '<compiler angle="degree"')
    for lo, hi in (("-2.0", "1.2"), ("0.2", "2.6"), ("-1.0", "1.0")):
        a = f'range="{lo} {hi}"'
        assert xml.count(a) == 1
        xml = xml.replace(a, f'range="{math.degrees(float(lo))!r} {math.degrees(float(hi))!r}"')
    path = tmp_path / "degrees_leg.xml"
    path.write_text(xml)
    robot, plain = mj.load_robot(path), mj.load_robot("planar_leg_free")
    np.testing.assert_allclose(robot.dof_range, plain.dof_range, atol=1e-12)
    np.testing.assert_allclose(robot.q0, plain.q0)  # keyframes are in radians either way


def test_a_plant_step_that_does_not_divide_the_tick_names_the_fix(tmp_path):
    from mppi_jax.sim.log import num_substeps

    xml = (MODELS / "planar_leg_free.xml").read_text()
    assert '<option timestep="0.001"' in xml
    path = tmp_path / "odd_step.xml"
    path.write_text(xml.replace('<option timestep="0.001"', '<option timestep="0.0015"'))
    robot = mj.load_robot(path)
    with pytest.raises(ValueError, match=r"timestep=...> to 0.00125 \(4 steps a tick\)") as e:
        num_substeps(robot, 0.005)
    assert "substeps=4" in str(e.value)
    assert num_substeps(robot, 0.005, substeps=4) == 4
    assert num_substeps(mj.load_robot("planar_leg_free"), 0.005) == 5
