"""The generic controller and the task seam: contract, validation, NaN handling, named terms."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import mppi_jax as mj
from mppi_jax import robots
from mppi_jax.plant import PlantParams, eq4, make_plant_params
from mppi_jax.robots import planar_leg


@pytest.fixture(scope="module")
def rail():
    setup = robots.build("planar_leg", "reach")  # shared with the task tests: one compile
    robot, fam, ctrl = setup
    params = ctrl.make_params(**fam.scenario_params("reach", fam.stance(robot)))
    return robot, ctrl, params


def test_planar_base(robots):
    b = planar_leg.planar_base(robots["planar_leg", "float32"])
    assert (b.x, b.z, b.pitch) == (0, 1, -1) and not b.free_pitch
    f = planar_leg.planar_base(robots["planar_leg_free", "float32"])
    assert (f.x, f.z, f.pitch) == (0, 1, 2) and f.free_pitch
    np.testing.assert_allclose(b.origin, (0.0, 0.66428), atol=1e-9)


def test_eq4_law_numpy_and_jax(robots):
    robot = robots["planar_leg", "float32"]
    q = np.asarray(robot.q0, np.float32)
    q_des = q.copy()
    q_des[2] += 0.1
    qd = np.zeros(robot.nv, np.float32)
    qd[3] = 2.0
    gains = PlantParams(kp=np.full(3, 10.0), kd=np.full(3, 0.5))
    expect = [1.0 + 10 * 0.1, 2.0 - 0.5 * 2.0, 3.0]
    tau_np = eq4(robot, np.array([1.0, 2.0, 3.0]), q_des, q, qd, gains)
    assert isinstance(tau_np, np.ndarray)
    np.testing.assert_allclose(tau_np, expect, rtol=1e-6)
    tau_jx = jax.jit(lambda *a: eq4(robot, *a, gains))(
        jnp.array([1.0, 2.0, 3.0]), jnp.asarray(q_des), jnp.asarray(q), jnp.asarray(qd)
    )
    np.testing.assert_allclose(tau_jx, expect, rtol=1e-6)
    big = eq4(robot, np.array([500.0, -500.0, 500.0]), q, q, qd * 0, PlantParams(0.0, 0.0))
    np.testing.assert_allclose(big, [80.0, -80.0, 40.0])


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(kp=-1.0), "kp=-1.0"),
        (dict(kd=(1.0, 2.0)), "kd=.*3 of them"),
        (dict(kp=True), "not a bool"),
    ],
)
def test_bad_plant_params(robots, kw, match):
    with pytest.raises(ValueError, match=match):
        make_plant_params(robots["planar_leg", "float32"], **kw)


def test_step_contract(rail):
    robot, ctrl, params = rail
    state = ctrl.init(params, robot.q0, jax.random.key(0))
    q = jnp.asarray(robot.q0, jnp.float32)
    qd = jnp.zeros(robot.nv, jnp.float32)
    out, state1 = ctrl.step(params, state, q, qd)
    size = ctrl.step._cache_size()
    params2 = ctrl.make_params(goal=np.asarray(params.task.goal) + 0.01, sigma=0.1)
    out2, _ = ctrl.step(params2, state1, q + 0.001, qd)
    assert ctrl.step._cache_size() == size  # new values, no recompilation
    assert out2.tau_star.shape == (robot.nu,) and out2.tau_star.dtype == jnp.float32
    assert out.ok and np.all(np.isfinite(out.tau_star))
    assert np.all(np.abs(out.tau_star) <= robot.tau_limits[:, 1] + 1e-5)
    assert out.q_des.shape == (robot.nq,)
    # The reach goal is inside the workspace: the governor's reference is about the goal (its
    # two Gauss-Newton iterations a tick start from the measured pose).
    np.testing.assert_allclose(out.reference, params.task.goal, atol=1e-3)
    again, _ = ctrl.step(params, state, q, qd)  # the same key gives the same command
    np.testing.assert_array_equal(out.tau_star, again.tau_star)


def test_step_checks_shapes(rail):
    robot, ctrl, params = rail
    state = ctrl.init(params, robot.q0, jax.random.key(0))
    q, qd = np.asarray(robot.q0, np.float32), np.zeros(robot.nv, np.float32)
    with pytest.raises(ValueError, match=r"q has shape \(1,\); planar_leg needs \(5,\)"):
        ctrl.step(params, state, q[:1], qd)
    with pytest.raises(ValueError, match=r"qd has shape \(\); planar_leg needs \(5,\)"):
        ctrl.step(params, state, q, np.float32(0.0))


def test_nan_state_gives_flagged_finite_command(rail):
    robot, ctrl, params = rail
    state = ctrl.init(params, robot.q0, jax.random.key(1))
    q = jnp.asarray(robot.q0, jnp.float32)
    out, state = ctrl.step(params, state, q, jnp.zeros(robot.nv))
    bad = q.at[3].set(jnp.nan)
    out_bad, state_bad = ctrl.step(params, state, bad, jnp.zeros(robot.nv))
    assert not bool(out_bad.ok)
    assert np.all(np.isfinite(out_bad.tau_star)) and np.all(np.isfinite(out_bad.q_des))
    assert np.all(np.isfinite(state_bad.mppi.mean)) and np.all(np.isfinite(state_bad.last_q))


def test_cost_is_the_weighted_sum_of_named_terms(rail):
    """The controller's cost of a rollout is sum(weights[name] * term), term by term, and the
    named terms of cost_terms add up to the MPPI cost of the same controls."""
    robot, ctrl, params = rail
    state = ctrl.init(params, robot.q0, jax.random.key(0))
    q, qd = np.asarray(robot.q0, np.float32), np.zeros(robot.nv, np.float32)
    u = 0.5 * jax.random.normal(jax.random.key(3), (ctrl.config.horizon, robot.nu))
    terms = ctrl.cost_terms(params, state, q, qd, u)
    assert {"goal", "velocity", "zmp", "unilateral", "friction", "limits"} <= set(terms)
    assert "terminal" in terms and "pitch" not in terms  # the rail's pitch is held
    for name, v in terms.items():
        assert v.shape == (ctrl.config.horizon,) and np.all(np.isfinite(v)), name
    # Doubling one weight doubles its term and nothing else.
    w2 = {**{k: float(v) for k, v in params.task.weights.items()}, "goal": 2e4}
    p2 = ctrl.make_params(goal=params.task.goal, weights=w2)
    terms2 = ctrl.cost_terms(p2, state, q, qd, u)
    np.testing.assert_allclose(terms2["goal"], 2 * terms["goal"], rtol=1e-6)
    np.testing.assert_allclose(terms2["zmp"], terms["zmp"], rtol=1e-6)
    # The MPPI cost of a rollout is the sum of its terms: a controller with one sample and
    # no noise rolls out exactly the mean.
    one = mj.make_controller(robot, ctrl.task, mj.ControllerConfig(num_samples=1))
    p1 = one.make_params(goal=params.task.goal, sigma=1e-7)
    s1 = one.init(p1, robot.q0, jax.random.key(0))
    s1 = s1._replace(mppi=s1.mppi._replace(mean=jnp.asarray(u, jnp.float32)))
    out, _ = one.step(p1, s1, q, qd)
    total = sum(np.sum(np.asarray(v)) for v in one.cost_terms(p1, s1, q, qd, u).values())
    np.testing.assert_allclose(out.best_cost, total, rtol=1e-4)


def test_poster_variant_runs(robots):
    """The poster's literal setting: per-step weights (its Eq 1), the ZMP indicator (Eq 2)."""
    robot = robots["planar_leg", "float32"]
    task = planar_leg.goal_task(robot, zmp="indicator")
    ctrl = mj.make_controller(
        robot, task, mj.ControllerConfig(num_samples=16, weighting="per_step")
    )
    p = ctrl.make_params(goal=(0.0, 0.64))
    state = ctrl.init(p, robot.q0, jax.random.key(2))
    out, _ = ctrl.step(p, state, jnp.asarray(robot.q0, jnp.float32), jnp.zeros(robot.nv))
    assert out.ok and np.all(np.isfinite(out.tau_star))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(num_samples=0), "num_samples=0"),
        (dict(horizon=-1), "horizon=-1"),
        (dict(dt=0.0), "dt=0.0"),
        (dict(dt=float("nan")), "dt=nan"),
        (dict(weighting="x"), "weighting='x'"),
        (dict(joint_stops="sometimes"), "joint_stops='sometimes'"),
        (dict(scan_unroll=0), "scan_unroll=0"),
        (dict(sample_devices=0), "sample_devices=0"),
    ],
)
def test_bad_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        mj.ControllerConfig(**kwargs)


def test_config_starts_no_backend():
    """Building a config touches no device (XLA flags set afterwards still apply)."""
    import subprocess
    import sys

    code = (
        "import mppi_jax as mj; from jax._src import xla_bridge as xb; "
        "mj.ControllerConfig(num_samples=8, sample_devices=None); "
        "print(xb.backends_are_initialized())"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().endswith("False")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(goal=(0.1, 0.2, 0.3)), r"shape \(2,\)"),
        (dict(goal=(np.nan, 0.6)), "finite base position"),
        (dict(goal=(1e39, 0.6)), "finite in float32"),
        (dict(goal=(True, False)), "real numbers of shape"),
        (dict(goal="0 0.6"), "real numbers of shape"),
        (dict(goal=(0.0, 0.6), sigma=0.0), r"sigma\[0\]=0.0"),
        (dict(goal=(0.0, 0.6), sigma=-1.0), r"sigma\[0\]=-1.0"),
        (dict(goal=(0.0, 0.6), sigma=float("inf")), r"sigma\[0\]=inf"),
        (dict(goal=(0.0, 0.6), temperature=0.0), "temperature=0.0"),
        (dict(goal=(0.0, 0.6), temperature=1e-46), "underflows to 0 in float32"),
        (dict(goal=(0.0, 0.6), weights={"goal": 1e39}), "weight goal=1e\\+39 .* float32"),
        (dict(goal=(0.0, 0.6), weights={"zmp": float("nan")}), "weight zmp=nan"),
        (dict(goal=(0.0, 0.6), weights={"gaol": 1.0}), r"unknown cost weights \['gaol'\]"),
        (dict(goal=(0.0, 0.6), settings={"max_speed_x": -1.0}), "max_speed_x=-1.0"),
        (dict(goal=(0.0, 0.6), settings={"mu": True}), "mu=True must be a real number"),
        (dict(goal=(0.0, 0.6), governor={"ref_speed": -1.0}), "ref_speed=-1.0"),
    ],
)
def test_bad_params(rail, kwargs, match):
    with pytest.raises(ValueError, match=match):
        rail[1].make_params(**kwargs)


def test_init_rejects_bad_state(rail):
    robot, ctrl, params = rail
    with pytest.raises(ValueError, match="initial q"):
        ctrl.init(params, np.full(robot.nq, np.nan), jax.random.key(0))


@pytest.mark.slow
def test_joint_stop_paths_agree(robots):
    """joint_stops="always" (the held-joint model every tick, no lax.cond: what the sweeps use)
    gives the default "branch" path's command, at the stance and with the knee on its stop."""
    robot = robots["planar_leg", "float32"]
    task = planar_leg.goal_task(robot)
    q_stop = np.asarray(robot.q0, np.float32).copy()
    q_stop[3] = robot.mj_model.jnt_range[3, 0]  # the knee on its stop
    out = {}
    for path in ("branch", "always"):
        ctrl = mj.make_controller(
            robot, task, mj.ControllerConfig(num_samples=16, joint_stops=path)
        )
        params = ctrl.make_params(goal=(0.0, 0.85))
        for name, q in (("stance", robot.q0), ("stop", q_stop)):
            state = ctrl.init(params, q, jax.random.PRNGKey(0))
            o, _ = ctrl.step(params, state, q, np.zeros(robot.nv))
            out[path, name] = np.asarray(o.tau_star), np.asarray(o.q_des)
    for name in ("stance", "stop"):
        for a, b in zip(out["branch", name], out["always", name]):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)


def test_add_terms(rail):
    """A user's own term goes into an existing task: named, weighted, validated."""
    robot, ctrl, params = rail

    def speed(params, ref, step):
        return jnp.sum(jnp.square(step.x.qd[:2]))

    task = mj.add_terms(ctrl.task, {"speed": speed}, {"speed": 50.0})
    p = task.make_params(goal=(0.03, 0.63))
    assert float(p.weights["speed"]) == 50.0 and "goal" in p.weights
    p = task.make_params(goal=(0.03, 0.63), weights={"speed": 5.0, "goal": 2e4})
    assert float(p.weights["speed"]) == 5.0 and float(p.weights["goal"]) == 2e4
    with pytest.raises(ValueError, match="weight speed=-1.0"):
        task.make_params(goal=(0.03, 0.63), weights={"speed": -1.0})
    with pytest.raises(ValueError, match="already cost terms"):
        mj.add_terms(ctrl.task, {"goal": speed}, {"goal": 1.0}).make_params(goal=(0.0, 0.6))
    with pytest.raises(ValueError, match="same terms"):
        mj.add_terms(ctrl.task, {"speed": speed}, {})


def test_nan_parameter_gives_flagged_finite_command_and_recovers(rail):
    """A NaN that reaches the mean (here from a zero temperature built by hand, past
    make_params' checks: the weights are 0/0) gives a finite, flagged command and a reset
    mean; the next clean tick is clean again."""
    robot, ctrl, params = rail
    state = ctrl.init(params, robot.q0, jax.random.key(4))
    q, qd = np.asarray(robot.q0, np.float32), np.zeros(robot.nv, np.float32)
    bad = params._replace(temperature=jnp.zeros((), jnp.float32))
    out, state = ctrl.step(bad, state, q, qd)
    assert not bool(out.ok)
    assert np.all(np.isfinite(out.tau_star)) and np.all(np.isfinite(out.q_des))
    assert np.all(np.asarray(state.mppi.mean) == 0.0)
    out, state = ctrl.step(params, state, q, qd)
    assert bool(out.ok) and np.all(np.isfinite(out.tau_star))
    assert np.all(np.isfinite(state.mppi.mean))


def test_memory_estimate_and_refusal(robots):
    """The estimate bounds XLA's own account of the compiled step from above (within 25 %),
    and a tick far too large is refused before anything compiles, naming what fits."""
    robot = robots["planar_leg", "float32"]
    task = planar_leg.goal_task(robot)
    cfg = mj.ControllerConfig(num_samples=2000, horizon=5)
    ctrl = mj.make_controller(robot, task, cfg)
    p = ctrl.make_params(goal=(0.03, 0.63))
    st = ctrl.init(p, robot.q0, jax.random.key(0))
    q, qd = np.asarray(robot.q0, np.float32), np.zeros(robot.nv, np.float32)
    used = ctrl.step.lower(p, st, q, qd).compile().memory_analysis().temp_size_in_bytes
    est = mj.memory.memory_estimate(robot, cfg)
    assert used <= est <= 1.25 * used, (used, est)
    huge = mj.ControllerConfig(num_samples=10**9, horizon=50)
    with pytest.raises(
        ValueError, match=r"N=1000000000, T=50 needs about .* GiB.*at most about N="
    ):
        mj.make_controller(robot, task, huge)


def test_inspect_a_rollout(rail):
    """The planned motion, whole: the states, positions and terms of one rollout of the mean."""
    robot, ctrl, params = rail
    state = ctrl.init(params, robot.q0, jax.random.key(0))
    q, qd = np.asarray(robot.q0, np.float32), np.zeros(robot.nv, np.float32)
    out, state = ctrl.step(params, state, q, qd)
    r = ctrl.inspect(params, state, q, qd, state.mppi.mean)
    T = ctrl.config.horizon
    assert r.q.shape == (T, robot.nq) and r.position.shape == (T, 2) and r.zmp.shape == (T, 3)
    assert np.all(np.isfinite(r.q)) and np.all(r.fz > 0)
    np.testing.assert_allclose(r.position, planar_leg.base_xz(planar_leg.planar_base(robot), r.q))
    # The first step of the mean's rollout is the command's prediction, q_des (the step that
    # produced the mean already shifted it by one: roll out the unshifted one instead).
    u = jnp.concatenate(
        [(out.tau_star - mj.static_torques(robot, q)[0])[None], state.mppi.mean[:-1]]
    )
    r0 = ctrl.inspect(params, state, q, qd, u)
    np.testing.assert_allclose(r0.q[0], out.q_des, atol=1e-5)
    assert set(r.terms) == set(ctrl.cost_terms(params, state, q, qd, state.mppi.mean))


def test_rollout_dt(robots):
    """A longer model step over the horizon: the rollouts take it (Eq 3 stepped at 20 ms)."""
    robot = robots["planar_leg", "float32"]
    task = planar_leg.goal_task(robot)
    q, qd = np.asarray(robot.q0, np.float32), np.zeros(robot.nv, np.float32)
    ctrl = mj.make_controller(robot, task, mj.ControllerConfig(num_samples=16, rollout_dt=0.02))
    params = ctrl.make_params(goal=(0.03, 0.63))
    state = ctrl.init(params, q, jax.random.key(0))
    u = jnp.asarray(np.random.default_rng(0).normal(0.0, 2.0, (ctrl.config.horizon, robot.nu)))
    r = ctrl.inspect(params, state, q, qd, u.astype(jnp.float32))
    tau_ff = mj.static_torques(robot, q)[0]
    lim = robot.tau_limits
    x = mj.State(jnp.asarray(q), jnp.asarray(qd))
    for k in range(ctrl.config.horizon):
        x, _ = mj.step(robot, x, jnp.clip(tau_ff + u[k], lim[:, 0], lim[:, 1]), 0.02)
        np.testing.assert_allclose(r.q[k], x.q, atol=2e-5)
    with pytest.raises(ValueError, match="rollout_dt=0.001"):
        mj.ControllerConfig(rollout_dt=0.001)


def test_disturbance_observer_learns_a_constant_force():
    """Against a plant that is the model plus an unknown constant generalised force, the
    observer's estimate moves the model as that force does, and the prediction error goes."""
    robot, fam, ctrl = robots.build("planar_leg_free", "reach")  # the defaults, compiled once
    cfg = ctrl.config
    params = ctrl.make_params(goal=fam.stance(robot))
    q = jnp.asarray(robot.q0, jnp.float32)
    state = ctrl.init(params, q, jax.random.key(0))
    assert float(jnp.abs(state.disturbance).max()) == 0.0 and float(state.predicted) == 0.0
    # A payload-like force on the base's vertical dof and a moment on its pitch.
    d_true = jnp.zeros(robot.nv, jnp.float32).at[1].set(-8.0).at[2].set(0.5)
    x = mj.State(q, jnp.zeros(robot.nv, jnp.float32))
    errors = []
    ticks = int(12 * cfg.observer_time / cfg.dt)  # twelve observer time constants
    for _ in range(ticks):
        out, state = ctrl.step(params, state, x.q, x.qd)
        x, _ = mj.step(robot, x, out.tau_star, cfg.dt, force=d_true)
        errors.append(float(jnp.abs(x.qd - state.qd_predicted).max()))
    assert errors[-1] < 1e-3 * max(errors[:3]) + 1e-4, (errors[:3], errors[-1])
    # Only the part of the force that moves the robot is seen (the ground takes the rest):
    # the model with the estimate accelerates as the plant does.
    tau = jnp.asarray(mj.static_torques(robot, x.q)[0])
    a_true = mj.contact_dynamics(robot, x.q, x.qd, tau, force=d_true).qdd
    a_est = mj.contact_dynamics(robot, x.q, x.qd, tau, force=state.disturbance).qdd
    np.testing.assert_allclose(a_est, a_true, atol=2e-3 * float(jnp.abs(a_true).max()) + 1e-4)
    # The holding torque includes it: the plant stays still under the command with u = 0.
    tau_hold = mj.static_torques(robot, x.q, state.disturbance)[0]
    a_hold = mj.contact_dynamics(robot, x.q, 0 * x.qd, tau_hold, force=d_true).qdd
    assert float(jnp.abs(a_hold).max()) < 1e-2
    # A NaN measurement moves no estimate.
    _, bad = ctrl.step(params, state, x.q.at[0].set(jnp.nan), x.qd)
    np.testing.assert_array_equal(bad.disturbance, state.disturbance)


def test_no_observer_keeps_the_estimate_zero(rail):
    robot, ctrl, params = rail
    # (The one-sample controller of test_cost_is_the_weighted_sum_of_named_terms: the same
    # program, from the session's compilation cache.)
    plain = mj.make_controller(robot, ctrl.task, mj.ControllerConfig(num_samples=1))
    state = plain.init(params, robot.q0, jax.random.key(0))
    qd = jnp.full(robot.nv, 0.1, jnp.float32)
    for _ in range(3):
        _, state = plain.step(params, state, jnp.asarray(robot.q0, jnp.float32), qd)
    assert float(jnp.abs(state.disturbance).max()) == 0.0 and float(state.predicted) == 1.0
    with pytest.raises(ValueError, match="observer_time=0.001"):
        mj.ControllerConfig(observer_time=0.001)
    with pytest.raises(ValueError, match="observer_time=nan"):
        mj.ControllerConfig(observer_time=float("nan"))
    with pytest.raises(ValueError, match="zero_samples=100 must be less than num_samples=100"):
        mj.ControllerConfig(zero_samples=100)
    with pytest.raises(ValueError, match="zero_samples=-1"):
        mj.ControllerConfig(zero_samples=-1)
    # The family's defaults: the pendulum time constant at the stance.
    t_p = 1.0 / planar_leg.defaults.pendulum(robot)[2]
    assert ctrl.config.observer_time == pytest.approx(t_p)
    assert planar_leg.default_observer_time(robot) == pytest.approx(t_p)


def test_goal_task_noise_scale_follows_what_is_left_to_do():
    """At rest at the goal the noise is the floor; a push (a base velocity) or a far goal
    makes it whole at once; noise_floor = 1 turns the scaling off. The scale is the
    capture point's distance from the target over noise_length, clipped to [floor, 1]."""
    robot, fam, ctrl = robots.build("planar_leg_free", "reach")  # the defaults, compiled once
    stance = np.asarray(fam.stance(robot), float)
    q = jnp.asarray(robot.q0, jnp.float32)
    rest = jnp.zeros(robot.nv, jnp.float32)
    settings = fam.default_settings(robot)
    floor, length = settings["noise_floor"], settings["noise_length"]
    assert 0 < floor < 1 and 0.01 < length < 0.05  # 2.3 cm on this leg

    def scale(goal, qd, **kw):
        params = ctrl.make_params(goal=goal, **kw)
        state = ctrl.init(params, q, jax.random.key(0))
        out, _ = ctrl.step(params, state, q, qd)
        return float(out.noise_scale), out

    s_rest, out_rest = scale(stance, rest)
    assert s_rest == pytest.approx(floor)
    push = rest.at[0].set(0.2)  # 0.2 m/s forward: its capture point 3 cm ahead
    assert scale(stance, push)[0] == 1.0
    assert scale(stance + [0.1, 0.0], rest)[0] == 1.0
    # Half the length away (the governor holds this near goal as it is): half the noise.
    omega = fam.defaults.pendulum(robot)[2]
    mid = scale(stance + [0.5 * length, 0.0], rest)[0]
    assert mid == pytest.approx(0.5, abs=0.02), (mid, omega)
    s_off, out_off = scale(stance, rest, settings={"noise_floor": 1.0})
    assert s_off == 1.0
    # Less noise, a narrower spread of the sample costs (same key, same state).
    assert float(out_rest.cost_spread) < 0.5 * float(out_off.cost_spread)
    # Nor more than the room the CoP has: the CoM 2.3 cm in from the heel after a push back
    # (a logged state), a far goal: the scale is that room less the ZMP margin, over the
    # length (CoM and sole from MuJoCo C).
    q_back = np.array([-0.066, -0.045, -0.011, -0.716, 1.224, -0.497])
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = q_back
    mujoco.mj_kinematics(m, d)
    com = np.sum(m.body_mass[:, None] * d.xipos, axis=0) / np.sum(m.body_mass)
    site = int(robot.contact_sites[0])
    along = d.site_xmat[site].reshape(3, 3)[0, 0] * (com[0] - d.site_xpos[site][0])
    heel, toe = robot.sole
    room = min(along - heel, toe - along) - settings["zmp_margin"]
    assert 0.3 * length < room < length
    q_b = jnp.asarray(q_back, jnp.float32)
    params = ctrl.make_params(goal=stance + [0.1, 0.0])
    out, _ = ctrl.step(params, ctrl.init(params, q_b, jax.random.key(0)), q_b, rest)
    assert float(out.noise_scale) == pytest.approx(room / length, abs=1e-3)
