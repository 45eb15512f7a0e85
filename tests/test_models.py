"""The shipped MJCF models: they load, state what they claim, and a standing foot holds still."""

import math

import jax
import mujoco
import numpy as np
import pytest
from conftest import MODELS

import mppi_jax as mj


@pytest.mark.parametrize("name", MODELS)
def test_model_facts(robots, name):
    robot = robots[name, "float32"]
    m = robot.mj_model
    assert mj.model_path(name).is_file()
    assert math.isclose(mujoco.mj_getTotalmass(m), 9.0)
    # Radians: the knee range is 0.2..2.6 rad (read as degrees it would be tiny).
    np.testing.assert_allclose(m.joint("knee").range, [0.2, 2.6])
    assert robot.nu == 3 and robot.actuated_dofs == tuple(range(robot.nv - 3, robot.nv))
    assert robot.base_dofs == tuple(range(robot.nv - 3))
    assert robot.contact_rows == ((0, 2, 4),)  # fx, fz, my: the planar flat foot
    assert robot.contact_full_rank
    np.testing.assert_allclose(robot.sole, (-0.05, 0.15), atol=1e-12)
    np.testing.assert_allclose(robot.tau_limits[:, 1], [80, 80, 40])
    # The stance keyframe puts the sole on the floor.
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    for s in ("foot", "heel", "toe"):
        assert abs(d.site(s).xpos[2]) < 1e-4


@pytest.mark.parametrize("name", MODELS)
def test_standing_foot_holds(robots, name):
    """Under a PD stance law MuJoCo's contact keeps the foot from slipping or sinking."""
    robot = robots[name, "float32"]
    m = robot.mj_model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    act = list(robot.actuated_dofs)
    p0 = d.site("foot").xpos.copy()
    for _ in range(2000):  # 2 s
        d.ctrl[:] = 300 * (robot.q0[act] - d.qpos[act]) - 20 * d.qvel[act]
        mujoco.mj_step(m, d)
    slip = abs(d.site("foot").xpos[0] - p0[0])
    sink = -min(d.site("heel").xpos[2], d.site("toe").xpos[2])
    assert slip < 1e-4 and sink < 1e-4, (slip, sink)
    assert d.ncon >= 2


def test_missing_parts_are_named(tmp_path):
    good = mj.model_path("planar_leg").read_text()
    cases = {
        "no_site": (good.replace('<site name="foot"', '<site name="sole_c"'), "no site 'foot'"),
        "no_key": (good.replace('name="stance"', 'name="other"'), "no keyframe 'stance'"),
        "no_act": (
            good[: good.index("<actuator>")] + good[good.index("</actuator>") + 11 :],
            "no actuators",
        ),
        "no_heel": (good.replace('<site name="heel"', '<site name="h"'), "no site 'heel'"),
    }
    for key, (xml, msg) in cases.items():
        p = tmp_path / f"{key}.xml"
        p.write_text(xml)
        with pytest.raises(ValueError, match=msg):
            mj.load_robot(p)
    # A model without the base's x slide loads (the dynamics is general) but the planar
    # controller names what it lacks.
    no_x = tmp_path / "no_x.xml"
    no_x.write_text(
        good.replace('<joint name="base_x" type="slide" axis="1 0 0" armature="0"/>', "").replace(
            'qpos="0 0 -0.5 1.0 -0.5"', 'qpos="0 -0.5 1.0 -0.5"'
        )
    )
    from mppi_jax.robots.planar_leg import planar_base

    with pytest.raises(ValueError, match="slide joints along world x and z"):
        planar_base(mj.load_robot(no_x))
    # An actuator on a joint that is not there: MuJoCo's compiler names it.
    no_hip = tmp_path / "no_hip.xml"
    no_hip.write_text(good.replace('<joint name="hip"', '<joint name="hip_renamed"'))
    with pytest.raises(ValueError, match="hip"):
        mj.load_robot(no_hip)
    with pytest.raises(FileNotFoundError, match="planar_leg_free"):
        mj.load_robot("no_such_robot")
    with pytest.raises(ValueError, match="choose from"):
        mj.load_robot("planar_leg", contact_rows=(("fq",),))


@pytest.mark.parametrize("name", MODELS)
def test_static_facts_for_other_modules(robots, name):
    robot = robots[name, "float32"]
    m = robot.mj_model
    # dof_range: the formula three modules computed themselves, per dof.
    jnt = m.dof_jntid
    lo = np.where(m.jnt_limited[jnt], m.jnt_range[jnt, 0], -np.inf)
    hi = np.where(m.jnt_limited[jnt], m.jnt_range[jnt, 1], np.inf)
    assert robot.dof_range.shape == (robot.nv, 2)
    np.testing.assert_array_equal(robot.dof_range, np.stack([lo, hi], axis=1))
    assert np.all(np.isinf(robot.dof_range[list(robot.base_dofs[:2])]))  # the base slides
    np.testing.assert_array_equal(robot.dof_range[robot.nv - 2], m.joint("knee").range)
    # actuated_qpos: the position address of each actuator's joint, in actuator order.
    for i, a in enumerate(robot.actuated_qpos):
        assert a == m.jnt_qposadr[m.actuator(i).trnid[0]]
    assert robot.actuated_qpos == robot.actuated_dofs  # hinges and slides: nq == nv
    # The support region is the sole as two half-lines.
    heel, toe = robot.sole
    np.testing.assert_array_equal(robot.support.normals, [[-1.0], [1.0]])
    np.testing.assert_array_equal(robot.support.offsets, [-heel, toe])


def test_backend_options(robots):
    robot = robots["planar_leg", "float32"]
    assert (robot.terms, robot.linalg, robot.jcdot) == ("planar", "unrolled", "analytic")
    assert robot.planar_tree is not None
    assert "terms='planar', linalg='unrolled', jcdot='analytic'" in repr(robot)
    other = robot.with_options(terms="mjx", linalg="lapack", jcdot="jvp")
    assert (other.terms, other.linalg, other.jcdot) == ("mjx", "lapack", "jvp")
    assert other.planar_tree is None
    # Shares the loaded models; only the static half differs, so jit sees a new robot.
    assert other.mj_model is robot.mj_model and other.model is robot.model
    assert other.data0 is robot.data0
    assert jax.tree_util.tree_structure(other) != jax.tree_util.tree_structure(robot)
    assert jax.tree_util.tree_structure(robot) == jax.tree_util.tree_structure(robot)
    # Unflattening keeps the options.
    leaves, tree = jax.tree_util.tree_flatten(other)
    again = jax.tree_util.tree_unflatten(tree, leaves)
    assert (again.terms, again.linalg, again.jcdot) == ("mjx", "lapack", "jvp")
    # None keeps an option; "auto" resolves again.
    assert robot.with_options(linalg="lapack").terms == "planar"
    assert other.with_options(terms="auto").terms == "planar"
    assert other.with_options(terms="auto").planar_tree is not None
    for bad, msg in (
        ({"terms": "closed"}, r"terms='closed' is not an option: choose from \('auto'"),
        ({"linalg": "cholesky"}, r"linalg='cholesky'.*\('unrolled', 'lapack'\)"),
        ({"jcdot": "fd"}, r"jcdot='fd'.*\('analytic', 'jvp'\)"),
    ):
        with pytest.raises(ValueError, match=msg):
            robot.with_options(**bad)
        with pytest.raises(ValueError, match=msg):
            mj.load_robot("planar_leg", **bad)
    loaded = mj.load_robot("planar_leg", terms="mjx", linalg="lapack", jcdot="jvp")
    assert (loaded.terms, loaded.linalg, loaded.jcdot) == ("mjx", "lapack", "jvp")


def test_jcdot_falls_back_where_mjx_lacks_jac_dot(robots, monkeypatch):
    """Where this MJX has no jac_dot, "analytic" becomes "jvp" with a warning that says why."""
    from mppi_jax.dynamics import mjx_terms

    monkeypatch.setattr(mjx_terms, "ANALYTIC_JCDOT_MISSING", "no jac_dot in this MJX")
    robot = robots["planar_leg", "float32"]
    with pytest.warns(UserWarning, match="jcdot='analytic' is unavailable: no jac_dot in this"):
        other = robot.with_options(jcdot="analytic")
    assert other.jcdot == "jvp"
    with pytest.warns(UserWarning, match="using jcdot='jvp'"):
        assert mj.load_robot("planar_leg").jcdot == "jvp"
