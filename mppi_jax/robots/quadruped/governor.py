"""Reference governor of the quadruped: the pose goal moved to one the feet can hold.

A 0.1 s horizon cannot see where chasing a trunk goal out of reach ends: a knee on its
stop, the centre of mass over the edge of the feet's polygon, a foot unloaded and gone. The
governor removes the cause. Every tick it moves the task's reference (a trunk pose) from
where it was toward the goal, as far as the pose stays *statically holdable with the feet in
contact where they are now*; the cost tracks the reference. A reachable goal is accepted at
once (the reference is the goal: the task is unchanged); an unreachable one ends at the
edge of the holdable set, which MPPI approaches and holds as it would a reachable goal.

A trunk pose ``(p, R)`` is holdable when:

- every leg in contact reaches its foot: the leg's joint angles that put the foot where it
  stands (inverse kinematics: damped Gauss-Newton on the robot's own kinematics, warm-started
  from the reference's angles of the last tick) leave less than ``IK_TOL`` of error;
- those angles are at least ``limit_margin`` inside their ranges;
- the feet in contact can carry the weight standing still with each at least ``fz_min``:
  with vertical forces ``f_i >= fz_min``, ``sum f_i = W`` and ``sum f_i p_i = W c`` (``c``
  the centre of mass over the ground), that is the point ``(c - fz_min/W sum p_i) / (1 -
  n fz_min / W)`` inside the polygon of the feet in contact, and it is asked to be at least
  ``com_margin`` inside. The margin leaves the centre of pressure room for the approach
  and for the samples' noise: the task's ``zmp_margin`` plus ``z_com a / g``, ``a = gain x
  max_speed`` the largest acceleration of the goal-seeking velocity (a table-cart bound),
  plus, from the family's controller, how far a tick's torque noise throws the ZMP
  (:func:`mppi_jax.robots.quadruped.margins.noise_margin`), by default.

The search per tick (a vmap over candidates, fixed shapes): the whole step to the goal and
its ``1/2 ... 1/16``, and each of the six pose coordinates' part of it alone (so that the
reference slides along the set's edge toward the goal where the straight way is blocked).
It takes the holdable candidate nearest the goal by the task's own position and
orientation weights; with none, it stays. Once the reference is on the goal the search is
skipped (a ``lax.cond``: a reachable goal costs the tick nothing after its first), and so
it is after a search that moved nothing, until the goal, the contact set or the margins
change (an unreachable goal costs the tick nothing once its reference has stopped).
Jittable; nothing recompiles when the goal, the contact set or the margins change.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mppi_jax import contact as contact_lib
from mppi_jax import dynamics
from mppi_jax.dynamics.manifold import quat_exp, quat_mul
from mppi_jax.robot import Robot, joint_chain
from mppi_jax.robots.quadruped.model import orientation_error

__all__ = ["GovernorState", "make_governor", "IK_TOL", "IK_ITERS", "FRACTIONS"]

#: The most a leg in contact may miss its foot for the pose to count as reachable [m].
IK_TOL = 1e-3
#: Gauss-Newton iterations of the inverse kinematics per candidate and tick.
IK_ITERS = 4
#: Fractions of the step to the goal tried along the straight way each tick.
FRACTIONS = (1.0, 0.5, 0.25, 0.125, 0.0625)
#: How close to the goal [m + rad] the reference counts as on it (rounding of a full step).
ON_GOAL = 1e-5
#: Fraction of the step each pose coordinate alone is tried at.
AXIS_FRACTION = 0.25


class GovernorState(NamedTuple):
    """The governor's state (the pose task's state).

    Attributes:
      pose: the reference trunk pose ``(7,)``: position and unit quaternion.
      angles: the leg joint angles that hold it ``(n_legs_joints,)`` (the IK warm start).
      asked: what the last search was asked (the goal, the contact set, the margins and
        the load, concatenated).
      stalled: whether that search moved nothing (a boolean scalar): the search is then
        skipped while the question is the same.
    """

    pose: jax.Array
    angles: jax.Array
    asked: jax.Array
    stalled: jax.Array


def _leg_columns(robot: Robot) -> np.ndarray:
    """``(n_sites, n_act)`` 1 where an actuated joint moves the foot of a contact site."""
    m = robot.mj_model
    out = np.zeros((len(robot.contact_sites), len(robot.actuated_dofs)))
    for i, s in enumerate(robot.contact_sites):
        chain = set(joint_chain(m, int(m.site_bodyid[s])))
        for j, dof in enumerate(robot.actuated_dofs):
            out[i, j] = float(int(m.dof_jntid[dof]) in chain)
    return out


def make_governor(robot: Robot, pos_weight: float, rot_weight: float):
    """The quadruped's governor: ``(init, update)``.

    ``init(q) -> GovernorState`` at the trunk's pose of ``q``; ``update(state, goal_pos,
    goal_quat, q, contact, limit_margin, com_margin, load, max_step) -> (pose, state)``: the
    reference pose ``(7,)`` of this tick, moved at most ``max_step`` (the norm of position
    [m] and rotation vector [rad]) from the last; ``load`` is the least normal force of a
    foot in contact over the weight.

    Args:
      robot: a quadruped (point feet, a free root joint, actuated legs).
      pos_weight: the task's weight of the squared position error [1/m^2].
      rot_weight: the task's weight of the squared rotation error [1/rad^2]; with
        ``pos_weight``, which candidate is nearest the goal.
    """
    act = jnp.asarray(robot.actuated_qpos)
    act_dofs = list(robot.actuated_dofs)
    lo = jnp.asarray(robot.dof_range[act_dofs, 0])
    hi = jnp.asarray(robot.dof_range[act_dofs, 1])
    cols = jnp.asarray(_leg_columns(robot))  # (n_sites, n_act)
    q_ref = jnp.asarray(robot.q0)

    def _q(pose, angles):
        return q_ref.astype(pose.dtype).at[0:7].set(pose).at[act].set(angles)

    def _feet(pose, angles):
        _, frames = dynamics.com_and_frames(robot, _q(pose, angles))
        return jnp.stack([p for p, _ in frames])

    def holdable(pose, angles0, feet, contact, limit_margin, com_margin, load):
        """Whether ``pose`` is holdable, and the leg angles that hold it."""
        dtype = pose.dtype
        # Rows of a leg in the air are its own angles held: its columns move nothing else.
        free = (1.0 - contact) @ cols  # (n_act,) 1 on a lifted leg's joints
        row_on = jnp.repeat(contact, 3)

        def gn(_, th):
            def flat(a):
                f = _feet(pose, a).reshape(-1)
                return f, f

            J, f = jax.jacfwd(flat, has_aux=True)(th)
            r = (feet.reshape(-1) - f) * row_on
            J = J * row_on[:, None]
            JtJ = J.T @ J + jnp.diag(free + 1e-8)
            th = th + jnp.linalg.solve(JtJ, J.T @ r)
            return jnp.clip(th, lo.astype(dtype), hi.astype(dtype))

        th = jax.lax.fori_loop(0, IK_ITERS, gn, angles0)
        q = _q(pose, th)
        com, frames = dynamics.com_and_frames(robot, q)
        reached = jnp.stack([p for p, _ in frames])
        miss = jnp.max(jnp.linalg.norm(reached - feet, axis=1) * contact)
        inside = (1.0 - free) * jnp.minimum(th - lo - limit_margin, hi - limit_margin - th)
        in_range = jnp.min(jnp.where(free > 0, jnp.inf, inside)) >= 0.0
        # Each foot down carries at least fz_min (``load`` = fz_min / W) standing still: the
        # rest of the weight, ``1 - n load``, must be held about this point by the feet.
        rest = 1.0 - load * jnp.sum(contact)
        c = (com[:2] - load * jnp.sum(contact[:, None] * feet[:, :2], axis=0)) / rest
        d = jnp.where(
            rest > 0, contact_lib.feet_polygon_distance(robot, feet[:, :2], c, contact), jnp.inf
        )
        ok = (miss < IK_TOL) & in_range & (d <= -com_margin)
        return ok, th

    def init(q) -> GovernorState:
        q = jnp.asarray(q)
        n_key = 3 + 4 + len(robot.contact_sites) + 3
        return GovernorState(
            pose=q[0:7],
            angles=q[act],
            asked=jnp.zeros((n_key,), q.dtype),
            stalled=jnp.zeros((), bool),
        )

    def update(state, goal_pos, goal_quat, q, contact, limit_margin, com_margin, load, max_step):
        """One tick: the new reference pose and the new state."""
        dtype = q.dtype
        p0, r0 = state.pose[0:3], state.pose[3:7]
        # The step to the goal: position, and rotation vector in the world frame.
        step = jnp.concatenate([goal_pos - p0, orientation_error(goal_quat, r0)])
        n = jnp.sqrt(jnp.sum(step**2))
        step = step * jnp.minimum(1.0, max_step / jnp.maximum(n, 1e-12))
        fr = jnp.asarray(FRACTIONS, dtype)
        cand = jnp.concatenate([fr[:, None] * step, AXIS_FRACTION * jnp.diag(step)])

        def pose_of(c):
            r = quat_mul(quat_exp(c[3:6]), r0)
            return jnp.concatenate([p0 + c[0:3], r / jnp.linalg.norm(r)])

        def error(pose):
            e_r = orientation_error(pose[3:7], goal_quat)
            return pos_weight * jnp.sum((pose[0:3] - goal_pos) ** 2) + rot_weight * jnp.sum(e_r**2)

        def search(_):
            _, frames = dynamics.com_and_frames(robot, q)
            feet = jnp.stack([p for p, _ in frames])
            poses = jax.vmap(pose_of)(cand)
            ok, angles = jax.vmap(
                lambda p: holdable(p, state.angles, feet, contact, limit_margin, com_margin, load)
            )(poses)
            err = jnp.where(ok, jax.vmap(error)(poses), jnp.inf)
            best = jnp.argmin(err)
            move = ok[best] & (err[best] < error(state.pose))
            return (
                jnp.where(move, poses[best], state.pose),
                jnp.where(move, angles[best], state.angles),
                key,
                ~move,
            )

        # Skipped with the reference on the goal already (a reachable goal after its first
        # tick), or where the same question found nothing better last time.
        scalars = jnp.stack([limit_margin, com_margin, load]).astype(dtype)
        key = jnp.concatenate([goal_pos.astype(dtype), goal_quat.astype(dtype), contact, scalars])
        same = state.stalled & jnp.all(key == state.asked)
        pose, th, asked, stalled = jax.lax.cond(
            (n > ON_GOAL) & ~same,
            search,
            lambda _: (state.pose, state.angles, state.asked, state.stalled),
            None,
        )
        return pose, GovernorState(pose=pose, angles=th, asked=asked, stalled=stalled)

    return init, update
