"""The quadruped's tick at the family's defaults, a few variants interleaved in one process.

Variants (``--variants``, any of): ``N256_u1`` (N = 256, the defaults), ``N256_u2`` and
``N256_u10`` (the horizon's scan unrolled 2 and 10 steps an iteration), ``N256_xpp`` (the
goal 30 cm forward, out of reach: the reference governor's search stops once the reference
has stopped), ``N512_u1``, ``N1024_u1``. Each controller is compiled first (timed apart),
then the variants are called in turn, 320 calls each on the model's own prediction from the
stance (the first 20 dropped); median, p90 and p99 per variant. Meant for a GPU (the
``XLA_FLAGS`` of the environment apply); on this CPU it runs too, slowly.

Usage: ``python benchmarks/gpu_tick_probe.py [--variants N256_u1 N256_xpp] [--out DIR]``
(writes ``DIR/<tag>.json`` atomically, ``--tag`` default ``probe``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mppi_jax.files import dumps, write_atomic  # noqa: E402
from mppi_jax.robots import quadruped as qp  # noqa: E402

VARIANTS = {
    "N256_u1": {"num_samples": 256},
    "N256_u2": {"num_samples": 256, "scan_unroll": 2},
    "N256_u10": {"num_samples": 256, "scan_unroll": 10},
    "N256_xpp": {"num_samples": 256, "goal": (0.3, 0.0, 0.0)},
    "N512_u1": {"num_samples": 512},
    "N1024_u1": {"num_samples": 1024},
}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--calls", type=int, default=300)
    p.add_argument("--out", default="benchmarks/results/quadruped/gpu")
    p.add_argument("--tag", default="probe")
    a = p.parse_args(argv)
    robot = qp.load_quadruped()
    cdt = np.dtype(robot.dtype)
    runs = {}
    for name in a.variants:
        kw = dict(VARIANTS[name])
        goal = kw.pop("goal", None)
        ctrl = qp.make_controller(robot, qp.pose_task(robot), **kw)
        params = ctrl.make_params(goal=None if goal is None else robot.q0[:3] + np.asarray(goal))
        q, qd = robot.q0.astype(cdt), np.zeros(robot.nv, cdt)
        state = ctrl.init(params, q, jax.random.key(0))
        t0 = time.perf_counter()
        jax.block_until_ready(ctrl.step(params, state, q, qd))
        runs[name] = {"ctrl": ctrl, "params": params, "x": (state, q, qd), "t": []}
        runs[name]["compile_s"] = time.perf_counter() - t0
        print(name, f"compiled in {runs[name]['compile_s']:.1f} s", flush=True)
    for _ in range(20 + a.calls):
        for r in runs.values():
            state, q, qd = r["x"]
            t0 = time.perf_counter()
            out, state = r["ctrl"].step(r["params"], state, q, qd)
            jax.block_until_ready((out, state))
            r["t"].append(time.perf_counter() - t0)
            r["x"] = (state, np.asarray(out.q_des), np.asarray(out.qd_des))
    result = {"device": str(jax.devices()[0]), "jax": jax.__version__}
    for name, r in runs.items():
        t = np.asarray(r["t"][20:]) * 1e3
        result[name] = {
            "median_ms": float(np.median(t)),
            "p90_ms": float(np.percentile(t, 90)),
            "p99_ms": float(np.percentile(t, 99)),
            "compile_s": r["compile_s"],
        }
        print(name, result[name], flush=True)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / f"{a.tag}.json", dumps(result, indent=1))


if __name__ == "__main__":
    main()
