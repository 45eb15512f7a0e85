"""The planar biped: its contact sets, support region, task terms, noise and closed loop.

Its physics against MuJoCo C (terms, Jcdot, the contact condition, a weld of every foot in
the contact set, the statics) is in ``tests/test_dynamics.py`` with the other robots.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

import mppi_jax as mj
from mppi_jax.contact import support_interval
from mppi_jax.robots import planar_biped as pb
from mppi_jax.robots.planar_leg import default_sigma as leg_sigma
from mppi_jax.types import State, Step


@pytest.fixture(scope="module")
def biped():
    return pb.load_biped()


def test_contact_sets(biped):
    assert biped.feet == ("l", "r")
    m = biped.double.mj_model
    assert [m.site(s).name for s in biped.double.contact_sites] == ["foot_l", "foot_r"]
    assert [m.site(s).name for s in biped.single[1].contact_sites] == ["foot_r"]
    assert biped.on("r") is biped.single[1] and biped.on(pb.BOTH) is biped.double
    assert biped.double.nc == 6 and biped.single[0].nc == 3
    # Each sole from its own heel and toe sites; the region spans both at the keyframe:
    # the left sole from -0.05 to 0.15 m of its ankle, the right's toe 0.31 m ahead of it.
    np.testing.assert_allclose(biped.double.soles, [(-0.05, 0.15)] * 2, atol=1e-9)
    np.testing.assert_allclose(biped.double.sole, (-0.05, 0.31), atol=1e-6)
    assert biped.single[0].sole == pytest.approx((-0.05, 0.15))
    assert pb.accepts(biped.double) == []
    assert mj.robots.family_of(biped.double) is pb
    with pytest.raises(ValueError, match="choose 'both' or a foot"):
        biped.on("x")


def test_one_foot_is_not_a_biped():
    m = mujoco.MjModel.from_xml_path(str(mj.model_path("planar_leg_free")))
    with pytest.raises(ValueError, match="two feet, each with sites foot_<s>"):
        pb.load_biped(m)


def test_support_region_follows_the_feet(biped):
    """The span of the soles is computed where the frames put the feet: a foot set down
    5 cm further ahead moves the region's front edge by as much."""
    robot = biped.double
    frames = mj.contact_frame(robot, jnp.asarray(robot.q0, robot.dtype))
    lo, hi = map(float, support_interval(robot, frames))
    assert (lo, hi) == pytest.approx(robot.sole, abs=1e-6)
    (p0, R0), (p1, R1) = frames
    moved = ((p0, R0), (p1 + jnp.asarray([0.05, 0.0, 0.0], p1.dtype), R1))
    lo2, hi2 = map(float, support_interval(robot, moved))
    assert lo2 == pytest.approx(lo, abs=1e-6) and hi2 == pytest.approx(hi + 0.05, abs=1e-6)
    # One foot: its own sole, fixed.
    assert support_interval(biped.single[0], frames[:1]) == biped.single[0].sole


def test_noise_by_contact_set(biped):
    """Both feet down: the planar-leg family's noise. On one foot, the lifted leg's joints,
    which move only the leg below them, get less (the ankle least); the standing leg's
    barely change."""
    both = pb.default_sigma(biped, pb.BOTH)
    np.testing.assert_allclose(both, leg_sigma(biped.double))
    on_l = pb.default_sigma(biped, "l")
    inertia = pb.joint_inertia(biped.on("l")) / pb.joint_inertia(biped.double)
    np.testing.assert_allclose(on_l, both * np.sqrt(np.minimum(inertia, 1.0)))
    assert on_l[3] < both[3] and np.all(on_l[4:] < 0.5 * both[4:]) and on_l[5] < 0.2 * both[5]
    np.testing.assert_allclose(on_l[:3], both[:3], rtol=0.05)


@pytest.mark.slow  # compiles the three controllers (about 35 s each here), which the lift reuses
def test_controllers_tick(biped):
    """Each contact set's controller: 20 ticks fed their own prediction, finite, within the
    torque limits, one state layout for all (the closed loop hands it on), no recompile."""
    ctrls = pb.controllers(biped)
    home = np.asarray(mj.robots.planar_leg.stance(biped.double))
    state = None
    for support, ctrl in ctrls.items():
        robot = biped.on(support)
        params = ctrl.make_params(goal=home)
        q, qd = np.asarray(robot.q0, np.float32), np.zeros(robot.nv, np.float32)
        fresh = ctrl.init(params, q, jax.random.key(0))
        if state is not None:
            assert jax.tree.structure(state) == jax.tree.structure(fresh)
        state, sizes = fresh, []
        for _ in range(20):
            out, state = ctrl.step(params, state, q, qd)
            q, qd = np.asarray(out.q_des), np.asarray(out.qd_des)
            sizes.append(ctrl.step._cache_size())
        assert bool(out.ok), support
        for name, value in out._asdict().items():
            assert np.all(np.isfinite(np.asarray(value))), (support, name)
        assert np.all(np.abs(np.asarray(out.tau_star)) <= robot.tau_limits[:, 1] + 1e-4)
        assert sizes[-1] == sizes[0], support


def _step(robot, q, tau):
    """One rollout step as a task's cost sees it, at rest at q under the torques tau."""
    with jax.enable_x64(False):
        q = jnp.asarray(q, robot.dtype)
        qd = jnp.zeros(robot.nv, robot.dtype)
        dyn = mj.contact_dynamics(robot, q, qd, jnp.asarray(tau, robot.dtype))
        cq = mj.contact_quantities(robot, dyn.wrench, dyn.frames)
        return Step(
            k=jnp.asarray(0),
            x=State(q, qd),
            dyn=dyn,
            contact=cq,
            u=jnp.zeros(robot.nu, robot.dtype),
            tau=jnp.asarray(tau, robot.dtype),
            stop_side=None,
            frames=dyn.frames,
        )


def test_task_terms_per_foot(biped):
    """Both feet down: the terms see each foot's own load. At the holding torques each
    foot's centre of pressure is inside its sole; a right-ankle torque that moves that
    foot's centre of pressure past its toe costs foot_cop while the sum's ZMP may stay
    inside the span; unloading a foot costs its force over the weight."""
    robot = biped.double
    task = pb.biped_task(biped, pb.BOTH)
    home = np.asarray(mj.robots.planar_leg.stance(robot))
    params = task.make_params(goal=home, unload=(0.0, 1.0))
    ref = jnp.concatenate([params.goal, params.swing])
    tau0 = np.asarray(mj.static_torques(robot, jnp.asarray(robot.q0, robot.dtype))[0])
    s0 = _step(robot, robot.q0, tau0)
    terms = task.stage_cost(params, ref, s0)
    assert float(terms["foot_cop"]) == 0.0
    w = np.asarray(mj.contact.wrench6(robot, s0.dyn.wrench))
    weight = float(np.sum(robot.mj_model.body_mass) * 9.81)
    assert float(terms["unload"]) == pytest.approx((abs(w[1, 2]) + abs(w[1, 0])) / weight, rel=1e-4)
    tipped = tau0.copy()
    tipped[5] += 15.0  # the right ankle: about 15 N m / 59 N = 25 cm of centre of pressure
    terms = task.stage_cost(params, ref, _step(robot, robot.q0, tipped))
    assert float(terms["foot_cop"]) > 1.0


def test_load_shared_by_the_lever_rule(biped):
    """Both feet down, ``allocate``: the totals (forces, moment about the origin) kept,
    hence the motion; each foot's centre of pressure at its sole's middle where the total's
    place allows, else the lighter foot at fz_min and both feet equally far from tipping;
    the same friction ratio on both; off while a foot is unloaded and with share_load off."""
    robot = biped.double
    task = pb.biped_task(biped, pb.BOTH)
    assert pb.biped_task(biped, pb.BOTH, share_load=False).allocate is None
    assert pb.biped_task(biped, "l").allocate is None
    home = np.asarray(mj.robots.planar_leg.stance(robot))
    params = task.make_params(goal=home)
    q = jnp.asarray(robot.q0, robot.dtype)
    x = State(q, jnp.zeros(robot.nv, robot.dtype))
    frames = mj.contact_frame(robot, q)
    px = [float(f[0][0]) for f in frames]
    mid = [px[i] + 0.5 * sum(robot.soles[i]) for i in range(2)]
    half = [0.5 * (robot.soles[i][1] - robot.soles[i][0]) for i in range(2)]
    fz_min = float(params.cost.fz_min)
    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(40):
        w = np.zeros((2, 6))
        w[:, 2] = rng.uniform(10.0, 110.0, 2)
        w[:, 0] = rng.uniform(-10.0, 10.0, 2)
        w[:, 4] = rng.uniform(-6.0, 6.0, 2)
        lam = jnp.asarray(w[:, [0, 2, 4]].reshape(-1), robot.dtype)
        out = np.asarray(mj.contact.wrench6(robot, task.allocate(params, x, lam, frames)))

        def totals(v):
            return v[:, 0].sum(), v[:, 2].sum(), sum(v[i, 4] - px[i] * v[i, 2] for i in range(2))

        np.testing.assert_allclose(totals(out), totals(w), atol=1e-3)
        fz, cop = out[:, 2], [px[i] - out[i, 4] / out[i, 2] for i in range(2)]
        assert np.all(fz >= fz_min - 1e-3)
        np.testing.assert_allclose(out[:, 0] / fz, w[:, 0].sum() / w[:, 2].sum(), rtol=1e-4)
        off = [abs(cop[i] - mid[i]) for i in range(2)]
        margin = [half[i] * fz[i] - off[i] * fz[i] for i in range(2)]
        if max(off) < 1e-5:
            seen.add("middles")
        elif min(off) < 1e-5:
            seen.add("lighter in the middle")
            light = int(np.argmin(fz))
            assert off[light] < 1e-5 and fz[light] == pytest.approx(fz_min, abs=1e-3)
        else:
            seen.add("equal margins")
            assert fz.min() == pytest.approx(fz_min, abs=1e-3)
            assert margin[0] == pytest.approx(margin[1], abs=1e-3)
    assert seen == {"middles", "lighter in the middle", "equal margins"}, seen
    unloading = task.make_params(goal=home, unload=(0.0, 1.0))
    np.testing.assert_array_equal(task.allocate(unloading, x, lam, frames), lam)


@pytest.mark.slow  # two inspect programs of the both-feet controller
def test_load_sharing_moves_the_split_not_the_motion(biped):
    """Corrections that only move load (50 N off the rear foot, the internal torque of that
    wrench change) rolled out with and without the lever rule: the same states to rounding
    (neither moves the robot), but only without it is the rear foot left below fz_min."""
    robot = biped.double
    home = np.asarray(mj.robots.planar_leg.stance(robot))
    q = np.asarray(robot.q0, np.float32)
    qd = np.zeros(robot.nv, np.float32)
    dw = np.zeros(robot.nc, np.float32)
    dw[1], dw[4] = -50.0, 50.0  # rows fx, fz, my of each foot: the left (rear) foot's fz down
    d_tau, _ = mj.dynamics.internal_torque(robot, jnp.asarray(q), jnp.asarray(qd), jnp.asarray(dw))
    u = jnp.broadcast_to(d_tau, (pb.controllers(biped)[pb.BOTH].config.horizon, robot.nu))
    outs = {}
    for share in (True, False):
        ctrl = pb.controllers(biped, share_load=share)[pb.BOTH]
        params = ctrl.make_params(goal=home)
        state = ctrl.init(params, q, jax.random.key(0))
        outs[share] = ctrl.inspect(params, state, q, qd, u)
    np.testing.assert_allclose(outs[True].q, outs[False].q, atol=2e-5)
    np.testing.assert_allclose(outs[True].fz, outs[False].fz, rtol=1e-4)  # the total's
    assert float(jnp.max(outs[False].terms["unilateral"])) > 1.0
    assert float(jnp.max(outs[True].terms["unilateral"])) == 0.0


def test_task_terms_lifted_foot(biped):
    """One foot down: the lifted foot's target error is where its site is from the target."""
    robot = biped.on("l")
    task = pb.biped_task(biped, "l")
    home = np.asarray(mj.robots.planar_leg.stance(robot))
    at_rest = task.make_params(goal=home)  # default target: where the right foot stands
    up = task.make_params(goal=home, swing=np.asarray(at_rest.swing) + [0.0, 0.03])
    tau0 = np.asarray(mj.static_torques(robot, jnp.asarray(robot.q0, robot.dtype))[0])
    s = _step(robot, robot.q0, tau0)
    for params, err in ((at_rest, 0.0), (up, 0.03)):
        ref = jnp.concatenate([params.goal, params.swing])
        terms = task.stage_cost(params, ref, s)
        assert float(terms["swing"]) == pytest.approx(err**2, abs=1e-9)
        assert float(terms["swing_pitch"]) < 1e-10
        assert "foot_cop" not in terms and "unload" not in terms
    with pytest.raises(ValueError, match="unload"):
        task.make_params(goal=home, unload=(0.0, 2.0))


def test_bad_phases(biped):
    home = tuple(mj.robots.planar_leg.stance(biped.double))
    with pytest.raises(ValueError, match="phases is empty"):
        pb.run_biped(biped, [])
    with pytest.raises(ValueError, match="until='later'"):
        pb.run_biped(biped, [pb.Phase(pb.BOTH, home, 1.0, until="later")])
    with pytest.raises(ValueError, match="'unloaded' needs both feet down"):
        pb.run_biped(biped, [pb.Phase("l", home, 1.0, until="unloaded", unload="r")])
    with pytest.raises(ValueError, match="'touchdown' needs one foot down"):
        pb.run_biped(biped, [pb.Phase(pb.BOTH, home, 1.0, until="touchdown")])
    with pytest.raises(ValueError, match="choose 'both' or a foot"):
        pb.run_biped(biped, [pb.Phase("x", home, 1.0)])


def _log(n, phases, **change):
    """A synthetic episode: both feet still and loaded, phase by phase."""
    per = n // len(phases)
    base = dict(
        t=np.arange(n) * 0.005,
        phase=np.repeat(np.arange(len(phases)), per),
        support=tuple(p.support for p in phases),
        q=np.zeros((n, 9)),
        qd=np.zeros((n, 9)),
        tau=np.zeros((n, 6)),
        position=np.tile([0.0, 0.664], (n, 1)),
        fz=np.full((n, 2), 59.0),
        fx=np.zeros((n, 2)),
        n_contacts=np.full((n, 2), 4),
        site=np.tile([[-0.13, 0.0], [0.03, 0.0]], (n, 1, 1)),
        sole_height=np.zeros((n, 2)),
        compute_time=np.full(n, 1e-3),
        ok=np.ones(n, bool),
        phase_end=np.arange(1, len(phases) + 1) * per,
        failed="",
    )
    base.update(change)
    return pb.BipedLog(**base)


def test_metrics_fail_what_they_should(biped):
    """The judge of an episode fails a foot that slips, a lifted foot that carries load or
    touches the floor, and a lost contact; it passes the clean episode."""
    home = (0.0, 0.664)
    phases = [pb.Phase(pb.BOTH, home, 1.0), pb.Phase("l", home, 1.0), pb.Phase(pb.BOTH, home, 1.0)]
    n = 600
    lifted = (np.arange(n) >= 200) & (np.arange(n) < 400)
    fz = np.where(lifted[:, None] & (np.arange(2) == 1), 0.0, 59.0)
    height = np.where(lifted[:, None] & (np.arange(2) == 1), 0.02, 0.0)
    good = pb.biped_metrics(_log(n, phases, fz=fz, sole_height=height), biped, phases)
    assert good["success"], good
    site = np.tile([[-0.13, 0.0], [0.03, 0.0]], (n, 1, 1))
    site[500:, 0, 0] += 0.002  # the left foot slides 2 mm
    slid = pb.biped_metrics(_log(n, phases, fz=fz, sole_height=height, site=site), biped, phases)
    assert not slid["success"] and slid["max_slip"] == pytest.approx(0.002)
    loaded = fz.copy()
    loaded[350, 1] = 5.0  # the lifted foot touches down
    touched = pb.biped_metrics(_log(n, phases, fz=loaded, sole_height=height), biped, phases)
    assert not touched["success"] and touched["lifted_load"] == 5.0
    lost = fz.copy()
    lost[450, 0] = 0.0
    dropped = pb.biped_metrics(_log(n, phases, fz=lost, sole_height=height), biped, phases)
    assert not dropped["success"] and dropped["contact_lost_in_phases"] == [2]


@pytest.mark.slow
def test_run_biped_takes_what_the_model_does_not_know(biped):
    """The loop's disturbances reach the plant only: a push adds about its impulse to the
    base's momentum, a payload adds its weight to the feet's loads, a tick of delay changes
    the run; a bad push is refused before anything runs."""
    from mppi_jax.sim import disturb

    home = tuple(mj.robots.planar_leg.stance(biped.double))
    phases = pb.goal_phases(biped, home, 0.15)
    with pytest.raises(ValueError, match="Push.duration"):
        pb.run_biped(biped, phases, pushes=(disturb.Push(0.05, (1.0, 0.0), 0.0),))
    plain = pb.run_biped(biped, phases, seed=0)
    pushed = pb.run_biped(biped, phases, seed=0, pushes=(disturb.Push(0.05, (2.0, 0.0), 0.02),))
    m = biped.double.mj_model
    d = mujoco.MjData(m)

    def momentum(log, k):  # the whole robot's, world x [N s]
        d.qpos[:], d.qvel[:] = log.q[k], log.qd[k]
        mujoco.mj_forward(m, d)
        mujoco.mj_subtreeVel(m, d)
        return m.body_subtreemass[0] * d.subtree_linvel[0][0]

    k = int(round(0.075 / 0.005))  # the push's end
    dp = momentum(pushed, k) - momentum(plain, k)
    assert 0.6 * 2.0 < dp < 1.02 * 2.0, dp  # the floor's friction takes some of it
    np.testing.assert_array_equal(pushed.q[:10], plain.q[:10])  # nothing before the push
    heavy = pb.run_biped(biped, phases, seed=0, error=disturb.ModelError(payload=1.0))
    g = 9.81
    load = heavy.fz[-10:].sum(axis=1).mean() - plain.fz[-10:].sum(axis=1).mean()
    assert load == pytest.approx(1.0 * g, rel=0.15), load
    late = pb.run_biped(biped, phases, seed=0, sensing=disturb.Sensing(delay=1))
    assert not np.array_equal(late.tau, plain.tau)
    assert pb.biped_metrics(late, biped, phases)["contact_kept"]


@pytest.mark.slow
def test_stand_on_one_foot(biped):
    """The whole lift on the MuJoCo C plant with the defaults: weight onto the left foot,
    the right lifted and held up, set down, back to the middle; every phase done, the
    feet that should be down never lose contact or slip 1 mm, the lifted one is up."""
    phases = pb.lift_phases(biped, "l", stand=1.0, settle=0.5)
    log = pb.run_biped(biped, phases, seed=1)
    m = pb.biped_metrics(log, biped, phases)
    assert m["success"], m
    assert m["lift_min"] > 0.01
    assert m["phases_done"] == len(phases)


def test_cli_refusals_and_check_model(capsys):
    """The command line names what is wrong before anything compiles, and check-model
    reports the biped's contact sets."""
    from mppi_jax.cli import main

    assert main(["biped", "--foot", "x"]) == 2
    assert "--foot 'x': the feet are ['l', 'r']" in capsys.readouterr().err
    assert main(["run", "--model", "planar_biped", "--task", "hold"]) == 2
    assert "mppi-leg biped" in capsys.readouterr().err
    assert main(["check-model", "planar_biped"]) == 0
    out = capsys.readouterr().out
    assert "family: planar_biped (feet l, r)" in out and "mppi-leg biped" in out
