"""Cost of one batched call of the Eq 3 dynamics and of one controller tick (not a test).

Usage: python benchmarks/bench_dynamics.py [--samples 100] [--calls 300]

Reports compile time separately, then median and p99 latency over --calls calls after
warm-up, for: the batched contact dynamics (N states, one jitted vmap), and one full
controller tick (N samples, T = 5), on each shipped model. Prints the device.
"""

import argparse
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

import mppi_jax as mj
from mppi_jax.robots import planar_leg


def _time(f, args, calls):
    t0 = time.perf_counter()
    jax.block_until_ready(f(*args))
    compile_s = time.perf_counter() - t0
    for _ in range(10):
        jax.block_until_ready(f(*args))
    ts = []
    for _ in range(calls):
        t = time.perf_counter()
        jax.block_until_ready(f(*args))
        ts.append(time.perf_counter() - t)
    ts = np.asarray(ts) * 1e3
    return compile_s, np.median(ts), np.percentile(ts, 99)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=100)
    ap.add_argument("--calls", type=int, default=300)
    a = ap.parse_args()
    print(
        f"device: {jax.devices()[0].device_kind} ({jax.default_backend()}), "
        f"{platform.processor() or platform.machine()}, jax {jax.__version__}"
    )
    print(f"{'what':44s} {'compile s':>9s} {'median ms':>9s} {'p99 ms':>8s}")
    for name in ("planar_leg", "planar_leg_free"):
        r = mj.load_robot(name)
        n = a.samples
        rng = np.random.default_rng(0)
        q = jnp.asarray(r.q0 + rng.normal(0, 0.05, (n, r.nq)), jnp.float32)
        qd = jnp.asarray(rng.normal(0, 0.5, (n, r.nv)), jnp.float32)
        tau = jnp.asarray(rng.normal(0, 5.0, (n, r.nu)), jnp.float32)
        f = jax.jit(jax.vmap(lambda q, qd, tau, r=r: mj.contact_dynamics(r, q, qd, tau)))
        c, med, p99 = _time(f, (q, qd, tau), a.calls)
        label = f"{name}: Eq 3 dynamics, N={n} batch"
        print(f"{label:44s} {c:9.2f} {med:9.3f} {p99:8.3f}")
        ctrl = planar_leg.make_controller(r, planar_leg.goal_task(r), num_samples=n, horizon=5)
        p = ctrl.make_params(goal=(0.03, 0.63))
        st = ctrl.init(p, r.q0, jax.random.key(0))
        x = (jnp.asarray(r.q0, jnp.float32), jnp.zeros(r.nv, jnp.float32))
        c, med, p99 = _time(
            lambda p, st, q, qd, c=ctrl: c.step(p, st, q, qd)[0], (p, st, *x), a.calls
        )
        label = f"{name}: controller tick, N={n}, T=5"
        print(f"{label:44s} {c:9.2f} {med:9.3f} {p99:8.3f}")


if __name__ == "__main__":
    main()
