"""How much memory a controller's tick needs, and a refusal before compiling one that cannot fit.

The estimate is a formula in the robot's sizes and the configuration's ``N`` and ``T``
(checked against XLA's own account of compiled steps in ``tests/test_controller.py``), so a
sweep or a run with a huge ``N`` is refused with a message before anything compiles, instead
of running out of memory after.
"""

from __future__ import annotations

import os

import jax
import numpy as np

from mppi_jax.robot import Robot

__all__ = ["memory_estimate", "check_memory"]


def memory_estimate(robot: Robot, config, batch: int = 1) -> int:
    """Bytes a tick's program needs for its arrays, before it is compiled (an estimate).

    Per sample: ``T (4 nu + 3) + 6 nv^2 + 4 (nq + nv) + 16`` values of the robot's float
    type (the noise, controls and costs of every step; the per-sample solves), times ``N`` and
    ``batch`` (episodes vmapped together, as in the sweeps). On the shipped legs it is 6 to
    20 % above what XLA's CPU compiler reports for the compiled step (T = 5 and 50, N = 1,000
    and 4,000).
    """
    per = config.horizon * (4 * robot.nu + 3) + 6 * robot.nv**2 + 4 * (robot.nq + robot.nv) + 16
    return int(np.dtype(robot.dtype).itemsize * per * config.num_samples * max(1, int(batch)))


def _device_memory(device) -> int | None:
    """Bytes the device can hold (its allocator's limit; a CPU: the memory available)."""
    stats = device.memory_stats() if hasattr(device, "memory_stats") else None
    if stats and stats.get("bytes_limit"):
        return int(stats["bytes_limit"])
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def check_memory(robot: Robot, config, batch: int = 1, device=None) -> int:
    """Refuses, before compiling, a tick that cannot fit the device's memory.

    Args:
      robot: the robot.
      config: the controller's configuration (its ``num_samples`` and ``horizon``).
      batch: episodes vmapped together (the sweeps' chunk).
      device: the device (default the first of ``jax.local_devices()``: under
        ``jax.distributed`` another process's devices have no memory statistics here).

    Returns:
      The estimate [bytes] (:func:`memory_estimate`).

    Raises:
      ValueError: if the estimate exceeds 90 % of the device's memory, naming both and the
        largest ``N`` that would fit.
    """
    need = memory_estimate(robot, config, batch)
    dev = device if device is not None else jax.local_devices()[0]
    have = _device_memory(dev)
    if have is not None and need > 0.9 * have:
        per_n = need / config.num_samples
        fit = int(0.9 * have / per_n)
        what = f"N={config.num_samples}, T={config.horizon}" + (
            f", {batch} episodes at once" if batch > 1 else ""
        )
        raise ValueError(
            f"{what} needs about {need / 2**30:.1f} GiB for its arrays; {dev.platform} device "
            f"{dev.id} has {have / 2**30:.1f} GiB: use at most about N={fit}"
            + (" (or fewer episodes at once: --chunk)" if batch > 1 else "")
            + "."
        )
    return need
