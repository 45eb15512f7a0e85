"""The closed loop on MuJoCo's C plant in MuJoCo's viewer: real time, markers, a goal to drag.

:func:`run_viewer` opens ``mujoco.viewer.launch_passive`` on a copy of the plant's model
(:func:`view_model`: built through ``mujoco.MjSpec``, with a mocap body ``"goal"`` whose
sphere collides with nothing; the robot's model, the controller's and the plant's, is
untouched) and runs :func:`mppi_jax.sim.run_mujoco` with a :class:`ViewerLoop` as its
``stop`` and ``on_tick``. Every tick the loop

- copies the plant's state into the viewer's data;
- at most :data:`SYNC_HZ` times a second, draws the markers (:mod:`mppi_jax.sim.scene`: the
  goal, the reference, the sole and its centre of pressure, the normal force, and the mean's
  planned base trace, ``controller.inspect(params, state, q, qd, state.mppi.mean)``) into
  the viewer's ``user_scn`` and syncs the window;
- reads the goal body's position and, when it moved, hands the controller the task's
  parameters with that goal (a traced value: the step does not recompile);
- waits while paused, then sleeps to the wall clock: tick ``k`` ends at ``(k + 1) dt /
  speed`` after the start, the controller's compute time inside the tick (a loop that falls
  more than :data:`MAX_LAG` behind starts counting again from there).

Keys (``key_callback``): space pauses and resumes, ``-`` and ``=`` halve and double the
playback speed (1/16x to 16x). In MuJoCo's viewer the goal is moved by double-clicking its
sphere (which selects it) and dragging it with ctrl and the right mouse button. Closing the
window ends the episode, whose log holds the ticks done.

The loop's logic is apart from the window, so that a test drives it with a fake viewer (any
object with ``is_running()``, ``sync()``, ``lock()``, ``user_scn`` and optionally ``cam``
and ``set_texts``) and a fake clock; only ``launch_passive`` needs a display.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
import warnings
from collections.abc import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mppi_jax.robot import Robot, model_path
from mppi_jax.sim import scene
from mppi_jax.sim.log import initial_q
from mppi_jax.sim.mujoco_plant import run_mujoco

__all__ = [
    "GOAL_BODY",
    "GOAL_TOL",
    "HELP",
    "KEY_FASTER",
    "KEY_PAUSE",
    "KEY_SLOWER",
    "MAX_LAG",
    "SPEEDS",
    "SYNC_HZ",
    "TEXT_PERIOD",
    "VIEWER_DURATION",
    "ViewerLoop",
    "check_viewer",
    "goal_of",
    "run_viewer",
    "view_model",
]

#: The name of the goal's mocap body in the viewer's model.
GOAL_BODY = "goal"
#: The goal body counts as moved when it is farther than this from the goal [m] (the goal
#: is float32, the body's position float64).
GOAL_TOL = 1e-6
#: GLFW key codes: space, minus, equal.
KEY_PAUSE, KEY_SLOWER, KEY_FASTER = 32, 45, 61
#: The playback speeds allowed, lowest and highest.
SPEEDS = (1.0 / 16.0, 16.0)
#: The most window updates (markers drawn, ``sync``) a second of wall time.
SYNC_HZ = 60.0
#: The least wall time [s] between two changes of the window's text (``set_texts`` waits
#: for the window's next frame).
TEXT_PERIOD = 0.25
#: Wall time [s] the loop may fall behind before it restarts its clock from there.
MAX_LAG = 0.25
#: The episode's length when none is given: until the window is closed, at most this [s].
VIEWER_DURATION = 600.0

#: How to use the viewer, in a line.
HELP = (
    "space pauses, - and = halve and double the speed, double-click the red sphere and "
    "ctrl + right-drag it to move the goal; close the window to end the run"
)

_GOAL_RADIUS = 0.02
_GOAL_RGBA = (0.9, 0.15, 0.15, 0.35)


def check_viewer() -> None:
    """Checks, before anything compiles, that a viewer window can open here.

    Raises:
      RuntimeError: no display (``DISPLAY`` unset on Linux), or GLFW cannot start on it;
        the message says what to do.
    """
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        raise RuntimeError(
            "the viewer needs a display and DISPLAY is unset: run it on a desktop, under "
            "xvfb-run (a virtual one), or render a video instead (--video works headless)"
        )
    import glfw

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # glfw warns its errors; we raise them
        ok = glfw.init()
        err = glfw.get_error()
    if not ok:
        raise RuntimeError(f"GLFW cannot open a window on this display: {err}")
    glfw.terminate()


def goal_of(params) -> np.ndarray | None:
    """The task's commanded goal in ``params`` (``params.task.goal``), or ``None``.

    A goal is a field ``goal`` of the task's parameters with 2 (world x, z) or 3 entries.
    """
    g = getattr(params.task, "goal", None)
    if g is None or np.shape(g) not in ((2,), (3,)):
        return None
    return np.asarray(g, float)


def view_model(robot: Robot, goal=None, model_file=None) -> mujoco.MjModel:
    """A copy of the robot's model for the viewer, with the goal as a mocap body.

    Built with ``mujoco.MjSpec`` from the model's file; the body :data:`GOAL_BODY` (a
    translucent sphere, ``contype`` and ``conaffinity`` 0: it touches nothing) comes after
    the robot's bodies, so the robot's body, geom and site ids are those of its model.

    Args:
      robot: the robot.
      goal: the goal (2 or 3 entries, :func:`mppi_jax.sim.scene.plane_point`), or ``None``
        for no goal body.
      model_file: the robot's MJCF file (default: the prepared MJCF of a model made ready by
        :func:`mppi_jax.prepare_model`, else the shipped model of ``robot.name``).

    Raises:
      ValueError: when the file is not found, or its model differs from the robot's.
    """
    if model_file is None and robot.source_xml is not None:  # a model made ready
        spec = mujoco.MjSpec.from_string(robot.source_xml)
    else:
        path = model_path(str(model_file if model_file is not None else robot.name))
        spec = mujoco.MjSpec.from_file(str(path))
    m0 = robot.mj_model
    if goal is not None:
        d0 = mujoco.MjData(m0)
        mujoco.mj_kinematics(m0, d0)
        y = float(d0.site_xpos[int(robot.contact_sites[0])][1]) + scene.DEPTH
        body = spec.worldbody.add_body(
            name=GOAL_BODY, mocap=True, pos=scene.plane_point(goal, y).tolist()
        )
        body.add_geom(
            name=GOAL_BODY,
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[_GOAL_RADIUS, 0.0, 0.0],
            rgba=list(_GOAL_RGBA),
            contype=0,
            conaffinity=0,
        )
    m = spec.compile()
    extra = 0 if goal is None else 1
    same = (
        (m.nq, m.nv, m.nu, m.nsite) == (m0.nq, m0.nv, m0.nu, m0.nsite)
        and m.nbody == m0.nbody + extra
        and m.ngeom == m0.ngeom + extra
        and np.allclose(m.body_mass[: m0.nbody], m0.body_mass)
        and np.isclose(float(m.opt.timestep), float(m0.opt.timestep), rtol=1e-5, atol=0)
    )
    if not same:
        where = "its prepared MJCF" if model_file is None and robot.source_xml else path
        raise ValueError(
            f"the viewer's model from {where} is not the robot's model ({robot.name}): pass "
            "model_file= the file the robot was loaded from."
        )
    return m


class ViewerLoop:
    """What the viewer does at every tick, apart from the window (see the module docstring).

    Attributes:
      params: the controller's parameters now (the goal where the user left it).
      goal: the goal now (task coordinates), or ``None`` where the task has none.
      paused: whether the loop is paused.
      speed: the playback speed (1: real time).
      viewer: the viewer (set by :meth:`attach`).
      syncs: window updates so far.
    """

    def __init__(
        self,
        controller,
        params,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        *,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
        sync_hz: float = SYNC_HZ,
    ):
        """Binds the loop to a controller and the viewer's model and data.

        Args:
          controller: the controller.
          params: its starting parameters.
          model: the viewer's model (:func:`view_model`).
          data: the viewer's data of ``model``.
          clock: wall clock [s].
          sleep: ``sleep(seconds)``.
          sync_hz: the most window updates a second.
        """
        self.controller, self.params = controller, params
        self.model, self.data = model, data
        self.clock, self.sleep = clock, sleep
        self.period = 1.0 / float(sync_hz)
        self.dt = float(controller.config.dt)
        self.robot = controller.robot
        self.goal = goal_of(params)
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, GOAL_BODY)
        self.mocap = int(model.body_mocapid[bid]) if bid >= 0 else -1
        if self.goal is None:
            self.mocap = -1
        self.plane_y = None
        self.paused = False
        self.speed = 1.0
        self.viewer = None
        self.syncs = 0
        self._anchor = None  # (wall time, tick) the pacing counts from
        self._last_sync = -np.inf
        self._shown_texts, self._texts_at = None, -np.inf
        self._cdt = np.dtype(self.robot.dtype)

    def attach(self, viewer) -> None:
        """Sets the viewer and points its camera at the robot, side on (as the videos)."""
        self.viewer = viewer
        cam = getattr(viewer, "cam", None)
        if cam is not None:
            with viewer.lock():
                cam.type = mujoco.mjtCamera.mjCAMERA_FREE
                cam.azimuth, cam.elevation, cam.distance = 90.0, -8.0, 1.5
                mujoco.mj_forward(self.model, self.data)
                cam.lookat[:] = [self.data.subtree_com[0][0], 0.0, 0.35]

    def key(self, keycode: int) -> None:
        """The viewer's ``key_callback`` (its own thread): pause, slower, faster."""
        if keycode == KEY_PAUSE:
            self.paused = not self.paused
        elif keycode == KEY_SLOWER:
            self.speed = max(SPEEDS[0], self.speed / 2.0)
        elif keycode == KEY_FASTER:
            self.speed = min(SPEEDS[1], self.speed * 2.0)
        else:
            return
        self._anchor = None  # count the wall clock afresh at the new speed

    def stop(self, k: int) -> bool:
        """``run_mujoco``'s ``stop``: the window was closed (after the first tick)."""
        return k > 0 and not (self.viewer is not None and self.viewer.is_running())

    def on_tick(self, k: int, data: mujoco.MjData, out, state, row: dict):
        """``run_mujoco``'s ``on_tick``: show, read the goal, pause, pace (the module doc).

        Returns:
          New parameters when the goal moved, else ``None``.
        """
        self.data.qpos[:] = data.qpos
        self.data.qvel[:] = data.qvel
        self.data.time = data.time
        mujoco.mj_forward(self.model, self.data)
        if self.clock() - self._last_sync >= self.period:
            self._show(k, out, state, row)
        new = self._read_goal()
        if self.paused:
            while self.paused and self._running():
                self.sleep(self.period)
                self._show(k, out, state, row)
                new = self._read_goal() or new
            self._anchor = (self.clock(), k + 1)
        anchor = self._anchor  # a key press (the viewer's thread) may reset it meanwhile
        if anchor is None:
            anchor = self._anchor = (self.clock(), k)
        wall0, k0 = anchor
        wait = wall0 + (k + 1 - k0) * self.dt / self.speed - self.clock()
        if wait > 0:
            self.sleep(wait)
        elif wait < -MAX_LAG:
            self._anchor = (self.clock(), k + 1)
        return new

    def _running(self) -> bool:
        return self.viewer is not None and self.viewer.is_running()

    def _read_goal(self):
        """The parameters with the goal body's position as the goal, if it moved."""
        if self.mocap < 0:
            return None
        p = np.array(self.data.mocap_pos[self.mocap], float)
        if self.plane_y is None:
            self.plane_y = float(p[1])
        p[1] = self.plane_y  # keep it on the markers' plane (a drag may leave it)
        self.data.mocap_pos[self.mocap] = p
        # The body is dragged in the x-z plane; a 3-entry goal keeps its own y.
        goal = p[[0, 2]] if self.goal.size == 2 else np.array([p[0], self.goal[1], p[2]])
        if np.allclose(goal, self.goal, rtol=0.0, atol=GOAL_TOL):
            return None
        self.goal = goal
        tp = self.params.task
        self.params = self.params._replace(
            task=tp._replace(goal=jnp.asarray(goal, dtype=tp.goal.dtype))
        )
        return self.params

    def _show(self, k: int, out, state, row: dict) -> None:
        """Draws the tick's markers into ``user_scn`` and syncs the window."""
        self._last_sync = self.clock()
        if not self._running():
            return
        c = self.controller
        q = np.asarray(self.data.qpos, self._cdt)
        qd = np.asarray(self.data.qvel, self._cdt)
        plan = jax.device_get(c.inspect(self.params, state, q, qd, state.mppi.mean))
        specs = scene.tick_markers(self.robot, self.data, row, out, plan, goal=self.goal)
        v = self.viewer
        with v.lock():
            v.user_scn.ngeom = 0
            scene.draw(v.user_scn, specs)
        texts = self._texts()
        if (
            hasattr(v, "set_texts")
            and texts != self._shown_texts
            and self._last_sync - self._texts_at >= TEXT_PERIOD
        ):
            v.set_texts(texts)  # waits for the window's next frame: seldom
            self._shown_texts, self._texts_at = texts, self._last_sync
        v.sync()
        self.syncs += 1

    def _texts(self):
        """The window's text: a narrow column, clear of the robot in the middle."""
        rows = [("speed", f"{self.speed:g}x" + (", paused" if self.paused else ""))]
        if self.goal is not None:
            rows.append(("goal", "(" + ", ".join(f"{v:.3f}" for v in self.goal) + ") m"))
        rows += [("keys", "space pause"), ("", "- / = speed")]
        if self.goal is not None:
            rows += [("drag", "double-click the red"), ("", "sphere, ctrl + right-drag")]
        rows += [
            ("markers", "red goal"),
            ("", "orange reference"),
            ("", "blue sole, green CoP"),
            ("", "and normal force"),
            ("", "cyan planned base"),
        ]
        return (
            mujoco.mjtFontScale.mjFONTSCALE_150,
            mujoco.mjtGridPos.mjGRID_TOPLEFT,
            "\n".join(a for a, _ in rows),
            "\n".join(b for _, b in rows),
        )


def _close(viewer, threads: set) -> None:
    """Closes the viewer and waits for its window to go (an exit during that is an X error)."""
    close = getattr(viewer, "close", None)
    if close is not None:
        close()
    for t in set(threading.enumerate()) - threads:
        t.join(timeout=2.0)


def _launch_passive(model, data, **kw):
    """``mujoco.viewer.launch_passive`` (its module imported only to open a window)."""
    from mujoco import viewer as mujoco_viewer

    return mujoco_viewer.launch_passive(model, data, **kw)


def run_viewer(
    controller,
    params,
    plant=None,
    *,
    duration: float = VIEWER_DURATION,
    q0=None,
    key=None,
    progress: bool = False,
    model_file=None,
    launch: Callable | None = None,
    clock: Callable[[], float] = time.perf_counter,
    sleep: Callable[[float], None] = time.sleep,
    on_compile: Callable[[float | None], None] | None = None,
):
    """Runs the closed loop on the MuJoCo C plant in MuJoCo's passive viewer, in real time.

    The controller's step and its ``inspect`` are compiled before the window opens. The
    episode ends after ``duration`` or when the window is closed (after the first tick).

    Args:
      controller: a :class:`mppi_jax.controller.Controller`.
      params: its :class:`mppi_jax.controller.ControllerParams` (the goal to start from).
      plant: the Eq 4 gains (default :func:`mppi_jax.plant.make_plant_params`'s).
      duration: the longest the episode runs [s] (default :data:`VIEWER_DURATION`).
      q0: initial position; default the robot's stance keyframe.
      key: PRNG key of the controller (default ``jax.random.key(0)``).
      progress: print a line every 0.5 s of simulated time to stderr.
      model_file: the robot's MJCF file, for :func:`view_model`.
      launch: ``launch(model, data, key_callback=..., show_left_ui=..., show_right_ui=...)``
        returning a viewer (default ``mujoco.viewer.launch_passive``; a test passes a fake).
      clock: wall clock [s].
      sleep: ``sleep(seconds)``.
      on_compile: as :func:`mppi_jax.sim.run_mujoco`'s, around the compile before the window
        opens.

    Returns:
      ``(log, params)``: the :class:`mppi_jax.sim.EpisodeLog` of the ticks done and the
      parameters of the last tick (the goal where the user left it).

    Raises:
      ValueError: as :func:`mppi_jax.sim.run_mujoco`, or :func:`view_model`'s.
      EpisodeInterrupted: on a Ctrl-C, with the log of the ticks done.
    """
    robot = controller.robot
    key = jax.random.key(0) if key is None else key
    q_init = initial_q(robot, q0)
    m = view_model(robot, goal_of(params), model_file)
    d = mujoco.MjData(m)
    d.qpos[:] = q_init
    mujoco.mj_forward(m, d)
    cdt = np.dtype(robot.dtype)
    state = controller.init(params, q_init, key)
    q, qd = q_init.astype(cdt), np.zeros(robot.nv, cdt)
    # Compiled before the window opens; inspect for the state a step returns (the loop's).
    if on_compile is not None:
        on_compile(None)
    t0 = clock()
    _, state = jax.block_until_ready(controller.step(params, state, q, qd))
    jax.block_until_ready(controller.inspect(params, state, q, qd, state.mppi.mean))
    if on_compile is not None:
        on_compile(clock() - t0)

    loop = ViewerLoop(controller, params, m, d, clock=clock, sleep=sleep)
    launch = _launch_passive if launch is None else launch
    threads = set(threading.enumerate())
    viewer = launch(m, d, key_callback=loop.key, show_left_ui=False, show_right_ui=False)
    with contextlib.ExitStack() as stack:
        stack.callback(_close, viewer, threads)
        loop.attach(viewer)
        log = run_mujoco(
            controller,
            params,
            plant,
            duration=duration,
            q0=q_init,
            key=key,
            progress=progress,
            stop=loop.stop,
            on_tick=loop.on_tick,
        )
    return log, loop.params
