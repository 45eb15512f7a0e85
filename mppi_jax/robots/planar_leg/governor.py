"""Reference governor: the goal MPPI tracks, projected onto the base positions the leg can hold.

A horizon of T = 5 steps (25 ms) cannot foresee what chasing an unreachable goal does to the
balance a second later: the base runs onto the edge of the workspace (the knee on its stop)
or the centre of mass past the toe, and the cost only notices when it is too late. The
governor removes the cause: at every tick it projects the commanded goal onto the set of
base positions that are *statically holdable with the foot planted where it is now*, and the
cost tracks that projected goal instead. For a reachable goal the projection is the goal
itself (Task 1 is unchanged); for an unreachable one it is a point inside the holdable set,
which MPPI approaches and settles on as it would on a reachable goal.

The holdable set, in the leg's joint angles ``theta = (hip, knee)`` with the base pitch 0
(the upright torso the cost asks for) and the ankle that keeps the foot flat
(:func:`mppi_jax.robots.planar_leg.base.flat_ankle`; ``-(hip + knee)`` on the shipped legs):

  - every joint at least ``joint_margin`` inside its range;
  - on a free-pitch base, the static ZMP (there: the centre of mass's x) at least
    ``com_margin`` inside the sole. On the rail, which carries a pitch moment, the static
    equilibrium has a free direction that can put the ZMP anywhere, so only the joint
    ranges bound the set there.

Method (deliberately not :mod:`~mppi_jax.robots.planar_leg.reach`'s, which is a grid search
over the angles with MuJoCo C quantities and a linear feasibility test, so that Task 2's
reference stays independent of the controller): a penalty formulation solved by damped,
box-projected Gauss-Newton in the two angles, on the robot's kinematics (the closed forms of
:mod:`mppi_jax.dynamics.planar`, or MJX's for a model that is not a planar tree) and its
forward-mode Jacobian. The residuals are the base position error ``p(theta) - goal``
and ``sqrt(penalty)`` times each violation of the linear (ankle range) and nonlinear (CoM)
constraints; the hip and knee ranges are boxes and are enforced exactly by clipping. It is
warm-started from the previous tick's angles (:class:`GovernorState`, the goal task's own
state), so a few iterations per tick suffice and a new goal is followed within a few ticks
without any recompilation (the goal is traced). Jittable and vmappable (the sweeps vmap it
over episodes).

Multi-start: the holdable set's edge is curved in the base position, and a descent from the
current pose can stop on a part of it that is not the closest to the goal (the free-pitch
leg's goal 40 cm behind stopped 38 mm from the closest holdable point, the rail leg's 40 cm
forward-down 172 mm from it). So beside the reference's own track the state carries
``STARTS x STARTS`` more, started on a grid of the hip and knee ranges when the goal
changes and each carried on by the same iterations every tick (a vmap; the shapes never
change). The reference takes a track's optimum where its merit is lower than its own by
``SWITCH_REL`` (and ``SWITCH_ABS``), and from there goes on warm-started as before, so two
optima about as good never alternate. On the catalogue's ring goals the projection is then
within 4.3 mm of :mod:`~mppi_jax.robots.planar_leg.reach`'s closest point on both legs.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mppi_jax import dynamics
from mppi_jax.robots.planar_leg.base import (
    PlanarBase,
    base_xz,
    flat_ankle,
    leg_joints,
    stance_pose,
)

__all__ = [
    "Projector",
    "make_projector",
    "GovernorParams",
    "GovernorState",
    "Governor",
    "make_governor",
    "GOVERNOR_PARAMS",
    "GOVERNOR_PARAM_DOCS",
]

#: The governor's default parameters (see :class:`GovernorParams`).
GOVERNOR_PARAMS = {"com_margin": 0.02, "ref_speed": float("inf")}
#: One line on each of :data:`GOVERNOR_PARAMS` (``mppi-leg weights`` prints them).
GOVERNOR_PARAM_DOCS = {
    "com_margin": "how far inside the sole the static CoM of the projected goal stays [m]",
    "ref_speed": "speed of the reference towards the projected goal [m/s] (inf: it jumps)",
}

#: Weight of the squared constraint violations against the squared goal error; at the
#: optimum a violation is about ``|p - goal| / penalty`` [m] (0.05 mm for a goal 0.5 m off).
PENALTY = 1.0e4
#: Width of the smoothed CoM hinge [m]; at the optimum the CoM sits about 3 of them
#: inside its line (where the penalty's pull balances the goal's).
SMOOTH = 1.0e-3
#: Levenberg-Marquardt damping of the 2x2 Gauss-Newton system [m^2/rad^2].
DAMPING = 1.0e-4
#: Largest angle change of one iteration [rad] (a trust region for the first ticks).
MAX_STEP = 0.2
#: Step lengths tried along each Gauss-Newton direction.
ALPHAS = np.asarray([1.0, 0.5, 0.25, 0.125, 0.0625])
#: The multi-start grid has STARTS x STARTS (hip, knee) pairs (see :func:`make_governor`).
STARTS = 4
#: The reference moves to another start's optimum only where that one's merit is lower by
#: this fraction (and by SWITCH_ABS): two optima about as good do not alternate.
SWITCH_REL = 1.0e-2
#: ... and by this much [m^2] (a millimetre squared: at a goal inside the set both are ~0).
SWITCH_ABS = 1.0e-6


def _least(values, f):
    """The entry (of each array in ``values``, along axis 0) with the least ``f``, and that f.

    The first of equal ones. Written as a chain of selects at static indices, not an argmin
    and a gather: a gather at a traced index, batched over tracks, is what the fused GPU
    tick cannot take (and the chain is as cheap for a handful of entries).
    """
    leaves, tree = jax.tree_util.tree_flatten(values)
    best, fb = [x[0] for x in leaves], f[0]
    for i in range(1, f.shape[0]):
        take = f[i] < fb
        best = [jnp.where(take, x[i], b) for x, b in zip(leaves, best)]
        fb = jnp.where(take, f[i], fb)
    return jax.tree_util.tree_unflatten(tree, best), fb


class Projector(NamedTuple):
    """The governor bound to a robot.

    Attributes:
      angles0: ``angles0(q) -> (2,)``: the (hip, knee) of a pose, the warm start.
      project: ``project(goal, q, angles, com_margin, joint_margin, iters) -> (p, angles,
        merit)``: the projected goal world ``(x, z)``, the angles that hold it and the
        penalty merit there (squared distance to the goal plus the weighted squared
        violations; ``inf`` if not finite), after ``iters`` (static) Gauss-Newton iterations
        from ``angles``, with the foot planted where it is at ``q``. ``angles`` ``(2,)``, or
        ``(K, 2)`` for ``K`` starts at once (then every output has a leading ``K``).
      starts: ``(K, 2)``: the multi-start grid of (hip, knee), inside the joint ranges.
      pose: ``pose(angles, foot_xz) -> (p, com_x, ankle)``: base position, CoM x and ankle
        angle of the flat-footed pose with the foot site at ``foot_xz``.
    """

    angles0: object
    project: object
    pose: object
    starts: np.ndarray


def make_projector(robot, base: PlanarBase) -> Projector:
    """Builds the governor's projection for a planar leg (hip, knee, ankle in actuator order).

    Args:
      robot: the robot.
      base: its :class:`mppi_jax.robots.planar_leg.base.PlanarBase`.
    """
    m = robot.mj_model
    act = list(leg_joints(robot))  # hip, knee, ankle; any other joint at its stance angle
    jnt = m.dof_jntid
    q_lo, q_hi = robot.dof_range[act, 0], robot.dof_range[act, 1]
    qadr = [int(m.jnt_qposadr[jnt[i]]) for i in act]
    site = 0  # the first contact site: the foot
    heel, toe = robot.sole
    free_pitch = base.free_pitch
    dtype = robot.dtype
    origin = np.asarray(base.origin)
    # The flat-footed pose (the base pitch and any other joint as at the stance): the ankle
    # from the hinges' signed sum.
    flat = flat_ankle(robot, base)
    template = stance_pose(robot, base)

    def pose(angles, foot_xz):
        h, k = angles[0], angles[1]
        a = flat(h, k)
        # Assembled entry by entry (no scatter: on a GPU each is a kernel of its own).
        at = {qadr[0]: h, qadr[1]: k, qadr[2]: a}
        q = jnp.stack([jnp.asarray(at.get(i, template[i]), dtype) for i in range(robot.nq)])
        com, frames = dynamics.com_and_frames(robot, q)  # slides at zero
        s = frames[site][0]
        shift = foot_xz - jnp.stack([s[0], s[2]])
        p = jnp.asarray(origin, dtype) + shift
        com_x = com[0] + shift[0]
        return p, com_x, a

    def residuals(angles, goal, foot_xz, com_margin, joint_margin):
        p, com_x, ankle = pose(angles, foot_xz)
        w = jnp.sqrt(jnp.asarray(PENALTY, dtype))
        r = [p - goal]
        r.append(
            w
            * jnp.stack(
                [
                    jnp.maximum(q_lo[2] + joint_margin - ankle, 0.0),
                    jnp.maximum(ankle - (q_hi[2] - joint_margin), 0.0),
                ]
            )
        )
        if free_pitch:
            lo = foot_xz[0] + heel + com_margin
            hi = foot_xz[0] + toe - com_margin

            # Smoothed hinge (softplus over SMOOTH): its slope reaches a few millimetres
            # inside the line, so that Gauss-Newton sees the constraint before it steps
            # across it and then slides along it (a plain hinge is invisible from inside,
            # and the penalty stalls at the line instead of sliding).
            def sp(x):
                return SMOOTH * jax.nn.softplus(x / SMOOTH)

            r.append(w * jnp.stack([sp(lo - com_x), sp(com_x - hi)]))
        return jnp.concatenate(r)

    def angles0(q):
        q = jnp.asarray(q)
        return jnp.stack([q[qadr[0]], q[qadr[1]]])

    def project(goal, q, angles, com_margin, joint_margin, iters: int):
        q = jnp.asarray(q)
        goal = jnp.asarray(goal, dtype)
        # Where the foot stands now (its contact site), at the measured pose.
        s = dynamics.com_and_frames(robot, q)[1][site][0]
        foot_xz = jnp.stack([s[0], s[2]])
        lo = jnp.asarray(q_lo[:2], dtype) + joint_margin
        hi = jnp.asarray(q_hi[:2], dtype) - joint_margin
        args = (goal, foot_xz, com_margin, joint_margin)

        def merit(th):
            return jnp.sum(jnp.square(residuals(th, *args)))

        def gn(_, th):
            r = residuals(th, *args)
            J = jax.jacfwd(residuals)(th, *args)
            g = J.T @ r
            # Active set of the boxes: an angle on its bound whose descent direction points
            # out of the box is held there, and the step is solved in the other one (a joint
            # solve clipped afterwards stalls at points that are not optimal).
            held = ((th <= lo) & (g > 0)) | ((th >= hi) & (g < 0))
            free = (~held).astype(dtype)
            A = (
                J.T @ J * jnp.outer(free, free)
                + jnp.diag(1.0 - free)
                + DAMPING * jnp.eye(2, dtype=dtype)
            )
            g = g * free
            # 2x2 solve written out (no LAPACK call per tick).
            det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
            step = (
                jnp.stack([A[1, 1] * g[0] - A[0, 1] * g[1], A[0, 0] * g[1] - A[1, 0] * g[0]]) / det
            )
            step = step * jnp.minimum(1.0, MAX_STEP / jnp.maximum(jnp.max(jnp.abs(step)), 1e-12))
            # Backtracking on the penalty merit, all trial lengths at once: the hinge
            # penalty makes a full step from a feasible point overshoot into the violation.
            trials = jnp.clip(th[None] - ALPHAS[:, None] * step[None], lo, hi)
            f = jax.vmap(merit)(trials)
            best, fb = _least(trials, f)
            return jnp.where(fb < merit(th), best, th)

        def one(th):
            th = jnp.clip(th, lo, hi)
            # Unrolled: ``iters`` is small and static, and the unrolled iterations fuse into
            # fewer kernels (no loop to launch per iteration on a GPU).
            th = jax.lax.fori_loop(0, iters, gn, th, unroll=True)
            ok = jnp.all(jnp.isfinite(th))
            th = jnp.where(ok, th, jnp.clip(angles0(q), lo, hi))
            f = merit(th)
            return pose(th, foot_xz)[0], th, jnp.where(jnp.isfinite(f), f, jnp.inf)

        angles = jnp.asarray(angles, dtype)
        return one(angles) if angles.ndim == 1 else jax.vmap(one)(angles)

    # The multi-start grid: STARTS x STARTS (hip, knee) pairs at the centres of equal cells of
    # the two ranges (never on a stop).
    u = (np.arange(STARTS) + 0.5) / STARTS
    hip = q_lo[0] + u * (q_hi[0] - q_lo[0])
    knee = q_lo[1] + u * (q_hi[1] - q_lo[1])
    starts = np.stack(np.meshgrid(hip, knee, indexing="ij"), -1).reshape(-1, 2).astype(dtype)
    return Projector(angles0=angles0, project=project, pose=pose, starts=starts)


class GovernorParams(NamedTuple):
    """The governor's traced parameters.

    Attributes:
      com_margin: on a free-pitch base, how far inside the sole's edges the static CoM of
        the projected goal stays [m].
      ref_speed: the speed at which the reference moves towards the projected goal [m/s]
        (``inf``: it jumps there).

    The joints of the projected pose stay as far inside their ranges as the joint-limit cost
    asks (the goal task passes its ``limit_margin``), so that the two do not fight.
    """

    com_margin: jax.Array
    ref_speed: jax.Array


class GovernorState(NamedTuple):
    """The governor's own state, carried between ticks.

    Attributes:
      angles: ``(1 + K, 2)`` (hip, knee): row 0 the projection the reference follows (its
        warm start), rows 1.. the ``K`` multi-start tracks, each carried on from its last
        tick.
      goal: the goal the tracks were started for; a new goal restarts them on the grid.
      point: the moving reference, world ``(x, z)`` [m].
    """

    angles: jax.Array
    goal: jax.Array
    point: jax.Array


class Governor(NamedTuple):
    """The reference governor as a hook with its own state (optax-style ``init`` / ``update``).

    Attributes:
      init: ``init(q) -> GovernorState``: the warm start at the measured pose, the
        reference at the measured base position.
      update: ``update(params, state, goal, q, dt, joint_margin) -> (reference (2,),
        state)``: the goal projected onto what the leg can hold with its foot where it
        stands at ``q`` (the joints ``joint_margin`` inside their ranges), and the reference
        moved towards it at ``params.ref_speed`` at most.
      projector: the underlying :class:`Projector`.
    """

    init: object
    update: object
    projector: Projector


def make_governor(robot, base: PlanarBase, iters: int = 2) -> Governor:
    """The reference governor of a planar leg, with ``iters`` Gauss-Newton iterations a tick.

    Raises:
      ValueError: if the leg is not a 3-hinge (hip, knee, ankle) leg, or ``iters`` < 1.
    """
    if isinstance(iters, bool) or not isinstance(iters, int) or iters < 1:
        raise ValueError(f"governor_iters={iters!r} must be an int >= 1.")
    proj = make_projector(robot, base)

    def init(q) -> GovernorState:
        q = jnp.asarray(q)
        a0 = proj.angles0(q).astype(q.dtype)
        angles = jnp.concatenate([a0[None], jnp.asarray(proj.starts, q.dtype)])
        nan = jnp.full((2,), jnp.nan, q.dtype)  # no goal yet: the first one restarts them
        return GovernorState(angles=angles, goal=nan, point=base_xz(base, q))

    def update(params: GovernorParams, state: GovernorState, goal, q, dt: float, joint_margin):
        goal = jnp.asarray(goal, q.dtype)
        new = jnp.any(goal != state.goal)
        starts = jnp.asarray(proj.starts, q.dtype)
        angles = jnp.concatenate([state.angles[:1], jnp.where(new, starts, state.angles[1:])])
        target, angles, f = proj.project(goal, q, angles, params.com_margin, joint_margin, iters)
        # The reference's projection moves to the best track only where that is clearly
        # better: a local optimum of the curved edge is left, two equal ones do not alternate.
        (best_a, best_p), fb = _least((angles[1:], target[1:]), f[1:])
        switch = fb < f[0] * (1.0 - SWITCH_REL) - SWITCH_ABS
        first = jnp.where(switch, best_a, angles[0])
        angles = jnp.concatenate([first[None], angles[1:]])
        target = jnp.where(switch, best_p, target[0])
        ref = state.point
        delta = target.astype(q.dtype) - ref
        n = jnp.sqrt(jnp.sum(jnp.square(delta)))
        ref = ref + delta * jnp.minimum(1.0, params.ref_speed * dt / jnp.maximum(n, 1e-12))
        return ref, GovernorState(angles=angles, goal=goal, point=ref)

    return Governor(init=init, update=update, projector=proj)
