"""Running a sweep's episodes: one compiled program per group, its chunks batched and sharded.

The configurations are grouped by :meth:`EpisodeConfig.static` (model, N, T, duration,
weighting, ZMP variant, task kind). Each group has one controller
(:func:`mppi_jax.robots.build`) and one compiled program of a chunk of episodes, from the
simulator's one cache (:func:`mppi_jax.sim.mjx_plant.compiled_episode`, the episode
function of :func:`mppi_jax.sim.run_mjx` vmapped over the chunk). The traced values of the
chunk's episodes are batched: their :class:`mppi_jax.ControllerParams` (sigma, lambda, the
task's goal or path, weights and settings) and :class:`mppi_jax.PlantParams` stacked, one
PRNG key per seed.

Devices: a chunk is sharded over a 1-D mesh of this process's devices (``("batch",)``;
``jax.local_devices()`` by default), padded to a multiple of the device count with copies
of its last episode (their rows are dropped).

Each episode's slice of the chunk's outputs becomes an :class:`mppi_jax.sim.EpisodeLog`
and its metrics are :func:`mppi_jax.sim.summarize`'s: the task's own ``evaluate`` judges
success, as for every other episode of the library.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from mppi_jax import robots
from mppi_jax.controller import Controller, ControllerParams
from mppi_jax.memory import check_memory
from mppi_jax.plant import PlantParams, make_plant_params
from mppi_jax.sim.log import (
    EpisodeLog,
    Start,
    finish_log,
    initial_q,
    num_substeps,
    num_ticks,
    start_quantities,
)
from mppi_jax.sim.metrics import summarize
from mppi_jax.sim.mjx_plant import compiled_episode, stack_params
from mppi_jax.sweep.columns import METRIC_COLUMNS, config_row
from mppi_jax.sweep.config import EpisodeConfig, joint_sigma, task_kwargs

__all__ = [
    "CHUNK_CAP",
    "controller_for",
    "episode_inputs",
    "metric_row",
    "metrics_from_log",
    "run_configs",
]

#: The largest default chunk (episodes per compiled call).
CHUNK_CAP = 256


def controller_for(config: EpisodeConfig) -> Controller:
    """The controller of ``config``'s group (cached by :func:`mppi_jax.robots.build`).

    Its joint stops are ``"always"``: vmapped over episodes, a ``lax.cond`` on the stop
    state would run (and compile) both rollout paths; the held-joint path gives the same
    result where no joint is on a stop.
    """
    return robots.build(
        config.model,
        config.task,
        samples=config.samples,
        horizon=config.horizon,
        weighting=config.weighting,
        zmp=config.zmp,
        joint_stops="always",
    ).controller


def episode_inputs(
    controller: Controller, config: EpisodeConfig
) -> tuple[ControllerParams, PlantParams, jax.Array]:
    """The traced inputs of ``config``'s episode: controller parameters, gains and PRNG key.

    The noise is ``config.sigma`` times the model's per-joint default
    (:func:`mppi_jax.sweep.config.joint_sigma`); it and ``temperature`` go to
    ``controller.make_params`` with :func:`task_kwargs`.
    """
    robot = controller.robot
    params = controller.make_params(
        sigma=joint_sigma(config.model, config.sigma),
        temperature=config.temperature,
        **task_kwargs(config),
    )
    gains = make_plant_params(robot, config.kp, config.kd)
    plant = PlantParams(gains.kp.astype(robot.dtype), gains.kd.astype(robot.dtype))
    return params, plant, jax.random.key(config.seed)


def _value(v):
    """A JSON-ready value (NaN and inf as None; NumPy scalars as Python ones)."""
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v) if math.isfinite(v) else None
    return v


def metric_row(summary: dict) -> dict:
    """The :data:`METRIC_COLUMNS` of a :func:`mppi_jax.sim.summarize` dict (None if absent)."""
    return {k: _value(summary.get(k)) for k in METRIC_COLUMNS}


def metrics_from_log(log: EpisodeLog, config: EpisodeConfig) -> dict:
    """The metric columns of any plant's episode of ``config`` (e.g. ``run_mujoco``'s).

    For the cross-check of a sweep's MJX row: :func:`mppi_jax.sim.summarize` of ``log``
    with ``config``'s task parameters, as the sweep's own rows.
    """
    controller = controller_for(config)
    params, _, _ = episode_inputs(controller, config)
    return metric_row(summarize(log, controller.robot, controller.task, params.task))


def _device_label(devices) -> str:
    d = devices[0]
    return f"{d.platform}:{getattr(d, 'device_kind', d.platform)}"


def _round_up(n: int, k: int) -> int:
    return int(math.ceil(n / k) * k)


def _to_host(out: dict) -> dict:
    out = jax.device_get(out)
    return {
        k: np.asarray(v, float) if np.issubdtype(np.asarray(v).dtype, np.floating) else v
        for k, v in out.items()
    }


def _episode_log(out: dict, i: int, task, start: Start, dt: float, wall: float) -> EpisodeLog:
    """Episode ``i`` of a chunk's host outputs as an :class:`EpisodeLog`.

    ``compute_time`` and ``tick_time`` are the episode's share of the chunk's wall time
    over its ticks (as :func:`mppi_jax.sim.run_mjx_batch`'s).
    """
    rows = {k: np.asarray(v)[i] for k, v in out.items()}
    n = rows["zmp"].shape[0]
    rows["compute_time"] = np.full(n, wall / n)
    rows["tick_time"] = np.full(n, wall / n)
    return finish_log(rows, task, start, dt)


def run_configs(
    configs: Sequence[EpisodeConfig],
    *,
    chunk: int | None = None,
    devices: Sequence | None = None,
    on_chunk: Callable[[list[dict]], None] | None = None,
    group_sizes: dict | None = None,
    on_compile: Callable[[tuple, int, float | None], None] | None = None,
) -> list[dict]:
    """Runs episodes (no files): group by static config, compile once each, run in chunks.

    Args:
      configs: the episodes.
      chunk: episodes per compiled call (rounded up to a multiple of the device count);
        default ``min(group size, CHUNK_CAP)`` rounded up.
      devices: the devices of the 1-D mesh (default ``jax.local_devices()``).
      on_chunk: called with each chunk's rows as soon as they are ready.
      group_sizes: sizes to base the default chunk on, per ``EpisodeConfig.static()``
        (a resumed sweep passes the full groups' sizes so that its chunks, hence its
        compiled programs, are those of the first run).
      on_compile: ``on_compile(static, chunk, seconds)``, called for a group whose program
        is not compiled yet: with ``seconds`` None before its compile, then with the
        compile's wall time (``static``: :meth:`EpisodeConfig.static`; ``chunk``: episodes
        per call). Not called for a group whose program is cached.

    Returns:
      The rows (dicts of ``COLUMNS``), in the order of ``configs`` within each group.

    Raises:
      ValueError: if ``chunk`` is not a positive integer, ``devices`` is empty, or a
        group's chunk would not fit a device's memory
        (:func:`mppi_jax.memory.check_memory` of ``N`` and the chunk's episodes per
        device), before anything is compiled.
    """
    devices = tuple(jax.local_devices() if devices is None else devices)
    if not devices:
        raise ValueError("devices is empty: pass None (all local devices) or a list of them.")
    if chunk is not None and (
        isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk <= 0
    ):
        raise ValueError(f"chunk={chunk!r} must be a positive integer (e.g. chunk=32).")
    n_dev = len(devices)
    mesh = Mesh(np.asarray(devices, dtype=object), ("batch",))
    sharded = NamedSharding(mesh, PartitionSpec("batch"))
    replicated = NamedSharding(mesh, PartitionSpec())
    label = _device_label(devices)
    groups: dict = {}
    for c in configs:
        groups.setdefault(c.static(), []).append(c)
    # Every group's controller and chunk first, its memory checked: a chunk that cannot fit
    # is refused before anything compiles (not after the groups before it have run).
    plans = []
    for static, members in groups.items():
        controller = controller_for(members[0])
        size = (group_sizes or {}).get(static, len(members))
        c_size = _round_up(min(size, CHUNK_CAP) if chunk is None else int(chunk), n_dev)
        check_memory(controller.robot, controller.config, batch=c_size // n_dev, device=devices[0])
        plans.append((static, members, controller, c_size))
    rows = []
    for static, members, controller, c_size in plans:
        robot, task = controller.robot, controller.task
        dt = float(controller.config.dt)
        n_ticks = num_ticks(dt, members[0].duration)
        substeps = num_substeps(robot, dt)
        q0 = initial_q(robot, None)
        start = start_quantities(robot, q0)
        fixed = jax.device_put(
            (jnp.asarray(q0, robot.dtype), jnp.asarray(start.array(robot.dtype))), replicated
        )
        for lo in range(0, len(members), c_size):
            part = members[lo : lo + c_size]
            padded = list(part) + [part[-1]] * (c_size - len(part))
            inputs = [episode_inputs(controller, c) for c in padded]
            params = [x[0] for x in inputs]
            batch = (
                stack_params(params),
                stack_params([x[1] for x in inputs]),
                jnp.stack([x[2] for x in inputs]),
            )
            args = (*jax.device_put(batch, sharded), *fixed)
            hook = None
            if on_compile is not None:

                def hook(seconds, static=static, c_size=c_size):
                    on_compile(static, c_size, seconds)

            fn, compile_s = compiled_episode(
                controller, n_ticks, substeps, args, batch=c_size, mesh=mesh, on_compile=hook
            )
            t0 = time.perf_counter()
            out = jax.block_until_ready(fn(*args))
            wall = time.perf_counter() - t0
            out = _to_host(out)
            chunk_rows = []
            for i, c in enumerate(part):
                log = _episode_log(out, i, task, start, dt, wall / c_size)
                row = config_row(c)
                row.update(metric_row(summarize(log, robot, task, params[i].task)))
                row.update(
                    {
                        "compile_s": round(compile_s, 3),
                        "chunk_size": c_size,
                        "chunk_wall_s": round(wall, 4),
                        "wall_per_episode_s": wall / c_size,
                        "device": label,
                        "n_devices": n_dev,
                        "process": jax.process_index(),
                    }
                )
                chunk_rows.append(row)
            rows.extend(chunk_rows)
            if on_chunk is not None:
                on_chunk(chunk_rows)
    return rows
