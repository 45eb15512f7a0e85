"""Closed-loop simulation (mppi_jax.sim); the command line is tests/test_cli.py.

The controller is the one the task tests use (``robots.build`` caches it, so its step is
compiled once for the whole run); these tests are about the plumbing, not the control
quality. The MJX test compiles a whole episode (controller and plant in one XLA program) and
is marked ``slow``.
"""

import json

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mppi_jax import robots, sim
from mppi_jax.robots import planar_leg
from mppi_jax.sim import log as log_mod
from mppi_jax.sim.metrics import contact_metrics, run_metrics, time_to_within

DURATION = 0.3


@pytest.fixture(scope="module")
def setup():
    robot, fam, controller = robots.build("planar_leg", "hold")
    stance = fam.stance(robot)
    params = controller.make_params(**fam.scenario_params("hold", stance))
    return robot, controller, stance, params


@pytest.fixture(scope="module")
def stance_log(setup):
    robot, controller, _, params = setup
    return sim.run_mujoco(controller, params, duration=DURATION)


def test_run_mujoco_log(setup, stance_log):
    robot, controller, stance, params = setup
    log = stance_log
    n = int(round(DURATION / controller.config.dt))
    assert log.t.shape == (n,)
    np.testing.assert_allclose(np.diff(log.t), controller.config.dt)
    assert log.q.shape == (n, robot.nq) and log.qd.shape == (n, robot.nv)
    assert log.tau.shape == (n, robot.nu) and log.tau_star.shape == (n, robot.nu)
    assert log.position.shape == (n, 2) and log.support.shape == (n, 2)
    assert log.reference.shape == (n, 2)
    for name in sim.EpisodeLog._fields:
        arr = np.asarray(getattr(log, name))
        assert arr.shape[0] == n, name
        if name != "ok":
            assert np.all(np.isfinite(arr)), name
    # Row 0 is the initial state; the position is the task's observation of q.
    np.testing.assert_allclose(log.q[0], robot.q0)
    np.testing.assert_allclose(log.position[0], stance, atol=1e-12)
    np.testing.assert_allclose(
        log.position, planar_leg.base_xz(planar_leg.planar_base(robot), log.q)
    )
    assert log.foot_slip[0] == 0.0
    assert np.all(log.tau >= robot.tau_limits[:, 0]) and np.all(log.tau <= robot.tau_limits[:, 1])
    # The support band is the sole in the world at the start.
    np.testing.assert_allclose(log.support[0] - (log.zmp - log.zmp_local)[0], robot.sole)
    s = sim.summarize(log, robot, controller.task, params.task)
    assert s["success"] and s["criteria"] == "reach"
    assert s["contact_kept"] and s["all_ok"] and not s["any_nan"]
    assert s["final_error"] < 0.01
    assert s["total_slip"] < 1e-3 and s["max_lift"] < 1e-3
    # The plant carries the robot's weight (9 kg) on average.
    assert 60 < np.mean(log.normal_force) < 120
    assert np.all(log.compute_time > 0) and np.all(log.tick_time >= log.compute_time)
    assert s["median_compute_ms"] > 0 and s["realtime_factor"] > 0
    assert s["cost_per_tick"] > 0 and s["mean_cost_per_tick"] >= s["cost_per_tick"]
    json.dumps(s)  # serialisable


def _synthetic_log(n, dt=0.005):
    t = np.arange(n) * dt
    zmp = np.full(n, 0.05)
    zmp[10] = 0.14  # 10 mm from the toe at 0.15
    return sim.EpisodeLog(
        t=t,
        q=np.zeros((n, 5)),
        qd=np.zeros((n, 5)),
        tau=np.zeros((n, 3)),
        tau_star=np.zeros((n, 3)),
        reference=np.zeros((n, 2)),
        position=np.zeros((n, 2)),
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
        best_cost=np.full(n, 3.0),
        mean_cost=np.full(n, 5.0),
    )


def test_metrics_synthetic(setup):
    robot = setup[0]
    n = 400  # 2 s
    t = np.arange(n) * 0.005
    err = np.full(n, 0.002)
    err[:100] = np.linspace(0.05, 0.006, 100)  # above 5 mm until t = 0.5 s
    err[240] = 0.0055  # a blip at t = 1.2 s
    assert time_to_within(t, err, 5e-3) == pytest.approx(1.205)
    assert time_to_within(t, np.full(50, 1e-3), 5e-3) == 0.0
    late = err.copy()
    late[-1] = 0.01
    assert time_to_within(t, late, 5e-3) is None
    log = _synthetic_log(n)
    c = contact_metrics(log)
    assert c["contact_kept"] and c["zmp_inside"] and c["all_ok"] and not c["any_nan"]
    assert c["zmp_margin"] == pytest.approx(0.01)
    assert c["total_slip"] == pytest.approx(2e-4) and c["max_lift"] == pytest.approx(1e-5)
    assert c["ticks_no_contact"] == c["ticks_slip"] == c["ticks_lift"] == 0
    r = run_metrics(log, robot)
    assert r["median_compute_ms"] == pytest.approx(2.0)
    assert r["p99_compute_ms"] == pytest.approx(2.0) and r["max_compute_ms"] == pytest.approx(2.0)
    assert r["realtime_factor"] == pytest.approx(2.0)  # 2 s simulated in 1 s of wall time
    assert r["cost_per_tick"] == 3.0 and r["mean_cost_per_tick"] == 5.0
    # A lost contact; a ZMP outside; a NaN.
    nf = log.normal_force.copy()
    nf[5] = 0.0
    zmp = log.zmp.copy()
    zmp[7] = 0.2
    tau = log.tau.copy()
    tau[3, 1] = np.nan
    c2 = contact_metrics(log._replace(normal_force=nf, zmp=zmp, tau=tau))
    assert not c2["contact_kept"] and c2["ticks_no_contact"] == 1
    assert not c2["zmp_inside"] and c2["zmp_violations"] == 1
    assert c2["zmp_margin"] == pytest.approx(-0.05)
    assert c2["any_nan"]


def test_nan_guard(setup):
    """A non-finite command is never sent: the last finite one is, and the tick is not ok."""
    robot, controller, _, params = setup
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
    s = sim.summarize(log, robot, controller.task, params.task)
    assert not s["all_ok"] and not s["success"]  # a fallback tick is never reported as fine


def test_plot_episode(setup, stance_log, tmp_path):
    robot, _, stance, _ = setup
    path = sim.plot_episode(stance_log, robot, tmp_path / "sub" / "ep.png", target=stance)
    assert path.is_file() and path.stat().st_size > 10_000
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_render_video_without_gl(setup, stance_log, tmp_path, monkeypatch):
    def no_gl(*a, **k):
        raise mujoco.FatalError("an OpenGL platform library has not been loaded")

    monkeypatch.setattr(mujoco, "Renderer", no_gl)
    with pytest.raises(RuntimeError, match="MUJOCO_GL=egl.*libegl1.*libosmesa6"):
        sim.render_video(stance_log, setup[0], tmp_path / "v.mp4")


def test_named_tasks():
    st = (0.0, 0.66428)
    p = planar_leg.scenario_params
    np.testing.assert_allclose(p("reach", st)["goal"], [0.03, 0.63428])
    np.testing.assert_allclose(p("hold", st)["goal"], st)
    np.testing.assert_allclose(p("unreachable-up", st)["goal"], [0.0, 0.85])
    np.testing.assert_allclose(p("unreachable-forward", st)["goal"], [0.6, 0.60])
    np.testing.assert_allclose(p("custom", st, (0.1, 0.5))["goal"], [0.1, 0.5])
    circle = p("track-circle", st)
    assert circle["radius"] == 0.02 and circle["frequency"] == 0.5
    np.testing.assert_allclose(circle["points"], [st])
    steps = p("track-steps", st)
    assert len(steps["points"]) == len(steps["times"]) == 4
    with pytest.raises(ValueError, match="--goal"):
        p("custom", st)
    with pytest.raises(ValueError, match="unknown task 'jump'"):
        p("jump", st)
    assert set(robots.task_names()) == set(planar_leg.SCENARIOS)


def test_stop_early(setup):
    """`stop` ends the episode after the ticks done; the log holds them, whole."""
    robot, controller, _, params = setup
    asked = []

    def stop(k):
        asked.append(k)
        return k == 10

    log = sim.run_mujoco(controller, params, duration=0.2, stop=stop)
    assert asked == list(range(11))
    assert log.t.shape == (10,) and log.reference.shape == (10, 2)
    for name in sim.EpisodeLog._fields:
        assert np.shape(getattr(log, name))[0] == 10, name
    np.testing.assert_allclose(log.t, np.arange(10) * controller.config.dt)
    assert np.all(np.isfinite(log.q)) and np.all(log.n_contacts > 0)
    s = sim.summarize(log, robot, controller.task, params.task)
    assert s["ticks"] == 10 and s["contact_kept"]
    none = sim.run_mujoco(controller, params, duration=0.2, stop=lambda k: True)
    assert none.t.shape == (0,) and none.q.shape == (0, robot.nq)


def test_ctrl_c_keeps_the_ticks_done(setup):
    """A KeyboardInterrupt in the loop: EpisodeInterrupted with the finished ticks' log."""
    robot, controller, _, params = setup
    calls = {"n": 0, "at": 9}  # call 0 is the warm-up, call k + 1 is tick k

    def step(*a):
        calls["n"] += 1
        if calls["n"] == calls["at"] + 1:
            raise KeyboardInterrupt
        return controller.step(*a)

    with pytest.raises(sim.EpisodeInterrupted) as e:
        sim.run_mujoco(controller._replace(step=step), params, duration=0.2)
    assert isinstance(e.value, KeyboardInterrupt)  # uncaught, it stops a program as Ctrl-C does
    assert (e.value.ticks, e.value.planned) == (8, 40)
    assert "after 8 of 40 ticks" in str(e.value)
    log = e.value.log
    for name in sim.EpisodeLog._fields:
        assert np.shape(getattr(log, name))[0] == 8, name
    # The same ticks as an episode stopped there: the cut tick left no partial row.
    ref = sim.run_mujoco(controller, params, duration=0.2, stop=lambda k: k == 8)
    np.testing.assert_array_equal(log.q, ref.q)
    np.testing.assert_array_equal(log.tau, ref.tau)
    calls.update(n=0, at=0)  # during the warm-up (the compile): nothing done
    with pytest.raises(sim.EpisodeInterrupted) as e:
        sim.run_mujoco(controller._replace(step=step), params, duration=0.2)
    assert e.value.log is None and e.value.ticks == 0


def test_duration_below_one_tick(setup):
    _, controller, _, params = setup
    assert log_mod.num_ticks(0.005, 0.005) == 1 and log_mod.num_ticks(0.005, 0.0074) == 1
    with pytest.raises(ValueError, match=r"duration=0.004 s is shorter than one control tick "):
        log_mod.num_ticks(0.005, 0.004)
    for run in (sim.run_mujoco, sim.run_mjx):  # refused before the compile
        with pytest.raises(ValueError, match=r"one control tick \(dt=0.005 s\)"):
            run(controller, params, duration=0.001)


def test_foot_inside_the_floor(setup):
    robot, controller, _, params = setup
    q0 = robot.q0.copy()
    q0[1] -= 0.005  # the base's z slide: the whole leg 5 mm lower
    needle = r"inside the floor: site 'foot' 5.03 mm below 'floor', site 'heel' 5.03 mm"
    with pytest.raises(ValueError, match=needle):
        log_mod.check_start(robot, q0)
    for run in (sim.run_mujoco, sim.run_mjx):  # refused before the compile
        with pytest.raises(ValueError, match=needle):
            run(controller, params, duration=0.05, q0=q0)
    q0[1] = robot.q0[1] - 0.0009  # 0.93 mm: within the tolerance
    np.testing.assert_array_equal(log_mod.initial_q(robot, q0), q0)
    # The toe alone in the floor: the ankle pitched toe-down.
    q1 = robot.q0.copy()
    q1[4] += 0.05
    with pytest.raises(ValueError, match=r"site 'toe' \d+.\d+ mm below 'floor' \(more than 1 mm\)"):
        log_mod.check_start(robot, q1)


@pytest.mark.slow
def test_run_mjx(setup):
    """One MJX-plant episode: the log's shapes, and the stance held on real soft contacts."""
    robot, controller, stance, params = setup
    log = sim.run_mjx(controller, params, duration=0.5)
    n = 100
    assert log.q.shape == (n, robot.nq) and log.tau.shape == (n, robot.nu)
    for name in sim.EpisodeLog._fields:
        if name != "ok":
            assert np.all(np.isfinite(getattr(log, name))), name
    s = sim.summarize(log, robot, controller.task, params.task)
    assert s["contact_kept"] and s["all_ok"] and s["final_error"] < 0.005
    np.testing.assert_allclose(log.position[0], stance, atol=1e-6)
    one_tick = jax.device_get(
        controller.step(
            params,
            controller.init(params, robot.q0, jax.random.key(0)),
            robot.q0,
            np.zeros(robot.nv),
        )
    )[0]
    np.testing.assert_allclose(log.tau_star[0], one_tick.tau_star, rtol=1e-5, atol=1e-5)
