"""Where one MPPI control step spends its time (a profiling aid, not part of the test suite).

For each variant (``--variants``: ``joint_stops:scan_unroll[:rollout[:layout]]``, e.g.
``branch:1 always:5 branch:1:scan branch:1:fused always:1:fused:leaves``; ``rollout`` as
``ControllerConfig.rollout``, ``layout`` the fused kernels' ``packed`` or ``leaves``) it
builds the controller, compiles it, and reports

- the tick as the benchmark times it (state in from host NumPy, torque out to host NumPy),
- the tick with the state already on the device and only a ``block_until_ready`` at the end
  (what is left without the host transfers), and the two halves (NumPy in and a block;
  device arrays in and the torque read back to NumPy),
- the same transfers around a program that does nothing (the floor of a tick),
- from a ``jax.profiler`` trace of ``--trace-ticks`` ticks: device kernels per tick, device
  busy time per tick, memory copies per tick, and the kernels that take the most time.

``--model quadruped`` profiles the quadruped family's controller (the pose task; its
defaults but for the variant's fields and ``--samples`` / ``--horizon``; use
``off:1`` for its own joint-stop setting).

Usage::

    python benchmarks/profile_step.py --samples 100 --horizon 5 --variants branch:1 always:1
    python benchmarks/profile_step.py --model quadruped --samples 256 --horizon 10 --variants off:1
"""

from __future__ import annotations

import argparse
import collections
import glob
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _median_ms(fn, n):
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(ts)


def _trace(fn, ticks, top_n=12):
    import jax

    d = tempfile.mkdtemp()
    with jax.profiler.trace(d):
        for _ in range(ticks):
            fn()
    path = glob.glob(f"{d}/**/*.xplane.pb", recursive=True)[0]
    data = jax.profiler.ProfileData.from_file(path)
    per_name = collections.Counter()
    count = collections.Counter()
    kernels = busy = copies = 0
    lines = collections.Counter()
    for plane in data.planes:
        if not plane.name.startswith("/device:"):
            continue
        for line in plane.lines:
            lines[f"{plane.name} | {line.name}"] += sum(1 for _ in line.events)
            if "stream" not in line.name.lower():
                continue
            for ev in line.events:
                name = ev.name
                if "memcpy" in name.lower() or "memset" in name.lower():
                    copies += 1
                    continue
                kernels += 1
                busy += ev.duration_ns
                per_name[name] += ev.duration_ns
                count[name] += 1
    top = [
        {"name": n[:90], "total_us_per_tick": t / 1e3 / ticks, "calls_per_tick": count[n] / ticks}
        for n, t in per_name.most_common(top_n)
    ]
    return {
        "kernels_per_tick": kernels / ticks,
        "device_busy_ms_per_tick": busy / 1e6 / ticks,
        "copies_per_tick": copies / ticks,
        "top_kernels": top,
        "trace_lines": {k: n / ticks for k, n in lines.items()},
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", default="planar_leg")
    p.add_argument("--samples", type=int, default=100)
    p.add_argument("--horizon", type=int, default=5)
    p.add_argument("--variants", nargs="+", default=["branch:1", "always:1"])
    p.add_argument("--ticks", type=int, default=300)
    p.add_argument("--trace-ticks", type=int, default=20)
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--top", type=int, default=12, help="kernels listed, by total time")
    p.add_argument(
        "--hlo-dir", type=Path, default=None, help="write each variant's optimised HLO here"
    )
    a = p.parse_args(argv)

    from mppi_jax import runtime

    runtime.tune_cpu()
    results = []
    for v in a.variants:
        row = _profile(a, v)
        results.append(row)
        print(json.dumps(row, indent=1), flush=True)
    if a.out:
        a.out.write_text(json.dumps(results, indent=1))
    return 0


def _profile(a, v: str) -> dict:
    """Builds, compiles and profiles one variant ``joint_stops:scan_unroll[:rollout[:layout]]``.

    ``layout`` (fused only): ``packed`` (the fused kernels' shared inputs packed into two
    vectors) or ``leaves`` (one kernel argument per leaf); absent: the library's default
    (``mppi_jax.fused.kernel.PACK``).
    """
    import jax

    import mppi_jax as mj
    from mppi_jax.robots import planar_leg

    joint_stops, unroll, *rest = v.split(":")
    from mppi_jax.fused import kernel as fused_kernel

    default = _profile.__dict__.setdefault("default_pack", fused_kernel.PACK)
    if rest[1:] and rest[1] not in ("packed", "leaves"):
        raise SystemExit(f"variant {v!r}: the layout must be 'packed' or 'leaves'.")
    fused_kernel.PACK = rest[1] == "packed" if rest[1:] else default
    options = {
        "num_samples": a.samples,
        "horizon": a.horizon,
        "joint_stops": joint_stops,
        "scan_unroll": int(unroll),
        "rollout": rest[0] if rest else "auto",
    }
    if a.model == "quadruped":  # its family: the pose task, the trunk 3 cm forward
        from mppi_jax.robots import quadruped

        robot = quadruped.load_quadruped()
        ctrl = quadruped.make_controller(robot, quadruped.pose_task(robot), **options)
        params = ctrl.make_params(goal=robot.q0[:3] + np.array([0.03, 0.0, 0.0]))
    else:
        robot = mj.load_robot(a.model)
        ctrl = planar_leg.make_controller(robot, planar_leg.goal_task(robot), **options)
        x, z = planar_leg.stance(robot)
        params = ctrl.make_params(goal=(x + 0.03, z - 0.03))
    state = [ctrl.init(params, robot.q0, jax.random.PRNGKey(0))]
    q_np = np.asarray(robot.q0, np.float32)
    qd_np = np.zeros(robot.nv, np.float32)
    q_dev, qd_dev = jax.device_put(q_np), jax.device_put(qd_np)

    def host_tick():
        out, state[0] = ctrl.step(params, state[0], q_np, qd_np)
        return np.asarray(out.tau_star)

    def device_tick():
        out, state[0] = ctrl.step(params, state[0], q_dev, qd_dev)
        out.tau_star.block_until_ready()

    def in_host_out_block():
        out, state[0] = ctrl.step(params, state[0], q_np, qd_np)
        out.tau_star.block_until_ready()

    def in_device_out_host():
        out, state[0] = ctrl.step(params, state[0], q_dev, qd_dev)
        return np.asarray(out.tau_star)

    @jax.jit
    def trivial(q, qd):
        return q[: qd.shape[0]] + qd  # (nq may exceed nv: a quaternion)

    def floor():
        # The same transfers around a program that does nothing: the floor of a tick.
        return np.asarray(trivial(q_np, qd_np))

    t0 = time.perf_counter()
    host_tick()
    compile_s = time.perf_counter() - t0
    for _ in range(20):
        host_tick()
    row = {
        "variant": v,
        "model": a.model,
        "N": a.samples,
        "T": a.horizon,
        "device": jax.devices()[0].device_kind,
        "compile_s": compile_s,
        "host_tick_ms": _median_ms(host_tick, a.ticks),
        "device_tick_ms": _median_ms(device_tick, a.ticks),
        "in_host_out_block_ms": _median_ms(in_host_out_block, a.ticks),
        "in_device_out_host_ms": _median_ms(in_device_out_host, a.ticks),
        "host_tick_again_ms": _median_ms(host_tick, a.ticks),
        "transfer_floor_ms": (floor(), _median_ms(floor, a.ticks))[1],
    }
    if a.hlo_dir:
        a.hlo_dir.mkdir(parents=True, exist_ok=True)
        text = ctrl.step.lower(params, state[0], q_dev, qd_dev).compile().as_text()
        name = f"{a.model}_{a.samples}x{a.horizon}_{v.replace(':', '-')}.hlo.txt"
        (a.hlo_dir / name).write_text(text)
    row.update(_trace(device_tick, a.trace_ticks, a.top))
    return row


if __name__ == "__main__":
    sys.exit(main())
