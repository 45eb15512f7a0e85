"""What one host-device round trip costs on this machine, by route (a profiling aid).

A control tick must move the state (a few floats) to the device and the torque (3 floats)
back. This script times that round trip around programs that do (almost) nothing, by
several routes, so that the floor under a tick is known before the tick is tuned:

- ``jax_*``: through JAX/PJRT, as the controller does (NumPy in and out; device arrays in;
  the output placed in pinned host memory by the program itself, ``memory_kind``);
- ``cupy_*`` (where CuPy is installed): the CUDA runtime called from the host thread
  directly (``cudaMemcpy`` to and from pinned and pageable buffers, one tiny kernel, a
  stream synchronisation), and a kernel that reads and writes mapped pinned host memory
  (no copy at all), and the same with a spinning instead of a blocking synchronisation;
- ``chain_K``: a jitted program of ``K`` dependent tiny kernels with device-resident
  input, so the cost of one more kernel in a tick can be read off.

Every row is the median and 99th percentile of ``--reps`` calls after warm-up [ms].

Usage::

    python benchmarks/transfer_floor.py --reps 500 --out floor.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

import numpy as np


def _stats(fn, reps: int) -> dict:
    for _ in range(20):
        fn()
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    ts = np.asarray(ts) * 1e3
    return {"median_ms": float(statistics.median(ts)), "p99_ms": float(np.percentile(ts, 99))}


def jax_rows(reps: int) -> dict:
    import jax
    import jax.numpy as jnp

    dev = jax.devices()[0]
    rows = {"device": dev.device_kind, "platform": dev.platform}
    q = np.random.default_rng(0).normal(size=8).astype(np.float32)
    qd = np.random.default_rng(1).normal(size=8).astype(np.float32)
    q_dev, qd_dev = jax.device_put(q), jax.device_put(qd)
    packed = np.concatenate([q, qd])

    add = jax.jit(lambda a, b: a + b)
    half = jax.jit(lambda x: x[:8] + x[8:])
    rows["jax_np2_in_np_out"] = _stats(lambda: np.asarray(add(q, qd)), reps)
    rows["jax_np1_in_np_out"] = _stats(lambda: np.asarray(half(packed)), reps)
    rows["jax_dev_in_block"] = _stats(lambda: add(q_dev, qd_dev).block_until_ready(), reps)
    rows["jax_np_in_block"] = _stats(lambda: add(q, qd).block_until_ready(), reps)
    rows["jax_dev_in_np_out"] = _stats(lambda: np.asarray(add(q_dev, qd_dev)), reps)
    rows["jax_device_put_block"] = _stats(lambda: jax.device_put(q).block_until_ready(), reps)

    def _readback():
        x = add(q_dev, qd_dev)
        x.copy_to_host_async()
        return np.asarray(x)

    rows["jax_dev_in_async_copy_np_out"] = _stats(_readback, reps)

    # The program writes its output to pinned host memory itself (no PJRT transfer after).
    try:
        s_dev = jax.sharding.SingleDeviceSharding(dev)
        s_pin = s_dev.with_memory_kind("pinned_host")
        add_pin = jax.jit(lambda a, b: a + b, out_shardings=s_pin)
        out = add_pin(q_dev, qd_dev)
        assert out.sharding.memory_kind == "pinned_host", out.sharding
        np.testing.assert_allclose(np.asarray(out), q + qd, rtol=1e-6)
        rows["jax_dev_in_pinned_out"] = _stats(lambda: np.asarray(add_pin(q_dev, qd_dev)), reps)
        rows["jax_np_in_pinned_out"] = _stats(lambda: np.asarray(add_pin(q, qd)), reps)
        q_pin = jax.device_put(q, s_pin)
        qd_pin = jax.device_put(qd, s_pin)
        add_pp = jax.jit(
            lambda a, b: jax.device_put(a, s_dev) + jax.device_put(b, s_dev),
            in_shardings=(s_pin, s_pin),
            out_shardings=s_pin,
        )
        np.testing.assert_allclose(np.asarray(add_pp(q_pin, qd_pin)), q + qd, rtol=1e-6)
        rows["jax_pinned_in_pinned_out"] = _stats(lambda: np.asarray(add_pp(q_pin, qd_pin)), reps)
        rows["jax_np_to_pinned_in_pinned_out"] = _stats(
            lambda: np.asarray(add_pp(jax.device_put(q, s_pin), jax.device_put(qd, s_pin))),
            reps,
        )
    except Exception as e:  # noqa: BLE001 - report, do not stop the other rows
        rows["pinned_error"] = f"{type(e).__name__}: {e}"[:300]

    # K dependent tiny kernels: one more kernel in a tick costs about the slope.
    for k in (1, 16, 64, 256):

        def chain(x, k=k):
            def body(i, x):
                # sort is never fused with its neighbours: one kernel per iteration
                return jnp.sort(x * 1.0001 + i)

            return jax.lax.fori_loop(0, k, body, x, unroll=True)

        f = jax.jit(chain)
        rows[f"chain_{k}_dev_in_block"] = _stats(lambda f=f: f(q_dev).block_until_ready(), reps)
    return rows


_CUPY = r"""
import json, statistics, sys, time
import numpy as np
spin = sys.argv[1] == "spin"
reps = int(sys.argv[2])
import cupy as cp
rt = cp.cuda.runtime
if spin:
    rt.setDeviceFlags(rt.cudaDeviceScheduleSpin)
def stats(fn):
    for _ in range(20): fn()
    ts = []
    for _ in range(reps):
        t0 = time.perf_counter(); fn(); ts.append(time.perf_counter() - t0)
    ts = np.asarray(ts) * 1e3
    return {"median_ms": float(statistics.median(ts)), "p99_ms": float(np.percentile(ts, 99))}
rows = {}
n = 16
x_np = np.random.default_rng(0).normal(size=n).astype(np.float32)
x_dev = cp.asarray(x_np)
y_dev = cp.empty_like(x_dev)
add = cp.ElementwiseKernel("float32 x", "float32 y", "y = x + 1.0f", "add1")
s = cp.cuda.Stream(non_blocking=True)
pin_in = cp.cuda.alloc_pinned_memory(4 * n)
pin_out = cp.cuda.alloc_pinned_memory(4 * n)
h_in = np.frombuffer(pin_in, np.float32, n); h_in[:] = x_np
h_out = np.frombuffer(pin_out, np.float32, n)
def kernel_sync():
    with s:
        add(x_dev, y_dev)
    s.synchronize()
rows["cupy_kernel_sync"] = stats(kernel_sync)
def pageable_roundtrip():
    with s:
        d = cp.asarray(x_np)
        add(d, y_dev)
        out = cp.asnumpy(y_dev, stream=s)
    s.synchronize()
    return out
rows["cupy_pageable_h2d_kernel_d2h"] = stats(pageable_roundtrip)
def pinned_roundtrip():
    rt.memcpyAsync(x_dev.data.ptr, h_in.ctypes.data, 4 * n, rt.memcpyHostToDevice, s.ptr)
    with s:
        add(x_dev, y_dev)
    rt.memcpyAsync(h_out.ctypes.data, y_dev.data.ptr, 4 * n, rt.memcpyDeviceToHost, s.ptr)
    s.synchronize()
    return h_out
r = pinned_roundtrip(); assert np.allclose(r, x_np + 1)
rows["cupy_pinned_h2d_kernel_d2h"] = stats(pinned_roundtrip)
# Mapped pinned memory: the kernel reads the state from, and writes the torque to, host RAM.
flags = rt.hostAllocMapped | rt.hostAllocPortable
p_in = rt.hostAlloc(4 * n, flags); p_out = rt.hostAlloc(4 * n, flags)
import ctypes
a_in = np.ctypeslib.as_array((ctypes.c_float * n).from_address(p_in))
a_out = np.ctypeslib.as_array((ctypes.c_float * n).from_address(p_out))
a_in[:] = x_np
d_in = rt.hostGetDevicePointer(p_in, 0); d_out = rt.hostGetDevicePointer(p_out, 0)
def wrap(ptr):
    mem = cp.cuda.UnownedMemory(ptr, 4 * n, None)
    return cp.ndarray((n,), cp.float32, cp.cuda.MemoryPointer(mem, 0))
m_in, m_out = wrap(d_in), wrap(d_out)
def mapped():
    with s:
        add(m_in, m_out)
    s.synchronize()
    return a_out
r = mapped(); assert np.allclose(r, x_np + 1), r
rows["cupy_mapped_kernel_sync"] = stats(mapped)
print(json.dumps(rows))
"""


def cupy_rows(reps: int) -> dict:
    rows = {}
    for mode in ("block", "spin"):
        try:
            out = subprocess.run(
                [sys.executable, "-c", _CUPY, mode, str(reps)],
                capture_output=True,
                text=True,
                timeout=300,
            )
            if out.returncode:
                rows[f"cupy_{mode}_error"] = out.stderr[-400:]
                continue
            for k, v in json.loads(out.stdout.strip().splitlines()[-1]).items():
                rows[f"{k}_{mode}"] = v
        except Exception as e:  # noqa: BLE001
            rows[f"cupy_{mode}_error"] = f"{type(e).__name__}: {e}"[:300]
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--reps", type=int, default=500)
    p.add_argument("--out", default=None)
    p.add_argument("--no-cupy", action="store_true")
    a = p.parse_args(argv)
    rows = jax_rows(a.reps)
    if not a.no_cupy:
        rows.update(cupy_rows(a.reps))
    print(f"{'route':44s} {'median ms':>10s} {'p99 ms':>10s}")
    for k, v in rows.items():
        if isinstance(v, dict):
            print(f"{k:44s} {v['median_ms']:10.4f} {v['p99_ms']:10.4f}")
        else:
            print(f"{k:44s} {v}")
    if a.out:
        with open(a.out, "w") as f:
            json.dump(rows, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
