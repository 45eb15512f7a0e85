"""Fused GPU kernels: the whole MPPI horizon of every sample in one Pallas kernel.

:func:`batched_scan` builds the kernel from a per-sample step written in plain JAX;
:mod:`mppi_jax.fused.scalarize` is the jaxpr interpreter that makes the step's small arrays
into one register vector per scalar. :class:`mppi_jax.ControllerConfig` selects it with
``rollout="fused"`` (the default ``"auto"`` picks it on a GPU).
"""

from mppi_jax.fused.kernel import BLOCK, batched_scan, call

__all__ = ["BLOCK", "batched_scan", "call"]
