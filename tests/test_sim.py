"""Closed-loop simulation (mppi_jax.sim) and the command line (mppi_jax.cli).

The controller is built once (through the CLI's cache, so the CLI test reuses its compiled
step) with few samples: these tests are about the plumbing, not the control quality. The
MJX tests compile a whole episode (controller and plant in one XLA program, ~45 s on a
2-core CPU) and are marked ``slow``.
"""

import json

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mppi_jax import cli, sim

N_SAMPLES = 100  # the seed value: shares the compiled controller with test_tasks.py
DURATION = 0.3


@pytest.fixture(scope="module")
def setup():
    robot, controller = cli.build_controller("planar_leg", N_SAMPLES, 5)
    goal = sim.base_xz(controller.base, robot.q0)  # stance hold
    params = controller.make_params(goal=goal)
    return robot, controller, goal, params


@pytest.fixture(scope="module")
def stance_log(setup):
    robot, controller, goal, params = setup
    return sim.run_mujoco(controller, params, duration=DURATION)


def test_run_mujoco_log(setup, stance_log):
    robot, controller, goal, _ = setup
    log = stance_log
    n = int(round(DURATION / controller.config.dt))
    assert log.t.shape == (n,)
    np.testing.assert_allclose(np.diff(log.t), controller.config.dt)
    assert log.q.shape == (n, robot.nq) and log.qd.shape == (n, robot.nv)
    assert log.tau.shape == (n, robot.nu) and log.tau_star.shape == (n, robot.nu)
    assert log.base_pos.shape == (n, 2) and log.support.shape == (n, 2)
    for name in sim.EpisodeLog._fields:
        arr = np.asarray(getattr(log, name))
        assert arr.shape[0] == n, name
        if name != "ok":
            assert np.all(np.isfinite(arr)), name
    # Row 0 is the initial state.
    np.testing.assert_allclose(log.q[0], robot.q0)
    np.testing.assert_allclose(log.base_pos[0], goal, atol=1e-12)
    assert log.foot_slip[0] == 0.0
    # Sent torques respect the limits.
    assert np.all(log.tau >= robot.tau_limits[:, 0]) and np.all(log.tau <= robot.tau_limits[:, 1])
    # The support band is the sole in the world at the start.
    np.testing.assert_allclose(log.support[0] - (log.zmp - log.zmp_local)[0], robot.sole)
    s = sim.summarize(log, robot, goal)
    assert s["contact_kept"] and s["all_ok"] and not s["any_nan"]
    assert s["final_error"] < 0.01
    assert s["total_slip"] < 1e-3 and s["max_lift"] < 1e-3
    # The plant carries the robot's weight (9 kg) on average.
    assert 60 < np.mean(log.normal_force) < 120
    assert np.all(log.compute_time > 0) and np.all(log.tick_time >= log.compute_time)
    assert s["median_compute_ms"] > 0 and s["realtime_factor"] > 0


def _synthetic_log(err, dt=0.005):
    n = len(err)
    t = np.arange(n) * dt
    base = np.stack([np.asarray(err), np.zeros(n)], axis=1)  # goal at the origin
    zmp = np.full(n, 0.05)
    zmp[10] = 0.14  # 10 mm from the toe at 0.15
    return sim.EpisodeLog(
        t=t,
        q=np.zeros((n, 5)),
        qd=np.zeros((n, 5)),
        tau=np.zeros((n, 3)),
        tau_star=np.zeros((n, 3)),
        base_pos=base,
        base_error=np.abs(err),
        zmp=zmp,
        zmp_local=zmp,
        support=np.tile([-0.05, 0.15], (n, 1)),
        normal_force=np.full(n, 90.0),
        tangential_force=np.zeros(n),
        foot_slip=np.linspace(0, -2e-4, n),
        foot_lift=np.full(n, 1e-5),
        n_contacts=np.full(n, 4),
        compute_time=np.full(n, 2e-3),
        tick_time=np.full(n, 2.5e-3),
        ok=np.ones(n, bool),
        pred_zmp=zmp,
        ess=np.ones(n),
    )


def test_summarize_synthetic(setup):
    robot = setup[0]
    n = 400  # 2 s
    err = np.full(n, 0.002)
    err[:100] = np.linspace(0.05, 0.006, 100)  # above 5 mm until t = 0.5 s
    err[240] = 0.0055  # a blip at t = 1.2 s
    log = _synthetic_log(err)
    s = sim.summarize(log, robot, [0.0, 0.0])
    assert s["time_to_5mm"] == pytest.approx(1.205)
    assert s["final_error"] == pytest.approx(0.002)
    assert s["max_error_last_second"] == pytest.approx(0.0055)  # t > 0.995 s includes 1.2 s
    assert s["contact_kept"] and s["zmp_inside"]
    assert s["zmp_margin"] == pytest.approx(0.01)
    assert s["total_slip"] == pytest.approx(2e-4)
    assert s["max_lift"] == pytest.approx(1e-5)
    assert s["median_compute_ms"] == pytest.approx(2.0)
    assert s["p99_compute_ms"] == pytest.approx(2.0) and s["max_compute_ms"] == pytest.approx(2.0)
    assert s["realtime_factor"] == pytest.approx(2.0)  # 2 s simulated in 1 s of wall time
    assert not s["any_nan"] and s["all_ok"]
    json.dumps(s)  # serialisable

    # Never settles; a lost contact; a ZMP outside; a NaN.
    err2 = err.copy()
    err2[-1] = 0.01
    log2 = _synthetic_log(err2)
    nf = log2.normal_force.copy()
    nf[5] = 0.0
    zmp = log2.zmp.copy()
    zmp[7] = 0.2
    tau = log2.tau.copy()
    tau[3, 1] = np.nan
    log2 = log2._replace(normal_force=nf, zmp=zmp, tau=tau)
    s2 = sim.summarize(log2, robot, [0.0, 0.0])
    assert s2["time_to_5mm"] is None
    assert not s2["contact_kept"] and not s2["zmp_inside"]
    assert s2["zmp_margin"] == pytest.approx(-0.05)
    assert s2["any_nan"]
    # Below 5 mm from the start.
    assert sim.summarize(_synthetic_log(np.full(50, 1e-3)), robot, [0, 0])["time_to_5mm"] == 0.0


def test_nan_guard(setup):
    """A non-finite command is never sent: the last finite one is, and the tick is not ok."""
    robot, controller, goal, params = setup
    calls = {"n": 0}
    bad_ticks = (6, 7, 8)  # call 0 is the warm-up, call k + 1 is tick k

    def bad_step(p, state, q, qd):
        out, state = controller.step(p, state, q, qd)
        k = calls["n"] - 1
        calls["n"] += 1
        if k in bad_ticks:
            out = out._replace(tau_star=jnp.full_like(out.tau_star, jnp.nan))
        return out, state

    log = sim.run_mujoco(controller._replace(step=bad_step), params, duration=0.06)
    assert calls["n"] == 1 + 12
    assert np.all(np.isfinite(log.tau)) and np.all(np.isfinite(log.q))
    bad = np.zeros(12, bool)
    bad[list(bad_ticks)] = True
    np.testing.assert_array_equal(log.ok, ~bad)
    assert np.all(np.isnan(log.tau_star[bad]))
    # During a bad tick the torque is held: the first bad tick repeats the last one sent.
    np.testing.assert_array_equal(log.tau[6], log.tau[7])
    assert np.all(log.n_contacts > 0)


def test_plot_episode(setup, stance_log, tmp_path):
    robot, _, goal, _ = setup
    path = sim.plot_episode(stance_log, robot, goal, tmp_path / "sub" / "ep.png")
    assert path.is_file() and path.stat().st_size > 10_000
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_render_video_without_gl(setup, stance_log, tmp_path, monkeypatch):
    def no_gl(*a, **k):
        raise mujoco.FatalError("an OpenGL platform library has not been loaded")

    monkeypatch.setattr(mujoco, "Renderer", no_gl)
    with pytest.raises(RuntimeError, match="MUJOCO_GL=egl.*libegl1.*libosmesa6"):
        sim.render_video(stance_log, setup[0], tmp_path / "v.mp4")


def test_task_goals():
    st = (0.0, 0.66428)
    np.testing.assert_allclose(cli.task_goal("reach", st), [0.03, 0.63428])
    np.testing.assert_allclose(cli.task_goal("unreachable-up", st), [0.0, 0.85])
    np.testing.assert_allclose(cli.task_goal("unreachable-forward", st), [0.6, 0.60])
    np.testing.assert_allclose(cli.task_goal("custom", st, (0.1, 0.5)), [0.1, 0.5])
    with pytest.raises(ValueError, match="--goal"):
        cli.task_goal("custom", st)


def test_cli_run(setup, tmp_path, capsys):
    rc = cli.main(["run", "--duration", "0.2", "--samples", str(N_SAMPLES), "--out", str(tmp_path)])
    assert rc == 0
    png = tmp_path / "planar_leg_reach.png"
    js = tmp_path / "planar_leg_reach.json"
    assert png.is_file() and png.stat().st_size > 0
    rec = json.loads(js.read_text())
    assert rec["task"] == "reach" and rec["samples"] == N_SAMPLES
    np.testing.assert_allclose(rec["goal"], np.asarray(setup[2]) + [0.03, -0.03])
    for k in ("final_error", "contact_kept", "zmp_margin", "median_compute_ms", "any_nan"):
        assert k in rec["summary"]
    out = capsys.readouterr().out
    assert "final error" in out and "real-time factor" in out


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--samples", "0"], "--samples: must be > 0; got '0'"),
        (["--horizon", "-3"], "--horizon: must be > 0; got '-3'"),
        (["--sigma", "0"], "--sigma: must be > 0; got '0'"),
        (["--duration", "nan"], "--duration: must be > 0; got 'nan'"),
        (["--samples", "ten"], "got 'ten'"),
        (["--task", "custom"], "--goal"),
        (["--goal", "0", "1"], "only used with --task custom"),
        (["--model", "nope"], "invalid choice: 'nope'"),
    ],
)
def test_cli_bad_args(args, needle, capsys, tmp_path):
    with pytest.raises(SystemExit) as e:
        cli.main(["run", "--out", str(tmp_path), *args])
    assert e.value.code not in (0, None)
    assert needle in capsys.readouterr().err


@pytest.fixture(scope="module")
def mjx_episodes(setup):
    """Two MJX-plant episodes of 3 s in one compiled, vmapped program (shared by the tests
    below): the reach goal, and a goal 2 cm further along (+x, -z)."""
    robot, controller, _, _ = setup
    goal = cli.task_goal("reach", sim.base_xz(controller.base, robot.q0))
    goals = [np.asarray(goal), np.asarray(goal) + [0.02, -0.02]]
    batch = jax.tree.map(lambda *x: jnp.stack(x), *[controller.make_params(goal=g) for g in goals])
    keys = jax.random.split(jax.random.key(0), 2)
    return goals, sim.run_mjx_batch(controller, batch, keys, duration=3.0)


@pytest.mark.slow
def test_run_mjx_matches_mujoco(setup, mjx_episodes):
    """Task 1 (reach) on the MJX plant: the same outcome as on the MuJoCo C plant.

    Both plants come from the same MjModel, so they share the contact model; they differ in
    float precision (float32 vs float64) and solver details, and the controller's sampling
    then diverges. The stated tolerance: both succeed, and the final base positions agree
    within 2 mm (the success radius is 5 mm).
    """
    robot, controller, _, _ = setup
    goals, batch = mjx_episodes
    goal = goals[0]
    log = jax.tree.map(lambda x: x[0], batch)
    params = controller.make_params(goal=goal)
    ref = sim.run_mujoco(controller, params, duration=3.0)
    n = 600
    assert log.q.shape == (n, robot.nq) and log.tau.shape == (n, robot.nu)
    for name in sim.EpisodeLog._fields:
        if name != "ok":
            assert np.all(np.isfinite(getattr(log, name))), name
    s, s_ref = sim.summarize(log, robot, goal), sim.summarize(ref, robot, goal)
    for summary in (s, s_ref):
        assert summary["contact_kept"] and summary["all_ok"] and summary["zmp_inside"]
        assert summary["time_to_5mm"] is not None and summary["time_to_5mm"] <= 3.0
        assert summary["total_slip"] < 1e-3
    np.testing.assert_allclose(log.base_pos[-1], ref.base_pos[-1], atol=2e-3)


@pytest.mark.slow
def test_run_mjx_batch(setup, mjx_episodes):
    robot, _, _, _ = setup
    goals, log = mjx_episodes
    assert log.q.shape == (2, 600, robot.nq) and log.base_error.shape == (2, 600)
    assert np.all(np.isfinite(log.q)) and np.all(log.n_contacts > 0)
    start = log.base_pos[:, 0]
    np.testing.assert_allclose(
        log.base_error[:, 0], np.linalg.norm(np.subtract(goals, start), axis=1), atol=1e-6
    )
    # Each episode follows its own goal: the second one ends 2 cm further along (+x, -z).
    d = log.base_pos[1, -1] - log.base_pos[0, -1]
    assert d[0] > 0.01 and d[1] < -0.01
