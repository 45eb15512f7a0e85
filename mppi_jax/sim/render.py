"""Pictures of an episode: a PNG of the tracked position, the ZMP and the torques; a video.

The video draws each frame's markers (:mod:`mppi_jax.sim.scene`) from the log: the goal
(when given), the reference, the sole, the plant's centre of pressure and its normal force.
A log holds no rollouts, so the planned trace is drawn only by the viewer
(:mod:`mppi_jax.sim.viewer`). On a machine without a display the OpenGL backend is chosen
before the first context (:func:`mppi_jax.sim.gl.headless_gl`).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import mujoco
import numpy as np

from mppi_jax.robot import Robot
from mppi_jax.sim import scene
from mppi_jax.sim.gl import headless_gl
from mppi_jax.sim.log import EpisodeLog

__all__ = ["plot_episode", "render_video", "check_video"]


def plot_episode(log: EpisodeLog, robot: Robot, path, target=None) -> Path:
    """Plots an episode to a PNG: the tracked position, the plant's ZMP, the joint torques.

    Uses matplotlib's Agg canvas directly (no global backend is changed).

    Args:
      log: one episode.
      robot: the robot (actuator names and torque limits).
      path: output PNG path (its folder is created).
      target: the commanded goal (first two coordinates of ``position``), marked with a
        star and a 5 mm circle; ``None``: none (a moving reference is drawn from the log).

    Returns:
      The path written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(15, 4.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax1, ax2, ax3 = fig.subplots(1, 3)
    t = np.asarray(log.t)
    bp = np.asarray(log.position)[:, :2]
    ref = np.asarray(log.reference)[:, :2]

    ax1.plot(bp[:, 0], bp[:, 1], "-", color="C0", lw=1.5, label="base path")
    ax1.plot(ref[:, 0], ref[:, 1], "--", color="C1", lw=1, label="reference")
    ax1.plot(*bp[0], "o", color="C2", label="start")
    title = "base path"
    if target is not None:
        goal = np.asarray(target, dtype=float)[:2]
        ax1.plot(*goal, "*", color="C3", ms=14, label="goal")
        circ = np.linspace(0, 2 * np.pi, 100)
        ax1.plot(goal[0] + 5e-3 * np.cos(circ), goal[1] + 5e-3 * np.sin(circ), ":", color="C3")
        title += f" (final error {np.linalg.norm(bp[-1] - goal) * 1e3:.1f} mm)"
    ax1.set_xlabel("base x [m]")
    ax1.set_ylabel("base z [m]")
    ax1.set_title(title)
    ax1.set_aspect("equal", adjustable="datalim")
    ax1.legend(loc="best", fontsize=8)
    ax1.grid(alpha=0.3)

    sup = np.asarray(log.support)
    ax2.fill_between(t, sup[:, 0], sup[:, 1], color="0.85", label="support (heel..toe)")
    ax2.plot(t, log.zmp, color="C0", lw=1.2, label="plant CoP")
    foot_x0 = np.asarray(log.zmp) - np.asarray(log.zmp_local)
    off = float(np.nanmean(foot_x0)) if np.any(np.isfinite(foot_x0)) else 0.0
    if not np.isfinite(off):
        off = 0.0
    ax2.plot(t, np.asarray(log.pred_zmp) + off, "--", color="C1", lw=1, label="controller ZMP")
    # The controller's ZMP of an unloaded foot is far off (its fz is clamped): keep the view
    # on the support band and mark the ticks without a plant CoP (no load).
    heel, toe = float(np.min(sup[:, 0])), float(np.max(sup[:, 1]))
    pad = max(0.05, 0.5 * (toe - heel))
    ax2.set_ylim(heel - pad, toe + pad)
    unloaded = ~np.isfinite(np.asarray(log.zmp, dtype=float))
    if np.any(unloaded):
        ax2.plot(
            t[unloaded],
            np.full(int(unloaded.sum()), heel - 0.9 * pad),
            "|",
            color="C3",
            label="no load (no plant CoP)",
        )
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("ZMP x (world) [m]")
    ax2.set_title("ZMP")
    ax2.legend(loc="best", fontsize=8)
    ax2.grid(alpha=0.3)

    m = robot.mj_model
    tau = np.asarray(log.tau)
    for i in range(tau.shape[1]):
        name = m.actuator(i).name or f"actuator {i}"
        ax3.plot(t, tau[:, i], color=f"C{i}", lw=1, label=name)
        for lim in robot.tau_limits[i]:
            if np.isfinite(lim):
                ax3.axhline(lim, color=f"C{i}", ls=":", lw=0.8)
    ax3.set_xlabel("t [s]")
    ax3.set_ylabel("torque sent (Eq 4) [N m]")
    ax3.set_title("joint torques")
    ax3.legend(loc="best", fontsize=8)
    ax3.grid(alpha=0.3)

    fig.savefig(path, dpi=100)
    return path


_GL_HELP = (
    "MuJoCo could not create an OpenGL context for offscreen rendering (MUJOCO_GL={gl!r}). "
    "Without a display, MUJOCO_GL=egl (GPU or Mesa EGL; apt-get install libegl1) or "
    "MUJOCO_GL=osmesa (software; apt-get install libosmesa6) is chosen when one of them "
    "works; install one, or set MUJOCO_GL in the environment before Python starts (it is "
    "read when mujoco is imported). Original error: {err}"
)


def check_video() -> None:
    """Checks, before an episode, that :func:`render_video` can write an mp4 here.

    Raises:
      RuntimeError: when no OpenGL context can be made (the message says how to get one).
      ModuleNotFoundError: when ``imageio`` or ``imageio-ffmpeg`` is not installed (without
        them :func:`render_video` writes PNG frames instead of an mp4).
    """
    headless_gl()
    m = mujoco.MjModel.from_xml_string("<mujoco/>")
    try:
        mujoco.Renderer(m, height=8, width=8).close()
    except Exception as e:  # as in render_video
        raise RuntimeError(_GL_HELP.format(gl=os.environ.get("MUJOCO_GL"), err=e)) from e
    import imageio.v2  # noqa: F401
    import imageio_ffmpeg  # noqa: F401


def render_video(
    log: EpisodeLog,
    robot: Robot,
    path,
    fps: int = 30,
    *,
    width: int = 640,
    height: int = 480,
    target=None,
    markers: bool = True,
) -> Path:
    """Renders the logged positions offscreen with ``mujoco.Renderer`` to an mp4.

    Each frame shows the markers of its log row (:func:`mppi_jax.sim.scene.episode_markers`:
    the goal if given, the reference, the sole, the CoP, the normal force; no planned trace,
    which a log does not hold). Without a display and without ``MUJOCO_GL``, an offscreen
    backend is chosen first (:func:`mppi_jax.sim.gl.headless_gl`).

    Writes an mp4 with imageio (needs ``imageio`` and ``imageio-ffmpeg``). Without imageio
    it writes PNG frames into the folder ``<path without suffix>_frames/`` instead, warns,
    and returns that folder.

    Args:
      log: one episode.
      robot: the robot.
      path: output ``.mp4`` path (its folder is created).
      fps: target frames per second (a frame every ``round(1 / (fps dt))`` ticks; the video
        plays back in real time at the resulting rate).
      width: frame width in pixels (at most the model's offscreen buffer width).
      height: frame height in pixels (at most the model's offscreen buffer height).
      target: the task's goal (as :func:`plot_episode`'s), drawn on every frame; ``None``:
        none (the log's reference is drawn all the same).
      markers: draw the markers (False: the robot only).

    Returns:
      The mp4 path, or the frames folder.

    Raises:
      RuntimeError: when no OpenGL context is available (set MUJOCO_GL=egl or osmesa).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    m = robot.mj_model
    width = min(width, int(m.vis.global_.offwidth))
    height = min(height, int(m.vis.global_.offheight))
    headless_gl()
    try:
        renderer = mujoco.Renderer(m, height=height, width=width)
    except Exception as e:  # FatalError, AttributeError, ImportError, depending on MUJOCO_GL
        raise RuntimeError(_GL_HELP.format(gl=os.environ.get("MUJOCO_GL"), err=e)) from e
    t = np.asarray(log.t)
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0 / fps
    stride = max(1, int(round(1.0 / (fps * dt))))
    idx = np.arange(0, t.size, stride)
    d = mujoco.MjData(m)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.azimuth = 90.0
    cam.elevation = -8.0
    cam.distance = 1.8
    frames = []
    try:
        for i in idx:
            d.qpos[:] = log.q[i]
            mujoco.mj_forward(m, d)
            cam.lookat[:] = [d.subtree_com[0][0], 0.0, 0.35]
            renderer.update_scene(d, camera=cam)
            if markers:
                scene.draw(renderer.scene, scene.episode_markers(robot, log, i, d, goal=target))
            frames.append(renderer.render().copy())
    finally:
        renderer.close()
    try:
        import imageio.v2 as imageio
    except ImportError:
        folder = path.parent / f"{path.stem}_frames"
        folder.mkdir(parents=True, exist_ok=True)
        from matplotlib.image import imsave

        for j, img in enumerate(frames):
            imsave(folder / f"frame_{j:05d}.png", img)
        warnings.warn(
            f"imageio is not installed: wrote {len(frames)} PNG frames to {folder} instead of "
            f"{path} (pip install imageio imageio-ffmpeg for mp4).",
            stacklevel=2,
        )
        return folder
    # Frames are every ``stride`` ticks: play them back in real time.
    imageio.mimwrite(path, frames, fps=1.0 / (stride * dt))
    return path
