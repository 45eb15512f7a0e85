"""A foot lifted and put back: the weight shift that makes room for it, and its schedule.

Standing on three feet needs the centre of mass over their triangle, and the shipped
quadruped's stands over the diagonal of the two feet beside the one to lift (its legs' mass
sits behind the hips), so the trunk moves first. :func:`shift_for` computes the smallest
horizontal trunk shift that puts the CoM ``margin`` inside the triangle of the other three
feet (the trunk carries the legs' upper parts with it; the shift is iterated on the model's
CoM with the feet held, a few Gauss-Newton steps). :func:`lift_margin` derives that margin
from the sampling noise: the samples' ZMP must not reach the ZMP term's shrunk edge, where
the term would favour the samples that accelerate the CoM towards it
(:mod:`.margins`). :func:`lift_schedule` then runs, on the pose task's parameters
(traced values: nothing compiles):

1. ``shift``: the trunk goal moves by that shift, four feet down; until the foot is back
   the reference governor's ``com_margin`` is the task's ``zmp_margin`` (the shift's own
   margin, from the noise on three feet, is what matters; the controller's four-foot
   default would stop a rear foot's shift 2 mm short);
2. ``unload``: the foot to lift is unloaded (the task's ``unload``, along a ramp from 0 to
   1 over 80 % of ``t_unload``, then held);
3. ``lift``: the contact mask drops it and its target rises ``height`` above where it
   stood along a smooth step over ``t_swing``; held for ``t_hold``;
4. ``lower``: its target comes down along the same step; when the plant's foot is within
   ``touch`` of the floor it is in contact again (mask 1) and the trunk goal goes back.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from mppi_jax.robot import Robot
from mppi_jax.robots.planar_biped.biped import joint_inertia
from mppi_jax.robots.quadruped.margins import noise_margin

__all__ = ["Phase", "shift_for", "lift_margin", "lift_schedule"]


class Phase(NamedTuple):
    """A phase of the lift: its name and start time [s].

    The ``lower`` phase starts when the foot is sent down; ``down`` when the plant's foot
    touches.
    """

    name: str
    start: float


def _com_and_feet(robot: Robot, q):
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    feet = np.array([d.site_xpos[s] for s in robot.contact_sites])
    return d.subtree_com[1].copy(), feet


def _closest_in_triangle(p, tri, margin):
    """The closest point to ``p`` of the triangle ``tri`` ``(3, 2)`` shrunk by ``margin``."""
    c = tri.mean(axis=0)
    a, b = tri[1] - tri[0], tri[2] - tri[0]
    area = a[0] * b[1] - a[1] * b[0]
    if area < 0:
        tri = tri[::-1]
    # Shrink: each edge moves inward by margin; the new vertices are the edges' crossings.
    lines = []
    for i in range(3):
        a, b = tri[i], tri[(i + 1) % 3]
        e = (b - a) / np.linalg.norm(b - a)
        n = np.array([e[1], -e[0]])  # outward for a counter-clockwise triangle
        lines.append((n, n @ a - margin))
    verts = []
    for i in range(3):
        (n1, b1), (n2, b2) = lines[i - 1], lines[i]
        verts.append(np.linalg.solve(np.stack([n1, n2]), [b1, b2]))
    verts = np.array(verts)
    if all(n @ p <= b for n, b in lines):
        return p
    best, dist = c, np.inf
    for i in range(3):
        a, b = verts[i], verts[(i + 1) % 3]
        t = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
        x = a + t * (b - a)
        if np.linalg.norm(x - p) < dist:
            best, dist = x, np.linalg.norm(x - p)
    return best


def shift_for(robot: Robot, foot: int, margin: float = 0.03, q=None):
    """The trunk's horizontal shift that puts the CoM ``margin`` inside the other feet.

    The feet stay where they stand at ``q`` (default the keyframe); the CoM is the model's
    with the legs' joints solved for the moved trunk (each leg's foot held: a few damped
    Gauss-Newton steps on MuJoCo's Jacobians).

    Args:
      robot: the quadruped.
      foot: the foot to lift (index into ``robot.contact_sites``).
      margin: how far inside the triangle of the other three feet the CoM goes [m].
      q: the stance (default the keyframe).

    Returns:
      ``(shift, q_shifted)``: the trunk's shift ``(2,)`` [m] and the stance after it
      ``(nq,)`` (the feet where they were).
    """
    q = np.array(robot.q0 if q is None else q, dtype=float)
    com, feet = _com_and_feet(robot, q)
    others = [i for i in range(len(robot.contact_sites)) if i != foot]
    tri = feet[others, :2]
    m = robot.mj_model
    d = mujoco.MjData(m)
    shift = np.zeros(2)
    for _ in range(6):
        target = _closest_in_triangle(com[:2], tri, margin)
        shift = shift + (target - com[:2])
        x = q.copy()
        x[0:2] = q[0:2] + shift
        for _ in range(20):  # legs: keep every foot where it stood
            d.qpos[:] = x
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            err, rows = [], []
            for s, p in zip(robot.contact_sites, feet):
                jp = np.zeros((3, m.nv))
                mujoco.mj_jacSite(m, d, jp, None, s)
                err.append(p - d.site_xpos[s])
                rows.append(jp[:, 6:])
            J, e = np.vstack(rows), np.concatenate(err)
            dq = np.linalg.solve(J.T @ J + 1e-8 * np.eye(J.shape[1]), J.T @ e)
            x[7:] += dq
            if np.max(np.abs(e)) < 1e-9:
                break
        com, _ = _com_and_feet(robot, x)
        if np.linalg.norm(_closest_in_triangle(com[:2], tri, margin) - com[:2]) < 1e-5:
            break
    return shift, x


def lift_margin(robot: Robot, params, foot: int, config=None) -> float:
    """How far inside the other three feet's triangle the CoM goes before ``foot`` lifts [m].

    The task's ``zmp_margin`` plus the farthest the samples' noise throws the ZMP beyond
    the mean's on the three feet (:func:`mppi_jax.robots.quadruped.margins.noise_margin`:
    ``sqrt(2 ln(N T))``, the expected largest of the ``N T`` draws of a tick, times the
    ZMP's scatter from one step's noise). Less, and the ZMP term, which only the
    samples thrown towards the near edge pay, favours the samples that accelerate the CoM
    towards it (the ZMP moves against the acceleration): the mean walks off the triangle.

    Args:
      robot: the quadruped.
      params: the controller's parameters (``sigma`` and the task's ``zmp_margin``).
      foot: the foot to lift.
      config: the controller's :class:`mppi_jax.ControllerConfig` (default the family's).
    """
    from mppi_jax.robots.quadruped.defaults import default_config

    cfg = default_config(robot) if config is None else config
    mask = 1.0 - np.eye(len(robot.contact_sites))[foot]
    zmp_margin = float(params.task.zmp_margin)
    _, q = shift_for(robot, foot, zmp_margin)
    return zmp_margin + noise_margin(robot, params.sigma, cfg, q, mask)


def lift_schedule(
    robot: Robot,
    params,
    foot: int,
    *,
    height: float = 0.03,
    margin: float | None = None,
    config=None,
    t_shift: float = 1.0,
    t_unload: float = 0.5,
    t_hold: float = 5.0,
    t_swing: float = 0.5,
    touch: float = 0.002,
):
    """A :func:`mppi_jax.robots.quadruped.run_quadruped` schedule that lifts ``foot``.

    Args:
      robot: the quadruped.
      params: the controller's parameters at the start (the pose task's, four feet down).
      foot: index of the foot to lift (into ``robot.contact_sites``).
      height: how high to lift it [m].
      margin: how far inside the three feet's triangle the CoM goes first [m] (None:
        :func:`lift_margin`, from the sampling noise).
      config: the controller's :class:`mppi_jax.ControllerConfig` (for :func:`lift_margin`;
        default the family's).
      t_shift: time for the trunk's shift [s].
      t_unload: time to unload the foot [s].
      t_hold: time on three feet with the foot up [s].
      t_swing: time the foot's target takes to go up, and again to go down [s].
      touch: the plant's foot this close to where it stood counts as down again [m].

    Returns:
      ``(schedule, phases)``: the callable, and the :class:`Phase` list (times at which
      each starts; the last, ``"down"``, is filled in when the foot touches).
    """
    task = params.task
    dtype = task.goal_pos.dtype
    if margin is None:
        margin = lift_margin(robot, params, foot, config)
    _, feet = _com_and_feet(robot, robot.q0)
    tri = np.delete(feet[:, :2], foot, axis=0)
    sides = [np.linalg.norm(tri[i] - tri[(i + 1) % 3]) for i in range(3)]
    half = 0.5 * sum(sides)
    inradius = np.sqrt(half * np.prod([half - a for a in sides])) / half
    if not margin < inradius:
        raise ValueError(
            f"margin={margin:.4f} m: the CoM cannot be that far inside the other feet's "
            f"triangle (its inradius is {inradius:.4f} m); lower the sampling noise "
            "(sigma) or the samples, or pass a smaller margin."
        )
    shift, _ = shift_for(robot, foot, margin)
    home = feet[foot]
    goal0 = np.asarray(task.goal_pos, dtype=float)
    margin0 = float(task.com_margin)
    n = len(robot.contact_sites)
    one = np.eye(n)[foot]
    t1, t2 = t_shift, t_shift + t_unload
    t3 = t2 + t_hold
    phases = [Phase("shift", 0.0), Phase("unload", t1), Phase("lift", t2), Phase("lower", t3)]
    state = {"down": False}

    def put(p, **kw):
        vals = {k: np.asarray(v, dtype) for k, v in kw.items()}
        return p._replace(task=p.task._replace(**vals))

    # A lifted leg moves only itself: the noise fit to the body it moved standing would
    # fling it. Its joints' noise scales by the square root of their effective inertia
    # lifted over standing (as the planar biped's lifted leg does: between the same torque
    # and the same acceleration).
    standing = joint_inertia(robot)
    lifted = joint_inertia(robot, contact_mask=1.0 - np.eye(len(robot.contact_sites))[foot])
    sigma_up = np.asarray(params.sigma, float) * np.sqrt(np.minimum(lifted / standing, 1.0))
    sigma0 = np.asarray(params.sigma, float)

    def schedule(k, t, data, p):
        shifted = goal0 + np.array([shift[0], shift[1], 0.0])
        swing = np.zeros((n, 3))
        if k == 0:
            return put(p, goal_pos=shifted, com_margin=float(task.zmp_margin))
        if t1 - 1e-9 <= t < t2 - 1e-9:
            # The load given up along a ramp (a step would jerk every foot's torque at
            # once): ``unload`` from 0 to 1 over the first 80 % of t_unload, then held at
            # 1 so that the plant settles on three feet before the foot leaves.
            return put(p, unload=one * min((t - t1) / (0.8 * t_unload), 1.0))
        if abs(t - t2) < 1e-9:
            swing[foot] = home
            p = p._replace(sigma=np.asarray(sigma_up, dtype))
            return put(p, unload=np.zeros(n), contact=1.0 - one, swing=swing)
        if t2 < t < t2 + t_swing + 1e-9 or t3 - 1e-9 < t < t3 + t_swing + 1e-9:
            # The target moves along a smooth step (zero speed at both ends), so that the
            # swing cost asks for a motion the horizon can carry out, not a jump.
            s = (t - t2 if t < t3 - 1e-9 else t3 + t_swing - t) / t_swing
            s = min(max(s, 0.0), 1.0)
            swing[foot] = home + [0.0, 0.0, height * s * s * (3.0 - 2.0 * s)]
            return put(p, swing=swing)
        if t > t3 and not state["down"]:
            z = data.site_xpos[robot.contact_sites[foot]][2]
            if z - home[2] < touch:
                state["down"] = True
                phases.append(Phase("down", t))
                p = p._replace(sigma=np.asarray(sigma0, dtype))
                return put(p, contact=np.ones(n), goal_pos=goal0, com_margin=margin0)
        return None

    return schedule, phases
