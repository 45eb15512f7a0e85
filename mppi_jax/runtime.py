"""Process-level settings of the XLA CPU backend, applied by the entry points (never on import).

On the CPU, XLA runs the operations of a program on a pool of threads and splits the larger
loops among them (Eigen's multi-threading). An MPPI step is thousands of small fused loops,
most too small to split profitably: handing them between threads costs more than it saves.
On the 2-core development machine, ``--xla_cpu_multi_thread_eigen=false`` took a controller
tick (N = 100, T = 5) from about 2.7 to 1.8-2.0 ms and one of N = 4,096 from 68 to 46 ms
(``benchmarks/RESULTS.md``). XLA reads its flags once, when JAX starts its CPU backend, so
this must run before the first computation; :func:`tune_cpu` says whether it could.
"""

from __future__ import annotations

import os
import warnings

__all__ = ["CPU_FLAGS", "tune_cpu"]

#: The XLA flags :func:`tune_cpu` adds (unless ``XLA_FLAGS`` already sets them).
CPU_FLAGS = ("--xla_cpu_multi_thread_eigen=false",)


def _backends_started() -> bool:
    try:
        from jax._src import xla_bridge
    except ImportError:  # pragma: no cover - depends on the JAX version
        return False
    started = getattr(xla_bridge, "backends_are_initialized", None)
    return bool(started()) if callable(started) else False


def tune_cpu() -> bool:
    """Adds :data:`CPU_FLAGS` to ``XLA_FLAGS`` if JAX has not started its backends yet.

    Flags already named in ``XLA_FLAGS`` are left as the user set them. No effect on a GPU
    backend (these are CPU flags).

    Returns:
      True if the flags are in effect for this process, False if JAX had already started
      (then nothing is changed, and a warning says so).
    """
    current = os.environ.get("XLA_FLAGS", "")
    missing = [f for f in CPU_FLAGS if f.split("=")[0] not in current]
    if not missing:
        return True
    if _backends_started():
        warnings.warn(
            "mppi_jax.runtime.tune_cpu: JAX has already started its backends, so the XLA CPU "
            f"flags {missing} cannot take effect; call it before the first JAX computation, or "
            "set XLA_FLAGS in the environment.",
            stacklevel=2,
        )
        return False
    os.environ["XLA_FLAGS"] = " ".join([current, *missing]).strip()
    return True
