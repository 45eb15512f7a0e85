"""Models as they come: mppi_jax.prepare_model on models written by others and on built ones.

The models written by others are read from the Python packages that ship them (the models
extra; tests skip where a package is missing). Their physics (Eq 3 against MuJoCo C) is in
test_dynamics.py; here: what prepare_model infers, checked against the model's geometry by
MuJoCo C, and the closed loop with the library's defaults (slow tier).
"""

import subprocess
import sys

import jax
import mujoco
import numpy as np
import pytest
from conftest import OTHERS, other_model

import mppi_jax as mj
from mppi_jax.robots import planar_leg
from mppi_jax.robots.planar_leg.base import flat_ankle, leg_joints, planar_base

# Sole lengths of the models written by others: their foot capsules' segments [m].
SOLE = {"dm_control_hopper": 0.25, "gymnasium_hopper": 0.39}


@pytest.fixture(scope="module")
def prepared():
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = mj.prepare_model(other_model(name))
        return cache[name]

    return get


def _at(m, q):
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    return d


@pytest.mark.parametrize("name", list(OTHERS))
def test_sole_sites_and_stance(prepared, name):
    """The sites mark the foot capsule's bottom line, the stance has the foot flat on the
    ground as at qpos0, the base at STANCE_HEIGHT of its straight height and the centre of
    mass over the middle of the sole; MuJoCo C holds it with the holding torques."""
    p = prepared(name)
    m = p.model
    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "stance")
    q = m.key_qpos[key]
    d, d0 = _at(m, q), _at(m, m.qpos0)
    sid = {s: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in ("foot", "heel", "toe")}
    heel, toe, foot = (d.site_xpos[sid[s]] for s in ("heel", "toe", "foot"))
    np.testing.assert_allclose(toe[0] - heel[0], SOLE[name], atol=1e-9)
    np.testing.assert_allclose([heel[2], toe[2], foot[2]], 0.0, atol=1e-9)  # on the ground
    np.testing.assert_allclose(foot[0], (heel[0] + toe[0]) / 2, atol=1e-9)
    np.testing.assert_allclose(d.site_xmat[sid["foot"]].reshape(3, 3), np.eye(3), atol=1e-9)
    fb = int(m.site_bodyid[sid["foot"]])
    np.testing.assert_allclose(d.xmat[fb], d0.xmat[fb], atol=1e-9)  # flat, as at qpos0
    # The capsule's lowest points are the sole: its segment's ends one radius down.
    g = [i for i in range(m.ngeom) if m.geom_bodyid[i] == fb][0]
    axis = d.geom_xmat[g].reshape(3, 3)[:, 2]
    ends = d.geom_xpos[g] + np.outer([-1, 1], m.geom_size[g][1] * axis)
    np.testing.assert_allclose(np.sort(ends[:, 0]), [heel[0], toe[0]], atol=1e-9)
    np.testing.assert_allclose(ends[:, 2] - m.geom_size[g][0], 0.0, atol=1e-9)
    np.testing.assert_allclose(d.subtree_com[0][0], foot[0], atol=1e-6)
    # The base at STANCE_HEIGHT of its height with the joints as at qpos0 (the note says it).
    robot = mj.load_robot(p)
    base = planar_base(robot)
    assert any(n.startswith("stance: searched") for n in p.notes)
    straight = float(
        p.notes[[i for i, n in enumerate(p.notes) if "searched" in n][0]]
        .split("straight height ")[1]
        .split(" m")[0]
    )
    body = int(m.jnt_bodyid[m.dof_jntid[base.z]])
    np.testing.assert_allclose(d.xpos[body][2], mj.prepare.STANCE_HEIGHT * straight, atol=1e-3)
    # Inside the joint ranges, holdable within the motor limits (by the library's statics).
    lim = m.jnt_limited.astype(bool)
    assert np.all(q[lim] >= m.jnt_range[lim, 0]) and np.all(q[lim] <= m.jnt_range[lim, 1])
    assert np.all(np.abs(planar_leg.stance(robot)) < 10)
    tau, lam = map(np.asarray, mj.static_torques(robot, robot.q0))
    assert np.all(np.abs(tau) <= robot.tau_limits[:, 1] + 1e-6)
    assert lam[1] > 0


def test_plant_step_divides_the_control_period(prepared):
    """The gymnasium hopper's 2 ms step becomes 5/3 ms (3 plant steps a tick), and says so;
    the dm_control hopper's 5 ms is kept."""
    g, d = prepared("gymnasium_hopper"), prepared("dm_control_hopper")
    assert g.model.opt.timestep == pytest.approx(0.005 / 3, rel=1e-12)
    assert any("set to 0.00166667 s (3 plant steps a tick)" in n for n in g.notes)
    assert d.model.opt.timestep == 0.005
    assert not any(n.startswith("timestep") for n in d.notes)
    assert mj.sim.log.num_substeps(mj.load_robot(g), 0.005, None) == 3


def test_saved_model_loads_as_prepared(prepared, tmp_path):
    """The prepared MJCF, saved and loaded again, is the same robot (six digits of XML)."""
    p = prepared("gymnasium_hopper")
    path = tmp_path / "hopper_ready.xml"
    p.save(path)
    again = mj.load_robot(path)
    robot = mj.load_robot(p)
    np.testing.assert_allclose(again.q0, robot.q0, atol=1e-5)
    np.testing.assert_allclose(again.sole, robot.sole, atol=1e-6)
    assert mj.sim.log.num_substeps(again, 0.005, None) == 3
    # Prepared again, it has everything: nothing is inferred.
    notes = mj.prepare_model(path).notes
    assert not any("added" in n or "searched" in n or n.startswith("timestep") for n in notes)


def test_shipped_models_are_kept():
    """A model with its sites and keyframe keeps them: the same robot as load_robot's."""
    for name in ("planar_leg", "planar_leg_free"):
        p = mj.prepare_model(name)
        assert p.notes[0] == "keyframe 'stance': the model's"
        a, b = mj.load_robot(p), mj.load_robot(name)
        np.testing.assert_array_equal(a.q0, b.q0)
        assert a.sole == b.sole
        assert a.mj_model.nsite == b.mj_model.nsite


def _built(foot: str, *, sites=(), ground=True, key=False) -> str:
    """A planar leg built in MJCF with the given foot geom, and optionally some sites."""
    site = "".join(f'<site name="{s}" pos="0 0 -0.03"/>' for s in sites)
    floor = '<geom name="floor" type="plane" size="2 1 0.1"/>' if ground else ""
    keyframe = '<keyframe><key name="stance" qpos="0 0 0 -0.4 0.8 -0.4"/></keyframe>' if key else ""
    return f"""<mujoco model="built"><compiler angle="radian"/><option timestep="0.001"/>
      <worldbody>{floor}
        <body name="base" pos="0 0 0.8">
          <joint name="x" type="slide" axis="1 0 0"/><joint name="z" type="slide" axis="0 0 1"/>
          <joint name="pitch" type="hinge" axis="0 1 0"/>
          <geom type="box" size="0.1 0.05 0.05" mass="5" contype="0" conaffinity="0"/>
          <body name="thigh"><joint name="hip" axis="0 1 0" range="-2 1.2"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.35" size="0.03" mass="1" contype="0"/>
            <body name="shank" pos="0 0 -0.35"><joint name="knee" axis="0 1 0" range="0.1 2.6"/>
              <geom type="capsule" fromto="0 0 0 0 0 -0.35" size="0.03" mass="1" contype="0"/>
              <body name="foot" pos="0 0 -0.35"><joint name="ankle" axis="0 1 0" range="-1 1"/>
                {foot}{site}
              </body></body></body></body></worldbody>
      <actuator><motor joint="hip" ctrlrange="-80 80"/><motor joint="knee" ctrlrange="-80 80"/>
        <motor joint="ankle" ctrlrange="-40 40"/></actuator>{keyframe}</mujoco>"""


def test_box_foot_and_errors(tmp_path):
    """A box foot's sole is its bottom face's length; a point foot, a model without ground or
    with only some of the sites are refused, each error naming what to add."""
    path = tmp_path / "box.xml"
    path.write_text(_built('<geom type="box" pos="0.04 0 -0.02" size="0.1 0.04 0.02" mass="0.5"/>'))
    p = mj.prepare_model(path)
    robot = mj.load_robot(p)
    np.testing.assert_allclose(robot.sole, (-0.1, 0.1), atol=1e-9)
    d = _at(p.model, robot.q0)
    toe = d.site_xpos[mujoco.mj_name2id(p.model, mujoco.mjtObj.mjOBJ_SITE, "toe")]
    assert abs(toe[2]) < 1e-9
    ankle = flat_ankle(robot, planar_base(robot))
    hip, knee, a = leg_joints(robot)
    assert robot.q0[a] == pytest.approx(ankle(robot.q0[hip], robot.q0[knee]), abs=1e-9)

    path.write_text(_built('<geom type="sphere" size="0.03" mass="0.5"/>'))
    with pytest.raises(ValueError, match="at a point, not along a sole"):
        mj.prepare_model(path)
    path.write_text(_built('<geom type="box" size="0.1 0.04 0.02"/>', ground=False))
    with pytest.raises(ValueError, match="no ground plane"):
        mj.prepare_model(path)
    path.write_text(_built('<geom type="box" size="0.1 0.04 0.02"/>', sites=("foot",)))
    with pytest.raises(ValueError, match=r"not \['heel', 'toe'\]"):
        mj.prepare_model(path)
    with pytest.raises(ValueError, match="no body 'paw'"):
        mj.prepare_model("planar_leg_free", foot_body="paw")
    # load_robot on the raw file names prepare_model.
    path.write_text(_built('<geom type="box" size="0.1 0.04 0.02"/>'))
    with pytest.raises(ValueError, match="prepare_model"):
        mj.load_robot(path)


def test_default_gains_scale_with_the_motors(prepared):
    """Eq 4's defaults are KP, KD on the shipped legs and scale with any robot's limits."""
    shipped = mj.make_plant_params(mj.load_robot("planar_leg_free"))
    np.testing.assert_allclose(shipped.kp, mj.plant.KP)
    np.testing.assert_allclose(shipped.kd, mj.plant.KD)
    robot = mj.load_robot(prepared("dm_control_hopper"))
    gains = mj.make_plant_params(robot)
    np.testing.assert_allclose(gains.kp, mj.plant.KP_PER_LIMIT * np.array([30, 40, 30, 10]))
    np.testing.assert_allclose(gains.kd, gains.kp * mj.plant.KD_TIME)


def test_extra_joints_held_at_the_stance(prepared):
    """The dm_control hopper's leg is its last three hinges (the waist is held at its stance
    angle), and its flat-foot ankle keeps the foot as at the stance (MuJoCo C)."""
    robot = mj.load_robot(prepared("dm_control_hopper"))
    m = robot.mj_model
    names = [m.joint(m.dof_jntid[i]).name for i in leg_joints(robot)]
    assert names == ["hip", "knee", "ankle"]
    base = planar_base(robot)
    ankle = flat_ankle(robot, base)
    hip, knee, a = leg_joints(robot)
    q = robot.q0.copy()
    q[hip] += 0.2
    q[knee] -= 0.3
    q[a] = ankle(q[hip], q[knee])
    foot = int(m.site_bodyid[robot.contact_sites[0]])
    np.testing.assert_allclose(_at(m, q).xmat[foot], _at(m, robot.q0).xmat[foot], atol=1e-9)


def test_check_model_command(tmp_path):
    """check-model says what it inferred (exit 0) and what to add (exit 2)."""
    file = other_model("gymnasium_hopper")
    run = [sys.executable, "-m", "mppi_jax.cli", "check-model"]
    ok = subprocess.run([*run, file], capture_output=True, text=True, timeout=300)
    assert ok.returncode == 0, ok.stderr
    assert "sites 'foot', 'heel', 'toe' added" in ok.stdout
    assert "3 plant steps a tick" in ok.stdout
    assert "family: planar_leg" in ok.stdout
    bad = tmp_path / "noground.xml"
    bad.write_text(_built('<geom type="box" size="0.1 0.04 0.02"/>', ground=False))
    no = subprocess.run([*run, str(bad)], capture_output=True, text=True, timeout=300)
    assert no.returncode == 2
    assert "no ground plane" in no.stderr
    missing = subprocess.run(
        [sys.executable, "-m", "mppi_jax.cli", "run", "--model", str(tmp_path / "nope.xml")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert missing.returncode == 2 and "an MJCF file" in missing.stderr


@pytest.mark.slow
@pytest.mark.parametrize("name", ["gymnasium_hopper"])
def test_closed_loop_with_the_defaults(prepared, name):
    """With the library's preparation and defaults, on MuJoCo C: a base goal 3 cm ahead is
    reached within 5 mm, the contact kept at every tick, the foot slipping under 1 mm.
    (The model with the most conventions to take: gear 200, -y hinges, degrees, a slide ref,
    RK4 at 2 ms. Both hoppers over 5 seeds: benchmarks/own_robots.py.)"""
    robot = mj.load_robot(prepared(name))
    task = planar_leg.goal_task(robot)
    controller = planar_leg.make_controller(robot, task)
    x, z = planar_leg.stance(robot)
    params = controller.make_params(goal=(x + 0.03, z))
    log = mj.sim.run_mujoco(controller, params, duration=3.0, key=jax.random.key(0))
    s = mj.sim.summarize(log, robot, task, params.task)
    assert s["contact_kept"] and not s["any_nan"] and not s["fell"]
    assert s["total_slip"] < 1e-3
    assert s["final_error"] < 5e-3, s["final_error"]


def test_stance_search_with_the_models_own_sites(tmp_path):
    """The shipped free-pitch leg without its keyframe: the search puts the centre of mass
    over the middle of the sole its own heel and toe sites bound (5 cm ahead of the ankle)."""
    xml = mj.model_path("planar_leg_free").read_text()
    start = xml.index("<keyframe>")
    path = tmp_path / "nokey.xml"
    path.write_text(xml[:start] + xml[xml.index("</keyframe>") + len("</keyframe>") :])
    p = mj.prepare_model(path)
    assert any(n.startswith("stance: searched") for n in p.notes)
    assert any("the model's" in n and "sites" in n for n in p.notes)
    robot = mj.load_robot(p)
    d = _at(robot.mj_model, robot.q0)
    foot = d.site_xpos[robot.contact_sites[0]]
    np.testing.assert_allclose(d.subtree_com[0][0] - foot[0], sum(robot.sole) / 2, atol=1e-6)
    assert abs(foot[2]) < 1e-9
