"""Disturbances (mppi_jax.sim.disturb) and the stress catalogue (mppi_jax.stress).

The disturbances are checked against MuJoCo directly (a push's impulse is the momentum it
adds, a model error changes only the plant's copy). The catalogue's episodes use the
controller the other tests compile (``robots.build`` caches it) over short durations: these
tests are about the harness, not about the control quality, which
``benchmarks/robustness.py`` measures.
"""

import math

import mujoco
import numpy as np
import pytest

from mppi_jax import robots as families
from mppi_jax import sim, stress
from mppi_jax.sim import disturb


@pytest.fixture(scope="module")
def rail():
    return stress.make_setup("planar_leg", "defaults")


def _free_air(robot):
    """The robot's model without gravity, lifted 1 m off the floor (no contact)."""
    m = robot.mj_model.__copy__()
    m.opt.gravity[:] = 0.0
    d = mujoco.MjData(m)
    d.qpos[:] = robot.q0
    d.qpos[1] += 1.0  # the base's z slide
    mujoco.mj_forward(m, d)
    return m, d


def _momentum(m, d):
    mujoco.mj_subtreeVel(m, d)
    return m.body_subtreemass[0] * d.subtree_linvel[0]


@pytest.mark.parametrize("duration", [0.005, 0.02, 0.023])
def test_push_adds_exactly_its_impulse(robots, duration):
    robot = robots[("planar_leg_free", "float64")]
    m, d = _free_air(robot)
    dt, sub = 0.005, 5
    impulse = (1.3, -0.4)
    hook = disturb.push_on_tick(robot, [disturb.Push(0.01, impulse, duration)], dt)
    p0 = _momentum(m, d)
    pushed = []
    for k in range(12):
        if np.any(d.xfrc_applied != 0.0):
            pushed.append(k)
        for _ in range(sub):
            mujoco.mj_step(m, d)
        hook(k, d, None, None, None)
    dp = _momentum(m, d) - p0
    # The slides x and z carry the whole robot: its linear momentum changes by the impulse
    # (to the integrator's error as the leg swings, O(dt) relative).
    np.testing.assert_allclose(dp[[0, 2]], impulse, rtol=2e-3, atol=1e-6)
    ticks = max(1, round(duration / dt))
    assert pushed == list(range(2, 2 + ticks))  # from t = 0.01 s, whole ticks
    assert np.all(d.xfrc_applied == 0.0)  # the window is over


def test_push_errors(robots):
    robot = robots[("planar_leg_free", "float64")]
    with pytest.raises(ValueError, match="at least one tick"):
        disturb.push_on_tick(robot, [disturb.Push(0.0, (1.0, 0.0))], 0.005)
    with pytest.raises(ValueError, match="no such body"):
        disturb.push_on_tick(robot, [disturb.Push(0.1, (1.0, 0.0), body="arm")], 0.005)
    with pytest.raises(ValueError, match="impulse"):
        disturb.push_on_tick(robot, [disturb.Push(0.1, (math.nan, 0.0))], 0.005)
    with pytest.raises(ValueError, match="duration"):
        disturb.push_on_tick(robot, [disturb.Push(0.1, (1.0, 0.0), duration=0.0)], 0.005)


def test_plant_model_changes_only_the_copy(robots):
    robot = robots[("planar_leg_free", "float64")]
    m0 = robot.mj_model
    mass0, fric0 = m0.body_mass.copy(), m0.geom_friction.copy()
    err = disturb.ModelError(
        mass_scale={"base": 0.8},
        payload=1.0,
        damping=0.5,
        frictionloss=0.2,
        ground_friction=0.5,
        torque_scale=0.7,
    )
    m = disturb.plant_model(robot, err)
    base = disturb.base_body(robot)
    assert m.body_mass[base] == pytest.approx(0.8 * mass0[base] + 1.0)
    assert np.all(m.geom_friction[:, 0] == 0.5)
    dofs = list(robot.actuated_dofs)
    np.testing.assert_allclose(m.dof_damping[dofs], 0.5)
    np.testing.assert_allclose(m.dof_frictionloss[dofs], 0.2)
    np.testing.assert_allclose(m.actuator_ctrlrange, 0.7 * robot.tau_limits)
    assert np.all(m.actuator_ctrllimited == 1)
    assert m.body_subtreemass[0] == pytest.approx(mass0.sum() - 0.2 * mass0[base] + 1.0)
    # the robot's own model is untouched
    np.testing.assert_array_equal(m0.body_mass, mass0)
    np.testing.assert_array_equal(m0.geom_friction, fric0)
    for bad, match in (
        (disturb.ModelError(mass_scale={"arm": 1.1}), "no body 'arm'"),
        (disturb.ModelError(mass_scale={"base": -1.0}), "must be > 0"),
        (disturb.ModelError(torque_scale=1.5), "torque_scale"),
        (disturb.ModelError(damping=-0.1), "damping"),
    ):
        with pytest.raises(ValueError, match=match):
            disturb.plant_model(robot, bad)


def test_sensor_delay_and_noise(robots):
    robot = robots[("planar_leg_free", "float64")]
    q = [np.full(robot.nq, float(k)) for k in range(4)]
    qd = [np.full(robot.nv, -float(k)) for k in range(4)]
    late = disturb.sensor(robot, disturb.Sensing(delay=1))
    seen = [late(k, q[k], qd[k]) for k in range(4)]
    assert [s[0][0] for s in seen] == [0.0, 0.0, 1.0, 2.0]
    assert [s[1][0] for s in seen] == [0.0, 0.0, -1.0, -2.0]
    noisy = disturb.sensor(robot, disturb.Sensing(q_noise=0.01, seed=3))
    draws = np.array([noisy(k, q[0], qd[0])[0] for k in range(2000)])
    act = list(robot.actuated_qpos)
    base = [i for i in range(robot.nq) if i not in act]
    assert np.std(draws[:, act], axis=0) == pytest.approx(0.01, rel=0.1)
    assert np.all(draws[:, base] == 0.0)  # no base noise asked for
    with pytest.raises(ValueError, match="delay"):
        disturb.sensor(robot, disturb.Sensing(delay=-1))
    with pytest.raises(ValueError, match="q_noise"):
        disturb.sensor(robot, disturb.Sensing(q_noise=math.inf))


def test_ankle_bound_is_the_lip_bound(robots):
    robot = robots[("planar_leg_free", "float64")]
    fwd, back = stress.ankle_bound(robot, robot.q0)
    m, d = robot.mj_model, mujoco.MjData(robot.mj_model)
    d.qpos[:] = robot.q0
    mujoco.mj_forward(m, d)
    mass = m.body_subtreemass[0]
    foot_z = d.site_xpos[robot.contact_sites[0]][2]  # the sole is flat on the floor
    omega = math.sqrt(np.linalg.norm(m.opt.gravity) / (d.subtree_com[0][2] - foot_z))
    # forward + backward = m omega (sole length); each is the CoM's distance to an edge
    assert fwd + back == pytest.approx(mass * omega * (robot.sole[1] - robot.sole[0]), rel=1e-6)
    assert fwd > back > 0  # the CoM is behind the sole's middle at the stance


def test_ankle_bound_spans_every_foot_down():
    """On both feet of the biped the bound runs to the front foot's toe and the rear one's
    heel, each foot's own sole (not the span's sole applied to each)."""
    from mppi_jax.robots import planar_biped as pb

    robot = pb.load_biped().double
    fwd, back = stress.ankle_bound(robot, robot.q0)
    m, d = robot.mj_model, mujoco.MjData(robot.mj_model)
    d.qpos[:] = robot.q0
    mujoco.mj_forward(m, d)
    x = [d.site_xpos[s][0] + np.asarray(robot.soles[i]) for i, s in enumerate(robot.contact_sites)]
    front, rear = max(v[1] for v in x), min(v[0] for v in x)
    mass, com, omega = families.planar_leg.defaults.pendulum(robot, robot.q0)
    assert fwd == pytest.approx(mass * omega * (front - com[0]), rel=1e-6)
    assert back == pytest.approx(mass * omega * (com[0] - rear), rel=1e-6)
    one = pb.load_biped().single[0]  # one foot down: its sole alone
    f1, b1 = stress.ankle_bound(one, one.q0)
    m1, _, w1 = families.planar_leg.defaults.pendulum(one, one.q0)
    assert f1 + b1 == pytest.approx(m1 * w1 * (one.sole[1] - one.sole[0]), rel=1e-6)


def test_run_mujoco_refuses_another_structure(rail):
    other = families.build("planar_leg_free", "reach")[0].mj_model
    params = rail.params((0.0, 0.0))
    with pytest.raises(ValueError, match="plant_model must have the robot's structure"):
        sim.run_mujoco(rail.controller, params, duration=0.1, plant_model=other)


def test_cases_judge_success_and_failure(rail):
    hold = stress.Case("hold", "hold", (0.0, 0.0), 0.4, "reach", reach_time=0.4)
    ok = stress.run_case(rail, hold, 0)
    assert ok["success"] and ok["reason"] == "" and ok["final_error"] < 5e-3, ok
    shove = hold._replace(pushes=(disturb.Push(0.05, (60.0, 0.0), 0.02),))
    bad = stress.run_case(rail, shove, 0)
    assert not bad["success"] and bad["reason"], bad
    heavy = hold._replace(criterion="near", tol=1e-2, error=disturb.ModelError(payload=1.0))
    r = stress.run_case(rail, heavy, 0)
    assert r["final_error"] != ok["final_error"]  # the plant really differs
    late = hold._replace(sensing=disturb.Sensing(delay=1))
    assert stress.run_case(rail, late, 0)["final_error"] != ok["final_error"]


@pytest.mark.slow
@pytest.mark.parametrize("error", ["base -15 %", "payload 1 kg"])
def test_free_leg_takes_out_a_model_error(error):
    """The free-pitch leg's defaults against a plant its model does not know: the Task 1
    goal within 1 cm (the disturbance observer; without one it ended 12 to 17 mm off)."""
    setup = stress.make_setup("planar_leg_free", "defaults")  # the cached defaults
    e = {
        "base -15 %": disturb.ModelError(mass_scale={"base": 0.85}),
        "payload 1 kg": disturb.ModelError(payload=1.0),
    }[error]
    case = stress.Case(error, "model", stress.TASK1, 4.0, "near", error=e, tol=1e-2)
    r = stress.run_case(setup, case, 0)
    assert r["success"] and r["final_error"] < 5e-3, r


def test_push_bisection_brackets(rail):
    pc = stress.PushCase("push", "hold", +1.0, 0.05, (0.0, 0.0), recover=0.3, iters=2)
    r = stress.run_push(rail, pc, 0, hi=80.0)
    assert not r["capped"] and r["failed_at"] is not None
    assert 0.0 <= r["impulse"] < r["failed_at"] <= 80.0
    assert r["failed_at"] - r["impulse"] == pytest.approx(80.0 / 4)
    assert r["ankle_bound"] > 0 and r["fraction"] == pytest.approx(r["impulse"] / r["ankle_bound"])


def test_catalogue_names_are_unique():
    for quick in (True, False):
        cases, pushes = stress.catalogue(quick)
        names = [c.name for c in cases] + [p.name for p in pushes]
        assert len(names) == len(set(names))
    with pytest.raises(ValueError, match="preset"):
        stress.make_setup("planar_leg", "tuned")


@pytest.mark.slow
def test_mjx_batch_matches_the_c_plant_under_a_push(rail):
    """A pushed and an unpushed episode in one MJX batch against the C plant's (same key):
    the base within 1e-5 m of the C plant's, the push visible, the rows judged alike."""
    from mppi_jax import stress_mjx

    push = disturb.Push(0.05, (4.0, 0.0), 0.02)
    hold = stress.Case("hold", "hold", (0.0, 0.0), 0.3, "reach", reach_time=0.3)
    jobs = [(hold._replace(pushes=(push,)), 0), (hold, 0)]
    got = {}
    for i, log, wall in stress_mjx._episodes(rail, jobs, batch=2):
        got[i] = log
        assert wall > 0
    dt = float(rail.controller.config.dt)
    params = rail.params(hold.goal)
    for i, pushes in ((0, [push]), (1, [])):
        hook = disturb.push_on_tick(rail.robot, pushes, dt) if pushes else None
        ref = sim.run_mujoco(rail.controller, params, duration=0.3, on_tick=hook)
        np.testing.assert_allclose(got[i].position, ref.position, atol=1e-5)
        np.testing.assert_allclose(got[i].normal_force, ref.normal_force, rtol=1e-3, atol=1e-2)
    moved = np.abs(got[0].position[:, 0] - got[1].position[:, 0]).max()
    assert moved > 1e-4, moved
    rows = stress_mjx.run_cases_mjx(rail, jobs, batch=2)  # the compiled program again
    assert [r["plant"] for r in rows] == ["mjx", "mjx"]
    assert rows[1]["success"] and rows[1]["final_error"] < 5e-3, rows[1]
    with pytest.raises(ValueError, match="needs the C plant"):
        stress_mjx.run_cases_mjx(rail, [(hold._replace(sensing=disturb.Sensing(delay=1)), 0)])


def test_mjx_push_search_reaches_the_bisections_resolution(rail, monkeypatch):
    """The batched k-ary push search, its episodes replaced by a threshold per seed: two
    rounds of 7 points bracket the threshold to 1/64 of the top, and a seed that recovers
    at the top is capped."""
    from mppi_jax import stress_mjx

    bound = 10.0
    threshold = {0: 3.3, 1: 11.9, 2: 99.0, 3: 0.1}  # seed 2 above the top (15 N s)
    monkeypatch.setattr(stress, "push_bound", lambda setup, pc, seed: bound)
    calls = []

    def episodes(setup, jobs, batch, fixed=False):
        assert fixed  # every round the same program
        calls.append(len(jobs))
        for i in range(len(jobs)):
            yield i, jobs[i], 0.0

    def case_row(setup, case, seed, job, wall, plant="c"):
        j = abs(case.pushes[0].impulse[0])
        ok = j < threshold[seed]
        return {"success": ok, "reason": "" if ok else f"fell at {j}"}

    monkeypatch.setattr(stress_mjx, "_episodes", episodes)
    monkeypatch.setattr(stress, "case_row", case_row)
    pc = stress.PushCase("push", "hold", -1.0, 1.0, (0.0, 0.0))
    rows = stress_mjx.run_pushes_mjx(rail, pc, list(threshold))
    assert calls == [8 * 4, 7 * 3]  # the capped seed skips the second round
    top = 1.5 * bound
    for r in rows:
        thr = threshold[r["seed"]]
        if thr > top:
            assert r["capped"] and r["impulse"] == top and r["failed_at"] is None
            continue
        assert not r["capped"] and r["impulse"] < thr <= r["failed_at"], r
        assert r["failed_at"] - r["impulse"] == pytest.approx(top / 64)
        assert r["failure"] == f"fell at {r['failed_at']}" and r["plant"] == "mjx"
        assert r["fraction"] == pytest.approx(r["impulse"] / bound)
    with pytest.raises(ValueError, match="points"):
        stress_mjx.run_pushes_mjx(rail, pc, [0], points=0)
