"""Closed-loop simulation: the controller against a MuJoCo plant, its log and its metrics.

Two plants run the same loop::

    every controller tick (controller.config.dt, 200 Hz by default):
        (q, qd) measured  -->  controller.step  -->  tau*, q_des
        every plant substep (the model's timestep, 1 ms -> 5 substeps per tick):
            tau = clip(tau* + Kp (q_des - q) - Kd qd)        (Eq 4, mppi_jax.plant)
            plant step with real (soft) contacts

- :func:`run_mujoco` (:mod:`.mujoco_plant`): MuJoCo's C plant, a host loop timed per tick;
- :func:`run_mjx`, :func:`run_mjx_batch` (:mod:`.mjx_plant`): an MJX plant, the whole
  episode one jitted ``lax.scan``, vmapped over episodes.

Both write an :class:`EpisodeLog` (:mod:`.log`); :func:`summarize` (:mod:`.metrics`) is the
one summary of it; :mod:`.render` draws it. :func:`run_viewer` (:mod:`.viewer`) runs the C
plant's loop in MuJoCo's viewer, in real time with a goal to drag; :mod:`.scene` has the
markers both it and the videos draw; :mod:`.gl` picks an offscreen OpenGL backend when
there is no display. A Ctrl-C during :func:`run_mujoco` raises
:class:`EpisodeInterrupted` with the log of the ticks done; the MJX plant's episode is one
program, and a Ctrl-C there loses it.
"""

from mppi_jax.sim.log import EpisodeInterrupted, EpisodeLog, Start, start_quantities
from mppi_jax.sim.metrics import contact_metrics, run_metrics, summarize, time_to_within
from mppi_jax.sim.mjx_plant import (
    compile_count,
    compiled_episode,
    run_mjx,
    run_mjx_batch,
    stack_params,
)
from mppi_jax.sim.mujoco_plant import run_mujoco
from mppi_jax.sim.render import check_video, plot_episode, render_video
from mppi_jax.sim.viewer import check_viewer, run_viewer

__all__ = [
    "EpisodeInterrupted",
    "EpisodeLog",
    "Start",
    "check_video",
    "check_viewer",
    "compile_count",
    "compiled_episode",
    "contact_metrics",
    "plot_episode",
    "render_video",
    "run_metrics",
    "run_mjx",
    "run_mjx_batch",
    "run_mujoco",
    "run_viewer",
    "stack_params",
    "start_quantities",
    "summarize",
    "time_to_within",
]
