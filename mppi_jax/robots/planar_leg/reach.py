"""The closest base position a planar leg can hold with its foot in place: Task 2's reference.

Independent of the controller and of :mod:`mppi_jax.dynamics`: it uses only MuJoCo's C
engine (``mj_kinematics``, ``mj_comPos``, ``mj_rne`` for the gravity forces, ``mj_jacSite``).

A pose is *feasible* when
  - the foot's contact frame is where it stands at the stance keyframe, flat (its pitch 0);
  - every joint is inside its range (and the base pitch, on the free-pitch leg, is the
    stance's: the torso the controller's cost asks for; any joint besides the hip, knee and
    ankle, a waist say, is at its stance angle too);
  - some torques within the actuator limits hold it still with the stance contact: the
    equilibrium ``B tau + Jc^T lam = g(q)`` has a solution with the normal force positive,
    the ZMP ``-my / fz`` inside the sole and ``|fx| <= mu fz``.

The equilibrium has ``nu + nc - rank`` free parameters: none on the free-pitch leg, one on
the rail leg (whose rail carries a pitch moment). The constraints are linear in the unknowns,
so along that one direction each gives an interval and the pose is feasible when the
intervals intersect. The search runs a grid over the hip and knee angles (the ankle follows
from the flat foot), then refines it around the best feasible pose.
"""

from __future__ import annotations

import mujoco
import numpy as np

from mppi_jax.robot import Robot
from mppi_jax.robots.planar_leg.base import (
    PlanarBase,
    base_xz,
    flat_ankle,
    leg_joints,
    stance_pose,
)

__all__ = ["SUPPORT_MARGIN", "closest_reachable", "static_feasible"]

#: The safety margin of the family's goal tasks [m]: the support region is the sole shrunk by
#: this much at the heel and the toe, both in the reference (``closest_reachable(...,
#: margin=SUPPORT_MARGIN)``) and in the controller's capture-point and governor terms. The
#: closest point with no margin puts the free-pitch leg's centre of mass exactly over the toe,
#: a pose no controller can hold robustly.
SUPPORT_MARGIN = 0.02


def _pose(robot: Robot, base: PlanarBase, d, hip_knee, foot0, flat, pitch=None):
    """Position ``q`` with the joint angles given and the foot at ``foot0``, flat.

    ``flat`` is :func:`~mppi_jax.robots.planar_leg.base.flat_ankle` of the robot; the base
    pitch (world, None: the stance's) and any joint besides the leg's as at the stance.
    """
    m = robot.mj_model
    act = list(leg_joints(robot))
    q = stance_pose(robot, base)
    if base.free_pitch:
        q[base.pitch] = base.pitch_sign * (base.pitch0 if pitch is None else pitch)
    q[act[0]], q[act[1]] = hip_knee
    q[act[2]] = flat(hip_knee[0], hip_knee[1], pitch)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    sid = robot.contact_sites[0]
    q[base.x] += foot0[0] - d.site_xpos[sid][0]
    q[base.z] += foot0[2] - d.site_xpos[sid][2]
    return q


def static_feasible(
    robot: Robot, q: np.ndarray, mu: float = 1.0, margin: float = 0.0, joint_margin: float = 0.0
) -> bool:
    """Whether torques within limits hold pose ``q`` still on a flat, planted foot.

    Args:
      robot: the robot (a planar leg with a fx, fz, my contact frame).
      q: the pose ``(nq,)``.
      mu: friction coefficient the foot may use.
      margin: the support region is the sole shrunk by this much at the heel and the toe [m].
      joint_margin: every limited joint at least this far inside its range [rad].

    Returns:
      True if a holding torque exists with fz > 0, the ZMP inside the (shrunk) sole and
      ``|fx| <= mu fz``.
    """
    m = robot.mj_model
    lo_q = np.where(m.jnt_limited, m.jnt_range[:, 0] + joint_margin, -np.inf)
    hi_q = np.where(m.jnt_limited, m.jnt_range[:, 1] - joint_margin, np.inf)
    if np.any(q < lo_q[m.dof_jntid]) or np.any(q > hi_q[m.dof_jntid]):
        return False
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    g = np.zeros(m.nv)
    mujoco.mj_rne(m, d, 0, g)  # qd = 0, qdd = 0: the gravity forces
    sid = robot.contact_sites[0]
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jacp, jacr, sid)
    rows = robot.contact_rows[0]
    if tuple(rows) != (0, 2, 4):
        raise ValueError("static_feasible needs a planar contact frame with rows fx, fz, my.")
    Jc = np.vstack([jacp, jacr])[list(rows)]
    A = np.hstack([robot.B, Jc.T])  # unknowns x = [tau (nu); fx, fz, my]
    x0, *_ = np.linalg.lstsq(A, g, rcond=None)
    if np.linalg.norm(A @ x0 - g) > 1e-8 * max(1.0, np.linalg.norm(g)):
        return False  # no equilibrium at all
    _, sv, vt = np.linalg.svd(A)
    rank = int(np.sum(sv > 1e-10 * sv[0]))
    N = vt[rank:].T  # null space, (nu + 3, k)
    nu = robot.nu
    heel, toe = robot.sole[0] + margin, robot.sole[1] - margin
    if heel >= toe:
        raise ValueError(f"margin={margin} leaves no support region of the sole {robot.sole}.")
    # Linear constraints c @ x <= b.
    C, b = [], []
    for i in range(nu):
        e = np.zeros(nu + 3)
        e[i] = 1.0
        C += [e, -e]
        b += [robot.tau_limits[i, 1], -robot.tau_limits[i, 0]]
    fx, fz, my = nu, nu + 1, nu + 2

    def row(**coef):
        r = np.zeros(nu + 3)
        for k, v in coef.items():
            r[{"fx": fx, "fz": fz, "my": my}[k]] = v
        return r

    C += [row(fz=-1.0)]  # fz >= small
    b += [-1e-6]
    C += [row(my=1.0, fz=heel)]  # -my/fz >= heel  <=>  my + heel fz <= 0
    b += [0.0]
    C += [row(my=-1.0, fz=-toe)]  # -my/fz <= toe  <=>  -my - toe fz <= 0
    b += [0.0]
    C += [row(fx=1.0, fz=-mu), row(fx=-1.0, fz=-mu)]
    b += [0.0, 0.0]
    C, b = np.asarray(C), np.asarray(b)
    slack = b - C @ x0
    if N.shape[1] == 0:
        return bool(np.all(slack >= -1e-9))
    if N.shape[1] > 1:
        raise ValueError("static_feasible handles at most one redundant equilibrium direction.")
    a = C @ N[:, 0]
    lo, hi = -np.inf, np.inf
    for ai, si in zip(a, slack):
        if abs(ai) < 1e-12:
            if si < -1e-9:
                return False
        elif ai > 0:
            hi = min(hi, si / ai)
        else:
            lo = max(lo, si / ai)
    return bool(lo <= hi + 1e-12)


def closest_reachable(
    robot: Robot,
    base,
    goal,
    *,
    mu: float = 1.0,
    margin: float = 0.0,
    joint_margin: float = 0.0,
    coarse: float = 0.02,
    fine: float = 0.002,
    tol: float = 0.01,
    max_refine: int = 24,
) -> tuple[np.ndarray, np.ndarray]:
    """Closest feasible base position (world ``(x, z)``) to ``goal``, and its pose.

    Args:
      robot: a planar leg (its hip, knee and ankle:
        :func:`~mppi_jax.robots.planar_leg.base.leg_joints`).
      base: its :class:`mppi_jax.robots.planar_leg.base.PlanarBase`.
      goal: the base goal world ``(x, z)`` [m].
      mu: friction coefficient the foot may use.
      margin: safety margin of the support region (see :func:`static_feasible`) [m]; Task 2
        uses :data:`SUPPORT_MARGIN`, the one the controller keeps.
      joint_margin: every limited joint at least this far inside its range [rad]; Task 2
        uses the goal task's ``limit_margin``, the one the controller's cost keeps.
      coarse: grid step of the first search over hip and knee angles [rad].
      fine: grid step of the refinement around each coarse candidate [rad].
      tol: every feasible coarse pose within this distance [m] of the nearest feasible one
        is refined (at most ``max_refine`` of them, nearest first): where the edge of the
        feasible set runs almost along a circle about the goal (the free-pitch leg's goal
        far ahead), the nearest coarse pose can lie in another part of that edge than the
        optimum, and refining it alone missed the optimum by 11 mm (2.9 mm farther from the
        goal).
      max_refine: the most coarse candidates refined.

    Returns:
      ``(p, q)``: the base position ``(2,)`` and the pose ``(nq,)``.

    Raises:
      ValueError: if no feasible pose exists on the grid.
    """
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = robot.q0
    mujoco.mj_kinematics(m, d)
    foot0 = d.site_xpos[robot.contact_sites[0]].copy()
    goal = np.asarray(goal, dtype=float)
    if goal.shape != (2,) or not np.all(np.isfinite(goal)):
        raise ValueError(f"goal={goal.tolist()} must be a finite base position (x, z) [m].")
    act = list(leg_joints(robot))
    rng = [m.jnt_range[m.dof_jntid[i]] + [joint_margin, -joint_margin] for i in act[:2]]
    if any(r[0] > r[1] for r in rng):
        raise ValueError(f"joint_margin={joint_margin} leaves no range of the hip or knee.")
    # Distances are ranked by how much farther than the stance base a pose is from the goal:
    # |p - g| - |c - g| = (|p - c|^2 - 2 (p - c).(g - c)) / (|p - g| + |c - g|), which keeps
    # its digits for a goal however far away (|p - g| itself rounds to the goal's magnitude:
    # at 1e17 m every pose is equally far, and the first on the grid won).
    c = base_xz(base, robot.q0)
    gc = goal - c

    def excess(p):
        r = p - c
        den = np.linalg.norm(r - gc) + np.linalg.norm(gc)
        return (r @ r - 2.0 * (r @ gc)) / den if den > 0 else 0.0

    flat = flat_ankle(robot, base)

    def candidates(hs, ks):
        """Feasible grid poses, nearest first: all within ``tol`` of the nearest one."""
        poses = [(h, k, _pose(robot, base, d, (h, k), foot0, flat)) for h in hs for k in ks]
        dists = np.array([excess(base_xz(base, q)) for _, _, q in poses])
        found = []
        for i in np.argsort(dists, kind="stable"):
            if found and dists[i] > found[0][0] + tol:
                break
            if static_feasible(robot, poses[i][2], mu, margin, joint_margin):
                found.append((dists[i], poses[i]))
                if len(found) >= max_refine:
                    break
        return found

    hs = np.arange(rng[0][0], rng[0][1] + 1e-9, coarse)
    ks = np.arange(rng[1][0], rng[1][1] + 1e-9, coarse)
    coarse_best = candidates(hs, ks)
    if not coarse_best:
        raise ValueError("no statically feasible pose with the foot in place was found.")
    span = np.arange(-coarse, coarse + 1e-12, fine)
    best = (np.inf, None)
    for _, (h0, k0, _) in coarse_best:
        fine_best = candidates(
            np.unique(np.clip(h0 + span, *rng[0])), np.unique(np.clip(k0 + span, *rng[1]))
        )
        if fine_best and fine_best[0][0] < best[0]:
            best = (fine_best[0][0], fine_best[0][1][2])
    q = best[1]
    return base_xz(base, q), q
