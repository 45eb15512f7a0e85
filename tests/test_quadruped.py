"""The quadruped: a free-joint trunk on four point feet, checked against MuJoCo C.

- M, h, Jc and Jcdot qd at random states (a random unit quaternion each) against MuJoCo's
  own (mj_fullM, qfrc_bias, mj_jacSite, mj_jacDot), float64 to rounding;
- the contact condition Jc qdd + Jcdot qd = 0 to rounding, with all feet down and with one
  lifted (the traced contact mask), and the masked dynamics equal to that of a robot loaded
  with the three feet alone;
- the wrench against MuJoCo's constraint forces with the feet held by point (connect)
  constraints;
- the quaternion integration against mj_integratePos; the statics at the stance, in the
  model and on MuJoCo's plant; the support polygon of the feet in contact.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import mppi_jax as mj
from mppi_jax.contact import feet_polygon_distance
from mppi_jax.dynamics import manifold
from mppi_jax.robots import quadruped as qp
from mppi_jax.support import support_region_from_points


@pytest.fixture(scope="module")
def robot64():
    with jax.enable_x64(True):
        return qp.load_quadruped()


@pytest.fixture(scope="module")
def robot32():
    return qp.load_quadruped()


def _states(robot, n, seed=0, spread=0.3, speed=1.0):
    """Random states about the stance: joints inside their ranges, a random orientation."""
    rng = np.random.default_rng(seed)
    m = robot.mj_model
    q = robot.q0 + rng.uniform(-spread, spread, (n, robot.nq))
    act = list(robot.actuated_qpos)
    lo, hi = robot.dof_range[list(robot.actuated_dofs)].T
    q[:, act] = np.clip(q[:, act], lo + 0.05, hi - 0.05)
    quat = rng.normal(size=(n, 4))
    q[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    qd = rng.normal(0.0, speed, (n, m.nv))
    tau = rng.uniform(-1, 1, (n, robot.nu)) * robot.tau_limits[:, 1]
    return q, qd, tau


def _mujoco_terms(robot, q, qd):
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = q, qd
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    Jc, Jdot = [], []
    for s in robot.contact_sites:
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jp, jr, s)
        Jc.append(jp)
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacDot(m, d, jp, jr, d.site_xpos[s], int(m.site_bodyid[s]))
        Jdot.append(jp)
    return M, d.qfrc_bias.copy(), np.vstack(Jc), np.vstack(Jdot) @ qd


def _rel(a, b):
    return float(np.max(np.abs(np.asarray(a) - b)) / max(1.0, float(np.max(np.abs(b)))))


def test_model_facts(robot32):
    r = robot32
    m = r.mj_model
    assert (r.nq, r.nv, r.nu) == (19, 18, 12)
    assert np.isclose(mujoco.mj_getTotalmass(m), 13.4)
    assert r.rotations == ((3, 3),)  # the trunk's quaternion at qpos 3, its rotation at dof 3
    assert r.base_dofs == tuple(range(6))
    assert r.point_feet and r.contact_rows == ((0, 1, 2),) * 4
    assert r.contact_full_rank
    np.testing.assert_allclose(np.abs(r.tau_limits[:, 1]), [23.7, 23.7, 35.5] * 4)
    # Counter-clockwise from above: the rear right, front right, front left, rear left.
    assert [qp.LEGS[i] for i in r.feet_order] == ["RR", "FR", "FL", "RL"]
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    for s in r.contact_sites:  # the spheres (r 2 cm) touch the floor at the stance
        assert abs(d.site_xpos[s][2] - 0.02) < 1e-4
    assert qp.accepts(r) == []
    assert mj.robots.planar_leg.accepts(r)  # and the planar family says why not


def test_terms_match_mujoco(robot64):
    r = robot64
    q, qd, _ = _states(r, 6, seed=1)
    with jax.enable_x64(True):
        for i in range(len(q)):
            t = mj.rigid_body_terms(r, jnp.asarray(q[i]), jnp.asarray(qd[i]))
            M, h, Jc, jd = _mujoco_terms(r, q[i], qd[i])
            assert _rel(t.M, M) < 1e-12
            assert _rel(t.h, h) < 1e-12
            assert _rel(t.Jc, Jc) < 1e-12
            assert _rel(t.Jcdot_qd, jd) < 1e-10


def test_jcdot_methods_agree(robot64):
    with jax.enable_x64(True):
        jvp = robot64.with_options(jcdot="jvp")
        q, qd, _ = _states(robot64, 3, seed=2)
        for i in range(3):
            a = mj.rigid_body_terms(robot64, jnp.asarray(q[i]), jnp.asarray(qd[i])).Jcdot_qd
            b = mj.rigid_body_terms(jvp, jnp.asarray(q[i]), jnp.asarray(qd[i])).Jcdot_qd
            np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("mask", [None, (1, 1, 0, 1), (0, 1, 1, 1)])
def test_contact_condition(robot64, robot32, mask):
    """Jc qdd + Jcdot qd = 0 on the feet down; a lifted foot carries nothing."""
    for r, tol in ((robot64, 1e-10), (robot32, 2e-4)):
        q, qd, tau = _states(r, 5, seed=3)
        with jax.enable_x64(r is robot64):
            cm = None if mask is None else jnp.asarray(mask, r.dtype)
            for i in range(len(q)):
                x = [jnp.asarray(v, r.dtype) for v in (q[i], qd[i], tau[i])]
                out = mj.contact_dynamics(r, *x, contact_mask=cm)
                t = mj.rigid_body_terms(r, x[0], x[1])
                acc = np.asarray(t.Jc @ out.qdd + t.Jcdot_qd).reshape(4, 3)
                down = np.ones(4, bool) if mask is None else np.asarray(mask, bool)
                scale = max(1.0, float(np.max(np.abs(t.Jcdot_qd))))
                assert np.max(np.abs(acc[down])) < tol * scale * 10
                assert np.all(np.asarray(out.wrench).reshape(4, 3)[~down] == 0.0)
                assert bool(out.ok)


def test_mask_equals_the_robot_of_the_feet_down(robot64):
    """Lifting a foot by the mask is the dynamics of the robot with three contact sites."""
    with jax.enable_x64(True):
        feet = [robot64.mj_model.site(s).name for s in robot64.contact_sites]
        three = mj.load_robot(
            robot64.mj_model, contact_sites=feet[:2] + feet[3:], support_sites=None
        )
        q, qd, tau = _states(robot64, 4, seed=5)
        mask = jnp.asarray([1.0, 1.0, 0.0, 1.0])
        for i in range(len(q)):
            x = [jnp.asarray(v) for v in (q[i], qd[i], tau[i])]
            a = mj.contact_dynamics(robot64, *x, contact_mask=mask)
            b = mj.contact_dynamics(three, *x)
            np.testing.assert_allclose(a.qdd, b.qdd, rtol=1e-9, atol=1e-9)
            w = np.asarray(a.wrench).reshape(4, 3)
            np.testing.assert_allclose(np.delete(w, 2, axis=0).ravel(), b.wrench, atol=1e-8)


def test_mask_changes_compile_nothing(robot32):
    from mppi_jax.dynamics.constrained import _contact_dynamics

    q, qd, tau = (jnp.asarray(v[0], jnp.float32) for v in _states(robot32, 1, seed=6))
    mj.contact_dynamics(robot32, q, qd, tau, contact_mask=jnp.ones(4))
    n = _contact_dynamics._cache_size()
    for mask in ((1, 0, 1, 1), (1, 1, 1, 0), (0, 1, 1, 1)):
        mj.contact_dynamics(robot32, q, qd, tau, contact_mask=jnp.asarray(mask, jnp.float32))
    assert _contact_dynamics._cache_size() == n
    with pytest.raises(ValueError, match="contact_mask"):
        mj.contact_dynamics(robot32, q, qd, tau, contact_mask=jnp.ones(3))
    with pytest.raises(ValueError, match="0 \\(lifted\\) or 1"):
        mj.contact_dynamics(robot32, q, qd, tau, contact_mask=jnp.full(4, 0.5))


def _connect_model(robot, solimp, mask=(1, 1, 1, 1)):
    """The quadruped with each foot of ``mask``'s centre held by a point (connect)
    constraint to a mocap anchor; contacts and joint limits off."""
    spec = mujoco.MjSpec.from_file(str(mj.model_path("quadruped")))
    for i, sid in enumerate(robot.contact_sites):
        if not mask[i]:
            continue
        spec.worldbody.add_body(name=f"anchor{i}", mocap=True).add_site(name=f"anchor{i}")
        eq = spec.add_equality(
            type=mujoco.mjtEq.mjEQ_CONNECT,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            name1=robot.mj_model.site(sid).name,
            name2=f"anchor{i}",
        )
        eq.solimp = [solimp, solimp, 0.001, 0.5, 2]
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
    return spec.compile()


def _anchored_at_stance(robot, mask):
    """:func:`_connect_model` at the stance, each anchor where its foot stands; with the
    ``MjData`` and the indices of the feet held."""
    m = _connect_model(robot, 0.9999, mask)
    d = mujoco.MjData(m)
    d.qpos[:] = robot.q0
    mujoco.mj_kinematics(m, d)
    on = [i for i in range(4) if mask[i]]
    for k, i in enumerate(on):
        d.mocap_pos[k] = d.site_xpos[robot.contact_sites[i]]
    return m, d, on


def test_matches_mujoco_connect(robot64):
    """Agreement with MuJoCo's constrained dynamics, each foot's centre held by a connect.

    On the constraint manifold (anchors at the feet, Jc qd = 0) MuJoCo's only difference
    from the rigid Eq 3 is its soft-constraint regularisation, of order 1 - solimp[0]: as
    for the legs' weld (tests/test_dynamics.py) the error is small at 0.9999 and shrinks
    about tenfold with 1 - d.
    """
    r = robot64
    q, qd, tau = _states(r, 6, seed=7)
    errs = {}
    with jax.enable_x64(True):
        for solimp in (0.9999, 0.999):
            m = _connect_model(r, solimp)
            d = mujoco.MjData(m)
            e_acc, e_frc = [], []
            for i in range(len(q)):
                Jc = _mujoco_terms(r, q[i], qd[i])[2]
                v = qd[i] - np.linalg.pinv(Jc) @ (Jc @ qd[i])
                out = mj.contact_dynamics(r, jnp.asarray(q[i]), jnp.asarray(v), jnp.asarray(tau[i]))
                d.qpos[:], d.qvel[:], d.ctrl[:] = q[i], v, tau[i] * r.ctrl_per_torque
                mujoco.mj_kinematics(m, d)
                for k, sid in enumerate(r.contact_sites):
                    d.mocap_pos[k] = d.site_xpos[sid]
                mujoco.mj_forward(m, d)
                e_acc.append(_rel(out.qdd, d.qacc))
                e_frc.append(_rel(Jc.T @ np.asarray(out.wrench), d.qfrc_constraint))
            errs[solimp] = (max(e_acc), max(e_frc))
    acc4, frc4 = errs[0.9999]
    acc3, frc3 = errs[0.999]
    assert frc4 < 2e-3 and acc4 < 1e-2, errs
    assert 5 < frc3 / frc4 < 20 and 5 < acc3 / acc4 < 20, errs


def test_integrate_matches_mujoco(robot64):
    q, qd, _ = _states(robot64, 5, seed=8, speed=3.0)
    with jax.enable_x64(True):
        for i in range(len(q)):
            for dt in (0.005, 0.1):
                want = q[i].copy()
                mujoco.mj_integratePos(robot64.mj_model, want, qd[i], dt)
                got = manifold.integrate(robot64, jnp.asarray(q[i]), jnp.asarray(qd[i]), dt)
                np.testing.assert_allclose(got, want, atol=1e-12)


def test_quaternion_maps():
    with jax.enable_x64(True):
        rng = np.random.default_rng(9)
        for r in [*rng.normal(0, 1, (5, 3)), np.zeros(3), np.full(3, 1e-6)]:
            r = jnp.asarray(r)
            back = manifold.quat_log(manifold.quat_exp(r))
            np.testing.assert_allclose(back, r, atol=1e-12)
            R = np.zeros(9)
            mujoco.mju_quat2Mat(R, np.asarray(manifold.quat_exp(r)))
            np.testing.assert_allclose(
                manifold.quat_to_mat(manifold.quat_exp(r)), R.reshape(3, 3), atol=1e-12
            )
        # The SO(3) error: 0.3 rad of yaw is 0.3 rad about z, whatever the quaternion's sign.
        g = jnp.asarray(qp.goal_quat(0, 0, 0.3))
        np.testing.assert_allclose(
            qp.orientation_error(g, jnp.asarray([1.0, 0, 0, 0])), [0, 0, 0.3], atol=1e-12
        )
        np.testing.assert_allclose(
            qp.orientation_error(-g, jnp.asarray([1.0, 0, 0, 0])), [0, 0, 0.3], atol=1e-12
        )
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, qp.goal_quat(0.1, -0.2, 0.3))
        cr, sr, cp, sp, cy, sy = (
            np.cos(0.1),
            np.sin(0.1),
            np.cos(-0.2),
            np.sin(-0.2),
            np.cos(0.3),
            np.sin(0.3),
        )
        Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        np.testing.assert_allclose(R.reshape(3, 3), Rz @ Ry @ Rx, atol=1e-12)


def test_statics(robot64):
    r = robot64
    weight = mujoco.mj_getTotalmass(r.mj_model) * 9.81
    with jax.enable_x64(True):
        q = jnp.asarray(r.q0)
        tau, lam = mj.static_torques(r, q)
        out = mj.contact_dynamics(r, q, jnp.zeros(r.nv), tau)
        cq = mj.contact_quantities(r, out.wrench, mj.contact_frame(r, q))
    assert np.max(np.abs(out.qdd)) < 1e-9
    np.testing.assert_allclose(cq.normal_force, weight, rtol=1e-9)
    assert bool(cq.inside) and float(cq.support_distance) < -0.05
    assert np.all(np.asarray(lam).reshape(4, 3)[:, 2] > 0)
    assert np.all(np.abs(tau) <= r.tau_limits[:, 1])
    d = mujoco.MjData(r.mj_model)
    d.qpos[:] = r.q0
    mujoco.mj_forward(r.mj_model, d)
    com = d.subtree_com[1]
    np.testing.assert_allclose(cq.zmp[:2], com[:2], atol=1e-9)  # the CoP under the CoM


def test_statics_hold_in_mujoco(robot64):
    """The holding torques keep MuJoCo's plant standing: the trunk moves < 3 mm in 1 s."""
    r = robot64
    with jax.enable_x64(True):
        tau, _ = mj.static_torques(r, jnp.asarray(r.q0))
    m = r.mj_model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    plant = mj.make_plant_params(r)
    for _ in range(1000):
        d.ctrl[:] = mj.plant.to_ctrl(r, mj.eq4(r, np.asarray(tau), r.q0, d.qpos, d.qvel, plant))
        mujoco.mj_step(m, d)
    assert np.linalg.norm(d.qpos[:3] - r.q0[:3]) < 3e-3
    assert d.ncon == 4


def test_feet_polygon_distance(robot32):
    """Against the polygon of support_region_from_points, all four feet and each three."""
    rng = np.random.default_rng(10)
    order = robot32.feet_order
    base = np.array([[0.19, 0.13], [-0.19, 0.13], [-0.19, -0.13], [0.19, -0.13]])
    for trial in range(4):
        feet = base + rng.normal(0, 0.02, base.shape)
        for lifted in (None, 0, 1, 2, 3):
            mask = np.ones(4)
            if lifted is not None:
                mask[lifted] = 0
            region = support_region_from_points(feet[mask > 0])
            for p in rng.uniform(-0.3, 0.3, (20, 2)):
                want = np.max(region.normals @ p - region.offsets)
                got = feet_polygon_distance(
                    robot32,
                    jnp.asarray(feet, jnp.float32),
                    jnp.asarray(p, jnp.float32),
                    jnp.asarray(mask),
                )
                assert abs(float(got) - want) < 1e-5, (trial, lifted, p)
    assert order == (2, 3, 0, 1)
    two = jnp.asarray([1.0, 0.0, 1.0, 0.0])  # a diagonal: the distance from its line
    got = feet_polygon_distance(robot32, jnp.asarray(base), jnp.asarray([0.0, 0.05]), two)
    assert abs(float(got) - 0.05 * np.cos(np.arctan2(0.26, 0.38))) < 1e-6


def test_point_feet_load_errors(tmp_path):
    m = mujoco.MjModel.from_xml_path(str(mj.model_path("quadruped")))
    with pytest.raises(ValueError, match="forces only"):
        mj.load_robot(
            m,
            contact_sites=("foot_FL", "foot_RL", "foot_RR"),
            support_sites=None,
            contact_rows=[("fx", "fz", "my")] * 3,
        )
    with pytest.raises(ValueError, match="at least three"):
        mj.load_robot(m, contact_sites=("foot_FL", "foot_RL"), support_sites=None)
    xml = mj.model_path("quadruped").read_text().replace('name="foot_RR"', 'name="toe_RR"')
    p = tmp_path / "q.xml"
    p.write_text(xml)
    with pytest.raises(ValueError, match="foot_RR"):
        qp.load_quadruped(str(p))


@pytest.fixture(scope="module")
def pose_controller(robot32):
    task = qp.pose_task(robot32)
    return qp.make_controller(robot32, task, num_samples=32)


def test_controller_ticks_and_contact_changes_compile_nothing(robot32, pose_controller):
    """20 ticks on the model's own prediction, then a foot lifted by the parameters: finite
    commands, the trunk held, one compiled program."""
    ctrl = pose_controller
    params = ctrl.make_params()
    state = ctrl.init(params, robot32.q0, jax.random.key(0))
    q, qd = np.asarray(robot32.q0, np.float32), np.zeros(robot32.nv, np.float32)
    sizes = []
    for k in range(20):
        if k == 10:
            params = ctrl.make_params(contact=(1, 1, 0, 1), swing=np.zeros((4, 3)))
        out, state = ctrl.step(params, state, q, qd)
        q, qd = np.asarray(out.q_des), np.asarray(out.qd_des)
        sizes.append(ctrl.step._cache_size())
        assert bool(out.ok)
        for name, value in out._asdict().items():
            assert np.all(np.isfinite(np.asarray(value))), name
    assert sizes[-1] == sizes[0]
    assert np.all(np.abs(np.asarray(out.tau_star)) <= robot32.tau_limits[:, 1] + 1e-4)
    assert abs(float(np.linalg.norm(q[3:7])) - 1.0) < 1e-5  # the quaternion stays unit
    with pytest.raises(ValueError, match="at least three"):
        ctrl.make_params(contact=(1, 0, 0, 1))


def test_shift_for_puts_the_com_inside_the_three_feet(robot64):
    """The weight shift before a lift: the CoM ends the margin inside the other three feet,
    the feet where they stood."""
    from mppi_jax.robots.quadruped.lift import _closest_in_triangle

    m = robot64.mj_model
    d = mujoco.MjData(m)

    def com_and_feet(q):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        return d.subtree_com[1][:2].copy(), np.array(
            [d.site_xpos[s] for s in robot64.contact_sites]
        )

    com0, feet0 = com_and_feet(robot64.q0)
    for foot in range(4):
        shift, q = qp.shift_for(robot64, foot, margin=0.03)
        com, feet = com_and_feet(q)
        np.testing.assert_allclose(feet, feet0, atol=1e-6)
        np.testing.assert_allclose(q[0:2] - robot64.q0[0:2], shift, atol=1e-12)
        tri = np.delete(feet0[:, :2], foot, axis=0)
        assert np.linalg.norm(_closest_in_triangle(com, tri, 0.03) - com) < 1e-4
        assert np.linalg.norm(_closest_in_triangle(com0, tri, 0.03) - com0) > 0.01


@pytest.mark.parametrize("mask", [(1, 1, 1, 1), (1, 1, 0, 1)])
def test_zmp_scatter_matches_mujoco_connect(robot64, mask):
    """The ZMP's scatter from one step's torque noise (what the lift's and the governor's
    margins rest on) against MuJoCo's constrained dynamics, the feet of ``mask`` held by
    connects: each joint's torque accelerates the CoM as MuJoCo's solver says (to its soft
    constraints' 1e-2); the scatter is linear in the noise; the noise margin is
    sqrt(2 ln(N T)) scatters in the worse direction."""
    from mppi_jax.robots.quadruped.margins import noise_margin, step_sigma, zmp_scatter

    r = robot64
    m, d, on = _anchored_at_stance(r, mask)
    sigma = np.linspace(0.5, 1.5, r.nu)  # [N m], each joint its own

    def com_acc(tau):
        d.qvel[:] = 0.0
        d.ctrl[:] = tau * r.ctrl_per_torque
        mujoco.mj_forward(m, d)
        jcom = np.zeros((3, m.nv))
        mujoco.mj_jacSubtreeCom(m, d, jcom, 1)
        return jcom @ d.qacc

    base = com_acc(np.zeros(r.nu))
    acc = np.stack([(com_acc(sigma[j] * np.eye(r.nu)[j]) - base) for j in range(r.nu)])
    z = d.subtree_com[1][2] - np.mean([d.site_xpos[r.contact_sites[i]][2] for i in on])
    want = z / 9.81 * np.sqrt(np.sum(acc[:, :2] ** 2, axis=0))
    with jax.enable_x64(True):
        on_mask = np.asarray(mask, float)
        got = zmp_scatter(r, r.q0, sigma, on_mask)
        np.testing.assert_allclose(got, want, rtol=1e-2)
        np.testing.assert_allclose(zmp_scatter(r, r.q0, 2 * sigma, on_mask), 2 * got)
        cfg = qp.default_config(r)
        rel = np.full(r.nu, 0.05)
        reach = noise_margin(r, rel, cfg, contact_mask=on_mask)
        spread = zmp_scatter(r, r.q0, step_sigma(r, rel, cfg), on_mask).max()
        assert reach == pytest.approx(np.sqrt(2 * np.log(128 * 10)) * spread, rel=1e-12)
    assert 0.005 < got.max() < 0.05  # [m]: a centimetre, not rounding nor metres


@pytest.mark.parametrize("mask", [(1, 1, 1, 1), (1, 1, 0, 1)])
def test_load_scatter_matches_mujoco_connect(robot64, mask):
    """Each foot's load scatter from one step's torque noise against MuJoCo's constrained
    dynamics, the feet of ``mask`` held by connects: each joint's torque changes each
    connect's vertical force as MuJoCo's solver says (to its soft constraints' 1e-2), from
    the holding torque's loads (Eq 3's magnitudes, to 1e-2 of the weight); linear in the
    noise."""
    from mppi_jax.robots.quadruped.margins import load_scatter

    r = robot64
    m, d, on = _anchored_at_stance(r, mask)
    with jax.enable_x64(True):
        mask_j = jnp.asarray(mask, float)
        tau0, lam = mj.static_torques(r, jnp.asarray(r.q0), None, mask_j)
    tau0 = np.asarray(tau0)
    weight = mujoco.mj_getTotalmass(r.mj_model) * 9.81

    def loads(tau):
        d.qvel[:] = 0.0
        d.ctrl[:] = tau * r.ctrl_per_torque
        mujoco.mj_forward(m, d)
        f = np.zeros(4)
        for k, i in enumerate(on):  # the vertical row of each connect (world axes)
            rows = np.flatnonzero(d.efc_id == k)
            f[i] = d.efc_force[rows[2]]
        return f

    base = loads(tau0)
    # One sign for all (MuJoCo's connect force acts on the anchor's side); on three feet at
    # the stance the CoM sits on the triangle's edge and one foot pulls.
    want_rest = np.asarray(lam).reshape(4, 3)[:, 2] * np.asarray(mask)
    sign = np.sign(base[on[1]] * want_rest[on[1]])
    np.testing.assert_allclose(sign * base, want_rest, atol=1e-2 * weight)
    sigma = np.linspace(0.5, 1.5, r.nu)  # [N m], each joint its own
    dfz = np.stack([loads(tau0 + sigma[j] * np.eye(r.nu)[j]) - base for j in range(r.nu)])
    want = np.sqrt(np.sum(dfz**2, axis=0))
    got = load_scatter(r, r.q0, sigma, np.asarray(mask))
    np.testing.assert_allclose(got, want, rtol=1e-2, atol=1e-9)
    np.testing.assert_allclose(load_scatter(r, r.q0, 2 * sigma, np.asarray(mask)), 2 * got)
    assert 1.0 < got.max() < 30.0  # [N]: of the loads' order (30 N a foot), not rounding


@pytest.mark.parametrize("mask", [(1, 1, 1, 1), (1, 1, 0, 1)])
def test_load_shared_by_least_squares(robot64, mask):
    """The pose task's split of the contact wrench: the same total force and moment, no
    load on a lifted foot or on one fully unloaded, half the share on one half unloaded, the
    least-squares split of the totals (any internal force added makes it larger); and the
    internal torque that gives it leaves the motion as it was (MuJoCo C's Jacobians)."""
    robot = robot64
    task = qp.pose_task(robot, share_load=True)
    assert qp.pose_task(robot).allocate is None  # off by default
    q, qd, tau = _states(robot, 3, seed=7, spread=0.1)
    rng = np.random.default_rng(2)
    m = robot.mj_model
    with jax.enable_x64(True):
        for i in range(len(q)):
            qi, qdi = jnp.asarray(q[i]), jnp.asarray(qd[i])
            frames = mj.dynamics.contact_frame(robot, qi)
            pos = np.array([np.asarray(p) for p, _ in frames])
            on = np.asarray(mask, float)
            wrench = rng.normal(size=12) * 20.0 * np.repeat(on, 3)
            for unload in (np.zeros(4), np.eye(4)[0], 0.5 * np.eye(4)[1]):
                params = task.make_params(contact=mask, unload=unload)
                got = np.asarray(task.allocate(params, None, jnp.asarray(wrench), frames))
                w = on * (1.0 - unload)
                if np.sum(w > 0) < 3:  # two feet cannot carry every total: left as sampled
                    np.testing.assert_array_equal(got, wrench)
                    continue
                f, g = wrench.reshape(4, 3), got.reshape(4, 3)
                np.testing.assert_allclose(g.sum(0), f.sum(0), atol=1e-8)
                np.testing.assert_allclose(
                    np.cross(pos, g).sum(0), np.cross(pos, f).sum(0), atol=1e-8
                )
                assert np.all(np.abs(g[w == 0]) < 1e-12)
                # The least-squares split: minimal sum |f_i|^2 / w_i among those with the
                # same totals (an internal force keeps the totals).
                A = np.vstack([np.hstack([np.eye(3)] * 4), np.hstack([_cross(p) for p in pos])])
                A = A * np.repeat(w > 0, 3)[None, :]
                null = np.linalg.svd(A)[2][np.linalg.matrix_rank(A) :].T
                free = np.repeat(w > 0, 3)
                scale = np.repeat(w, 3)[free]
                best = np.sum(got[free] ** 2 / scale)
                for _ in range(5):
                    extra = null @ rng.normal(size=null.shape[1])
                    extra[~free] = 0.0  # still internal: those columns of A are 0
                    assert np.sum((got + extra)[free] ** 2 / scale) >= best - 1e-9
                # Reached by torques alone, with the same acceleration.
                d_tau, d_lam = mj.dynamics.internal_torque(
                    robot, qi, qdi, jnp.asarray(got - wrench), jnp.asarray(on)
                )
                t0 = jnp.asarray(tau[i])
                a = mj.contact_dynamics(robot, qi, qdi, t0, contact_mask=jnp.asarray(on))
                b = mj.contact_dynamics(robot, qi, qdi, t0 + d_tau, contact_mask=jnp.asarray(on))
                np.testing.assert_allclose(np.asarray(b.qdd), np.asarray(a.qdd), atol=1e-8)
                moved = np.asarray(a.wrench) + np.asarray(d_lam)
                np.testing.assert_allclose(np.asarray(b.wrench), moved, atol=1e-8)
                assert m.nv == 18


def _cross(r):
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


@pytest.mark.slow
def test_pose_goal_on_the_mujoco_plant(robot32, shipped):
    """The trunk 3 cm forward on MuJoCo's C plant: within 1 cm and 0.02 rad by 3 s and from
    then on, no foot sliding 2 mm, every foot loaded (the family's defaults, seed 0)."""
    ctrl = shipped
    params = ctrl.make_params(goal=robot32.q0[:3] + [0.03, 0.0, 0.0])
    log = qp.run_quadruped(ctrl, params, duration=3.5)
    m = qp.pose_metrics(log, settle=3.0)
    assert m["success"], m


@pytest.mark.slow
def test_a_foot_lifted_and_put_back_on_the_mujoco_plant(robot32, shipped):
    """The rear right foot unloaded, lifted 3 cm and held on three feet, then put back, on
    MuJoCo's C plant (the family's defaults, seed 0, a 1 s hold): the foot within 1 cm of
    its height over the hold, the three feet down loaded all along, no slip of 2 mm, the
    foot down again and loaded at the end."""
    ctrl = shipped
    params = ctrl.make_params()
    foot = qp.LEGS.index("RR")
    schedule, phases = qp.lift_schedule(robot32, params, foot, t_hold=1.0, config=ctrl.config)
    log = qp.run_quadruped(ctrl, params, duration=4.0, schedule=schedule)
    start = {p.name: p.start for p in phases}
    hold = (log.t >= start["lift"] + 0.5) & (log.t < start["lower"])
    up = log.foot[hold, foot, 2] - log.foot[0, foot, 2]
    assert np.all(np.abs(up - 0.03) < 0.01), (up.min(), up.max())
    others = [i for i in range(4) if i != foot]
    assert log.fz[:, others].min() > 0.0
    assert log.slip.max() < 0.002 and log.other_contacts.max() == 0 and log.ok.all()
    assert "down" in start and log.fz[-1, foot] > qp.episode.DOWN_FZ


@pytest.mark.slow
def test_a_goal_out_of_reach_forward_on_the_mujoco_plant(robot32, shipped):
    """The trunk sent 30 cm forward, far out of reach, on MuJoCo's C plant: the governor
    stops the reference where the feet can hold the trunk with the samples' noise to spare,
    and the trunk reaches it and holds it there on four loaded feet (seed 0), as a
    reachable goal's (no tipping over at the edge)."""
    params = shipped.make_params(goal=robot32.q0[:3] + [0.3, 0.0, 0.0])
    log = qp.run_quadruped(shipped, params, duration=3.5)
    m = qp.pose_metrics(log, settle=3.0, track="reference")
    assert m["success"], m
    moved = float(log.reference[-1][0] - robot32.q0[0])
    assert 0.05 < moved < 0.25, moved  # toward the goal, stopped short of it
    assert log.fz.min() > 5.0  # [N] every foot all along (it tipped over at 3 cm margin)


@pytest.mark.slow
def test_a_push_and_a_payload_on_the_mujoco_plant(robot32, shipped):
    """The catalogue's disturbances reach the plant and the controller holds them (seed 0):
    a 20 ms push sideways of 15 % of the ankle bound sets the trunk moving at about the
    impulse over the mass and the trunk comes back on four loaded feet; with a 1 kg payload
    the model does not know the trunk still reaches 3 cm forward within 1 cm."""
    from mppi_jax.robots.quadruped import stress as qs
    from mppi_jax.robots.quadruped.margins import ankle_bound

    j = 0.15 * ankle_bound(robot32, robot32.q0, (0.0, 1.0))
    ok, why, m = qs.push_trial(shipped, (0.0, 1.0), j, 0)
    assert ok, (why, m)
    log = qp.run_quadruped(
        shipped,
        shipped.make_params(),
        duration=1.1,
        pushes=(mj.sim.disturb.Push(1.0, (0.0, j, 0.0)),),
    )
    mass = float(robot32.mj_model.body_mass.sum())
    peak = float(log.qd[190:, 1].max())
    assert 0.7 * j / mass < peak < 1.5 * j / mass, (peak, j / mass)
    assert float(np.abs(log.qd[:199, 1]).max()) < 0.02  # still before the push
    row = qs.run_disturbed(shipped, "model", "payload 1 kg", 0)
    assert row["success"], row


@pytest.mark.slow
def test_mjx_plant_matches_the_c_plant(robot32, pose_controller):
    """A batch of two pose goals on the MJX plant: each episode the C plant's to 1e-4 (the
    state), 0.05 N (each foot's load) and 0.1 mm (slip); a second batch compiles nothing."""
    from mppi_jax.sim import mjx_plant

    ctrl = pose_controller
    goals = [dict(goal=robot32.q0[:3] + [0.03, 0.0, 0.0]), dict(rpy=(0.0, 0.0, 0.15))]
    params = [ctrl.make_params(**g) for g in goals]
    keys = jax.random.split(jax.random.key(0), 2)
    batch = mjx_plant.stack_params(params)
    logs = qp.run_quadruped_mjx_batch(ctrl, batch, keys, duration=0.25)
    n = mjx_plant.compile_count()
    assert len(logs) == 2
    for p, k, lm in zip(params, keys, logs):
        lc = qp.run_quadruped(ctrl, p, duration=0.25, key=k)
        np.testing.assert_allclose(lm.q, lc.q, atol=1e-4)
        np.testing.assert_allclose(lm.fz, lc.fz, atol=0.05)
        np.testing.assert_allclose(lm.slip, lc.slip, atol=1e-4)
        np.testing.assert_allclose(lm.goal, lc.goal)
        assert np.all(lm.fz > 1.0) and lm.ok.all() and lm.other_contacts.max() == 0
    assert np.abs(logs[0].q[-1, 0] - logs[1].q[-1, 0]) > 1e-3  # the goals differ
    qp.run_quadruped_mjx_batch(ctrl, batch, keys, duration=0.25)
    assert mjx_plant.compile_count() == n


@pytest.fixture(scope="module")
def governor(robot32):
    from mppi_jax.robots.quadruped.governor import make_governor

    init, update = make_governor(robot32, qp.WEIGHTS["position"], qp.WEIGHTS["orientation"])
    return init, jax.jit(update)


def _govern(robot, governor, goal, rpy, ticks, contact=(1, 1, 1, 1), params=None):
    init, update = governor
    dt = robot.dtype
    q = jnp.asarray(robot.q0, dt)
    if params is None:
        params = qp.pose_task(robot).make_params(goal=goal, rpy=rpy, contact=contact)
    state = init(q)
    for _ in range(ticks):
        args = (params.contact, params.limit_margin, params.com_margin)
        load = params.fz_min / (robot.mj_model.body_mass.sum() * 9.81)
        pose, state = update(state, params.goal_pos, params.goal_quat, q, *args, load, jnp.inf)
    return np.asarray(pose, float), state, params


@pytest.fixture(scope="module")
def shipped(robot32):
    """The family's controller as shipped (N = 128, T = 10); compiled once, where used."""
    return qp.make_controller(robot32, qp.pose_task(robot32))


def test_controller_keeps_its_noise_from_the_edge(robot32, shipped):
    """The family's controller: the governor's ``com_margin`` is the task's plus the reach of
    the parameters' own noise (twice the noise, twice the reach); one given stays."""
    from mppi_jax.robots.quadruped.margins import noise_margin

    base = float(shipped.task.make_params().com_margin)
    p = shipped.make_params()
    reach = noise_margin(robot32, p.sigma, shipped.config)
    assert 0.03 < reach < 0.08  # [m]
    assert float(p.task.com_margin) == pytest.approx(base + reach, rel=1e-6)
    p2 = shipped.make_params(sigma=2.0 * np.asarray(p.sigma))
    assert float(p2.task.com_margin) == pytest.approx(base + 2.0 * reach, rel=1e-5)
    assert float(shipped.make_params(com_margin=0.05).task.com_margin) == pytest.approx(0.05)
    assert float(shipped.make_params(zmp_margin=0.03).task.com_margin) == pytest.approx(
        base + 0.01 + reach, rel=1e-6
    )


@pytest.mark.parametrize("name", [n for n in qp.POSES if n != "stand"])
def test_governor_passes_a_reachable_goal(robot32, governor, shipped, name):
    """A goal the feet can hold is the reference at the first tick, exactly (with the
    family's controller's margin)."""
    dx, dy, dz, r, p, y = qp.POSES[name]
    params = shipped.make_params(goal=robot32.q0[:3] + [dx, dy, dz], rpy=(r, p, y)).task
    pose, _, params = _govern(robot32, governor, None, None, 1, params=params)
    np.testing.assert_allclose(pose[:3], np.asarray(params.goal_pos), atol=1e-6)
    assert abs(abs(float(np.dot(pose[3:], np.asarray(params.goal_quat)))) - 1.0) < 1e-6


@pytest.mark.parametrize("delta", [(0.3, 0, 0), (0, 0.3, 0), (0, 0, 0.15)])
def test_governor_stops_an_unreachable_goal_at_the_holdable_edge(robot32, governor, delta):
    """A goal out of reach: the reference moves toward it and stops where the feet can still
    hold the trunk: the legs reach their feet inside their ranges, the static loads leave
    every foot fz_min and com_margin to spare; 1 cm further toward the goal they do not."""
    from mppi_jax.robots.quadruped.governor import IK_TOL

    goal = robot32.q0[:3] + np.asarray(delta)
    pose, state, params = _govern(robot32, governor, goal, None, 40)
    gap = goal - pose[:3]
    assert 0.01 < np.linalg.norm(gap) < np.linalg.norm(delta) - 0.02  # moved, stopped short
    q = np.asarray(robot32.q0, float).copy()
    q[:7] = pose
    q[np.asarray(robot32.actuated_qpos)] = np.asarray(state.angles)
    feet0 = np.asarray([p for p, _ in mj.contact_frame(robot32, jnp.asarray(robot32.q0))])
    feet = np.asarray([p for p, _ in mj.contact_frame(robot32, jnp.asarray(q, robot32.dtype))])
    assert np.max(np.linalg.norm(feet - feet0, axis=1)) < IK_TOL
    lo, hi = robot32.dof_range[list(robot32.actuated_dofs)].T
    th = np.asarray(state.angles)
    assert np.all(th >= lo + 0.05 - 1e-6) and np.all(th <= hi - 0.05 + 1e-6)
    # 1 cm further on, nothing holds it: the reference does not move there.
    init, update = governor
    further = pose.copy()
    further[:3] += 0.01 * gap / np.linalg.norm(gap)
    st = state._replace(pose=jnp.asarray(further, robot32.dtype))
    load = params.fz_min / (robot32.mj_model.body_mass.sum() * 9.81)
    args = (params.contact, params.limit_margin, params.com_margin, load, jnp.inf)
    back, _ = update(st, params.goal_pos, params.goal_quat, jnp.asarray(robot32.q0), *args)
    np.testing.assert_allclose(np.asarray(back), further, atol=1e-6)  # stays: none holdable


def test_governor_skips_its_search_once_stalled(robot32, governor):
    """Once a search has moved nothing the governor remembers the question and skips the
    search while it is the same; a new goal or margin asks again."""
    init, update = governor
    goal = robot32.q0[:3] + np.array([0.3, 0.0, 0.0])
    pose, state, params = _govern(robot32, governor, goal, None, 40)
    assert bool(state.stalled)  # stopped short, the question remembered
    q = jnp.asarray(robot32.q0, robot32.dtype)
    load = params.fz_min / (robot32.mj_model.body_mass.sum() * 9.81)

    def tick(st, goal_pos, com_margin):
        args = (params.contact, params.limit_margin, com_margin, load, jnp.inf)
        return update(st, jnp.asarray(goal_pos, robot32.dtype), params.goal_quat, q, *args)

    again, st = tick(state, params.goal_pos, params.com_margin)
    np.testing.assert_array_equal(np.asarray(again), pose)
    assert bool(st.stalled)
    np.testing.assert_array_equal(np.asarray(st.asked), np.asarray(state.asked))
    # A smaller margin: the search runs and the reference moves on toward the goal.
    on, st = tick(state, params.goal_pos, 0.5 * params.com_margin)
    assert float(on[0]) > float(pose[0]) + 1e-3
    # A goal within reach: accepted at once, and nothing is remembered.
    near = robot32.q0[:3] + np.array([0.02, 0.0, 0.0])
    back, st = tick(state, near, params.com_margin)
    np.testing.assert_allclose(np.asarray(back[:3]), near, atol=1e-6)
    assert not bool(st.stalled)
