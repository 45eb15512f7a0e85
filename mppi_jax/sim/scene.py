"""Markers of what the controller aims at and what the plant does, for a viewer or a video.

Two steps, so that what is drawn can be tested without a display:

- :func:`markers` (and :func:`episode_markers`, :func:`tick_markers` for a log row or a
  tick) turns a state into a list of :class:`Marker` specs in plain NumPy: the task's goal,
  the tracked reference, the plant's centre of pressure against the sole (the sole as a
  segment from heel to toe, the CoP as a dot on it), the normal force as an arrow at the CoP
  (:data:`FORCE_LENGTH` per body weight) and the planned base trace (a rollout's positions
  as a polyline);
- :func:`draw` appends such specs to a :class:`mujoco.MjvScene` (``mjv_initGeom``,
  ``mjv_connector``): a passive viewer's ``user_scn`` or a :class:`mujoco.Renderer`'s
  ``scene``, never past its ``maxgeom``.

Positions in the task's coordinates (``task.observe``; the planar legs: the base's world
``(x, z)``) have 2 entries, world ``(x, z)``, or 3, world ``(x, y, z)``, of which the x and z
are drawn. Every marker is drawn on the plane ``y = y_site + depth`` (``y_site``: the first
contact site's world y), by default :data:`DEPTH` in front of the robot as the default
camera sees it (it looks along +y), so that a goal inside the base's body stays visible.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from mppi_jax.robot import Robot
from mppi_jax.sim.log import sole_points

__all__ = [
    "COLORS",
    "CONNECTORS",
    "DEPTH",
    "FORCE_LENGTH",
    "LABEL_GAP",
    "Marker",
    "draw",
    "episode_markers",
    "markers",
    "plane_point",
    "tick_markers",
]

#: Offset [m] along world y of the plane the markers are drawn on, from the robot's plane.
DEPTH = -0.1
#: Length [m] of the normal force arrow when the force equals the robot's weight.
FORCE_LENGTH = 0.25
#: The goal and the reference closer than this [m] share one label.
LABEL_GAP = 0.02
#: Marker colours, RGBA in [0, 1].
COLORS = {
    "goal": (0.90, 0.15, 0.15, 1.0),
    "reference": (1.00, 0.65, 0.00, 1.0),
    "sole": (0.15, 0.45, 1.00, 0.9),
    "cop": (0.10, 0.80, 0.20, 1.0),
    "cop_outside": (0.95, 0.10, 0.85, 1.0),
    "force": (0.10, 0.80, 0.20, 0.8),
    "trace": (0.00, 0.85, 0.95, 1.0),
}
#: Marker types drawn between two points (``Marker.pos`` to ``Marker.to``).
CONNECTORS = ("capsule", "arrow", "line")

_RADIUS = {"goal": 0.016, "reference": 0.011, "cop": 0.011}
_WIDTH = {"sole": 0.004, "force": 0.006, "trace": 3.0}  # trace: a line, in pixels
_EYE = np.eye(3).ravel()


class Marker(NamedTuple):
    """One thing to draw, in plain NumPy (world frame, SI units).

    Attributes:
      type: ``"sphere"`` or a connector: ``"capsule"`` (a segment), ``"arrow"``, ``"line"``
        (a segment whose width is in pixels).
      pos: ``(3,)``: the centre; for a connector its start.
      size: ``(3,)``: MuJoCo's geom size (a sphere's radius first); for a connector
        ``size[0]`` is its width (radius [m], or pixels for a line).
      mat: ``(9,)`` orientation, row-major (identity for a sphere; a connector's is set
        from its ends by :func:`draw`).
      rgba: ``(4,)`` colour.
      label: text drawn beside it (empty: none).
      to: ``(3,)``: a connector's end; ``None`` otherwise.
    """

    type: str
    pos: np.ndarray
    size: np.ndarray
    mat: np.ndarray
    rgba: np.ndarray
    label: str = ""
    to: np.ndarray | None = None


def _sphere(pos, radius: float, rgba, label: str = "") -> Marker:
    return Marker(
        "sphere",
        np.asarray(pos, float),
        np.array([radius, radius, radius]),
        _EYE.copy(),
        np.asarray(rgba, float),
        label,
    )


def _connector(kind: str, start, end, width: float, rgba, label: str = "") -> Marker:
    return Marker(
        kind,
        np.asarray(start, float),
        np.array([width, width, width]),
        _EYE.copy(),
        np.asarray(rgba, float),
        label,
        np.asarray(end, float),
    )


def plane_point(p, y: float) -> np.ndarray:
    """A position in the task's coordinates as a world point on the plane ``y`` ``(..., 3)``.

    Args:
      p: ``(..., 2)`` world ``(x, z)``, or ``(..., 3)`` world ``(x, y, z)`` (its y replaced).
      y: the plane's world y [m].

    Raises:
      ValueError: if the last axis has neither 2 nor 3 entries.
    """
    p = np.asarray(p, float)
    if p.shape[-1] not in (2, 3):
        raise ValueError(f"a position has 2 (x, z) or 3 (x, y, z) entries; got shape {p.shape}.")
    x, z = p[..., 0], p[..., -1]
    return np.stack([x, np.full_like(x, y), z], axis=-1)


def _weight(robot: Robot) -> float:
    m = robot.mj_model
    return float(mujoco.mj_getTotalmass(m) * np.linalg.norm(m.opt.gravity))


def markers(
    robot: Robot,
    data: mujoco.MjData,
    *,
    zmp: float,
    normal_force: float,
    reference=None,
    goal=None,
    trace=None,
    depth: float = DEPTH,
) -> list[Marker]:
    """The markers of one moment (pure: reads ``data``, changes nothing).

    In order: the goal (if given), the reference (if given), the sole, the CoP and the
    force arrow (only where the foot is loaded: ``zmp`` finite and ``normal_force > 0``),
    then the trace's segments (``len(trace) - 1`` lines, vertex ``i`` at ``trace[i]``).

    Args:
      robot: the robot.
      data: MuJoCo data of the robot's model (or of a copy with bodies added after the
        robot's) whose kinematics are current: the sole's heel and toe come from its first
        contact site's pose.
      zmp: the plant's centre of pressure, world x [m] (NaN: the foot is unloaded).
      normal_force: the plant's total normal force on the foot [N].
      reference: the tracked reference's position (2 or 3 entries; see the module
        docstring), e.g. the first entries of ``ControlOutput.reference``.
      goal: the task's commanded goal (same coordinates), if it has one.
      trace: planned positions ``(T, 2 or 3)``, e.g. ``Rollout.position``.
      depth: the markers' plane, as an offset along world y from the robot's plane [m].

    Returns:
      The :class:`Marker` list, every entry finite.
    """
    sid = int(robot.contact_sites[0])
    heel, toe = sole_points(robot, np.asarray(data.site_xpos[sid]), np.asarray(data.site_xmat[sid]))
    y = float(heel[1]) + depth
    out = []
    # One label where the goal and the reference coincide (two would overlap).
    apart = (
        goal is None
        or reference is None
        or np.linalg.norm(plane_point(goal, y) - plane_point(reference, y)) > LABEL_GAP
    )
    if goal is not None:
        label = "goal" if apart else "goal = reference"
        out.append(_sphere(plane_point(goal, y), _RADIUS["goal"], COLORS["goal"], label))
    if reference is not None:
        label = "reference" if apart else ""
        out.append(
            _sphere(plane_point(reference, y), _RADIUS["reference"], COLORS["reference"], label)
        )
    w = _WIDTH["sole"]
    lift = np.array([0.0, 0.0, w])  # on the sole's surface, not half inside the floor
    heel, toe = heel + lift, toe + lift
    heel[1] = toe[1] = y
    out.append(_connector("capsule", heel, toe, w, COLORS["sole"]))
    fz = float(normal_force)
    if np.isfinite(zmp) and np.isfinite(fz) and fz > 0:
        # The CoP on the heel-toe line, where its world x is zmp (extrapolated past the ends).
        dx = toe[0] - heel[0]
        s = (float(zmp) - heel[0]) / dx if abs(dx) > 1e-9 else 0.0
        cop = heel + s * (toe - heel)
        color = COLORS["cop" if 0.0 <= s <= 1.0 else "cop_outside"]
        out.append(_sphere(cop, _RADIUS["cop"], color, f"CoP, fz {fz:.0f} N"))
        top = cop + np.array([0.0, 0.0, FORCE_LENGTH * fz / _weight(robot)])
        out.append(_connector("arrow", cop, top, _WIDTH["force"], COLORS["force"]))
    if trace is not None:
        pts = plane_point(np.asarray(trace, float), y)
        for i in range(len(pts) - 1):
            out.append(_connector("line", pts[i], pts[i + 1], _WIDTH["trace"], COLORS["trace"]))
    return [mk for mk in out if _finite(mk)]


def _finite(mk: Marker) -> bool:
    parts = [mk.pos, mk.size, mk.rgba] + ([] if mk.to is None else [mk.to])
    return all(np.all(np.isfinite(a)) for a in parts)


def episode_markers(
    robot: Robot, log, k: int, data: mujoco.MjData, goal=None, depth: float = DEPTH
) -> list[Marker]:
    """The markers of row ``k`` of an :class:`mppi_jax.sim.EpisodeLog`, without a trace.

    A log holds no rollouts, so there is no planned trace. Writes ``log.q[k]`` into
    ``data`` and runs ``mujoco.mj_kinematics`` on it.

    Args:
      robot: the robot.
      log: one episode.
      k: the row.
      data: scratch MuJoCo data of the robot's model.
      goal: the task's goal (e.g. the CLI's; a log does not hold it), or ``None``.
      depth: as in :func:`markers`.
    """
    data.qpos[:] = log.q[k]
    mujoco.mj_kinematics(robot.mj_model, data)
    dim = np.shape(log.position)[-1]
    return markers(
        robot,
        data,
        zmp=float(log.zmp[k]),
        normal_force=float(log.normal_force[k]),
        reference=np.asarray(log.reference[k])[:dim],
        goal=goal,
        depth=depth,
    )


def tick_markers(
    robot: Robot,
    data: mujoco.MjData,
    row: dict,
    out,
    rollout=None,
    goal=None,
    depth: float = DEPTH,
) -> list[Marker]:
    """The markers of a closed-loop tick: its measured contact, its command, its plan.

    Args:
      robot: the robot.
      data: the plant's data, kinematics current (as in :func:`markers`).
      row: the tick's log row (``zmp``, ``normal_force``; see
        :func:`mppi_jax.sim.run_mujoco`'s ``on_tick``).
      out: the tick's :class:`mppi_jax.controller.ControlOutput` (its ``reference``).
      rollout: the mean's planned motion, a :class:`mppi_jax.controller.Rollout`
        (``controller.inspect(params, state, q, qd, state.mppi.mean)``), or ``None``.
      goal: the task's goal, or ``None``.
      depth: as in :func:`markers`.
    """
    trace = None if rollout is None else np.asarray(rollout.position, float)
    if trace is not None:
        dim = trace.shape[-1]
    else:
        dim = len(goal) if goal is not None else 2
    return markers(
        robot,
        data,
        zmp=float(row["zmp"]),
        normal_force=float(row["normal_force"]),
        reference=np.asarray(out.reference, float).ravel()[:dim],
        goal=goal,
        trace=trace,
        depth=depth,
    )


def draw(scene: mujoco.MjvScene, specs) -> int:
    """Appends markers to ``scene`` after its ``ngeom`` geoms, up to its ``maxgeom``.

    Args:
      scene: e.g. a passive viewer's ``user_scn`` (reset its ``ngeom`` to 0 first to redraw)
        or a :class:`mujoco.Renderer`'s ``scene`` after ``update_scene``.
      specs: :class:`Marker` specs, drawn in order.

    Returns:
      How many were drawn (fewer than ``len(specs)`` where the scene was full).
    """
    n = 0
    for mk in specs:
        if scene.ngeom >= scene.maxgeom:
            break
        g = scene.geoms[scene.ngeom]
        kind = int(getattr(mujoco.mjtGeom, f"mjGEOM_{mk.type.upper()}"))
        mujoco.mjv_initGeom(
            g,
            kind,
            np.asarray(mk.size, float),
            np.asarray(mk.pos, float),
            np.asarray(mk.mat, float),
            np.asarray(mk.rgba, np.float32),
        )
        if mk.to is not None:
            mujoco.mjv_connector(
                g, kind, float(mk.size[0]), np.asarray(mk.pos, float), np.asarray(mk.to, float)
            )
        g.category = int(mujoco.mjtCatBit.mjCAT_DECOR)
        if mk.label:
            g.label = mk.label[:99]
        scene.ngeom += 1
        n += 1
    return n
