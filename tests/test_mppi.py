"""Tests of the generic MPPI optimizer (mppi_jax.mppi) against plain NumPy references."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from mppi_jax import mppi

N, T, NU = 32, 5, 3
U_STAR = np.array([2.0, -1.5, 1.0], np.float32)

# Python-side trace counter: incremented each time JAX traces the quadratic rollout.
TRACES = {"quadratic": 0}


def quadratic_rollout(x0, u):
    """Cost sum_k x0 * ||u_k - u_star||^2; x0 is a traced scale (nan -> every cost is nan)."""
    TRACES["quadratic"] += 1
    c = x0 * jnp.sum(jnp.square(u - U_STAR), axis=1)
    return c, {"u": u, "c": c}


def KEY(seed):
    """PRNG key for the tests. The "rbg" generator compiles ~3x faster on CPU than the default
    threefry (whose XLA compile dominates these tiny programs); the code is key-agnostic."""
    return jax.random.key(seed, impl="rbg")


def key_data(tree):
    """Typed PRNG keys -> their uint32 data, so that NumPy can compare whole outputs."""

    def f(x):
        return jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else x

    return jax.tree_util.tree_map(f, tree)


def np_softmin(S, lam):
    S = np.asarray(S, np.float64)
    e = np.exp(-(S - S.min()) / lam)
    return e / e.sum()


def random_problem(seed, n=N, t=T, nu=NU):
    rng = np.random.default_rng(seed)
    mean = rng.normal(size=(t, nu)).astype(np.float32)
    eps = (0.4 * rng.normal(size=(n, t, nu))).astype(np.float32)
    costs = rng.uniform(0.0, 2.0, size=(n, t)).astype(np.float32)
    return mean, eps, costs


@pytest.fixture(scope="module")
def configs():
    return {
        w: mppi.MPPIConfig(num_samples=N, horizon=T, nu=NU, weighting=w) for w in mppi.WEIGHTINGS
    }


# step jitted directly, with the config and the rollout function static (the documented way).
J_STEP = jax.jit(mppi.step, static_argnames=("config", "rollout_fn"))


@pytest.fixture(scope="module")
def steps(configs):
    """One jitted step per weighting, compiled once for the whole module: "trajectory" through
    make_step, "per_step" through J_STEP, so that both routes are exercised."""
    per_step = configs["per_step"]
    return {
        "trajectory": mppi.make_step(configs["trajectory"], quadratic_rollout),
        "per_step": lambda p, s, x0: J_STEP(per_step, p, s, quadratic_rollout, x0),
    }


# ---------------------------------------------------------------- 1. trajectory weighting


@pytest.mark.parametrize("lam", [0.1, 1.0, 5.0])
def test_trajectory_weights_match_numpy(configs, lam):
    cfg = configs["trajectory"]
    _, _, costs = random_problem(1)
    params = mppi.make_params(cfg, temperature=lam)
    w, total = mppi.weights(cfg, params, costs)
    S = costs.astype(np.float64).sum(axis=1)
    assert w.shape == (N,)
    np.testing.assert_allclose(total, S, rtol=1e-6)
    np.testing.assert_allclose(w, np_softmin(S, lam), rtol=2e-5, atol=1e-7)
    assert float(jnp.sum(w)) == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("lam", [0.1, 0.5])
def test_relative_temperature_matches_numpy(lam):
    """temperature_scale="relative": lambda_eff = lambda * (median S - min S), so scaling
    every cost by a constant leaves the weights unchanged."""
    cfg = mppi.MPPIConfig(num_samples=N, horizon=T, nu=NU, temperature_scale="relative")
    _, _, costs = random_problem(2)
    params = mppi.make_params(cfg, temperature=lam)
    w, _ = mppi.weights(cfg, params, costs)
    S = costs.astype(np.float64).sum(axis=1)
    np.testing.assert_allclose(
        w, np_softmin(S, lam * (np.median(S) - S.min())), rtol=2e-5, atol=1e-7
    )
    w_scaled, _ = mppi.weights(cfg, params, 1000.0 * costs)
    np.testing.assert_allclose(w_scaled, w, rtol=1e-4, atol=1e-7)
    with pytest.raises(ValueError, match="temperature_scale='hot'"):
        mppi.MPPIConfig(temperature_scale="hot")


@pytest.mark.parametrize("lam, gamma", [(0.5, 0.0), (0.5, 0.7), (2.0, 0.3)])
def test_trajectory_update_matches_numpy_with_control_cost(configs, lam, gamma):
    cfg = configs["trajectory"]
    mean, eps, costs = random_problem(2)
    sigma = np.array([0.3, 0.5, 0.8])
    params = mppi.make_params(cfg, sigma=sigma, temperature=lam, control_cost=gamma)
    state = mppi.init(cfg, mean, KEY(0))
    new_mean, opt_state, w, total = mppi.update(cfg, params, state, eps, costs)

    m, e = mean.astype(np.float64), eps.astype(np.float64)
    ctrl = np.array([gamma * lam * np.sum(m * e[n] / sigma**2) for n in range(N)])
    S = costs.astype(np.float64).sum(axis=1) + ctrl
    w_ref = np_softmin(S, lam)
    delta_ref = np.einsum("n,ntu->tu", w_ref, e)
    assert opt_state == ()
    np.testing.assert_allclose(total, S, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(w, w_ref, rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(new_mean - mean, delta_ref, rtol=1e-4, atol=1e-6)
    if gamma > 0:  # the control-cost term really changes the weights
        assert not np.allclose(w_ref, np_softmin(costs.sum(axis=1), lam), atol=1e-3)


# ---------------------------------------------------------------- 2. per-step (poster's Eq 1)


def poster_eq1(eps, costs):
    """Literal Eq 1: u_k += sum_n w_{n,k} eps_{n,k}, w from exp(-S~_{n,k+1}), lambda = 1."""
    n_s, t_h, nu = eps.shape
    W = np.zeros((t_h, n_s))
    delta = np.zeros((t_h, nu))
    for k in range(t_h):
        S = np.zeros(n_s)
        for n in range(n_s):
            S[n] = sum(float(costs[n, j]) for j in range(k + 1))  # S~_{n,k+1}
        denom = sum(math.exp(-S[m]) for m in range(n_s))
        for n in range(n_s):
            W[k, n] = math.exp(-S[n]) / denom
            delta[k] += W[k, n] * eps[n, k].astype(np.float64)
    return W, delta


def test_per_step_weights_and_update_match_poster_eq1(configs):
    cfg = configs["per_step"]
    mean, eps, costs = random_problem(3)
    # temperature and control cost must be ignored by "per_step"
    params = mppi.make_params(cfg, sigma=0.4, temperature=7.0, control_cost=3.0)
    W_ref, delta_ref = poster_eq1(eps, costs)

    w, total = mppi.weights(cfg, params, costs)
    assert w.shape == (T, N)
    np.testing.assert_allclose(w, W_ref, rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(total, costs.astype(np.float64).sum(axis=1), rtol=1e-6)

    state = mppi.init(cfg, mean, KEY(0))
    new_mean, _, w2, _ = mppi.update(cfg, params, state, eps, costs)
    np.testing.assert_allclose(w2, W_ref, rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(new_mean - mean, delta_ref, rtol=1e-4, atol=1e-6)


# ---------------------------------------------------------------- 3. convergence


@pytest.mark.parametrize("weighting", mppi.WEIGHTINGS)
def test_quadratic_problem_converges(configs, steps, weighting):
    cfg, f = configs[weighting], steps[weighting]
    params = mppi.make_params(cfg, sigma=0.5, temperature=1.0)
    state = mppi.init(cfg, jnp.zeros(NU), KEY(42))
    errs = [float(np.linalg.norm(state.mean - U_STAR))]
    for _ in range(30):
        action, state, info = f(params, state, 1.0)
        errs.append(float(np.linalg.norm(state.mean - U_STAR)))
    errs = np.array(errs)
    assert errs[-1] < errs[0] / 5, errs
    assert errs[10] < errs[0] / 2, errs
    assert errs[:10].mean() > errs[10:20].mean() > 0.0, errs
    assert errs[:10].mean() > 2 * errs[-10:].mean(), errs
    assert float(np.linalg.norm(action - U_STAR)) < 0.5 * float(np.linalg.norm(U_STAR))
    assert float(info.finite_fraction) == 1.0
    assert 1.0 <= float(info.ess) <= N
    assert float(info.best_cost) <= float(info.mean_cost)
    assert info.aux["u"].shape == (N, T, NU) and info.aux["c"].shape == (N, T)


# ---------------------------------------------------------------- 4. limits


@pytest.mark.parametrize("weighting", mppi.WEIGHTINGS)
def test_samples_and_mean_respect_limits(configs, weighting):
    cfg = configs[weighting]
    lo, hi = np.array([-0.1, -1.0, 0.0]), np.array([0.1, 1.0, 0.5])
    params = mppi.make_params(cfg, sigma=2.0, u_min=lo, u_max=hi)
    mean = jnp.broadcast_to(jnp.array([0.05, 0.9, 0.0]), (T, NU))
    eps, controls = mppi.sample(cfg, params, mean, KEY(1))
    assert eps.shape == controls.shape == (N, T, NU)
    assert np.all(controls >= lo.astype(np.float32)) and np.all(controls <= hi.astype(np.float32))
    assert np.any(controls == lo.astype(np.float32)) and np.any(controls == hi.astype(np.float32))
    np.testing.assert_allclose(eps, controls - mean, atol=1e-7)  # the effective noise

    state = mppi.init(cfg, mean, KEY(0))
    costs = jnp.sum(jnp.square(controls - 10.0), axis=2)  # pulls towards +10, beyond u_max
    new_mean, *_ = mppi.update(cfg, params, state, eps, costs)
    assert np.all(new_mean >= lo.astype(np.float32)) and np.all(new_mean <= hi.astype(np.float32))
    # With an optimizer that overshoots (sgd(5)), the mean is still clipped.
    cfg_o = mppi.MPPIConfig(N, T, NU, weighting, optimizer=optax.sgd(5.0))
    state_o = mppi.init(cfg_o, mean, KEY(0))
    new_mean_o, *_ = mppi.update(cfg_o, params, state_o, eps, costs)
    assert np.all(new_mean_o >= lo.astype(np.float32))
    assert np.all(new_mean_o <= hi.astype(np.float32))


def test_zero_samples_pull_a_drifted_mean_back():
    """The first ``zero_samples`` samples are the zero control clipped into the limits, the
    others the plain sampler's; where the mean has drifted from an optimum at zero and
    every noisy sample costs more, the zero sample's weight brings it back, which the plain
    sampler's update does not."""
    plain = mppi.MPPIConfig(N, T, NU)
    zero = mppi.MPPIConfig(N, T, NU, zero_samples=2)
    params = mppi.make_params(zero, sigma=0.1, temperature=0.1, u_min=[0.2, -1, -1], u_max=1)
    mean = jnp.full((T, NU), 0.8)
    eps0, c0 = mppi.sample(plain, params, mean, KEY(4))
    eps1, c1 = mppi.sample(zero, params, mean, KEY(4))
    np.testing.assert_array_equal(c1[2:], c0[2:])
    np.testing.assert_allclose(c1[:2], np.broadcast_to([0.2, 0.0, 0.0], (2, T, NU)))
    np.testing.assert_allclose(eps1, c1 - mean, atol=1e-7)

    costs = lambda c: jnp.sum(jnp.square(c - jnp.asarray([0.2, 0.0, 0.0])), axis=2)  # noqa: E731
    new0, *_ = mppi.update(plain, params, mppi.init(plain, mean, KEY(0)), eps0, costs(c0))
    new1, *_ = mppi.update(zero, params, mppi.init(zero, mean, KEY(0)), eps1, costs(c1))
    assert np.max(np.abs(np.asarray(new1) - [0.2, 0.0, 0.0])) < 0.01
    assert np.min(np.abs(np.asarray(new0) - [0.2, 0.0, 0.0])) > 0.4


# ---------------------------------------------------------------- 5. non-finite costs


@pytest.mark.parametrize("weighting", mppi.WEIGHTINGS)
def test_nonfinite_samples_get_zero_weight(configs, weighting):
    cfg = configs[weighting]
    mean, eps, costs = random_problem(5)
    bad = np.array([0, 3, 17])
    costs[0, 2] = np.nan
    costs[3, 0] = np.inf
    costs[17, 4] = -np.inf
    params = mppi.make_params(cfg, temperature=0.7)
    w, _ = mppi.weights(cfg, params, costs)
    w = np.asarray(w).reshape(-1, N)  # rows: (1, N) or (T, N)
    assert np.all(np.isfinite(w))
    assert np.all(w[:, bad] == 0.0)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, rtol=1e-6)
    good = np.setdiff1d(np.arange(N), bad)
    if weighting == "trajectory":  # the good samples are weighted as if alone
        np.testing.assert_allclose(w[0, good], np_softmin(costs[good].sum(1), 0.7), rtol=1e-4)
    state = mppi.init(cfg, mean, KEY(0))
    new_mean, *_ = mppi.update(cfg, params, state, eps, costs)
    assert np.all(np.isfinite(new_mean))


@pytest.mark.parametrize("weighting", mppi.WEIGHTINGS)
def test_all_nan_leaves_mean_unchanged(configs, steps, weighting):
    cfg = configs[weighting]
    params = mppi.make_params(cfg, sigma=0.5)
    mean = np.linspace(-1, 1, T * NU, dtype=np.float32).reshape(T, NU)
    state = mppi.init(cfg, mean, KEY(3))
    action, new_state, info = steps[weighting](params, state, jnp.nan)  # every cost is nan
    assert float(info.finite_fraction) == 0.0
    assert np.all(np.asarray(info.weights) == 0.0)
    assert float(info.ess) == 0.0 and float(info.best_cost) == np.inf
    np.testing.assert_array_equal(action, mean[0])
    np.testing.assert_array_equal(new_state.mean, mppi.shift(mean))

    # With a momentum optimizer the mean and the optimizer state are both left untouched.
    cfg_m = mppi.MPPIConfig(N, T, NU, weighting, optimizer=optax.sgd(1.0, momentum=0.9))
    st = mppi.init(cfg_m, mean, KEY(0))
    st = st._replace(opt_state=jax.tree_util.tree_map(lambda x: x + 0.3, st.opt_state))
    eps, _ = mppi.sample(cfg_m, params, st.mean, KEY(1))
    nan_costs = jnp.full((N, T), jnp.nan)
    new_mean, new_opt, _, _ = mppi.update(cfg_m, params, st, eps, nan_costs)
    np.testing.assert_array_equal(new_mean, mean)
    jax.tree_util.tree_map(np.testing.assert_array_equal, new_opt, st.opt_state)


# ---------------------------------------------------------------- 6. validation


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"num_samples": 0}, "num_samples=0"),
        ({"horizon": -1}, "horizon=-1"),
        ({"nu": True}, "nu=True"),
        ({"num_samples": 2.5}, "num_samples=2.5"),
        ({"weighting": "bogus"}, "weighting='bogus'"),
        ({"optimizer": "adam"}, "optimizer='adam'"),
        ({"zero_samples": 100}, "zero_samples=100"),
        ({"zero_samples": -1}, "zero_samples=-1"),
        ({"zero_samples": True}, "zero_samples=True"),
    ],
)
def test_config_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        mppi.MPPIConfig(**kwargs)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"sigma": 0.0}, r"sigma=\[0\.0, 0\.0, 0\.0\]"),
        ({"sigma": -0.1}, r"sigma=\[-0\.1"),
        ({"sigma": [0.1, np.nan, 0.2]}, r"sigma=\[0\.1.*nan"),
        ({"temperature": 0.0}, r"temperature=0\.0"),
        ({"temperature": np.inf}, r"temperature=inf"),
        ({"control_cost": -1.0}, r"control_cost=-1\.0"),
        ({"u_min": 1.0, "u_max": [2.0, 0.5, 3.0]}, r"u_min=.*u_max=.*indices \[1\]"),
        ({"sigma": [0.1, 0.2]}, r"sigma has shape \(2,\)"),
    ],
)
def test_params_validation(configs, kwargs, match):
    with pytest.raises(ValueError, match=match):
        mppi.make_params(configs["trajectory"], **kwargs)


@pytest.mark.parametrize(
    "mean, match",
    [
        (np.zeros(NU + 1), r"shape \(4,\)"),
        (np.zeros((T + 1, NU)), r"shape \(6, 3\)"),
        (np.array([0.0, np.nan, 0.0]), r"non-finite.*nan"),
    ],
)
def test_init_validation(configs, mean, match):
    with pytest.raises(ValueError, match=match):
        mppi.init(configs["trajectory"], mean, KEY(0))


def test_init_and_shift_shapes(configs):
    cfg = configs["trajectory"]
    with pytest.raises(ValueError, match="key=0"):
        mppi.init(cfg, np.zeros(NU), 0)
    st = mppi.init(cfg, np.array([1, 2, 3]), KEY(0))  # ints -> float
    assert st.mean.shape == (T, NU) and jnp.issubdtype(st.mean.dtype, jnp.floating)
    m = np.arange(T * NU, dtype=np.float32).reshape(T, NU)
    np.testing.assert_array_equal(mppi.shift(m), np.concatenate([m[1:], m[-1:]]))
    np.testing.assert_array_equal(mppi.shift(m, np.ones(NU)), np.concatenate([m[1:], [[1] * NU]]))
    # A step of the sequence lasting 4 calls: a quarter of the way to the whole shift.
    np.testing.assert_allclose(mppi.shift(m, fraction=0.25), 0.75 * m + 0.25 * mppi.shift(m))
    np.testing.assert_array_equal(mppi.shift(m, fraction=1.0), mppi.shift(m))
    with pytest.raises(ValueError, match="fraction=0"):
        mppi.shift(m, fraction=0)
    with pytest.raises(ValueError, match="shift_fraction=1.5"):
        mppi.MPPIConfig(N, T, NU, shift_fraction=1.5)
    with pytest.raises(ValueError, match="step_costs has shape"):
        mppi.weights(cfg, mppi.make_params(cfg), np.zeros((N, T + 1)))


# ---------------------------------------------------------------- 7. JAX contract


def test_no_recompile_and_deterministic(configs, steps):
    cfg, f = configs["trajectory"], steps["trajectory"]
    state = mppi.init(cfg, jnp.zeros(NU), KEY(7))
    p1 = mppi.make_params(cfg, sigma=0.5, temperature=1.0)
    p2 = mppi.make_params(cfg, sigma=np.array([0.1, 0.2, 0.3]), temperature=np.float64(0.2))
    out1 = f(p1, state, 1.0)
    traces, cache = TRACES["quadratic"], f._cache_size()
    out2 = f(p2, state, 1.0)
    out1b = f(p1, state, 1.0)
    assert TRACES["quadratic"] == traces and f._cache_size() == cache == 1
    # stable shapes and dtypes; different params give a different answer
    s1, s2 = jax.tree_util.tree_structure(out1), jax.tree_util.tree_structure(out2)
    assert s1 == s2
    for a, b in zip(jax.tree_util.tree_leaves(out1), jax.tree_util.tree_leaves(out2), strict=True):
        assert a.shape == b.shape and a.dtype == b.dtype
    assert not np.allclose(out1[0], out2[0])
    # determinism: same state (key) and params -> bit-identical results
    jax.tree_util.tree_map(np.testing.assert_array_equal, *map(key_data, (out1, out1b)))
    # the key advances, so the next call differs
    out3 = f(p1, out1[1], 1.0)
    assert not np.array_equal(out3[2].costs, out1[2].costs)
    # the jitted step agrees with the eager one
    eager = mppi.step(cfg, p1, state, quadratic_rollout, 1.0)
    jax.tree_util.tree_map(
        lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5),
        *map(key_data, (eager, out1)),
    )

    # J_STEP (jax.jit(step, static_argnames=...)): new params values, no new trace either.
    cfg_p, g = configs["per_step"], steps["per_step"]
    st = mppi.init(cfg_p, jnp.zeros(NU), KEY(7))
    g(mppi.make_params(cfg_p, sigma=0.5), st, 1.0)
    traces, cache = TRACES["quadratic"], J_STEP._cache_size()
    g(mppi.make_params(cfg_p, sigma=0.2, temperature=3.0, u_min=-1.0, u_max=1.0), st, 2.0)
    assert TRACES["quadratic"] == traces and J_STEP._cache_size() == cache


def test_config_with_optimizer_is_hashable():
    opt = optax.chain(optax.clip(0.5), optax.sgd(1.0))
    a = mppi.MPPIConfig(8, 4, 2, optimizer=opt)
    b = mppi.MPPIConfig(8, 4, 2, optimizer=opt)
    assert a == b and hash(a) == hash(b) and len({a, b}) == 1
    assert a != mppi.MPPIConfig(8, 4, 2)


# ---------------------------------------------------------------- 8. optax


@pytest.mark.parametrize("weighting", mppi.WEIGHTINGS)
def test_optax_sgd1_equals_plain_update_and_clip_limits_step(configs, weighting):
    cfg = configs[weighting]
    mean, eps, costs = random_problem(8)
    eps = 4.0 * eps  # large steps, so the clip is active
    params = mppi.make_params(cfg, sigma=1.6, temperature=0.5, control_cost=0.2)
    plain, _, w, _ = mppi.update(cfg, params, mppi.init(cfg, mean, KEY(0)), eps, costs)
    delta = np.asarray(plain - mean)

    cfg_sgd = mppi.MPPIConfig(N, T, NU, weighting, optimizer=optax.sgd(1.0))
    st = mppi.init(cfg_sgd, mean, KEY(0))
    via_sgd, _, w_sgd, _ = mppi.update(cfg_sgd, params, st, eps, costs)
    np.testing.assert_allclose(via_sgd, plain, rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(w_sgd, w)

    c = 0.05
    assert np.abs(delta).max() > 2 * c  # the test is not vacuous
    cfg_clip = mppi.MPPIConfig(
        N, T, NU, weighting, optimizer=optax.chain(optax.clip(c), optax.sgd(1.0))
    )
    st = mppi.init(cfg_clip, mean, KEY(0))
    clipped, _, _, _ = mppi.update(cfg_clip, params, st, eps, costs)
    step_taken = np.asarray(clipped - mean)
    assert np.all(np.abs(step_taken) <= c + 1e-6)
    np.testing.assert_allclose(step_taken, np.clip(delta, -c, c), atol=1e-6)


def test_step_with_sgd1_equals_plain_and_momentum_state_is_shifted():
    # Eager (un-jitted) steps: same shapes as the module's, so no new XLA programs to compile.
    params = mppi.make_params(mppi.MPPIConfig(N, T, NU), sigma=0.5)
    key = KEY(0)
    out = {}
    for name, opt, flag in [
        ("plain", None, True),
        ("sgd", optax.sgd(1.0), True),
        ("momentum", optax.sgd(0.5, momentum=0.9), True),
        ("momentum_unshifted", optax.sgd(0.5, momentum=0.9), False),
    ]:
        c = mppi.MPPIConfig(N, T, NU, optimizer=opt, shift_opt_state=flag)
        out[name] = mppi.step(c, params, mppi.init(c, jnp.zeros(NU), key), quadratic_rollout, 1.0)
    np.testing.assert_allclose(out["sgd"][0], out["plain"][0], atol=1e-6)
    np.testing.assert_allclose(out["sgd"][1].mean, out["plain"][1].mean, atol=1e-6)
    trace = np.asarray(out["momentum"][1].opt_state[0].trace)
    unshifted = np.asarray(out["momentum_unshifted"][1].opt_state[0].trace)
    assert np.abs(unshifted).max() > 0
    np.testing.assert_array_equal(trace, mppi.shift(unshifted))
    np.testing.assert_array_equal(out["momentum"][1].mean, out["momentum_unshifted"][1].mean)


def test_fractional_shift_keeps_the_command():
    """With ``shift_fraction`` < 1 the command is still the updated mean's first step and
    only the carried mean is advanced (by interpolation)."""
    cfg = mppi.MPPIConfig(N, T, NU, "trajectory", shift_fraction=0.25)
    params = mppi.make_params(cfg, sigma=0.5)
    mean = np.linspace(-1, 1, T * NU, dtype=np.float32).reshape(T, NU)
    state = mppi.init(cfg, mean, KEY(3))
    action, new_state, info = J_STEP(cfg, params, state, quadratic_rollout, jnp.float32(0.3))
    eps, _ = mppi.sample(cfg, params, state.mean, jax.random.split(state.key)[1])
    costs, _ = jax.vmap(quadratic_rollout, in_axes=(None, 0))(jnp.float32(0.3), mean + eps)
    updated, *_ = mppi.update(cfg, params, state, eps, costs)
    np.testing.assert_allclose(action, updated[0], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(
        new_state.mean, mppi.shift(updated, fraction=0.25), rtol=1e-5, atol=1e-6
    )
