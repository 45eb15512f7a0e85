"""The fused Pallas rollout against the plain vmapped scan.

On a CPU the kernel runs through Pallas's interpreter (the same kernel program, executed
by XLA); on a GPU (``test_gpu_*``, skipped elsewhere) it is compiled by Triton. Also: the
entry-by-entry jaxpr interpreter behind it, primitive family by primitive family, and the
controller's choice and fallback.
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax

import mppi_jax as mj
from mppi_jax.fused import batched_scan
from mppi_jax.fused import scalarize as sc
from mppi_jax.robots import planar_leg

GPU = jax.default_backend() == "gpu"


def _plain(step, T):
    def run(consts, x0, u, xs):
        def one(ui):
            body = lambda x, inp: step(consts, x, inp[0], inp[1], inp[2])  # noqa: E731
            return lax.scan(body, x0, (ui, jnp.arange(T), xs))[1]

        return jax.vmap(one)(u)

    return jax.jit(run)


def _toy_step(c, x, u, k, s):
    q = x["q"] + 0.01 * jnp.sin(x["v"]) + s[0]
    M = jnp.outer(q[:2], q[:2]) + 2.0 * jnp.eye(2)
    v = x["v"] + (M @ u[:2]) * c["a"] - c["n"].astype(q.dtype) * 1e-3
    cost = jnp.sum(q**2) + jnp.where(k == 2, 10.0, 0.0) + jnp.max(jnp.abs(u))
    return {"q": q, "v": v}, (cost, cost > 1.0, q[::-1], k)


def _toy_inputs(N=37, T=4, nu=3):
    u = jax.random.normal(jax.random.key(0), (N, T, nu))
    consts = {"a": jnp.float32(0.3), "n": jnp.int32(2)}
    x0 = {"q": jnp.array([0.1, 0.2]), "v": jnp.array([0.0, -0.1])}
    xs = jnp.linspace(0.0, 1.0, T)[:, None] * jnp.ones((T, 2))
    return consts, x0, u, xs


def _close(a, b, atol):
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        assert x.shape == y.shape and x.dtype == y.dtype, (x.shape, y.shape, x.dtype, y.dtype)
        np.testing.assert_allclose(np.asarray(x, float), np.asarray(y, float), atol=atol)


@pytest.mark.parametrize("block,pack", [(16, False), (128, False), (16, True)])
def test_toy_rollout_matches_the_vmapped_scan(block, pack):
    """Shapes, dtypes (float, bool, int outputs), shared per-step inputs, a ragged last block;
    the shared inputs one argument per leaf and packed."""
    args = _toy_inputs()
    ref = _plain(_toy_step, 4)(*args)
    f = batched_scan(_toy_step, length=4, block=block, interpret=not GPU, pack=pack)
    _close(ref, jax.jit(f)(*args), atol=1e-6)


def test_toy_rollout_under_vmap():
    """Vmapped over episodes (the batched MJX plant, the sweeps): a grid axis more."""
    consts, x0, u, xs = _toy_inputs()
    cb = {"a": jnp.array([0.3, 0.5]), "n": jnp.array([2, 3], jnp.int32)}
    ub = jnp.stack([u, 0.5 * u])
    axes = (0, None, 0, None)
    ref = jax.vmap(_plain(_toy_step, 4), in_axes=axes)(cb, x0, ub, xs)
    f = batched_scan(_toy_step, length=4, block=16, interpret=not GPU)
    _close(ref, jax.jit(jax.vmap(f, in_axes=axes))(cb, x0, ub, xs), atol=1e-6)
    g = mj.fused.call(lambda a: (a * 2.0 + jnp.sum(a), a > 0.5), interpret=not GPU)
    a = jnp.linspace(0.0, 1.0, 12).reshape(3, 4)
    _close(jax.vmap(lambda a: (a * 2.0 + jnp.sum(a), a > 0.5))(a), jax.vmap(g)(a), atol=1e-6)


@pytest.mark.parametrize("pack", [False, True])
def test_single_program_call_matches_jax(pack):
    def fn(a, d):
        M = jnp.outer(a, a) + jnp.eye(3)
        return {"x": M @ a, "n": d["n"] + 1, "b": a > 0.15, "s": jnp.sum(a)}

    a, d = jnp.array([0.1, 0.2, 0.3]), {"n": jnp.int32(3)}
    _close(fn(a, d), jax.jit(mj.fused.call(fn, interpret=not GPU, pack=pack))(a, d), atol=1e-6)


def test_wrong_length_is_refused():
    consts, x0, u, xs = _toy_inputs(T=4)
    with pytest.raises(ValueError, match="u has 4 steps; this rollout was built for length=5"):
        batched_scan(_toy_step, length=5, interpret=True)(consts, x0, u, xs)


# ----------------------------------------------------------- the entry-by-entry interpreter


def _check_entrywise(fn, *xs, atol=1e-6):
    """``fn`` evaluated entry by entry, with traced entries (inside jit) and with constants."""
    xs = [jnp.asarray(x) for x in xs]
    ref = fn(*xs)
    avals = [jax.ShapeDtypeStruct(x.shape, x.dtype) for x in xs]

    @jax.jit
    def traced(*xs):
        outs = sc.evaluate(fn, avals, [sc.entries(x) for x in xs])
        return [sc.assemble(o, r.dtype) for o, r in zip(outs, jax.tree_util.tree_leaves(ref))]

    const = sc.evaluate(fn, avals, [sc.entries(np.asarray(x)) for x in xs])
    for o in const:
        assert all(sc.is_constant(e) for e in o.reshape(-1))  # folded while tracing
    for r, t, c in zip(jax.tree_util.tree_leaves(ref), traced(*xs), const):
        np.testing.assert_allclose(np.asarray(t, float), np.asarray(r, float), atol=atol)
        np.testing.assert_allclose(np.asarray(c, float), np.asarray(r, float), atol=atol)


A = np.arange(12.0, dtype=np.float32).reshape(3, 4) / 7.0
B = np.linspace(-1.0, 1.0, 20, dtype=np.float32).reshape(4, 5)


@pytest.mark.parametrize(
    "fn",
    [
        lambda a: jnp.concatenate([a, a[::-1] * 2.0], axis=0)[1:5, ::2].T,  # slice, rev, concat
        lambda a: jnp.pad(a, ((1, 0), (0, 2)), constant_values=3.0).reshape(-1)[
            jnp.array([0, 5, 7])
        ],
        lambda a: (a[1], a[:, 2], a[jnp.array([2, 0])], jnp.stack([a[0], a[2]])),  # gathers
        lambda a: lax.dynamic_slice(a, (1, 1), (2, 2)) + jnp.broadcast_to(a[0], (3, 4))[1:, :2],
        lambda a: a.at[1, 2].set(9.0).at[0].set(a[2]),  # scatters with constant indices
        lambda a: (jnp.sum(a, 0), jnp.max(a, 1), jnp.min(a), jnp.prod(a[0] + 1.0)),
        lambda a: (jnp.cumsum(a, 1), jnp.argmax(a[:, 1] * jnp.array([1.0, -2.0, 0.5]))),
        lambda a: (jnp.any(a > 1.0), jnp.all(a >= 0.0, axis=1), jnp.where(a > 0.5, a, -a)),
        lambda a: (jnp.sqrt(a + 1.0), jnp.arctan2(a, 1.0 + a), jnp.exp(-a), jnp.clip(a, 0.2, 1.0)),
        lambda a: lax.cond(a[0, 0] > 0.5, lambda b: b * 2.0, lambda b: b - 1.0, a),
        lambda a: lax.scan(lambda c, r: (c + r, c * r), jnp.zeros(4), a)[1],
        lambda a: lax.fori_loop(0, 3, lambda i, c: c * 0.5 + a[i], jnp.zeros(4)),
        lambda a: (a.astype(jnp.int32) + 1, jnp.float32(2.0) ** a, jnp.abs(a - 0.5) ** 3),
    ],
)
def test_entrywise_matches_jax(fn):
    _check_entrywise(fn, A)


def test_entrywise_dot_general():
    _check_entrywise(lambda a, b: (a @ b, jnp.einsum("ij,ij->i", a, a), b.T @ a.T[:, :2]), A, B)
    _check_entrywise(lambda a: jnp.einsum("bij,bjk->bik", a, a), np.ones((2, 3, 3)) * 0.5)


def test_entrywise_refuses_what_it_cannot_do_by_name():
    v = [jax.ShapeDtypeStruct((3,), jnp.float32)]
    with pytest.raises(NotImplementedError, match="'sort'"):
        sc.evaluate(jnp.sort, v, [sc.entries(A[0, :3])])
    with pytest.raises(NotImplementedError, match="'cumlogsumexp'"):
        sc.evaluate(lambda a: lax.cumlogsumexp(a), v, [sc.entries(A[0, :3])])
    with pytest.raises(NotImplementedError, match="'top_k'"):
        sc.evaluate(lambda a: lax.top_k(a, 2)[0], v, [sc.entries(A[0, :3])])

    def traced(fn, a, i):
        avals = [jax.ShapeDtypeStruct(a.shape, a.dtype), jax.ShapeDtypeStruct(i.shape, i.dtype)]
        out = sc.evaluate(fn, avals, [sc.entries(a), sc.entries(i)])[0]
        return sc.assemble(out, a.dtype)

    a = jnp.asarray(A)
    # A traced scalar start is fine (every start, then a selection), clamped as XLA does.
    for i in (0, 2, 7, -9):
        got = jax.jit(lambda a, i: traced(lambda a, i: lax.dynamic_slice(a, (i, 1), (2, 2)), a, i))(
            a, jnp.int32(i)
        )
        np.testing.assert_array_equal(got, lax.dynamic_slice(a, (i, 1), (2, 2)))
    # A traced index array (a gather) is not.
    with pytest.raises(NotImplementedError, match="index operand computed from traced values"):
        jax.jit(lambda a, i: traced(lambda a, i: a[0][i], a, i))(a, jnp.array([1, 3]))


# ------------------------------------------------------------------------ the controller


@pytest.fixture(scope="module")
def rail():
    return mj.load_robot("planar_leg")


def _ticks(robot, rollout, n=3, N=16, joint_stops="branch", governor=None):
    task = planar_leg.goal_task(robot, governor=governor)
    c = planar_leg.make_controller(
        robot, task, rollout=rollout, num_samples=N, joint_stops=joint_stops
    )
    x, z = planar_leg.stance(robot)
    p = c.make_params(goal=(x + 0.03, z - 0.03))
    st = c.init(p, robot.q0, jax.random.key(0))
    q, qd, outs = robot.q0, jnp.zeros(robot.nv), []
    for _ in range(n):
        out, st = c.step(p, st, q, qd)
        outs.append(out)
    return outs


def _same_ticks(a, b):
    for x, y in zip(a, b):
        np.testing.assert_allclose(np.asarray(x.tau_star), np.asarray(y.tau_star), atol=2e-4)
        np.testing.assert_allclose(float(x.best_cost), float(y.best_cost), rtol=2e-5)
        np.testing.assert_allclose(float(x.ess), float(y.ess), rtol=1e-3)
        assert bool(x.ok) and bool(y.ok)


@pytest.mark.slow
def test_controller_fused_equals_scan_rail(rail):
    """Three ticks of the seed's controller: the same command to rounding either way (the
    joint stops always modelled: the larger of the step's two forms; both legs and the
    branch on a GPU, below). Without the reference governor: in Pallas's interpreter its
    17 tracks are four fifths of the fused tick's first compile (100 s with, 22 s without,
    on the 2-core development machine), and its fused form is checked by the lowering
    below and against the scan on a GPU."""
    kw = {"joint_stops": "always", "governor": False}
    _same_ticks(_ticks(rail, "scan", **kw), _ticks(rail, "fused", **kw))


@pytest.mark.parametrize("pack", [True, False])
def test_kernels_lower_for_triton_without_a_gpu(pack):
    """Pallas's Triton lowering (what a GPU would compile) runs on any machine: a kernel that
    Triton's lowering refuses is caught here, not first on a GPU."""
    f = batched_scan(_toy_step, length=4, block=16, pack=pack)
    text = jax.jit(f).trace(*_toy_inputs()).lower(lowering_platforms=("cuda",)).as_text()
    assert text.count("stablehlo.custom_call @__gpu$xla.gpu.triton") == 1
    # Vmapped over episodes (the batched plant, the sweeps): still one kernel.
    consts, x0, u, xs = _toy_inputs()
    cb = jax.tree_util.tree_map(lambda a: jnp.stack([a, a]), consts)
    vf = jax.jit(jax.vmap(f, in_axes=(0, None, 0, None)))
    low = vf.trace(cb, x0, jnp.stack([u, u]), xs).lower(lowering_platforms=("cuda",))
    assert low.as_text().count("stablehlo.custom_call @__gpu$xla.gpu.triton") == 1


@pytest.mark.slow
@pytest.mark.parametrize(
    "model,name", [("planar_leg", "reach"), ("planar_leg_free", "track-circle")]
)
def test_fused_tick_lowers_for_triton(model, name, monkeypatch):
    """The whole tick of a goal task (with the governor) and of a tracking task: every part
    fused (no fallback: an unfusable part would warn, and warnings are errors here)."""
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")  # compile, not interpret
    robot = mj.load_robot(model)
    task = planar_leg.make_task(robot, planar_leg.scenario(name).kind)
    c = planar_leg.make_controller(robot, task, rollout="auto", num_samples=100)
    p = c.make_params(**planar_leg.scenario_params(name, planar_leg.stance(robot)))
    st = c.init(p, robot.q0, jax.random.key(0))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        low = c.step.trace(p, st, robot.q0, jnp.zeros(robot.nv))
    text = low.lower(lowering_platforms=("cuda",)).as_text()
    # The two rollout kernels of the joint-stop branch, the plan and the prediction.
    assert text.count("stablehlo.custom_call @__gpu$xla.gpu.triton") == 4


def test_rollout_option_is_checked():
    with pytest.raises(ValueError, match=r"rollout='pallas': choose one of \['auto', 'scan'"):
        mj.ControllerConfig(rollout="pallas")


def test_unfusable_task_falls_back_or_names_the_primitive(rail, monkeypatch):
    """ "auto" uses the plain path when a step cannot be fused; "fused" says why it cannot."""
    task = planar_leg.goal_task(rail)

    def sort_cost(tp, ref, s):
        terms = dict(task.stage_cost(tp, ref, s))
        terms["goal"] = terms["goal"] + 0.0 * jnp.sort(s.x.q)[0]  # a primitive not fusable
        return terms

    bad = task._replace(stage_cost=sort_cost)
    x, z = planar_leg.stance(rail)
    fused = planar_leg.make_controller(rail, bad, rollout="fused", num_samples=8)
    p = fused.make_params(goal=(x, z))
    st = fused.init(p, rail.q0, jax.random.key(0))
    with pytest.raises(ValueError, match="cannot be fused.*'sort'.*rollout='scan'"):
        fused.step(p, st, rail.q0, jnp.zeros(rail.nv))
    # "auto" chooses the fused path only on a GPU; force the choice to test the fallback
    # (the kernels that can be fused then still run through the interpreter).
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    for name in ("call", "batched_scan"):
        orig = getattr(mj.fused, name)
        monkeypatch.setattr(
            mj.fused, name, lambda *a, _f=orig, **k: _f(*a, **{**k, "interpret": True})
        )
    auto = planar_leg.make_controller(rail, bad, rollout="auto", num_samples=8)
    st = auto.init(p, rail.q0, jax.random.key(0))
    with pytest.warns(UserWarning, match="rollouts cannot be fused.*'sort'.*rollout='scan'"):
        jaxpr = str(jax.make_jaxpr(auto.step)(p, st, rail.q0, jnp.zeros(rail.nv)))
    # The plan and the prediction still fused, the rollouts on the plain path.
    assert jaxpr.count("pallas_call[") == 2 and " sort[" in jaxpr


@pytest.mark.skipif(not GPU, reason="needs a GPU (Triton)")
def test_gpu_fused_equals_scan_both_legs():
    for name in ("planar_leg", "planar_leg_free"):
        robot = mj.load_robot(name)
        _same_ticks(_ticks(robot, "scan", N=100), _ticks(robot, "fused", N=100))
    robot = mj.load_robot("planar_leg")
    _same_ticks(
        _ticks(robot, "scan", N=300, joint_stops="always"),
        _ticks(robot, "fused", N=300, joint_stops="always"),
    )
