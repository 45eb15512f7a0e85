"""Hyperparameter sweeps over batched closed-loop MJX episodes, sharded over devices.

A sweep is a list of :class:`EpisodeConfig` (from :func:`grid` or :func:`configs_from_dicts`).
Each one is a closed-loop episode of the whole-body MPPI controller on the MJX plant (the
episode of :func:`mppi_jax.sim.run_mjx`: controller and ``mjx.step`` plant in one
``lax.scan``), scored by :func:`mppi_jax.sim.summarize` (the task's own success criteria).

The parts:

- :mod:`.config`: the configurations, their validation, keys and static part;
- :mod:`.columns`: the rows' columns (configuration, metrics, run);
- :mod:`.run`: :func:`run_configs`: groups by what compiles (model, N, T, duration,
  weighting, ZMP variant, task kind), one program per group from the simulator's cache,
  the traced values (sigma, lambda, goal or path, weights, settings, gains, seed) batched
  with ``vmap`` in chunks sharded over the devices; every value not given is the model's
  default, and a sigma is a scale of the model's per-joint default noise;
- :mod:`.files`: crash-safe files (replaced whole, or appended to) and the folder's lock;
- :mod:`.store`: the folder's files (what survives what), reading the rows, rejected
  lines, :func:`merge`;
- :mod:`.session`: :func:`run_sweep`: the lock, resume by key, the list of runs in
  ``meta.json``, several processes;
- :mod:`.report`: heat maps, compute time against N, the summary and :func:`cheapest`.

Example::

    configs = sweep.grid(samples=[32, 64], sigma=[0.6, 1.0], tasks=["reach"], seeds=[0, 1])
    result = sweep.run_sweep(configs, "out/sweep", plots=True)
"""

from mppi_jax.files import FolderLocked
from mppi_jax.sim.mjx_plant import compile_count
from mppi_jax.sweep.columns import COLUMNS, CONFIG_COLUMNS, METRIC_COLUMNS, RUN_COLUMNS
from mppi_jax.sweep.config import (
    CONFIG_KEYS,
    EpisodeConfig,
    configs_from_dicts,
    grid,
    joint_sigma,
    task_kwargs,
)
from mppi_jax.sweep.report import cheapest, report
from mppi_jax.sweep.run import metrics_from_log, run_configs
from mppi_jax.sweep.session import run_sweep
from mppi_jax.sweep.store import RowsSkipped, SweepResult, merge, read_rows, versions

__all__ = [
    "COLUMNS",
    "CONFIG_COLUMNS",
    "CONFIG_KEYS",
    "METRIC_COLUMNS",
    "RUN_COLUMNS",
    "EpisodeConfig",
    "FolderLocked",
    "RowsSkipped",
    "SweepResult",
    "cheapest",
    "compile_count",
    "configs_from_dicts",
    "grid",
    "joint_sigma",
    "merge",
    "metrics_from_log",
    "read_rows",
    "report",
    "run_configs",
    "run_sweep",
    "task_kwargs",
    "versions",
]
