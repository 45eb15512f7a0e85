"""The whole-body MPPI controller and the Eq 4 law: contract, validation, NaN handling."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mppi_jax.control import pd_feedforward
from mppi_jax.controller import ControllerConfig, make_controller, make_params, planar_base
from mppi_jax.cost import CostWeights


@pytest.fixture(scope="module")
def rail(robots):
    robot = robots["planar_leg", "float32"]
    ctrl = make_controller(robot, ControllerConfig())
    base = ctrl.base
    goal = (base.origin[0] + 0.03, base.origin[1] + robot.q0[base.z] - 0.03)
    return robot, ctrl, ctrl.make_params(goal=goal)


def test_planar_base(robots):
    b = planar_base(robots["planar_leg", "float32"])
    assert (b.x, b.z, b.pitch) == (0, 1, -1)
    f = planar_base(robots["planar_leg_free", "float32"])
    assert (f.x, f.z, f.pitch) == (0, 1, 2)
    np.testing.assert_allclose(b.origin, (0.0, 0.66428), atol=1e-9)


def test_eq4_law(robots):
    robot = robots["planar_leg", "float32"]
    q = jnp.asarray(robot.q0, jnp.float32)
    q_des = q.at[2].add(0.1)
    qd = jnp.zeros(robot.nv).at[3].set(2.0)
    tau = pd_feedforward(robot, jnp.array([1.0, 2.0, 3.0]), q_des, q, qd, 10.0, 0.5)
    np.testing.assert_allclose(tau, [1.0 + 10 * 0.1, 2.0 - 0.5 * 2.0, 3.0], rtol=1e-6)
    big = pd_feedforward(robot, jnp.array([500.0, -500.0, 500.0]), q, q, qd * 0, 0.0, 0.0)
    np.testing.assert_allclose(big, [80.0, -80.0, 40.0])


def test_step_contract(rail):
    robot, ctrl, params = rail
    state = ctrl.init(params, robot.q0, jax.random.key(0))
    q = jnp.asarray(robot.q0, jnp.float32)
    qd = jnp.zeros(robot.nv, jnp.float32)
    out, state1 = ctrl.step(params, state, q, qd)
    size = ctrl.step._cache_size()
    params2 = params._replace(goal=params.goal + 0.01, sigma=params.sigma * 2.0)
    out2, _ = ctrl.step(params2, state1, q + 0.001, qd)
    assert ctrl.step._cache_size() == size  # new values, no recompilation
    assert out2.tau_star.shape == (robot.nu,) and out2.tau_star.dtype == jnp.float32
    assert out.ok and np.all(np.isfinite(out.tau_star))
    assert np.all(np.abs(out.tau_star) <= robot.tau_limits[:, 1] + 1e-5)
    assert out.q_des.shape == (robot.nq,)
    # Determinism: the same key gives the same command.
    again, _ = ctrl.step(params, state, q, qd)
    np.testing.assert_array_equal(out.tau_star, again.tau_star)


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


def test_poster_variant_runs(robots):
    robot = robots["planar_leg", "float32"]
    cfg = ControllerConfig(num_samples=16, weighting="per_step", zmp_penalty="indicator")
    ctrl = make_controller(robot, cfg)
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
        (dict(zmp_penalty="box"), "zmp_penalty='box'"),
        (dict(weighting="x"), "weighting='x'"),
        (dict(stop_path="sometimes"), "stop_path='sometimes'"),
        (dict(scan_unroll=0), "scan_unroll=0"),
    ],
)
def test_bad_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ControllerConfig(**kwargs)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(goal=(0.1, 0.2, 0.3)), r"shape \(2,\)"),
        (dict(goal=(np.nan, 0.6)), "finite base position"),
        (dict(goal=(0.0, 0.6), sigma=0.0), "sigma=0.0"),
        (dict(goal=(0.0, 0.6), sigma=-1.0), "sigma=-1.0"),
        (dict(goal=(0.0, 0.6), sigma=float("inf")), "sigma=inf"),
        (dict(goal=(0.0, 0.6), temperature=0.0), "temperature=0.0"),
        (dict(goal=(0.0, 0.6), kp=-1.0), "kp=-1.0"),
        (dict(goal=(0.0, 0.6), weights=CostWeights(max_speed_x=-1.0)), "max_speed_x=-1.0"),
        (dict(goal=(0.0, 0.6), weights=CostWeights(zmp=float("nan"))), "zmp=nan"),
        (dict(goal=(0.0, 0.6), weights=CostWeights(goal=float("inf"))), "goal=inf"),
    ],
)
def test_bad_params(robots, kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_params(robots["planar_leg", "float32"], **kwargs)


def test_init_rejects_bad_state(rail):
    robot, ctrl, params = rail
    with pytest.raises(ValueError, match="initial q"):
        ctrl.init(params, np.full(robot.nq, np.nan), jax.random.key(0))


def test_stop_paths_agree(robots):
    """stop_path="always" (the held-joint model every tick, no lax.cond: what the sweeps use)
    gives the default "branch" path's command, at the stance and with the knee on its stop."""
    robot = robots["planar_leg", "float32"]
    q_stop = np.asarray(robot.q0, np.float32).copy()
    q_stop[3] = robot.mj_model.jnt_range[3, 0]  # the knee on its stop
    out = {}
    for path in ("branch", "always"):
        ctrl = make_controller(robot, ControllerConfig(num_samples=16, stop_path=path))
        params = ctrl.make_params(goal=(0.0, 0.85))
        for name, q in (("stance", robot.q0), ("stop", q_stop)):
            state = ctrl.init(params, q, jax.random.PRNGKey(0))
            o, _ = ctrl.step(params, state, q, np.zeros(robot.nv))
            out[path, name] = np.asarray(o.tau_star), np.asarray(o.q_des)
    for name in ("stance", "stop"):
        for a, b in zip(out["branch", name], out["always", name]):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5)
