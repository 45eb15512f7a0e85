"""The viewer and the markers (mppi_jax.sim.viewer, .scene) and the headless GL choice (.gl).

Without a display: the markers are plain NumPy; the viewer's loop runs against a fake viewer
and a fake clock (only ``launch_passive`` needs a window). The controller is the cached one
of the other tests (``robots.build("planar_leg", "reach")``, N=100). The real viewer runs
under Xvfb where ``xvfb-run`` exists (slow).
"""

import contextlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import mujoco
import numpy as np
import pytest

from mppi_jax import cli, robots, sim
from mppi_jax.sim import gl, scene
from mppi_jax.sim import viewer as vw
from mppi_jax.sim.log import sole_points, start_quantities

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def setup():
    robot, fam, controller = robots.build("planar_leg", "reach")
    kw = fam.scenario_params("reach", fam.stance(robot))
    return robot, controller, controller.make_params(**kw), np.asarray(kw["goal"], float)


@pytest.fixture()
def data(setup):
    robot = setup[0]
    d = mujoco.MjData(robot.mj_model)
    d.qpos[:] = robot.q0
    mujoco.mj_kinematics(robot.mj_model, d)
    return d


def _plane_y(robot, d):
    return float(d.site_xpos[int(robot.contact_sites[0])][1]) + scene.DEPTH


# --- the markers, pure -------------------------------------------------------------------


def test_markers_loaded(setup, data):
    robot, _, _, goal = setup
    start = start_quantities(robot, robot.q0)
    ref = goal + [0.0, 0.05]
    trace = goal + np.linspace(0.0, 0.01, 5)[:, None] * [1.0, -1.0]
    zmp, fz = start.foot_x + 0.03, 88.0
    mks = scene.markers(
        robot, data, zmp=zmp, normal_force=fz, reference=ref, goal=goal, trace=trace
    )
    assert [m.type for m in mks] == ["sphere", "sphere", "capsule", "sphere", "arrow"] + [
        "line"
    ] * 4
    y = _plane_y(robot, data)
    g, r, sole, cop, arrow = mks[:5]
    np.testing.assert_allclose(g.pos, [goal[0], y, goal[1]])
    np.testing.assert_allclose(r.pos, [ref[0], y, ref[1]])
    assert (g.label, r.label) == ("goal", "reference")
    np.testing.assert_allclose(g.rgba, scene.COLORS["goal"])
    np.testing.assert_allclose(r.rgba, scene.COLORS["reference"])
    # The sole from heel to toe, on the floor, on the markers' plane.
    sid = robot.contact_sites[0]
    heel, _ = sole_points(robot, data.site_xpos[sid], data.site_xmat[sid])
    np.testing.assert_allclose([sole.pos[0], sole.to[0]], start.support)
    assert sole.pos[1] == sole.to[1] == y and abs(sole.pos[2] - heel[2]) < 0.01
    # The CoP on it at x = zmp, green (inside), the force arrow up from it, scaled by weight.
    np.testing.assert_allclose(cop.pos[0], zmp)
    assert abs(cop.pos[2] - sole.pos[2]) < 1e-12
    np.testing.assert_allclose(cop.rgba, scene.COLORS["cop"])
    assert cop.label == "CoP, fz 88 N"
    weight = mujoco.mj_getTotalmass(robot.mj_model) * 9.81
    np.testing.assert_allclose(arrow.pos, cop.pos)
    np.testing.assert_allclose(arrow.to - arrow.pos, [0, 0, scene.FORCE_LENGTH * fz / weight])
    # The trace's vertices are the given positions, in order.
    lines = mks[5:]
    verts = np.array([m.pos for m in lines] + [lines[-1].to])
    np.testing.assert_allclose(verts[:, [0, 2]], trace)
    assert np.all(verts[:, 1] == y)
    for a, b in zip(lines[:-1], lines[1:]):
        np.testing.assert_array_equal(a.to, b.pos)


def test_markers_unloaded_and_outside(setup, data):
    robot, _, _, goal = setup
    for zmp, fz in ((np.nan, 0.0), (np.nan, np.nan), (0.0, -3.0), (0.0, 0.0)):
        mks = scene.markers(robot, data, zmp=zmp, normal_force=fz, reference=goal, goal=goal)
        assert [m.type for m in mks] == ["sphere", "sphere", "capsule"]
        for m in mks:
            for a in (m.pos, m.size, m.mat, m.rgba) + (() if m.to is None else (m.to,)):
                assert np.all(np.isfinite(a))
    # Goal and reference together: one label. A CoP past the toe: another colour.
    mks = scene.markers(robot, data, zmp=0.5, normal_force=10.0, reference=goal, goal=goal)
    assert (mks[0].label, mks[1].label) == ("goal = reference", "")
    np.testing.assert_allclose(mks[3].rgba, scene.COLORS["cop_outside"])
    assert not scene.markers(robot, data, zmp=0.0, normal_force=1.0)[0].label  # the sole
    with pytest.raises(ValueError, match="2 .* or 3"):
        scene.plane_point([1.0], 0.0)


def test_draw_respects_maxgeom(setup, data):
    robot, _, _, goal = setup
    mks = scene.markers(
        robot, data, zmp=0.05, normal_force=80.0, reference=goal, goal=goal, trace=[goal, goal]
    )
    assert len(mks) == 6
    scn = mujoco.MjvScene(robot.mj_model, maxgeom=4)
    assert scene.draw(scn, mks) == 4 and scn.ngeom == 4
    assert scene.draw(scn, mks) == 0 and scn.ngeom == 4
    g = scn.geoms
    assert g[0].type == mujoco.mjtGeom.mjGEOM_SPHERE and g[0].label == "goal = reference"
    np.testing.assert_allclose(g[0].pos, mks[0].pos)
    np.testing.assert_allclose(g[0].rgba, scene.COLORS["goal"], atol=1e-6)
    # The sole's capsule: mjv_connector puts it between heel and toe.
    sole = mks[2]
    assert g[2].type == mujoco.mjtGeom.mjGEOM_CAPSULE
    np.testing.assert_allclose(g[2].pos, (sole.pos + sole.to) / 2, atol=1e-12)
    np.testing.assert_allclose(g[2].size[2], np.linalg.norm(sole.to - sole.pos) / 2)
    scn.ngeom = 0
    assert scene.draw(mujoco.MjvScene(robot.mj_model, maxgeom=100), mks) == 6


def test_episode_markers(setup, data):
    robot, controller, params, goal = setup
    log = sim.run_mujoco(controller, params, duration=0.05)
    mks = scene.episode_markers(robot, log, 5, data, goal=goal)
    assert [m.type for m in mks] == ["sphere", "sphere", "capsule", "sphere", "arrow"]
    y = _plane_y(robot, data)
    np.testing.assert_allclose(mks[1].pos, [log.reference[5][0], y, log.reference[5][1]])
    np.testing.assert_allclose(mks[3].pos[0], log.zmp[5])
    np.testing.assert_allclose(data.qpos, log.q[5])


# --- the viewer's loop, a fake viewer -----------------------------------------------------


class FakeClock:
    def __init__(self):
        self.t, self.slept = 0.0, []

    def __call__(self):
        return self.t

    def sleep(self, s):
        self.slept.append(s)
        self.t += s


class FakeViewer:
    """What the loop uses of a passive viewer; ``script[n](viewer)`` runs at sync ``n``."""

    def __init__(self, model, data, key_callback, script):
        self.model, self.data, self.key = model, data, key_callback
        self.user_scn = mujoco.MjvScene(model, maxgeom=50)
        self.cam = mujoco.MjvCamera()
        self.script, self.running, self.syncs = script, True, 0
        self.times, self.texts, self.closed = [], None, False

    def is_running(self):
        return self.running

    def lock(self):
        return contextlib.nullcontext()

    def set_texts(self, texts):
        self.texts = texts

    def sync(self):
        self.syncs += 1
        self.times.append(float(self.data.time))
        if self.syncs in self.script:
            self.script[self.syncs](self)

    def close(self):
        self.running, self.closed = False, True


def _run(setup, script, duration=0.1):
    robot, controller, params, _ = setup
    clock, box = FakeClock(), {}

    def launch(m, d, key_callback, **kw):
        box["viewer"] = FakeViewer(m, d, key_callback, script)
        return box["viewer"]

    log, last = vw.run_viewer(
        controller, params, duration=duration, launch=launch, clock=clock, sleep=clock.sleep
    )
    return log, last, box["viewer"], clock


def test_viewer_loop_drag_goal_no_recompile(setup):
    robot, controller, params, goal = setup
    new = goal + [0.01, -0.01]

    def drag(v):  # what ctrl + right-drag does to the mocap body, off the plane too
        v.data.mocap_pos[0] = [new[0], 0.3, new[1]]

    # As run_viewer compiles before the window opens; then the new goal must not recompile.
    q, qd = robot.q0.astype(np.float32), np.zeros(robot.nv, np.float32)
    _, state = controller.step(params, controller.init(params, q, jax.random.key(0)), q, qd)
    controller.inspect(params, state, q, qd, state.mppi.mean)
    compiled = controller.step._cache_size(), controller.inspect._cache_size()
    log, last, v, clock = _run(setup, {2: drag})
    assert (controller.step._cache_size(), controller.inspect._cache_size()) == compiled
    print(f"\nfake viewer: {len(log.t)} ticks, {v.syncs} syncs, {clock.t:.3f} s fake wall time")
    n = 20
    assert len(log.t) == n and v.closed
    np.testing.assert_allclose(np.asarray(last.task.goal), new, atol=1e-6)
    assert np.asarray(last.task.goal).dtype == np.asarray(params.task.goal).dtype
    # The reference (the governor's) follows the new goal; the body is put back on the plane.
    np.testing.assert_allclose(log.reference[0], goal, atol=1e-4)  # the governor: 0.03 mm
    np.testing.assert_allclose(log.reference[-1], new, atol=1e-4)
    y = v.data.mocap_pos[0][1]
    assert abs(y - (v.data.site_xpos[robot.contact_sites[0]][1] + scene.DEPTH)) < 1e-9
    # Real time: tick k ends (k + 1) dt after the start (the fake clock moves only in sleep).
    dt = controller.config.dt
    assert clock.t == pytest.approx(n * dt)
    assert 4 <= v.syncs <= 7  # at most SYNC_HZ a second
    # The last sync's markers: goal (moved), reference, sole, CoP, force, a trace of T - 1.
    T = controller.config.horizon
    types = [int(v.user_scn.geoms[i].type) for i in range(v.user_scn.ngeom)]
    G = mujoco.mjtGeom
    expect = [G.mjGEOM_SPHERE] * 2 + [G.mjGEOM_CAPSULE, G.mjGEOM_SPHERE, G.mjGEOM_ARROW]
    assert types == [int(t) for t in expect + [G.mjGEOM_LINE] * (T - 1)]
    np.testing.assert_allclose(v.user_scn.geoms[0].pos[[0, 2]], new, atol=1e-9)
    assert "goal" in v.texts[2] and f"({goal[0]:.3f}, {goal[1]:.3f}) m" in v.texts[3]
    assert v.cam.azimuth == 90.0


def test_viewer_loop_pause_speed_close(setup):
    _, controller, _, _ = setup
    dt = controller.config.dt

    def key(code):
        return lambda v: v.key(code)

    def close(v):
        v.running = False

    script = {
        1: key(vw.KEY_SLOWER),
        2: key(vw.KEY_PAUSE),
        6: key(vw.KEY_PAUSE),
        7: key(vw.KEY_FASTER),
        8: key(vw.KEY_FASTER),
        9: close,
    }
    log, last, v, clock = _run(setup, script, duration=0.2)
    assert last is setup[2]  # the goal body did not move: the parameters were kept
    # Paused from sync 2 to 6: the plant stood still (the same time at every sync).
    assert v.times[2] == v.times[3] == v.times[4] == v.times[5]
    assert v.times[6] > v.times[5]
    # Half speed: a tick took 2 dt of wall time; paused: the loop slept SYNC_HZ periods.
    assert any(s == pytest.approx(2 * dt) for s in clock.slept)
    assert sum(s == pytest.approx(1 / vw.SYNC_HZ) for s in clock.slept) == 4
    # Closing the window ends the episode: the log has the ticks done, all finite.
    assert 0 < len(log.t) < 40
    assert np.all(np.isfinite(log.q)) and np.all(np.isfinite(log.reference))
    print(f"\nfake viewer, closed at sync 9: {len(log.t)} of 40 ticks")
    loop = vw.ViewerLoop(controller, setup[2], v.model, v.data)
    for _ in range(10):
        loop.key(vw.KEY_FASTER)
    assert loop.speed == vw.SPEEDS[1]
    for _ in range(20):
        loop.key(vw.KEY_SLOWER)
    assert loop.speed == vw.SPEEDS[0]
    loop.key(ord("a"))
    assert loop.speed == vw.SPEEDS[0] and not loop.paused


def test_view_model(setup):
    robot, _, params, goal = setup
    m0 = robot.mj_model
    m = vw.view_model(robot, vw.goal_of(params))
    assert (m.nbody, m.ngeom, m.nmocap) == (m0.nbody + 1, m0.ngeom + 1, 1)
    g = m.ngeom - 1
    assert m.geom_contype[g] == 0 and m.geom_conaffinity[g] == 0
    assert m.body(vw.GOAL_BODY).mocapid[0] == 0
    np.testing.assert_allclose(m.body(vw.GOAL_BODY).pos[[0, 2]], goal)
    assert m0.nmocap == 0  # the robot's model is untouched
    assert vw.view_model(robot).nbody == m0.nbody
    with pytest.raises(ValueError, match="not the robot's model"):
        vw.view_model(robot, goal, model_file=ROOT / "models" / "planar_leg_free.xml")


# --- the command line ---------------------------------------------------------------------


def _cli(argv, capsys):
    rc = cli.main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_cli_viewer_refuses_mjx(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["run", "--viewer", "--plant", "mjx", "--out", str(tmp_path)])
    assert e.value.code == 2
    assert "--viewer runs the mujoco plant only" in capsys.readouterr().err


def test_cli_viewer_without_display_exit_3(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    rc, _, err = _cli(["run", "--viewer", "--out", str(tmp_path)], capsys)
    assert rc == 3 and "mppi-leg: no viewer:" in err and "xvfb-run" in err


def test_cli_viewer_writes_files(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sim, "check_viewer", lambda: None)
    box = {}

    def launch(m, d, key_callback, **kw):
        new = [0.05, 0.62]
        box["viewer"] = FakeViewer(m, d, key_callback, {1: lambda v: _put(v, new)})
        return box["viewer"]

    def _put(v, p):
        v.data.mocap_pos[0][[0, 2]] = p

    monkeypatch.setattr(vw, "_launch_passive", launch)
    argv = ["run", "--viewer", "--duration", "0.05", "--out", str(tmp_path), "--no-cpu-tuning"]
    rc, out, err = _cli(argv, capsys)
    assert rc == 0, err
    rec = json.loads((tmp_path / "planar_leg_reach.json").read_text())
    assert rec["ticks"] == 10 and rec["interrupted"] is False
    assert rec["viewer"]["goal_moved"] is True
    np.testing.assert_allclose(rec["viewer"]["last_goal"], [0.05, 0.62], atol=1e-6)
    assert (tmp_path / "planar_leg_reach.npz").is_file()
    assert "the goal was moved in the viewer" in err and "viewer: space pauses" in err


# --- headless OpenGL ----------------------------------------------------------------------


def test_headless_gl_leaves_a_choice_alone(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    assert gl.headless_gl() is None and os.environ["MUJOCO_GL"] == "osmesa"
    monkeypatch.delenv("MUJOCO_GL")
    monkeypatch.setenv("DISPLAY", ":123")
    assert gl.headless_gl() is None and "MUJOCO_GL" not in os.environ


_HEADLESS = """
import json, sys, warnings
import numpy as np
import mujoco
from mppi_jax import load_robot, sim
robot = load_robot("planar_leg")
log = sim.EpisodeLog(**dict(np.load(sys.argv[1])))
goal = json.loads(sys.argv[2])
with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # without imageio: PNG frames and a warning
    a = sim.render_video(log, robot, sys.argv[3] + "/a.mp4", target=goal)
    b = sim.render_video(log, robot, sys.argv[3] + "/b.mp4", markers=False)
import os
print(json.dumps({"gl": os.environ.get("MUJOCO_GL"), "a": str(a), "b": str(b)}))
"""


@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # imageio's ffmpeg reading an mp4
def test_render_video_headless_with_markers(setup, tmp_path):
    if not any(gl.probe(b) for b in gl.BACKENDS):
        pytest.skip("neither EGL nor OSMesa makes a context here")
    robot, controller, params, goal = setup
    log = sim.run_mujoco(controller, params, duration=0.05)
    np.savez(tmp_path / "log.npz", **log._asdict())
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "MUJOCO_GL")}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    r = subprocess.run(
        [sys.executable, "-c", _HEADLESS, str(tmp_path / "log.npz"), json.dumps(goal.tolist())]
        + [str(tmp_path)],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        close_fds=False,  # posix_spawn, not a fork of this JAX process
    )
    assert r.returncode == 0, r.stderr[-2000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    print(f"\nheadless: MUJOCO_GL={res['gl']} chosen; {res['a']}")
    assert res["gl"] in gl.BACKENDS
    fa, fb = _first_frame(Path(res["a"])), _first_frame(Path(res["b"]))
    assert fa.shape[:2] == (480, 640)
    # The markers are there: pixels differ, some of them the goal's red.
    assert np.abs(fa - fb).max() > 0.2
    red = (fa[..., 0] > 0.6) & (fa[..., 1] < 0.3) & (fa[..., 2] < 0.3)
    assert red.sum() > 0 and not ((fb[..., 0] > 0.6) & (fb[..., 1] < 0.3)).any()


def _first_frame(path: Path) -> np.ndarray:
    """The first frame, RGB in [0, 1], of an mp4 or of a folder of PNG frames."""
    if path.suffix == ".mp4":
        import imageio.v2 as imageio

        with imageio.get_reader(path) as r:
            return np.asarray(r.get_data(0), float)[..., :3] / 255.0
    from matplotlib.image import imread

    return np.asarray(imread(sorted(path.glob("*.png"))[0]), float)[..., :3]


# --- the real viewer under Xvfb -----------------------------------------------------------


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("xvfb-run") is None, reason="no xvfb-run (CI has no Xvfb)")
def test_viewer_under_xvfb(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "MUJOCO_GL")}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    cmd = ["xvfb-run", "-a", "-s", "-screen 0 1024x768x24", sys.executable, "-m", "mppi_jax.cli"]
    cmd += ["run", "--viewer", "--duration", "0.5", "--out", str(tmp_path)]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=540, close_fds=False)
    assert r.returncode == 0, r.stderr[-3000:]
    rec = json.loads((tmp_path / "planar_leg_reach.json").read_text())
    assert rec["ticks"] == 100 and rec["viewer"]["goal_moved"] is False
    np.testing.assert_allclose(rec["viewer"]["last_goal"], rec["task_params"]["goal"])
    ms = rec["summary"]["median_compute_ms"]
    print(f"\nxvfb viewer: {rec['ticks']} ticks, compute median {ms:.2f} ms")
