"""The rows' schema: a row is a configuration, its episode's metrics and the run's timing.

One row per episode, in the rows files (:mod:`.store`) and the report (:mod:`.report`):
:data:`CONFIG_COLUMNS` (:func:`config_row`), :data:`METRIC_COLUMNS` (the names of
:func:`mppi_jax.sim.summarize`'s dict) and :data:`RUN_COLUMNS`; :func:`row_problem` tells
a row from a foreign or damaged line.
"""

from __future__ import annotations

import json
import math
import re

from mppi_jax.sweep.config import EpisodeConfig, joint_sigma, task_kwargs

__all__ = [
    "CONFIG_COLUMNS",
    "METRIC_COLUMNS",
    "RUN_COLUMNS",
    "COLUMNS",
    "config_row",
    "row_problem",
]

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
    "sigma_joints",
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
        "sigma_joints": " ".join(f"{v:.6g}" for v in joint_sigma(c.model, c.sigma)),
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


_KEY = re.compile(r"[0-9a-f]{16}")


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def row_problem(row) -> str | None:
    """Why ``row`` (a parsed JSON line) is not a sweep row; None if it is one.

    A row has every column of :data:`COLUMNS`, a 16-hex-digit ``key``, an integer
    ``index`` >= 0, positive integers ``samples`` and ``horizon``, a string ``task``, a
    boolean ``success``, a finite ``wall_per_episode_s`` >= 0 and, for the ``custom`` task,
    its goal (what the resume, the merge and the report read).
    """
    if not isinstance(row, dict):
        return f"not a JSON object but a {type(row).__name__}"
    missing = [c for c in COLUMNS if c not in row]
    if missing:
        more = f" and {len(missing) - 4} more" if len(missing) > 4 else ""
        return f"missing columns {missing[:4]}{more}"
    checks = (
        ("key", isinstance(row["key"], str) and _KEY.fullmatch(row["key"]) is not None),
        ("index", _is_int(row["index"]) and row["index"] >= 0),
        ("samples", _is_int(row["samples"]) and row["samples"] > 0),
        ("horizon", _is_int(row["horizon"]) and row["horizon"] > 0),
        ("task", isinstance(row["task"], str)),
        ("success", isinstance(row["success"], bool)),
        ("wall_per_episode_s", _is_number(row["wall_per_episode_s"])),
    )
    bad = [k for k, ok in checks if not ok]
    if bad:
        return "bad " + ", ".join(f"{k}={row[k]!r}" for k in bad)
    if row["wall_per_episode_s"] < 0:
        return f"bad wall_per_episode_s={row['wall_per_episode_s']!r}"
    if row["task"] == "custom" and not (_is_number(row["goal_x"]) and _is_number(row["goal_z"])):
        return f"a custom task without its goal (goal_x={row['goal_x']!r})"
    return None
