"""Flat feet in 3D, stacked with point feet: six contact rows beside three, against MuJoCo C.

The shipped quadruped with its front left foot given a sole (four corner sites on its shank,
on the ground at the stance) and six rows (a weld: force and moment), the other three
point feet (three rows each): 15 contact rows. Checked, float64:

- the contact condition Jc qdd + Jcdot qd = 0 to rounding at random states, all feet down
  and with a foot lifted (the traced mask);
- the wrench and the acceleration against MuJoCo's constrained dynamics, the flat foot held
  by a weld and the point feet by connects;
- the ground points (the sole's corners where the frames put them) against MuJoCo's own
  site positions; the support polygon's signed distance against the half-planes of
  the convex hull of the points in contact; the centre of pressure of a flat foot's
  wrench.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import mppi_jax as mj
from mppi_jax import contact as contact_lib
from mppi_jax.support import support_region_from_points

FEET = ("foot_FL", "foot_RL", "foot_RR", "foot_FR")
CORNERS = tuple(f"sole_FL_{i}" for i in range(4))


def _spec_with_sole(weld: bool = False, solimp: float = 0.9999):
    """The quadruped's spec with four sole corners on the front left shank, on the ground at
    the stance (3 cm fore and aft, 2 cm to each side of the foot's centre); with ``weld``,
    the flat foot welded and the point feet connected to mocap anchors (contacts and joint
    limits off)."""
    spec = mujoco.MjSpec.from_file(str(mj.model_path("quadruped")))
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "foot_FL")
    bid = int(m.site_bodyid[sid])
    Rb, pb = d.xmat[bid].reshape(3, 3), d.xpos[bid]
    ground = d.site_xpos[sid] - np.array([0.0, 0.0, 0.02])  # the sphere's lowest point
    body = spec.body(m.body(bid).name)
    for name, (dx, dy) in zip(
        CORNERS, ((0.03, 0.02), (-0.03, 0.02), (-0.03, -0.02), (0.03, -0.02))
    ):
        world = ground + np.array([dx, dy, 0.0])
        body.add_site(name=name, pos=Rb.T @ (world - pb), size=[0.005, 0, 0])
    if weld:
        for i, foot in enumerate(FEET):
            spec.worldbody.add_body(name=f"anchor{i}", mocap=True).add_site(name=f"anchor{i}")
            eq = spec.add_equality(
                type=mujoco.mjtEq.mjEQ_WELD if i == 0 else mujoco.mjtEq.mjEQ_CONNECT,
                objtype=mujoco.mjtObj.mjOBJ_SITE,
                name1=foot,
                name2=f"anchor{i}",
            )
            eq.solimp = [solimp, solimp, 0.001, 0.5, 2]
        spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
        spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
    return spec


def _load(m):
    return mj.load_robot(m, contact_sites=FEET, support_sites=None, sole_corners={FEET[0]: CORNERS})


@pytest.fixture(scope="module")
def flat64():
    with jax.enable_x64(True):
        return _load(_spec_with_sole().compile())


def _states(robot, n, seed=0, spread=0.2):
    rng = np.random.default_rng(seed)
    q = robot.q0 + rng.uniform(-spread, spread, (n, robot.nq))
    quat = rng.normal(size=(n, 4))
    q[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    qd = rng.normal(0.0, 1.0, (n, robot.nv))
    tau = rng.uniform(-1, 1, (n, robot.nu)) * robot.tau_limits[:, 1]
    return q, qd, tau


def test_loaded_rows_and_errors(flat64):
    """Six rows on the flat foot, three on each point foot; its corners in its frame."""
    r = flat64
    assert r.contact_rows == ((0, 1, 2, 3, 4, 5),) + ((0, 1, 2),) * 3 and r.nc == 15
    assert r.point_feet and len(r.sole_corners[0]) == 4 and r.sole_corners[1:] == ((),) * 3
    m = _spec_with_sole().compile()
    with pytest.raises(ValueError, match="three or more"):
        mj.load_robot(
            m, contact_sites=FEET, support_sites=None, sole_corners={FEET[0]: CORNERS[:2]}
        )
    with pytest.raises(ValueError, match="not among contact_sites"):
        mj.load_robot(m, contact_sites=FEET, support_sites=None, sole_corners={"toe": CORNERS})
    with pytest.raises(ValueError, match="same body|own body"):
        bad = {FEET[1]: CORNERS}  # the front left shank's corners for the rear left foot
        mj.load_robot(m, contact_sites=FEET, support_sites=None, sole_corners=bad)
    with pytest.raises(ValueError, match="point foot forces only"):
        rows = [("fx", "fy", "fz")] * 3 + [("fx", "fy", "fz", "mz")]
        mj.load_robot(m, contact_sites=FEET, support_sites=None, contact_rows=rows)


@pytest.mark.parametrize("mask", [(1, 1, 1, 1), (1, 1, 0, 1), (0, 1, 1, 1)])
def test_contact_condition(flat64, mask):
    """Jc qdd + Jcdot qd = 0 to rounding for the stacked 6- and 3-row contacts."""
    r = flat64
    q, qd, tau = _states(r, 4, seed=3)
    on = np.repeat(np.asarray(mask, float), [len(x) for x in r.contact_rows])
    with jax.enable_x64(True):
        for i in range(len(q)):
            out = mj.contact_dynamics(
                r,
                jnp.asarray(q[i]),
                jnp.asarray(qd[i]),
                jnp.asarray(tau[i]),
                contact_mask=jnp.asarray(mask, jnp.float64),
            )
            terms = mj.dynamics.rigid_body_terms(r, jnp.asarray(q[i]), jnp.asarray(qd[i]))
            res = np.asarray(terms.Jc) @ np.asarray(out.qdd) + np.asarray(terms.Jcdot_qd)
            assert np.max(np.abs(res * on)) < 1e-8, res
            assert np.all(np.asarray(out.wrench)[on == 0] == 0.0)


def test_matches_mujoco_weld_and_connects(flat64):
    """The flat foot welded, the point feet connected: MuJoCo's acceleration and constraint
    forces. MuJoCo's only difference from the rigid Eq 3 is its soft constraints'
    regularisation, of order 1 - solimp[0] (0.9999 is its stiffest): the error is under 1 %
    there and tenfold larger at 0.999."""
    r = flat64
    q, qd, tau = _states(r, 5, seed=11)
    errs = {}
    with jax.enable_x64(True):
        for solimp in (0.9999, 0.999):
            m = _spec_with_sole(weld=True, solimp=solimp).compile()
            d = mujoco.MjData(m)
            e_acc, e_frc = [], []
            for i in range(len(q)):
                terms = mj.dynamics.rigid_body_terms(r, jnp.asarray(q[i]), jnp.asarray(qd[i]))
                Jc = np.asarray(terms.Jc)
                v = qd[i] - np.linalg.pinv(Jc) @ (Jc @ qd[i])  # on the constraint manifold
                out = mj.contact_dynamics(r, jnp.asarray(q[i]), jnp.asarray(v), jnp.asarray(tau[i]))
                d.qpos[:], d.qvel[:], d.ctrl[:] = q[i], v, tau[i] * r.ctrl_per_torque
                mujoco.mj_kinematics(m, d)
                for k, foot in enumerate(FEET):
                    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, foot)
                    d.mocap_pos[k] = d.site_xpos[sid]
                    quat = np.zeros(4)
                    mujoco.mju_mat2Quat(quat, d.site_xmat[sid])
                    d.mocap_quat[k] = quat
                mujoco.mj_forward(m, d)
                scale = max(1.0, float(np.max(np.abs(d.qacc))))
                e_acc.append(float(np.max(np.abs(np.asarray(out.qdd) - d.qacc)) / scale))
                frc = Jc.T @ np.asarray(out.wrench)
                scale = max(1.0, float(np.max(np.abs(d.qfrc_constraint))))
                e_frc.append(float(np.max(np.abs(frc - d.qfrc_constraint)) / scale))
            errs[solimp] = (max(e_acc), max(e_frc))
    acc4, frc4 = errs[0.9999]
    acc3, frc3 = errs[0.999]
    assert frc4 < 1e-2 and acc4 < 1e-2, errs
    assert 5 < frc3 / frc4 < 20 and 5 < acc3 / acc4 < 20, errs


def test_ground_points_and_the_support_hull(flat64):
    """The sole's corners where the frames put them are MuJoCo's sites; the support distance
    is the half-plane distance of the hull of the points in contact; a flat foot's wrench
    puts the centre of pressure where its force acts."""
    r = flat64
    m = r.mj_model
    d = mujoco.MjData(m)
    q, _, _ = _states(r, 3, seed=5)
    corner_ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, c) for c in CORNERS]
    rng = np.random.default_rng(0)
    with jax.enable_x64(True):
        for qi in q:
            frames = mj.dynamics.contact_frame(r, jnp.asarray(qi))
            d.qpos[:] = qi
            mujoco.mj_kinematics(m, d)
            pts, _ = contact_lib.ground_points(r, frames)
            p0 = d.site_xpos[r.contact_sites[0]][:2]
            want = [d.site_xpos[c][:2] - p0 for c in corner_ids]
            want += [d.site_xpos[s][:2] - p0 for s in r.contact_sites[1:]]
            np.testing.assert_allclose(np.asarray(pts), np.asarray(want), atol=1e-12)
        # The stance: hull distances against the exact half-planes, for several contact sets.
        frames = mj.dynamics.contact_frame(r, jnp.asarray(r.q0))
        pts, _ = contact_lib.ground_points(r, frames)
        pts = np.asarray(pts)
        owner = np.array([0, 0, 0, 0, 1, 2, 3])
        for mask in ((1, 1, 1, 1), (1, 1, 0, 1), (0, 1, 1, 1), (1, 0, 1, 0)):
            on = np.asarray(mask, float)[owner]
            region = support_region_from_points(pts[on > 0])
            for p in rng.uniform(-0.5, 0.5, (40, 2)) + pts.mean(axis=0):
                want = np.max(region.normals @ p - region.offsets)
                got = contact_lib.ground_hull_distance(
                    jnp.asarray(pts), jnp.asarray(p), jnp.asarray(on)
                )
                assert abs(float(got) - want) < 1e-9, (mask, p, float(got), want)
        # 60 N straight up at a corner of the flat sole, nothing on the others: the centre of
        # pressure is that corner, on the polygon's edge (distance 0).
        pos = np.asarray(frames[0][0])
        corner = pos + np.asarray(frames[0][1]) @ np.asarray(r.sole_corners[0][0])
        force = np.array([0.0, 0.0, 60.0])
        wrench = np.zeros(r.nc)
        wrench[0:3], wrench[3:6] = force, np.cross(corner - pos, force)
        cq = contact_lib.contact_quantities(r, jnp.asarray(wrench), frames)
        np.testing.assert_allclose(np.asarray(cq.zmp)[:2], corner[:2], atol=1e-12)
        assert abs(float(cq.support_distance)) < 1e-9
