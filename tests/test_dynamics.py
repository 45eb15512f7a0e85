"""The contact-consistent dynamics (Eq 3) against MuJoCo's C engine, the reference.

Tolerances (relative to the largest entry of the quantity compared):
  - M, h, Jc vs mj_fullM / qfrc_bias / mj_jacSite: float64 1e-10, float32 1e-5
    (float32 rounding of a few hundred flops on entries of order 1-100).
  - Jcdot qd vs a central difference of MuJoCo C's Jc along qd: 1e-6 (the difference's
    truncation error, O(eps^2) with eps = 1e-5).
  - Contact condition ||Jc qdd + Jcdot qd||: float64 1e-12, float32 1e-5 relative to
    |Jc| |qdd| + |Jcdot qd| (rounding through two Cholesky solves).
  - MuJoCo weld: see test_matches_mujoco_weld.
"""

import contextlib
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from conftest import ALL_MODELS, BIPEDS, DTYPES, MODELS, OTHERS, random_states

import mppi_jax as mj
from mppi_jax.dynamics import com_and_frames, mjx_terms

N_STATES = 20
# The shipped legs in both float types; the models written by others in float64 (their
# physics against MuJoCo C; float32 rounding is the shipped legs' test).
MODEL_DTYPES = [(n, d) for n in MODELS for d in DTYPES] + [
    (n, "float64") for n in tuple(OTHERS) + tuple(BIPEDS)
]
TERMS_RTOL = {"float32": 1e-5, "float64": 1e-10}
COND_RTOL = {"float32": 1e-5, "float64": 1e-12}


@functools.cache
def _batched(robot):
    """One compiled batch evaluation of the terms and the dynamics per robot."""

    def f(q, qd, tau):
        return mj.rigid_body_terms(robot, q, qd), mj.contact_dynamics(robot, q, qd, tau)

    return jax.jit(jax.vmap(f))


def _eval(robot, dtype, q, qd, tau):
    with jax.enable_x64(dtype == "float64"):
        dt = robot.dtype
        out = _batched(robot)(jnp.asarray(q, dt), jnp.asarray(qd, dt), jnp.asarray(tau, dt))
        return jax.tree.map(np.asarray, out)


def _mujoco_terms(robot, q, qd):
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = q, qd
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    rows = []
    for sid, sel in zip(robot.contact_sites, robot.contact_rows):
        jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jacp, jacr, sid)
        rows.append(np.vstack([jacp, jacr])[list(sel)])
    return M, d.qfrc_bias - d.qfrc_passive, np.vstack(rows)


def _rel(a, b):
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-12)


@contextlib.contextmanager
def _backend_compiles():
    """Counts XLA compilations inside the block (JAX's public monitoring events)."""
    n = [0]

    def listener(event, duration, **_):
        if event == "/jax/core/compile/backend_compile_duration":
            n[0] += 1

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield n
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)


@pytest.mark.parametrize(("name", "dtype"), MODEL_DTYPES)
def test_terms_match_mujoco(robots, name, dtype):
    robot = robots[name, dtype]
    q, qd, tau = random_states(robot, N_STATES, seed=1)
    terms, out = _eval(robot, dtype, q, qd, tau)
    assert terms.M.dtype == np.dtype(dtype)
    for i in range(N_STATES):
        M, h, Jc = _mujoco_terms(robot, q[i], qd[i])
        assert _rel(terms.M[i], M) < TERMS_RTOL[dtype], i
        assert _rel(terms.h[i], h) < TERMS_RTOL[dtype], i
        assert _rel(terms.Jc[i], Jc) < TERMS_RTOL[dtype], i


@pytest.mark.parametrize("name", ALL_MODELS)
def test_jcdot_matches_finite_difference(robots, name):
    robot = robots[name, "float64"]
    q, qd, tau = random_states(robot, 5, seed=2)
    terms, _ = _eval(robot, "float64", q, qd, tau)
    eps = 1e-5
    for i in range(5):
        Jp = _mujoco_terms(robot, q[i] + eps * qd[i], qd[i])[2]
        Jm = _mujoco_terms(robot, q[i] - eps * qd[i], qd[i])[2]
        ref = (Jp - Jm) / (2 * eps) @ qd[i]
        assert _rel(terms.Jcdot_qd[i], ref) < 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("name", MODELS)
def test_jcdot_methods_agree(robots, name):
    """The analytic Jcdot qd (MJX's jac_dot) and the jvp of q -> Jc(q) qd agree to rounding,
    and so do the two ways of getting the CoM velocity (cvel sum vs the jvp of the CoM)."""
    robot = robots[name, "float64"]
    analytic = robot.with_options(jcdot="analytic")
    by_jvp = robot.with_options(jcdot="jvp")
    assert (analytic.jcdot, by_jvp.jcdot) == ("analytic", "jvp")
    q, qd, _ = random_states(robot, 5, seed=8)
    with jax.enable_x64(True):

        def both(q, qd):
            a = mjx_terms.terms_and_data(analytic, q, qd)[0]
            b = mjx_terms.terms_and_data(by_jvp, q, qd)[0]
            _, com_vel = jax.jvp(
                lambda x: mjx_terms.position_data(analytic, x).subtree_com[0], (q,), (qd,)
            )
            return a.Jcdot_qd, b.Jcdot_qd, a.com_vel, com_vel

        a, b, va, vb = map(np.asarray, jax.jit(jax.vmap(both))(jnp.asarray(q), jnp.asarray(qd)))
    assert _rel(a, b) < 1e-12
    assert _rel(va, vb) < 1e-12


@pytest.mark.parametrize(("name", "dtype"), MODEL_DTYPES)
def test_contact_condition(robots, name, dtype):
    robot = robots[name, dtype]
    q, qd, tau = random_states(robot, N_STATES, seed=3)
    terms, out = _eval(robot, dtype, q, qd, tau)
    assert out.ok.all()
    for i in range(N_STATES):
        a = terms.Jc[i] @ out.qdd[i]
        resid = np.linalg.norm(a + terms.Jcdot_qd[i])
        # Scale of the terms that cancel: |Jc| |qdd| and |Jcdot qd|.
        scale = np.linalg.norm(terms.Jc[i], 2) * np.linalg.norm(out.qdd[i])
        scale += np.linalg.norm(terms.Jcdot_qd[i])
        assert resid <= COND_RTOL[dtype] * scale, (i, resid, scale)
        # The equations of motion hold with the returned wrench.
        lhs = terms.M[i] @ out.qdd[i] + terms.h[i]
        rhs = robot.B @ tau[i] + terms.Jc[i].T @ out.wrench[i]
        assert _rel(lhs, rhs) < 100 * TERMS_RTOL[dtype]


def test_contact_damping(robots):
    """With a Baumgarte gain kd the contact condition becomes Jc qdd + Jcdot qd = -kd Jc qd."""
    robot = robots["planar_leg", "float64"]
    q, qd, tau = random_states(robot, 5, seed=9)
    kd = 7.0
    with jax.enable_x64(True):

        def f(q, qd, tau):
            terms = mj.rigid_body_terms(robot, q, qd)
            out = mj.contact_dynamics(robot, q, qd, tau, contact_damping=kd)
            return terms.Jc @ out.qdd + terms.Jcdot_qd + kd * (terms.Jc @ qd)

        resid = np.asarray(jax.jit(jax.vmap(f))(*map(jnp.asarray, (q, qd, tau))))
    assert np.max(np.abs(resid)) < 1e-9


def test_held_dofs(robots):
    """Held dofs follow qdd_i = -rate qd_i while the contact condition still holds; an
    all-zero mask gives the plain Eq 3 (through the pseudo-inverse path)."""
    robot = robots["planar_leg", "float64"]
    q, qd, tau = random_states(robot, 5, seed=10)
    rate = 200.0
    held = np.zeros(robot.nv)
    held[3] = 1.0  # the knee
    with jax.enable_x64(True):

        def f(q, qd, tau):
            terms = mj.rigid_body_terms(robot, q, qd)
            out = mj.contact_dynamics(robot, q, qd, tau, held=jnp.asarray(held), held_rate=rate)
            none = mj.contact_dynamics(robot, q, qd, tau, held=jnp.zeros(robot.nv))
            plain = mj.contact_dynamics(robot, q, qd, tau)
            cond = terms.Jc @ out.qdd + terms.Jcdot_qd
            return out.qdd, cond, none.qdd, plain.qdd, out.wrench

        qdd, cond, none, plain, wrench = map(
            np.asarray, jax.jit(jax.vmap(f))(*map(jnp.asarray, (q, qd, tau)))
        )
    np.testing.assert_allclose(qdd[:, 3], -rate * qd[:, 3], rtol=1e-9, atol=1e-9)
    assert np.max(np.abs(cond)) < 1e-8
    assert _rel(none, plain) < 1e-9
    assert wrench.shape == (5, robot.nc)
    with pytest.raises(ValueError, match="held has shape"):
        mj.contact_dynamics(robot, q[0], qd[0], tau[0], held=np.zeros(3))


def _weld_model(robot, solimp):
    """The same robot with its contact frame welded to a mocap anchor; contacts and limits off."""
    if robot.source_xml is not None:  # a model made ready by prepare_model
        spec = mujoco.MjSpec.from_string(robot.source_xml)
    else:
        spec = mujoco.MjSpec.from_file(str(mj.model_path(robot.name)))
    for i, sid in enumerate(robot.contact_sites):  # every foot in the contact set
        spec.worldbody.add_body(name=f"anchor{i}", mocap=True).add_site(name=f"anchor{i}")
        eq = spec.add_equality(
            type=mujoco.mjtEq.mjEQ_WELD,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            name1=robot.mj_model.site(sid).name,
            name2=f"anchor{i}",
        )
        eq.solimp = [solimp, solimp, 0.001, 0.5, 2]
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_LIMIT)
    return spec.compile()


def _weld_errors(robot, q, qd, tau, qdd, wrench, solimp):
    m = _weld_model(robot, solimp)
    d = mujoco.MjData(m)
    e_acc, e_frc = [], []
    for i in range(len(q)):
        d.qpos[:], d.qvel[:], d.ctrl[:] = q[i], qd[i], tau[i] * robot.ctrl_per_torque
        mujoco.mj_kinematics(m, d)
        for k, sid in enumerate(robot.contact_sites):
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, d.site_xmat[sid])
            d.mocap_pos[k], d.mocap_quat[k] = d.site_xpos[sid], quat
        mujoco.mj_forward(m, d)
        Jc = _mujoco_terms(robot, q[i], qd[i])[2]
        e_acc.append(_rel(qdd[i], d.qacc))
        e_frc.append(_rel(Jc.T @ wrench[i], d.qfrc_constraint))
    return np.max(e_acc), np.max(e_frc)


@pytest.mark.parametrize("name", ALL_MODELS)
def test_matches_mujoco_weld(robots, name):
    """Agreement with MuJoCo's own constrained dynamics, the foot welded in place.

    States are on the constraint manifold (weld error zero, Jc qd = 0), so MuJoCo's reference
    acceleration aref (its Baumgarte terms) is zero and the only difference from the rigid
    Eq 3 is MuJoCo's soft-constraint regularisation R = (1 - d)/d * diag(A) with impedance
    d = solimp[0]. At d = 0.9999 (MuJoCo's stiffest) that perturbs the constraint force by
    ~1e-4 relative, amplified by the conditioning of Jc M^-1 Jc^T into the accelerations of
    the light links: we allow 2e-3 on the constraint force and 1e-2 on qacc. The test also
    shows the difference is the regularisation: it shrinks tenfold when (1 - d) does.
    """
    robot = robots[name, "float64"]
    q, qd, tau = random_states(robot, 10, seed=4)
    Jcs = [_mujoco_terms(robot, q[i], qd[i])[2] for i in range(10)]
    qd = np.stack([v - np.linalg.pinv(J) @ (J @ v) for v, J in zip(qd, Jcs)])
    _, out = _eval(robot, "float64", q, qd, tau)
    acc4, frc4 = _weld_errors(robot, q, qd, tau, out.qdd, out.wrench, 0.9999)
    acc3, frc3 = _weld_errors(robot, q, qd, tau, out.qdd, out.wrench, 0.999)
    assert frc4 < 2e-3 and acc4 < 1e-2, (frc4, acc4)
    assert 5 < frc3 / frc4 < 20 and 5 < acc3 / acc4 < 20, (frc3 / frc4, acc3 / acc4)


#: The robots whose stance keyframe is statically held: all but the biped on one foot (its
#: keyframe has both feet down, the CoM between them).
HELD_AT_KEYFRAME = tuple(n for n in ALL_MODELS if n != "planar_biped_l")


@pytest.mark.parametrize("name", HELD_AT_KEYFRAME)
def test_statics(robots, name):
    """In the stance with the holding torques qdd ~ 0, the foot carries the weight, and on
    the free-pitch leg the ZMP sits under the centre of mass. (On the rail leg the rail also
    carries a pitch moment, so there the ZMP is set by the torque distribution instead.)"""
    robot = robots[name, "float64"]
    with jax.enable_x64(True):
        q = jnp.asarray(robot.q0)
        tau, lam = mj.static_torques(robot, q)
        out = mj.contact_dynamics(robot, q, jnp.zeros(robot.nv), tau)
        cq = mj.contact_quantities(robot, out.wrench, mj.contact_frame(robot, q))
        tau, lam, out, cq = jax.tree.map(np.asarray, (tau, lam, out, cq))
    weight = mujoco.mj_getTotalmass(robot.mj_model) * 9.81
    assert np.max(np.abs(out.qdd)) < 1e-9
    np.testing.assert_allclose(out.wrench, lam, atol=1e-9)
    np.testing.assert_allclose(cq.normal_force, weight, rtol=1e-9)
    assert abs(cq.force[0]) < 1e-9
    assert cq.inside
    assert np.all(np.abs(tau) <= robot.tau_limits[:, 1])
    if name == "planar_leg_free" or name in BIPEDS:  # free pitch: the ZMP under the CoM
        d = mujoco.MjData(robot.mj_model)
        d.qpos[:] = robot.q0
        mujoco.mj_forward(robot.mj_model, d)
        com_x = d.subtree_com[robot.mj_model.body("base").id][0]
        assert abs(float(cq.zmp[0]) - com_x) < 1e-9


@pytest.mark.parametrize("name", HELD_AT_KEYFRAME)
def test_statics_hold_in_mujoco(robots, name):
    """The holding torques keep MuJoCo's plant still (real contacts) and its contact force
    matches the predicted wrench to within the soft contact's settling (1 %)."""
    robot = robots[name, "float64"]
    with jax.enable_x64(True):
        tau, lam = map(np.asarray, mj.static_torques(robot, jnp.asarray(robot.q0)))
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = robot.q0
    mujoco.mj_forward(m, d)
    p0 = d.site_xpos[robot.contact_sites[0]].copy()
    act = list(robot.actuated_dofs)
    gains = mj.make_plant_params(robot)  # light PD only damps the settling into the contact
    for _ in range(round(0.5 / m.opt.timestep)):  # 0.5 s
        tau_pd = tau + 1.7 * gains.kp * (robot.q0[act] - d.qpos[act]) - 2.0 * d.qvel[act]
        d.ctrl[:] = mj.plant.to_ctrl(robot, tau_pd)
        mujoco.mj_step(m, d)
    f, total = np.zeros(6), np.zeros(3)
    for c in range(d.ncon):
        mujoco.mj_contactForce(m, d, c, f)
        total += d.contact.frame[c].reshape(3, 3).T @ f[:3]
    moved = d.site_xpos[robot.contact_sites[0]] - p0
    assert abs(moved[0]) < 1e-4  # no slide
    # The sink into the ground is the contact's own compliance: well under 0.1 mm on the
    # shipped legs' stiff contact (solref 0.004), 2 mm on the others' default (0.02).
    assert abs(moved[2]) < (1e-4 if name in MODELS else 5e-3)
    assert np.max(np.abs(d.qpos - robot.q0)) < 5e-3
    fz = [i for i, r in enumerate(r for rows in robot.contact_rows for r in rows) if r == 2]
    np.testing.assert_allclose(total[2], np.sum(lam[fz]), rtol=1e-2)


def test_rank_deficient_contact_set(robots):
    """Heel and toe points stacked (4 rows of rank 3) give no NaN, and where the contact is
    consistent (Jc qd = 0) the same motion as the 3-row foot frame."""
    with jax.enable_x64(True):
        pts = mj.load_robot(
            "planar_leg_free",
            contact_sites=("heel", "toe"),
            contact_rows=(("fx", "fz"), ("fx", "fz")),
        )
    assert not pts.contact_full_rank and pts.nc == 4
    frame = robots["planar_leg_free", "float64"]
    q, qd, tau = random_states(pts, 10, seed=5)
    terms_p, out_any = _eval(pts, "float64", q, qd, tau)
    assert np.all(np.isfinite(out_any.qdd)) and np.all(np.isfinite(out_any.wrench))
    assert out_any.ok.all()
    qd = np.stack([v - np.linalg.pinv(J) @ (J @ v) for v, J in zip(qd, terms_p.Jc)])
    terms_p, out_p = _eval(pts, "float64", q, qd, tau)
    _, out_f = _eval(frame, "float64", q, qd, tau)
    for i in range(10):
        resid = terms_p.Jc[i] @ out_p.qdd[i] + terms_p.Jcdot_qd[i]
        assert np.linalg.norm(resid) < 1e-8 * (1 + np.linalg.norm(terms_p.Jcdot_qd[i]))
        assert _rel(out_p.qdd[i], out_f.qdd[i]) < 1e-7
    # float32 too: finite.
    pts32 = mj.load_robot(
        "planar_leg_free", contact_sites=("heel", "toe"), contact_rows=(("fx", "fz"),) * 2
    )
    _, out32 = _eval(pts32, "float32", q, qd, tau)
    assert np.all(np.isfinite(out32.qdd)) and out32.ok.all()


def test_step_keeps_contact(robots):
    """Integrating with step: the foot stays put (to O(dt^2) drift) over a short rollout."""
    robot = robots["planar_leg_free", "float64"]
    with jax.enable_x64(True):
        q0 = jnp.asarray(robot.q0)
        tau, _ = mj.static_torques(robot, q0)
        tau = tau + jnp.array([2.0, -3.0, 1.0])

        @jax.jit
        def roll(state):
            def body(s, _):
                s, out = mj.step(robot, s, tau, 0.005)
                return s, out.wrench

            return jax.lax.scan(body, state, None, length=20)

        final, wrenches = roll(mj.State(q0, jnp.zeros(robot.nv)))
        p0 = np.asarray(mj.contact_frame(robot, q0)[0][0])
        p1 = np.asarray(mj.contact_frame(robot, final.q)[0][0])
        moved = np.max(np.abs(np.asarray(final.q - q0)))
    assert np.linalg.norm(p1 - p0) < 1e-4
    assert moved > 1e-3  # it did move
    assert wrenches.shape == (20, robot.nc)


def test_jit_vmap_no_recompile(robots):
    robot = robots["planar_leg", "float32"]
    q, qd, tau = random_states(robot, 4, seed=6)
    f = _batched(robot)
    f(q, qd, tau)
    size = f._cache_size()
    out1 = f(q + 0.01, qd * 2, tau * 0.5)
    assert f._cache_size() == size
    assert out1[1].qdd.shape == (4, robot.nv) and out1[1].qdd.dtype == jnp.float32
    assert out1[1].wrench.shape == (4, robot.nc)
    # The unbatched public functions also compile once for new values.
    mj.contact_dynamics(robot, q[0], qd[0], tau[0])
    with _backend_compiles() as n:
        mj.contact_dynamics(robot, q[1], qd[1], tau[1])
    assert n[0] == 0
    with _backend_compiles() as n:
        mj.rigid_body_terms(robot, q[1], qd[1])
        mj.rigid_body_terms(robot, q[2], qd[2])
    assert n[0] <= 1
    # The counter does see a compilation: a robot with other options compiles anew.
    with _backend_compiles() as n:
        mj.contact_dynamics(robot.with_options(linalg="lapack"), q[1], qd[1], tau[1])
    assert n[0] >= 1


@pytest.mark.parametrize("terms", ["planar", "mjx"])
def test_com_and_frames_match_mujoco(robots, terms):
    """The public CoM and contact frames, jitted, on either backend, against MuJoCo C; the
    shape check works on tracers."""
    robot = robots["planar_leg_free", "float64"].with_options(terms=terms)
    q, _, _ = random_states(robot, 3, seed=12)
    m, d = robot.mj_model, mujoco.MjData(robot.mj_model)
    with jax.enable_x64(True):
        f = jax.jit(lambda q: com_and_frames(robot, q))
        for i in range(3):
            com, frames = jax.tree.map(np.asarray, f(jnp.asarray(q[i])))
            d.qpos[:] = q[i]
            mujoco.mj_forward(m, d)
            assert _rel(com, d.subtree_com[0]) < TERMS_RTOL["float64"]
            for s, (p, R) in zip(robot.contact_sites, frames):
                assert _rel(p, d.site_xpos[s]) < TERMS_RTOL["float64"]
                assert _rel(R.reshape(3, 3), d.site_xmat[s].reshape(3, 3)) < TERMS_RTOL["float64"]
        with pytest.raises(ValueError, match=r"q has shape \(4,\)"):
            jax.jit(lambda q: com_and_frames(robot, q))(jnp.zeros(4))


def test_bad_input(robots):
    robot = robots["planar_leg", "float32"]
    q, qd, tau = (np.asarray(x[0]) for x in random_states(robot, 1))
    with pytest.raises(ValueError, match=r"q has shape \(4,\).*needs \(5,\)"):
        mj.contact_dynamics(robot, q[:4], qd, tau)
    with pytest.raises(ValueError, match="tau has shape"):
        mj.contact_dynamics(robot, q, qd, np.zeros(5))
    with pytest.raises(ValueError, match="jax.vmap"):
        mj.contact_dynamics(robot, np.stack([q, q]), qd, tau)
    bad = qd.copy()
    bad[2] = np.nan
    with pytest.raises(ValueError, match=r"qd has non-finite entries at indices \[2\]"):
        mj.contact_dynamics(robot, q, bad, tau)
    with pytest.raises(ValueError, match="non-finite"):
        mj.validate_state(robot, np.full(robot.nq, np.inf), qd)


def test_nan_under_jit_is_flagged(robots):
    robot = robots["planar_leg", "float32"]
    q, qd, tau = random_states(robot, 2, seed=7)
    q[1, 3] = np.nan
    _, out = _eval(robot, "float32", q, qd, tau)
    assert out.ok[0] and not out.ok[1]


@pytest.mark.slow
@pytest.mark.parametrize("model", ["planar_leg", "planar_leg_free"])
def test_unrolled_and_lapack_solves_agree(model):
    """The unrolled Cholesky path (default) and jax.scipy.linalg's give the same Eq 3
    accelerations and wrenches to rounding, with and without a held dof (float64)."""
    with jax.enable_x64(True):
        fast = mj.load_robot(model)
        slow = mj.load_robot(model, linalg="lapack")
        assert (fast.linalg, slow.linalg) == ("unrolled", "lapack")
        q, qd, tau = map(jnp.asarray, random_states(fast, 6, seed=3))
        held = jnp.zeros(fast.nv).at[fast.actuated_dofs[1]].set(1.0)

        def f(robot):
            def one(q, qd, tau):
                a = mj.contact_dynamics(robot, q, qd, tau)
                b = mj.contact_dynamics(robot, q, qd, tau, held=held, held_rate=100.0)
                return a.qdd, a.wrench, b.qdd, b.wrench

            return [np.asarray(x) for x in jax.jit(jax.vmap(one))(q, qd, tau)]

        ref = f(slow)
        got = f(fast)
    for g, r in zip(got, ref):
        assert _rel(g, r) < 1e-9


def test_generalised_force_enters_as_torque_and_keeps_the_contact(robots):
    """``force`` adds to ``B tau - h``: a force ``B dtau`` is the torque ``dtau``; any force
    keeps the contact condition; statics balance it."""
    for name in ("planar_leg", "planar_leg_free"):
        with jax.enable_x64(True):
            robot = robots[name, "float64"]
            q, qd, tau = random_states(robot, 3, seed=5)
            rng = np.random.default_rng(1)
            for i in range(3):
                dtau = rng.normal(0, 3.0, robot.nu)
                a = mj.contact_dynamics(robot, q[i], qd[i], tau[i] + dtau)
                b = mj.contact_dynamics(robot, q[i], qd[i], tau[i], force=robot.B @ dtau)
                np.testing.assert_allclose(b.qdd, a.qdd, rtol=1e-10, atol=1e-10)
                f = rng.normal(0, 5.0, robot.nv)
                c = mj.contact_dynamics(robot, q[i], qd[i], tau[i], force=f)
                t = mj.rigid_body_terms(robot, q[i], qd[i])
                np.testing.assert_allclose(t.Jc @ c.qdd + t.Jcdot_qd, 0.0, atol=1e-9)
                tau_s, _ = mj.static_torques(robot, q[i], f)
                still = mj.contact_dynamics(robot, q[i], 0 * qd[i], tau_s, force=f)
                np.testing.assert_allclose(still.qdd, 0.0, atol=1e-9)
            with pytest.raises(ValueError, match=r"force has shape \(2,\)"):
                mj.contact_dynamics(robot, q[0], qd[0], tau[0], force=np.zeros(2))


@pytest.mark.parametrize("name", ["planar_biped", "planar_leg_free"])
def test_internal_torque_moves_the_wrench_not_the_robot(robots, name):
    """The internal torque of a wrench change: the same acceleration, the wrench moved by
    its internal part, which the unactuated dofs do not feel (MuJoCo C's Jacobians:
    ``B d_tau + Jc^T d_lam = 0``); one flat foot on a floating base has no internal part."""
    robot = robots[(name, "float64")]
    q, qd, _ = random_states(robot, 4, seed=3, spread=0.1)
    rng = np.random.default_rng(5)
    m = robot.mj_model
    with jax.enable_x64(True):
        for i in range(len(q)):
            tau = rng.normal(size=robot.nu)
            dw = rng.normal(size=robot.nc) * 20.0
            qi, qdi = jnp.asarray(q[i]), jnp.asarray(qd[i])
            d_tau, d_lam = map(np.asarray, mj.dynamics.internal_torque(robot, qi, qdi, dw))
            if name == "planar_leg_free":
                assert np.max(np.abs(d_tau)) < 1e-9 and np.max(np.abs(d_lam)) < 1e-9
                continue
            assert np.max(np.abs(d_lam)) > 1.0  # two feet: a part of it is internal
            a = mj.contact_dynamics(robot, qi, qdi, jnp.asarray(tau))
            b = mj.contact_dynamics(robot, qi, qdi, jnp.asarray(tau + d_tau))
            assert _rel(np.asarray(b.qdd), np.asarray(a.qdd)) < 1e-9
            np.testing.assert_allclose(b.wrench, np.asarray(a.wrench) + d_lam, atol=1e-8)
            _, _, Jc = _mujoco_terms(robot, q[i], qd[i])
            gen = robot.B @ d_tau + Jc.T @ d_lam
            assert np.max(np.abs(gen)) < 1e-8 * max(1.0, np.max(np.abs(Jc.T @ d_lam)))
            free = [j for j in range(m.nv) if not np.any(robot.B[j])]
            assert np.max(np.abs((Jc.T @ d_lam)[free])) < 1e-8
