"""Latency of the quadruped's control tick against MuJoCo's native rollouts, over N.

- ``ours``: the quadruped family's jitted tick (:func:`mppi_jax.robots.quadruped.make_controller`:
  holding torque, N samples of T = 10 Eq 3 steps of 10 ms through MJX's rigid-body terms,
  the pose task's cost, the update, the command and its prediction), host arrays in and out.
- ``mujoco_rollout``: ``mujoco.rollout`` of the same N x T torque sequences on the model at
  the same 10 ms step with its soft contacts, on all cores (a persistent thread pool), plus
  the NumPy sampling and weighting of the trunk's pose error: the least a native CPU MPPI
  of this horizon does per tick.

Both are timed in one process, interleaved call by call; the compile (first call) is timed
apart. Usage: ``python benchmarks/bench_quadruped.py [--samples 32 64 128 256 512]
[--horizons 10] [--linalg lapack|unrolled] [--steps 100]
[--out benchmarks/results/quadruped/bench_cpu.json]``.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _ours(robot, N, T):
    import jax

    from mppi_jax.robots import quadruped as qp

    ctrl = qp.make_controller(robot, qp.pose_task(robot), num_samples=N, horizon=T)
    params = ctrl.make_params(goal=robot.q0[:3] + [0.03, 0.0, 0.0])
    state = [ctrl.init(params, robot.q0, jax.random.key(0))]
    dt = np.dtype(robot.dtype)

    def tick(q, qd):
        out, state[0] = ctrl.step(params, state[0], q.astype(dt), qd.astype(dt))
        return np.asarray(out.tau_star)

    return tick, ctrl.config.horizon, ctrl.config.rollout_dt


class _Native:
    def __init__(self, robot, N, T, step, threads):
        import mujoco
        from mujoco import rollout

        from mppi_jax import static_torques

        spec = mujoco.MjSpec.from_file(str(_path()))
        spec.option.timestep = step
        self.m = spec.compile()
        self.mj = mujoco
        self.rollout = rollout.Rollout(nthread=threads)
        self.datas = [mujoco.MjData(self.m) for _ in range(threads)]
        self.d = mujoco.MjData(self.m)
        self.N, self.T, self.nu = N, T, robot.nu
        self.lim = robot.tau_limits
        self.sigma = 0.05 * self.lim[:, 1] * np.sqrt(0.005 / step)
        self.tau_ff = np.asarray(static_torques(robot, robot.q0)[0], float)
        self.goal = robot.q0[:3] + [0.03, 0.0, 0.0]
        self.mean = np.zeros((T, robot.nu))
        self.rng = np.random.default_rng(0)
        self.spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.s0 = np.zeros(mujoco.mj_stateSize(self.m, self.spec))
        self.out = np.zeros((N, T, self.s0.size))

    def tick(self, q, qd):
        d = self.d
        d.qpos[:], d.qvel[:] = q, qd
        self.mj.mj_getState(self.m, d, self.s0, self.spec)
        lo, hi = self.lim[:, 0] - self.tau_ff, self.lim[:, 1] - self.tau_ff
        eps = self.rng.standard_normal((self.N, self.T, self.nu)) * self.sigma
        u = np.clip(self.mean + eps, lo, hi)
        states, _ = self.rollout.rollout(
            self.m, self.datas, self.s0[None], self.tau_ff + u, state=self.out
        )
        p = states[..., 1:4]
        S = np.sum(np.sum((p - self.goal) ** 2, -1), -1) * 1e4
        w = np.exp(-(S - S.min()) / (0.2 * max(np.median(S) - S.min(), 1e-9)))
        w /= w.sum()
        self.mean = np.clip(np.tensordot(w, u, axes=1), lo, hi)
        return self.tau_ff + self.mean[0]


def _path():
    import mppi_jax as mj

    return mj.model_path("quadruped")


def _stats(ts):
    ts = np.asarray(ts) * 1e3
    return {"median_ms": float(np.median(ts)), "p99_ms": float(np.percentile(ts, 99))}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--samples", type=int, nargs="+", default=[32, 64, 128, 256, 512])
    p.add_argument("--horizons", type=int, nargs="+", default=[10], help="model steps T")
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--linalg", default="lapack", choices=("lapack", "unrolled"))
    p.add_argument("--threads", type=int, default=os.cpu_count())
    p.add_argument("--out", default="benchmarks/results/quadruped/bench_cpu.json")
    a = p.parse_args(argv)

    import jax

    from mppi_jax import runtime
    from mppi_jax.files import dumps, write_atomic
    from mppi_jax.robots import quadruped as qp

    runtime.tune_cpu()
    robot = qp.load_quadruped(linalg=a.linalg)
    q, qd = np.asarray(robot.q0, float), np.zeros(robot.nv)
    rows = []
    for N, T in [(N, T) for T in a.horizons for N in a.samples]:
        ours, T, step = _ours(robot, N, T)
        native = _Native(robot, N, T, step, a.threads)
        t0 = time.perf_counter()
        ours(q, qd)
        compile_s = time.perf_counter() - t0
        native.tick(q, qd)
        times = {"ours": [], "mujoco_rollout": []}
        for _ in range(a.steps):
            for name, f in (("ours", ours), ("mujoco_rollout", native.tick)):
                t0 = time.perf_counter()
                f(q, qd)
                times[name].append(time.perf_counter() - t0)
        for name, ts in times.items():
            row = {"impl": name, "N": N, "T": T, "rollout_dt": step, **_stats(ts)}
            if name == "ours":
                row["compile_s"] = compile_s
            rows.append(row)
            print(row, flush=True)
    machine = {
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "device": str(jax.devices()[0]),
        "jax": jax.__version__,
        "dtype": str(robot.dtype),
        "linalg": a.linalg,
    }
    lines = [f"machine: {machine}", "", "| impl | N | T | median [ms] | p99 [ms] | compile [s] |"]
    lines.append("|---|---|---|---|---|---|")
    for r in rows:
        c = f"{r['compile_s']:.1f}" if "compile_s" in r else ""
        lines.append(
            f"| {r['impl']} | {r['N']} | {r['T']} | {r['median_ms']:.2f} | "
            f"{r['p99_ms']:.2f} | {c} |"
        )
    print("\n".join(lines))
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(out, dumps({"machine": machine, "rows": rows}, indent=1))
    write_atomic(out.with_suffix(".md"), "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
