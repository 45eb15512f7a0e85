"""The episode log both plants write, and what both plants share to set an episode up.

Logging convention: row ``k`` is control tick ``k``, at time ``t = k dt``. ``q``, ``qd``,
``position``, ``foot_slip`` and ``foot_lift`` are the state the controller measured at
``t``; ``tau_star`` its answer and ``tau`` the Eq 4 torque sent during the tick's first
substep; the contact quantities (``zmp``, forces, ``n_contacts``) are the plant's contact
solution of that first substep, i.e. at the state ``q`` under the torque ``tau``. The state
after the last tick is not logged.

The plant's centre of pressure comes from the contacts between the foot's geoms (the bodies
of the robot's contact sites) and the world's (the floor): ``zmp = sum_i p_i fz_i / sum_i
fz_i`` with contact points ``p_i`` and world-z forces ``fz_i`` on the robot (NaN when
``sum fz <= FZ_EPS``, no load).

An episode is refused before it compiles when it could not mean anything: a duration shorter
than one control tick (:func:`num_ticks`), a start with the foot inside the floor
(:func:`initial_q`, :func:`check_start`). A Ctrl-C during :func:`mppi_jax.sim.run_mujoco`'s
loop raises :class:`EpisodeInterrupted`, which carries the log of the ticks done.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mppi_jax.robot import Robot

__all__ = [
    "FZ_EPS",
    "FLOOR_TOL",
    "EpisodeLog",
    "EpisodeInterrupted",
    "Start",
    "check_start",
    "start_quantities",
    "contact_geoms",
    "initial_q",
    "num_ticks",
    "num_substeps",
    "finish_log",
    "observe",
    "sole_points",
]

#: Total normal force [N] below which the foot counts as unloaded (the CoP is then NaN).
FZ_EPS = 1e-6
#: Depth [m] below the floor's surface from which a start point counts as inside the floor.
FLOOR_TOL = 1e-3


class EpisodeLog(NamedTuple):
    """One closed-loop episode, one row per control tick (see the module docstring).

    All arrays are NumPy; ``n`` ticks (a batch has a leading batch axis on every field).

    Attributes:
      t: tick start time ``(n,)`` [s].
      q, qd: measured plant state at ``t``, ``(n, nq)``, ``(n, nv)``.
      tau: Eq 4 torque sent during the tick's first substep ``(n, nu)`` [N m] (always finite).
      tau_star: the controller's feedforward torque ``(n, nu)`` [N m] (as returned).
      reference: the task's reference of the tick (``ControlOutput.reference``) ``(n, d)``.
      position: what the task controls, at ``q`` (``task.observe``; the planar legs: the
        base's world ``(x, z)``) ``(n, d_obs)``.
      zmp: the plant's centre of pressure x in the world ``(n,)`` [m] (NaN without load).
      zmp_local: ``zmp`` minus the foot site's world x at the start ``(n,)`` [m].
      support: world x of the support region ``(heel, toe)`` at the start, ``(n, 2)`` [m].
      normal_force: total world-z contact force on the feet ``(n,)`` [N].
      tangential_force: total world-x contact force on the feet ``(n,)`` [N].
      foot_slip: the first contact site's world x minus its start value ``(n,)`` [m].
      foot_lift: max over the sole's heel and toe points of their height above their start
        height ``(n,)`` [m].
      n_contacts: active foot-floor contact points ``(n,)``.
      compute_time: host wall time of the controller step, ``block_until_ready`` included
        ``(n,)`` [s]; on the MJX plant the episode's wall time (controller and plant,
        compilation excluded) over the number of ticks, on every row.
      tick_time: host wall time of the whole tick ``(n,)`` [s] (MJX plant: as above).
      ok: the tick was clean: the controller's flag was set, every Eq 4 command of the tick
        was finite (otherwise the last finite command was sent instead) and (C plant)
        MuJoCo reported no unstable step ``(n,)`` bool.
      pred_zmp: the controller's predicted ZMP in the foot frame ``(n,)`` [m].
      ess: the controller's effective sample size ``(n,)``.
      best_cost, mean_cost: the best and the mean sample cost of the tick ``(n,)``.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    tau_star: np.ndarray
    reference: np.ndarray
    position: np.ndarray
    zmp: np.ndarray
    zmp_local: np.ndarray
    support: np.ndarray
    normal_force: np.ndarray
    tangential_force: np.ndarray
    foot_slip: np.ndarray
    foot_lift: np.ndarray
    n_contacts: np.ndarray
    compute_time: np.ndarray
    tick_time: np.ndarray
    ok: np.ndarray
    pred_zmp: np.ndarray
    ess: np.ndarray
    best_cost: np.ndarray
    mean_cost: np.ndarray


class EpisodeInterrupted(KeyboardInterrupt):
    """A Ctrl-C during an episode's host loop, with the log of the ticks it finished.

    A :class:`KeyboardInterrupt`, so where nobody catches it the program still stops as on
    any Ctrl-C; a caller that wants what was simulated catches it and reads :attr:`log`.

    Attributes:
      log: the :class:`EpisodeLog` of the ticks finished before the interrupt (a tick cut
        short is left out), or ``None`` if none was (e.g. during the compile).
      ticks: how many ticks were finished (``len(log.t)``, or 0).
      planned: the episode's ticks.
    """

    def __init__(self, log: EpisodeLog | None, ticks: int, planned: int):
        super().__init__(f"episode interrupted after {ticks} of {planned} ticks")
        self.log, self.ticks, self.planned = log, ticks, planned


class Start(NamedTuple):
    """Reference quantities of the foot at the episode's initial state (host, float64).

    Attributes:
      foot_x: the first contact site's world x [m].
      support: world x of the sole's ``(heel, toe)`` ``(2,)`` [m], sorted.
      sole_z: world z of the sole's heel and toe points ``(2,)`` [m].
    """

    foot_x: float
    support: np.ndarray
    sole_z: np.ndarray

    def array(self, dtype) -> np.ndarray:
        """``(foot_x, heel z, toe z)`` in ``dtype``: what the MJX plant takes."""
        return np.concatenate([[self.foot_x], self.sole_z]).astype(dtype)


def sole_points(robot: Robot, site_xpos: np.ndarray, site_xmat: np.ndarray) -> np.ndarray:
    """World positions ``(2, 3)`` of the sole's heel and toe points (on the foot's x axis)."""
    ex = site_xmat.reshape(3, 3)[:, 0]
    return np.stack([site_xpos + s * ex for s in robot.sole])


def start_quantities(robot: Robot, q0) -> Start:
    """The foot's :class:`Start` quantities at ``q0``."""
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(q0, float)
    mujoco.mj_kinematics(m, d)
    sid = int(robot.contact_sites[0])
    pts = sole_points(robot, d.site_xpos[sid], d.site_xmat[sid])
    return Start(
        foot_x=float(d.site_xpos[sid][0]), support=np.sort(pts[:, 0]), sole_z=pts[:, 2].copy()
    )


def contact_geoms(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """Geom ids of the feet (the bodies of the contact sites) and of the world (the floor).

    Raises:
      ValueError: if either has no geom.
    """
    m = robot.mj_model
    bodies = sorted({int(m.site_bodyid[s]) for s in robot.contact_sites})
    foot = np.flatnonzero(np.isin(m.geom_bodyid, bodies))
    ground = np.flatnonzero(m.geom_bodyid == 0)
    if foot.size == 0 or ground.size == 0:
        names = [m.body(b).name for b in bodies]
        raise ValueError(
            f"{robot.name}: need geoms on the foot bodies {names} and on the world body (a "
            "floor) to measure the plant's contact forces."
        )
    return foot, ground


def initial_q(robot: Robot, q0) -> np.ndarray:
    """The episode's start position (the stance keyframe by default), checked.

    Raises:
      ValueError: on a wrong shape or a non-finite entry, or a start with the foot inside
        the floor (:func:`check_start`).
    """
    q = np.array(robot.q0 if q0 is None else q0, dtype=float)
    if q.shape != (robot.nq,) or not np.all(np.isfinite(q)):
        raise ValueError(f"q0 must be finite with shape ({robot.nq},); got {q0!r}.")
    check_start(robot, q)
    return q


def _foot_points(robot: Robot, m, d) -> dict[str, np.ndarray]:
    """World positions of the contact sites and of the sole's heel and toe points, by name."""
    pts = {}
    for s in robot.contact_sites:
        pts[f"site {m.site(int(s)).name or int(s)!r}"] = d.site_xpos[int(s)].copy()
    sid = int(robot.contact_sites[0])
    body = int(m.site_bodyid[sid])
    on_body = [s for s in range(m.nsite) if int(m.site_bodyid[s]) == body]
    for which, p in zip(("heel", "toe"), sole_points(robot, d.site_xpos[sid], d.site_xmat[sid])):
        # Name the point by the site that marks it (the shipped models' "heel" and "toe").
        named = [s for s in on_body if np.allclose(d.site_xpos[s], p, atol=1e-9)]
        name = m.site(named[0]).name if named else ""
        pts[f"site {name!r}" if name else f"the sole's {which} point"] = p
    return pts


def check_start(robot: Robot, q) -> None:
    """Refuses a start position with the foot inside the floor.

    The floor is the world body's plane geoms that face up; a point is inside when it lies
    more than :data:`FLOOR_TOL` below one of them. The points are the contact sites and the
    sole's heel and toe points. A model without such a plane is not checked.

    Args:
      robot: the robot.
      q: the start position ``(nq,)``.

    Raises:
      ValueError: naming each point inside the floor and its depth.
    """
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(q, float)
    mujoco.mj_kinematics(m, d)
    plane = int(mujoco.mjtGeom.mjGEOM_PLANE)
    floors = [
        int(g)
        for g in np.flatnonzero(m.geom_bodyid == 0)
        if int(m.geom_type[g]) == plane and d.geom_xmat[g][8] > 0.5  # its normal points up
    ]
    if not floors:
        return
    inside = []
    for name, p in _foot_points(robot, m, d).items():
        depths = [
            (-float((p - d.geom_xpos[g]) @ d.geom_xmat[g].reshape(3, 3)[:, 2]), g) for g in floors
        ]
        depth, g = max(depths)
        if depth > FLOOR_TOL:
            inside.append((depth, name, m.geom(g).name or f"geom {g}"))
    if inside:
        what = ", ".join(
            f"{name} {depth * 1e3:.2f} mm below {floor!r}" for depth, name, floor in inside
        )
        raise ValueError(
            f"the start position q0 puts the foot inside the floor: {what} (more than "
            f"{FLOOR_TOL * 1e3:g} mm); start with the sole on the floor's surface."
        )


def num_ticks(dt: float, duration: float) -> int:
    """Control ticks in ``duration`` seconds: ``round(duration / dt)``, at least one.

    Raises:
      ValueError: if ``duration`` is not a finite number > 0, or is shorter than one control
        tick ``dt``.
    """
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration={duration!r} must be a finite number > 0 [s].")
    if duration < dt * (1 - 1e-9):
        raise ValueError(
            f"duration={duration!r} s is shorter than one control tick (dt={dt:g} s): give at "
            f"least {dt:g} s."
        )
    return max(1, int(round(duration / dt)))


def num_substeps(robot: Robot, dt: float, substeps: int | None = None) -> int:
    """Plant steps per control tick (default ``dt / timestep``, which must be whole).

    Raises:
      ValueError: if the control period is not a whole number of plant steps and
        ``substeps`` is not given, or ``substeps`` is not a positive integer.
    """
    h = float(robot.mj_model.opt.timestep)
    if substeps is None:
        ratio = dt / h
        substeps = int(round(ratio))
        # 1e-5: an MJCF file holds six digits (a step of 5 ms / 3 reads back 0.00166667 s).
        if substeps < 1 or abs(ratio - substeps) > 1e-5 * ratio:
            k = max(1, int(math.ceil(ratio - 1e-9)))
            raise ValueError(
                f"the control period {dt:g} s is not a whole number of the model's plant steps "
                f"of {h:g} s ({ratio:.4g} of them): set the model's <option timestep=...> to "
                f"{dt / k:.6g} ({k} steps a tick) or another divisor of {dt:g} s, or pass "
                f"substeps={k} (a tick then covers {k * h:g} s of plant time while the "
                f"controller assumes {dt:g} s)."
            )
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps={substeps!r} must be a positive integer.")
    return int(substeps)


def observe(task, q: np.ndarray) -> np.ndarray:
    """``task.observe`` over every row of ``q`` ``(..., nq)`` (host)."""
    q = np.asarray(q)
    flat = q.reshape(-1, q.shape[-1])
    out = np.asarray(jax.vmap(task.observe)(jnp.asarray(flat)), dtype=float)
    return out.reshape(q.shape[:-1] + out.shape[-1:])


def finish_log(rows: dict, task, start: Start, dt: float) -> EpisodeLog:
    """The :class:`EpisodeLog` from the per-tick ``rows`` (NumPy, one or a batch of episodes)."""
    lead = np.shape(rows["zmp"])  # (n,) or (B, n)
    n = lead[-1]
    rows = dict(rows)
    rows["t"] = np.broadcast_to(np.arange(n) * dt, lead).copy()
    rows["position"] = observe(task, rows["q"])
    rows["zmp_local"] = np.asarray(rows["zmp"]) - start.foot_x
    rows["support"] = np.broadcast_to(start.support, (*lead, 2)).copy()
    return EpisodeLog(**{k: rows[k] for k in EpisodeLog._fields})
