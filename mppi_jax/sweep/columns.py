"""The rows' schema: a row is a configuration, its episode's metrics and the run's timing.

One row per episode, in the rows files (:mod:`.store`) and the report (:mod:`.report`):
:data:`CONFIG_COLUMNS` (:func:`config_row`), :data:`METRIC_COLUMNS` (the names of
:func:`mppi_jax.sim.summarize`'s dict) and :data:`RUN_COLUMNS`.
"""

from __future__ import annotations

import json

from mppi_jax.sweep.config import EpisodeConfig, task_kwargs

__all__ = ["CONFIG_COLUMNS", "METRIC_COLUMNS", "RUN_COLUMNS", "COLUMNS", "config_row"]

#: Columns of the rows table, in order: configuration, metrics, run.
CONFIG_COLUMNS = (
    "key",
    "index",
    "model",
    "task",
    "goal_x",
    "goal_z",
    "samples",
    "horizon",
    "sigma",
    "temperature",
    "kp",
    "kd",
    "weights",
    "settings",
    "seed",
    "duration",
    "weighting",
    "zmp",
)
#: The episode's metrics: names of :func:`mppi_jax.sim.summarize`'s dict (None where the
#: task has no such metric: the goal task's for a tracking row and the other way round).
METRIC_COLUMNS = (
    "criteria",
    "success",
    "final_error",
    "final_x",
    "final_z",
    "time_to_converge",
    "closest_x",
    "closest_z",
    "final_dist_closest",
    "max_dist_closest_last_second",
    "track_rms",
    "track_max",
    "contact_violations",
    "ticks_no_contact",
    "ticks_slip",
    "ticks_lift",
    "total_slip",
    "max_lift",
    "zmp_violations",
    "zmp_margin",
    "peak_torque",
    "peak_torque_frac",
    "cost_per_tick",
    "mean_cost_per_tick",
    "any_nan",
    "all_ok",
    "fell",
    "ticks",
)
#: What the run measured (depends on the devices and the chunk, not on the episode).
RUN_COLUMNS = (
    "compile_s",
    "chunk_size",
    "chunk_wall_s",
    "wall_per_episode_s",
    "device",
    "n_devices",
    "process",
)
COLUMNS = CONFIG_COLUMNS + METRIC_COLUMNS + RUN_COLUMNS


def config_row(config: EpisodeConfig) -> dict:
    """The :data:`CONFIG_COLUMNS` of ``config``'s row (the goal task's goal resolved)."""
    goal = task_kwargs(config).get("goal")
    g = (None, None) if goal is None else (float(goal[0]), float(goal[1]))
    c = config
    return {
        "key": c.key(),
        "index": c.index,
        "model": c.model,
        "task": c.task,
        "goal_x": g[0],
        "goal_z": g[1],
        "samples": c.samples,
        "horizon": c.horizon,
        "sigma": c.sigma,
        "temperature": c.temperature,
        "kp": " ".join(f"{v:g}" for v in c.kp),
        "kd": " ".join(f"{v:g}" for v in c.kd),
        "weights": json.dumps(dict(c.weights), sort_keys=True),
        "settings": json.dumps(dict(c.settings), sort_keys=True),
        "seed": c.seed,
        "duration": c.duration,
        "weighting": c.weighting,
        "zmp": c.zmp,
    }
