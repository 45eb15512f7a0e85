"""Does a push on the base, by itself, ask the foot for more friction than it has?

At the stance (velocities zero), Eq 3 with the foot held gives the contact force as a linear
function of the torques and of a horizontal force ``F`` on the base body's centre of mass
(where ``MjData.xfrc_applied`` acts, as the stress catalogue's pushes do), from MuJoCo C's
mass matrix, bias forces and Jacobians. A linear program over the torques within their
limits then finds the largest ``F`` forward and backward for which some torques keep the
contact: ``fz > 0``, ``|fx| <= mu fz`` (the plant's friction) and the CoP on the sole.

Usage: ``python benchmarks/push_contact.py [--models M ...] [--mu 1.0]``. Prints, per model
and direction, the contact force's change per newton of push at fixed torques and the
largest push force (``inf``: unbounded), beside the ankle-strategy bound's 20 ms force.

``--trace FRACTION [...]`` also runs the stress catalogue's "push hold fwd" case on the
MuJoCo C plant (the defaults, ``--seed``) at those fractions of the ankle bound and prints
what the foot did: the largest ``|fx| / fz``, the foot site's largest x motion (what the
catalogue's slip criterion reads) and the sole's largest lift (heel or toe off the floor).
"""

from __future__ import annotations

import argparse

import mujoco
import numpy as np
from scipy.optimize import linprog

from mppi_jax import robots, stress
from mppi_jax.robots import planar_leg


def contact_map(robot, q):
    """``(lam0, G_tau, G_f)``: contact force ``(fx, fz, my) = lam0 + G_tau tau + G_f F``."""
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jp, jr, int(robot.contact_sites[0]))
    Jc = np.vstack([jp, jr])[list(robot.contact_rows[0])]
    jb, jbr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacBodyCom(m, d, jb, jbr, int(m.dof_bodyid[0]))  # the base: the first dof's body
    Mi = np.linalg.inv(M)
    K = np.linalg.inv(Jc @ Mi @ Jc.T) @ Jc @ Mi
    return K @ d.qfrc_bias, -K @ robot.B, -K @ jb[0]


def largest_push(robot, q, sign: float, mu: float) -> float:
    """The largest push force [N] (``sign`` +1 forward, -1 back) with the contact kept."""
    lam0, G_tau, G_f = contact_map(robot, q)
    heel, toe = robot.sole
    a = np.hstack([G_tau, sign * G_f[:, None]])  # rows fx, fz, my over [tau, F]
    fx, fz, my = (0, 1, 2)
    rows = [
        (-a[fz], lam0[fz]),  # fz >= 0
        (a[fx] - mu * a[fz], -(lam0[fx] - mu * lam0[fz])),
        (-a[fx] - mu * a[fz], -(-lam0[fx] - mu * lam0[fz])),
        (a[my] + heel * a[fz], -(lam0[my] + heel * lam0[fz])),  # CoP -my/fz >= heel
        (-a[my] - toe * a[fz], -(-lam0[my] - toe * lam0[fz])),  # CoP <= toe
    ]
    A, b = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
    bounds = [tuple(robot.tau_limits[i]) for i in range(robot.nu)] + [(0.0, None)]
    c = np.zeros(robot.nu + 1)
    c[-1] = -1.0
    res = linprog(c, A_ub=A, b_ub=b, bounds=bounds, method="highs")
    if res.status == 3:
        return float("inf")
    if not res.success:
        raise RuntimeError(f"no torques keep the contact even without a push: {res.message}")
    return float(res.x[-1])


def trace(model: str, fractions, seed: int = 0) -> None:
    """The catalogue's forward push during a hold at ``fractions`` of the ankle bound."""
    import jax

    from mppi_jax.sim import disturb
    from mppi_jax.sim.mujoco_plant import run_mujoco

    setup = stress.make_setup(model)
    pc = next(p for p in stress.catalogue(quick=True)[1] if p.name == "push hold fwd")
    bound = stress.ankle_bound(setup.robot, stress._push_q(setup, pc, seed))[0]
    dt = float(setup.controller.config.dt)
    print(
        "| model | push / bound | impulse [N s] | max abs(fx)/fz | max site motion [mm] | "
        "max sole lift [mm] | site at the end [mm] |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for frac in fractions:
        push = disturb.Push(pc.time, (frac * bound, 0.0), pc.duration)
        log = run_mujoco(
            setup.controller,
            setup.params(pc.goal),
            duration=pc.time + pc.recover,
            key=jax.random.key(seed),
            on_tick=disturb.push_on_tick(setup.robot, (push,), dt),
        )
        after = log.t >= pc.time
        ratio = np.abs(log.tangential_force[after]) / np.maximum(log.normal_force[after], 1e-9)
        print(
            f"| {model} | {frac:.2f} | {frac * bound:.2f} | {ratio.max():.2f} | "
            f"{1e3 * np.abs(log.foot_slip).max():.2f} | {1e3 * np.nanmax(log.foot_lift):.1f} | "
            f"{1e3 * log.foot_slip[-1]:.2f} |"
        )


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=["planar_leg_free", "planar_leg"])
    ap.add_argument("--mu", type=float, default=1.0, help="the plant's friction (shipped legs)")
    ap.add_argument("--duration", type=float, default=0.02, help="the push's length [s]")
    ap.add_argument("--trace", nargs="*", type=float, default=(), help="push fractions to run")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    print(
        "| model | push | dfx/dF, dfz/dF at fixed torques | largest force [N] | "
        "ankle bound [N s] | its force over the push [N] |"
    )
    print("|---|---|---|---:|---:|---:|")
    for name in args.models:
        robot = robots.load(name)
        q = np.asarray(robot.q0, float)
        _, _, G_f = contact_map(robot, q)
        bounds = stress.ankle_bound(robot, q)
        for k, (label, sign) in enumerate((("forward", 1.0), ("backward", -1.0))):
            f = largest_push(robot, q, sign, args.mu)
            print(
                f"| {name} | {label} | {sign * G_f[0]:.3f}, {sign * G_f[1]:.3f} | {f:.1f} | "
                f"{bounds[k]:.2f} | {bounds[k] / args.duration:.0f} |"
            )
    for name in args.models if args.trace else ():
        if not planar_leg.planar_base(robots.load(name)).free_pitch:
            continue  # the rail carries the pitch: the ankle bound does not limit it
        print()
        trace(name, args.trace, args.seed)


if __name__ == "__main__":
    main()
