"""Benchmark: closed-loop MJX episodes per second in a sweep (not a timed test).

Runs ``--episodes`` episodes of the reach task (seeds 0..E-1, one (N, T) group, so one
compiled program) through ``mppi_jax.sweep.run_configs``: chunks of ``--chunk`` episodes,
each chunk sharded over the devices. Reports the compile time separately from the run, the
episodes per second (run only, and including compilation), and writes JSON with ``--out``.

Example (the H100 target: 1,000 episodes of 2 s, N=100, T=5, within 60 s including compile)::

    python benchmarks/bench_sweep.py --episodes 1000 --duration 2 --samples 100 --horizon 5 \\
        --devices auto --chunk 1000 --out out/bench_sweep.json
"""

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

from mppi_jax import sweep


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=32)
    p.add_argument("--duration", type=float, default=1.0, help="simulated seconds per episode")
    p.add_argument("--samples", type=int, default=100, help="MPPI N")
    p.add_argument("--horizon", type=int, default=5, help="MPPI T")
    p.add_argument("--task", default="reach")
    p.add_argument("--model", default="planar_leg")
    p.add_argument(
        "--devices", default="auto", help="'auto' (all local devices) or a number (the first k)"
    )
    p.add_argument(
        "--chunk",
        type=int,
        default=None,
        help="episodes per compiled call [min(episodes, 1024), rounded up to a "
        "multiple of the device count]",
    )
    p.add_argument(
        "--repeats", type=int, default=1, help="warm reruns after the first (compiling) run [1]"
    )
    p.add_argument("--out", type=Path, default=None, help="write the results as JSON here")
    a = p.parse_args(argv)
    if a.episodes < 1 or a.repeats < 0:
        p.error("--episodes must be >= 1 and --repeats >= 0")
    devs = jax.local_devices()
    if a.devices != "auto":
        k = int(a.devices)
        if not 1 <= k <= len(devs):
            p.error(f"--devices {k}: this process sees {len(devs)} device(s)")
        devs = devs[:k]
    chunk = a.chunk if a.chunk is not None else min(a.episodes, 1024)
    configs = sweep.grid(
        model=a.model,
        samples=[a.samples],
        horizon=[a.horizon],
        tasks=[a.task],
        seeds=list(range(a.episodes)),
        duration=a.duration,
    )

    runs = []
    for rep in range(1 + a.repeats):
        t0 = time.perf_counter()
        rows = sweep.run_configs(configs, chunk=chunk, devices=devs)
        total = time.perf_counter() - t0
        compile_s = sum({(r["compile_s"]) for r in rows if r["compile_s"] > 0})
        # Each chunk's wall time appears on each of its rows; count it once per chunk.
        chunk_walls = {}
        for i, r in enumerate(rows):
            chunk_walls.setdefault(i // r["chunk_size"], r["chunk_wall_s"])
        device_s = float(sum(chunk_walls.values()))
        runs.append(
            {
                "run": rep,
                "compile_s": compile_s,
                "device_run_s": device_s,
                "total_s": total,
                "host_s": total - compile_s - device_s,
                "episodes_per_s": a.episodes / device_s,
                "episodes_per_s_incl_all": a.episodes / total,
                "sim_s_per_wall_s": a.episodes * a.duration / device_s,
                "success_rate": float(np.mean([r["success"] for r in rows])),
            }
        )
        print(f"run {rep}: {total:.1f} s total", file=sys.stderr)
    d0 = devs[0]
    result = {
        "episodes": a.episodes,
        "duration_s": a.duration,
        "samples": a.samples,
        "horizon": a.horizon,
        "task": a.task,
        "model": a.model,
        "chunk": chunk,
        "devices": len(devs),
        "device": f"{d0.platform}:{getattr(d0, 'device_kind', '')}",
        "versions": sweep.versions(),
        "runs": runs,
    }
    head = (
        "run",
        "compile s",
        "run s",
        "host s",
        "total s",
        "episodes/s",
        "ep/s incl. all",
        "sim s / s",
        "success",
    )
    print(
        f"sweep benchmark: {a.episodes} episodes x {a.duration:g} s, N={a.samples} "
        f"T={a.horizon}, chunk {chunk}, {len(devs)} x {result['device']}"
    )
    print(" | ".join(head))
    for r in runs:
        print(
            f"{r['run']} | {r['compile_s']:.1f} | {r['device_run_s']:.2f} | {r['host_s']:.2f} "
            f"| {r['total_s']:.1f} | {r['episodes_per_s']:.2f} | "
            f"{r['episodes_per_s_incl_all']:.2f} | {r['sim_s_per_wall_s']:.2f} | "
            f"{r['success_rate']:.0%}"
        )
    if a.out is not None:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
