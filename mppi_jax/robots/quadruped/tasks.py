"""The quadruped's task: a trunk pose goal on the feet in contact, a lifted foot's target.

One task serves standing, trunk pose goals and a foot lifted: its parameters say which
feet are down (``contact``, the controller's traced contact mask), which are being unloaded
before a lift (``unload``) and where a lifted foot should go (``swing``). Changing them
between ticks compiles nothing. The cost of a rollout step, each term weighed by name:

- ``position``, ``orientation``: the trunk's squared position error [m^2] and squared
  SO(3) error (the rotation vector from the reference, :func:`.model.orientation_error`)
  [rad^2]; again at the horizon's end. The reference is the goal moved by the reference
  governor (:mod:`.governor`) to a pose the feet in contact can hold: the goal itself when
  it is reachable;
- ``velocity``, ``turn``: the trunk's world linear and angular velocity from goal-seeking
  ones, ``gain x error`` capped at ``max_speed`` [m/s] and ``max_turn`` [rad/s] (the
  approach the horizon can see; the errors alone barely move over 0.1 s);
- ``zmp``: the centre of pressure outside the polygon of the feet in contact, shrunk by
  ``zmp_margin`` (1 per cm, :func:`mppi_jax.costs.zmp_smooth`);
- ``contact``: each foot in contact's normal force below ``fz_min`` (squared, over the
  weight squared); ``friction``: its tangential force beyond ``mu`` times its normal force
  (the pyramid's inscribed cone, in force form: finite as its load goes to zero);
- ``unload``: the normal and tangential force of a foot being unloaded, over the weight
  (linear: its pull stays as the load nears zero); its ``fz_min`` is scaled by
  ``1 - unload``;
- ``swing``: a lifted foot's squared distance from its target [m^2];
- ``joint_limits``: the legs' joints inside their ranges shrunk by ``limit_margin``.

With :func:`pose_task`'s ``share_load`` the feet down share the load by the least squares of
the totals the sampled motion needs (the task's ``allocate``); by default the torques stay
as sampled.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mppi_jax import costs, dynamics
from mppi_jax import linalg as la
from mppi_jax.robot import Robot
from mppi_jax.robots.quadruped.governor import make_governor
from mppi_jax.robots.quadruped.model import (
    orientation_error,
    rpy_to_quat,
    trunk_pose,
    trunk_velocity,
)
from mppi_jax.task import check_array, check_scalar, check_weights
from mppi_jax.types import Task

__all__ = [
    "WEIGHTS",
    "WEIGHT_DOCS",
    "POSES",
    "FAR_POSES",
    "PoseParams",
    "pose_task",
    "default_weights",
    "goal_quat",
]

#: Default weight of each term; a unit of each is about as bad as 1 cm off the goal.
WEIGHTS = {
    "position": 1.0e4,
    "orientation": 2.5e3,
    "velocity": 400.0,
    "turn": 16.0,
    "zmp": 1000.0,
    "contact": 1.0e3,
    "friction": 1.0e3,
    "unload": 100.0,
    "swing": 1.0e4,
    "joint_limits": 1.0e3,
}
#: What each of :data:`WEIGHTS` weighs.
WEIGHT_DOCS = {
    "position": "squared trunk position error [1/m^2]: 1 cm costs 1",
    "orientation": "squared trunk rotation from the goal [1/rad^2]: 0.02 rad costs 1",
    "velocity": "squared trunk velocity from the goal-seeking one [s^2/m^2]: 5 cm/s costs 1",
    "turn": "squared trunk angular velocity from the goal-seeking one [s^2/rad^2]",
    "zmp": "centre of pressure outside the feet's polygon shrunk by zmp_margin, per cm "
    "(the poster's 1000)",
    "contact": "squared normal-force shortfall below fz_min, over the weight squared",
    "friction": "squared tangential force beyond mu x normal, over the weight squared",
    "unload": "normal plus tangential force of a foot being unloaded, over the weight",
    "swing": "squared distance of a lifted foot from its target [1/m^2]",
    "joint_limits": "squared excursion past the joint ranges shrunk by limit_margin [1/rad^2]",
}
#: The terms counted again at the horizon's end.
TERMINAL = ("position", "orientation")


class PoseParams(NamedTuple):
    """The pose task's traced parameters (every leaf an array of the robot's float type).

    Attributes:
      goal_pos: the trunk's world position goal ``(3,)`` [m].
      goal_quat: its orientation goal, a unit quaternion ``(4,)``.
      contact: ``(4,)`` 1 for each foot down, 0 for one lifted (the contact mask).
      unload: ``(4,)`` 1 for a foot being unloaded before a lift, else 0.
      swing: ``(4, 3)`` world targets of lifted feet [m] (rows of feet down unused).
      gain: goal-seeking rate [1/s].
      max_speed: cap of the goal-seeking speed [m/s].
      max_turn: cap of the goal-seeking turn rate [rad/s].
      fz_min: the least normal force a foot down should carry [N].
      mu: the friction coefficient the controller assumes.
      zmp_margin: how far inside the feet's polygon the centre of pressure should stay [m].
      limit_margin: how far inside their ranges the joints should stay [rad] (the cost's
        and the governor's).
      com_margin: how far inside the feet's polygon the governor keeps the reference's
        centre of mass [m]. The task's default is ``zmp_margin`` plus the approach's
        table-cart shift; the family's controller adds its noise's reach
        (:func:`mppi_jax.robots.quadruped.make_controller`).
      weights: one weight per term (:data:`WEIGHTS`).
    """

    goal_pos: jax.Array
    goal_quat: jax.Array
    contact: jax.Array
    unload: jax.Array
    swing: jax.Array
    gain: jax.Array
    max_speed: jax.Array
    max_turn: jax.Array
    fz_min: jax.Array
    mu: jax.Array
    zmp_margin: jax.Array
    limit_margin: jax.Array
    com_margin: jax.Array
    weights: dict


#: The trunk pose goals of the family's catalogue, ``name: (dx, dy, dz, roll, pitch, yaw)``
#: from the stance [m, rad]: the stance, 3 cm along each axis, 0.15 rad about each.
POSES = {
    "stand": (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    "x+": (0.03, 0.0, 0.0, 0.0, 0.0, 0.0),
    "x-": (-0.03, 0.0, 0.0, 0.0, 0.0, 0.0),
    "y+": (0.0, 0.03, 0.0, 0.0, 0.0, 0.0),
    "y-": (0.0, -0.03, 0.0, 0.0, 0.0, 0.0),
    "z+": (0.0, 0.0, 0.03, 0.0, 0.0, 0.0),
    "z-": (0.0, 0.0, -0.03, 0.0, 0.0, 0.0),
    "roll+": (0.0, 0.0, 0.0, 0.15, 0.0, 0.0),
    "roll-": (0.0, 0.0, 0.0, -0.15, 0.0, 0.0),
    "pitch+": (0.0, 0.0, 0.0, 0.0, 0.15, 0.0),
    "pitch-": (0.0, 0.0, 0.0, 0.0, -0.15, 0.0),
    "yaw+": (0.0, 0.0, 0.0, 0.0, 0.0, 0.15),
    "yaw-": (0.0, 0.0, 0.0, 0.0, 0.0, -0.15),
}
#: Far goals, as :data:`POSES`: 15 cm up, 30 cm forward, back and to either side, 0.8 rad
#: about each axis. All but the yaw are out of reach: the reference governor stops short.
FAR_POSES = {
    "z++": (0.0, 0.0, 0.15, 0.0, 0.0, 0.0),
    "x++": (0.3, 0.0, 0.0, 0.0, 0.0, 0.0),
    "x--": (-0.3, 0.0, 0.0, 0.0, 0.0, 0.0),
    "y++": (0.0, 0.3, 0.0, 0.0, 0.0, 0.0),
    "y--": (0.0, -0.3, 0.0, 0.0, 0.0, 0.0),
    "roll++": (0.0, 0.0, 0.0, 0.8, 0.0, 0.0),
    "pitch++": (0.0, 0.0, 0.0, 0.0, 0.8, 0.0),
    "yaw++": (0.0, 0.0, 0.0, 0.0, 0.0, 0.8),
}


def default_weights() -> dict:
    """A copy of :data:`WEIGHTS`."""
    return dict(WEIGHTS)


def goal_quat(roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    """The orientation goal of roll, pitch and yaw [rad] (``Rz Ry Rx``), a unit quaternion."""
    return rpy_to_quat(roll, pitch, yaw)


def _cap(v, vmax):
    """``v`` scaled down to norm ``vmax`` where it is longer (smooth, finite at 0)."""
    n2 = v[0] ** 2 + v[1] ** 2 + v[2] ** 2
    n = jnp.sqrt(jnp.where(n2 > 0, n2, 1.0))
    return v * jnp.where(n > vmax, vmax / n, 1.0)


def pose_task(robot: Robot, share_load: bool = False) -> Task:
    """The trunk pose task of a quadruped (see the module's docstring).

    ``make_params(goal=(x, y, z), rpy=(roll, pitch, yaw), ...)``: the goal defaults to the
    stance keyframe's trunk pose; ``goal`` is in the world, ``rpy`` of ``Rz Ry Rx``.

    With ``share_load`` the task's ``allocate`` sets how the feet down share
    the load that the sampled motion needs: the least-squares split of the total force and
    moment, each foot's share weighed by ``1 - unload`` (a foot being unloaded gives its
    load up as ``unload`` goes to 1, whatever the motion; at 1 it carries nothing). The
    feet then neither squeeze the ground against each other nor trade load between the
    diagonals by chance: MPPI's samples choose the motion, the model the split. With fewer
    than three feet weighed (a foot unloaded while another is lifted) the torques stay as
    sampled. Off by default: with the family's zero sample
    (:data:`mppi_jax.robots.quadruped.defaults.ZERO_SAMPLES`) the pose goals and the lifts
    pass as well without it, and it costs a quarter of the tick (see ``docs/quadruped.md``).
    """
    dtype = robot.dtype
    mass = float(np.sum(robot.mj_model.body_mass))
    weight = mass * float(-robot.mj_model.opt.gravity[2])
    act = np.asarray(robot.actuated_qpos)
    lo = robot.dof_range[list(robot.actuated_dofs), 0]
    hi = robot.dof_range[list(robot.actuated_dofs), 1]
    n_feet = len(robot.contact_sites)
    p0, quat0 = robot.q0[0:3], robot.q0[3:7]
    gravity = float(-robot.mj_model.opt.gravity[2])
    z_com = float(np.asarray(dynamics.com_and_frames(robot, jnp.asarray(robot.q0, dtype))[0])[2])
    init_governor, update_governor = make_governor(
        robot, WEIGHTS["position"], WEIGHTS["orientation"]
    )

    def make_params(
        *,
        goal=None,
        rpy=None,
        contact=None,
        unload=None,
        swing=None,
        gain=4.0,
        max_speed=0.1,
        max_turn=0.5,
        fz_min=None,
        mu=0.6,
        zmp_margin=0.02,
        limit_margin=0.05,
        com_margin=None,
        weights=None,
    ) -> PoseParams:
        g = p0 if goal is None else check_array("goal", goal, (3,), dtype, "a position (x, y, z)")
        quat = quat0 if rpy is None else goal_quat(*check_array("rpy", rpy, (3,), float, "angles"))
        c = (
            np.ones(n_feet)
            if contact is None
            else check_array("contact", contact, (n_feet,), dtype, "0/1 per foot")
        )
        if not np.all((c == 0) | (c == 1)) or c.sum() < 3:
            raise ValueError(
                f"contact={np.asarray(c).tolist()} must be 0 or 1 per foot with at least three "
                "feet down (three bound the support polygon)."
            )
        un = (
            np.zeros(n_feet)
            if unload is None
            else check_array("unload", unload, (n_feet,), dtype, "0..1 per foot")
        )
        sw = (
            np.zeros((n_feet, 3))
            if swing is None
            else check_array("swing", swing, (n_feet, 3), dtype, "a world target per foot")
        )
        scalars = {
            "gain": check_scalar("gain", gain, dtype, strict=True),
            "max_speed": check_scalar("max_speed", max_speed, dtype, strict=True),
            "max_turn": check_scalar("max_turn", max_turn, dtype, strict=True),
            "fz_min": check_scalar(
                "fz_min", 0.1 * weight / n_feet if fz_min is None else fz_min, dtype
            ),
            "mu": check_scalar("mu", mu, dtype, strict=True),
            "zmp_margin": check_scalar("zmp_margin", zmp_margin, dtype),
            "limit_margin": check_scalar("limit_margin", limit_margin, dtype),
        }
        if com_margin is None:
            # Room for the centre of pressure: the cost's margin, plus what the approach's
            # largest acceleration (gain x max_speed) moves it by (a table-cart bound).
            com_margin = (
                scalars["zmp_margin"] + z_com * scalars["gain"] * scalars["max_speed"] / gravity
            )
        scalars["com_margin"] = check_scalar("com_margin", com_margin, dtype)
        arr = {k: jnp.asarray(v, dtype) for k, v in scalars.items()}
        return PoseParams(
            goal_pos=jnp.asarray(g, dtype),
            goal_quat=jnp.asarray(quat, dtype),
            contact=jnp.asarray(c, dtype),
            unload=jnp.asarray(un, dtype),
            swing=jnp.asarray(sw, dtype),
            weights=check_weights(weights, WEIGHTS, dtype),
            **arr,
        )

    def init(params, q):
        return init_governor(q)

    def plan(params, state, x0, horizon):
        pose, state = update_governor(
            state,
            params.goal_pos,
            params.goal_quat,
            x0.q,
            params.contact,
            params.limit_margin,
            params.com_margin,
            params.fz_min / weight,
            jnp.inf,
        )
        return jnp.broadcast_to(pose, (horizon.steps, 7)), state

    def stage_cost(params, ref, s):
        p, quat = trunk_pose(s.x.q)
        v, w = trunk_velocity(s.x.q, s.x.qd)
        e_p = p - ref[0:3]
        e_r = orientation_error(quat, ref[3:7])
        v_star = _cap(-params.gain * e_p, params.max_speed)
        w_star = _cap(-params.gain * e_r, params.max_turn)
        f = s.dyn.wrench.reshape(n_feet, 3)
        fz, ft = f[:, 2], jnp.sqrt(f[:, 0] ** 2 + f[:, 1] ** 2)
        down, unload = params.contact, params.unload
        floor = params.fz_min * (1.0 - unload)
        feet = jnp.stack([pos for pos, _ in s.dyn.frames])
        return {
            "position": jnp.sum(e_p**2),
            "orientation": jnp.sum(e_r**2),
            "velocity": jnp.sum((v - v_star) ** 2),
            "turn": jnp.sum((w - w_star) ** 2),
            "zmp": costs.zmp_smooth(s.contact.support_distance, params.zmp_margin),
            "contact": jnp.sum(down * costs.unilateral(fz, floor)) / weight**2,
            "friction": jnp.sum(down * jnp.maximum(ft - params.mu * fz, 0.0) ** 2) / weight**2,
            "unload": jnp.sum(down * unload * (jnp.abs(fz) + ft)) / weight,
            "swing": jnp.sum((1.0 - down) * jnp.sum((feet - params.swing) ** 2, axis=1)),
            "joint_limits": costs.joint_limits(s.x.q[act], lo, hi, params.limit_margin),
        }

    def terminal_cost(params, ref, s, stage):
        return {n: stage[n] for n in TERMINAL}

    def allocate(params, x, wrench, frames):
        # The split of the totals (force F, moment M about the feet's mean) that minimises
        # sum_i |f_i|^2 / w_i, w_i = contact_i (1 - unload_i): f_i = w_i A_i^T y with
        # A_i = [I; [r_i]x] and (sum_i w_i A_i A_i^T) y = (F, M). Three feet not in a line
        # carry any totals, so w_i = 0 for one of four leaves a solvable system.
        f = wrench.reshape(n_feet, 3)
        w = params.contact * (1.0 - params.unload)
        pos = [frames[i][0] for i in range(n_feet)]
        on = params.contact
        centre = sum(on[i] * pos[i] for i in range(n_feet)) / jnp.maximum(jnp.sum(on), 1.0)
        eye = jnp.eye(3, dtype=wrench.dtype)

        def cross_mat(r):
            z = jnp.zeros((), r.dtype)
            return jnp.stack(
                [
                    jnp.stack([z, -r[2], r[1]]),
                    jnp.stack([r[2], z, -r[0]]),
                    jnp.stack([-r[1], r[0], z]),
                ]
            )

        A = [jnp.concatenate([eye, cross_mat(pos[i] - centre)], axis=0) for i in range(n_feet)]
        b = sum(on[i] * (A[i] @ f[i]) for i in range(n_feet))
        G = sum(w[i] * (A[i] @ A[i].T) for i in range(n_feet))
        G = G + 1e-12 * jnp.trace(G) * jnp.eye(6, dtype=G.dtype)
        y = la.solve_spd(G, b) if robot.linalg == "unrolled" else jnp.linalg.solve(G, b)
        target = jnp.stack([w[i] * (A[i].T @ y) for i in range(n_feet)]).reshape(-1)
        # Two weighed feet cannot carry every total (no moment about their line): then the
        # wrench as sampled stays (a foot unloaded while another is lifted).
        return jnp.where(jnp.sum(w > 0.0) >= 3, target, wrench)

    def contact_mask(params, state):
        return params.contact

    def observe(q):
        p, quat = trunk_pose(q)
        return jnp.concatenate([p, orientation_error(quat, jnp.asarray([1.0, 0, 0, 0], q.dtype))])

    def evaluate(log, params):
        from mppi_jax.robots.quadruped.episode import pose_metrics

        return pose_metrics(log, params)

    return Task(
        name="pose",
        init=init,
        plan=plan,
        stage_cost=stage_cost,
        terminal_cost=terminal_cost,
        make_params=make_params,
        evaluate=evaluate,
        observe=observe,
        contact_mask=contact_mask,
        allocate=allocate if share_load else None,
    )
