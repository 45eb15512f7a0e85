"""Latency of one full MPPI control step: ours against baselines, over a sweep of N and T.

One control step is what a controller does every tick: the measured state goes in (host
NumPy arrays), the static holding torque is computed, N perturbed torque sequences are
sampled, rolled out over T steps, costed, weighted and averaged into the new mean, and the
torque command comes out (a host NumPy array). Implementations, on the same model and the
same work, all timed in the same process and interleaved call by call so that drift of a
shared machine hits them alike:

- ``ours``: :func:`mppi_jax.make_controller`'s jitted step (Eq 3 rollouts, fast path: the
  closed-form planar-tree terms of :mod:`mppi_jax.dynamics.planar`, unrolled small Cholesky
  solves).
- ``ours_scan``: ours with ``rollout="scan"``: a ``lax.scan`` per sample, vmapped. The
  same as ``ours`` on a CPU; on a GPU ``ours`` runs the fused Pallas rollout
  (``rollout="auto"``, :mod:`mppi_jax.fused`) and this is the path before it.
- ``ours_noloop``: ours with no loop in the program (``scan_unroll=T``,
  ``joint_stops="always"``): fewer, larger kernels (measured on an H100: no faster).
- ``ours_mjx``: the same with the rigid-body terms from MJX (its analytic ``Jcdot qd``): the
  fast path of a model that is not a planar tree (``load_robot(..., terms="mjx")``).
- ``straightforward``: the same controller through the straightforward MJX path: ``Jcdot qd``
  by a ``jax.jvp`` through MJX's kinematics and the solves by ``jax.scipy.linalg`` (LAPACK
  calls on a CPU), the rigid-body terms from MJX (``terms="mjx", linalg="lapack",
  jcdot="jvp"``). Same physics to rounding (``tests/test_dynamics.py``).
- ``mujoco_rollout``: the same MPPI (same sampling about the holding torque, same tracking,
  ZMP and unilateral cost terms, same relative temperature and update) in NumPy, with the
  rollouts done by MuJoCo's native multi-threaded ``mujoco.rollout`` (all cores, persistent
  thread pool) on the model at the control step ``dt`` with its soft contacts: what a CPU
  user would pick instead.

Usage (not part of the test suite)::

    python benchmarks/bench_mppi.py                       # the full sweep
    python benchmarks/bench_mppi.py --samples 100 --horizons 5 --steps 1000   # the seed config

Output: a table on stdout, a JSON file (``--out``) and a plot of latency against N for each
T (``--plot``, needs matplotlib). Each (implementation, N, T) gets ``--steps`` timed calls
after ``--warmup`` untimed ones, unless its first timed calls show that they would overrun
``--budget`` seconds: then it runs as many as fit (at least ``--min-steps``) and the row says
how many; a configuration whose single call is over ``--max-call`` seconds is skipped.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

IMPLS = ("ours", "ours_scan", "ours_noloop", "ours_mjx", "straightforward", "mujoco_rollout")

#: The dynamics backend options (``mppi_jax.load_robot``'s) each JAX implementation's robot
#: is loaded with.
_OPTIONS = {
    "ours": {},
    "ours_scan": {},
    "ours_noloop": {},
    "ours_mjx": {"terms": "mjx"},
    "straightforward": {"terms": "mjx", "linalg": "lapack", "jcdot": "jvp"},
}


def _args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--model", default="planar_leg")
    p.add_argument("--samples", type=int, nargs="+", default=[100, 1000, 4096, 16384, 65536])
    p.add_argument("--horizons", type=int, nargs="+", default=[5, 25, 50])
    p.add_argument("--impls", nargs="+", default=list(IMPLS), choices=IMPLS)
    p.add_argument("--steps", type=int, default=200, help="timed calls per row [200]")
    p.add_argument("--warmup", type=int, default=10, help="untimed calls after compiling [10]")
    p.add_argument("--min-steps", type=int, default=20)
    p.add_argument("--budget", type=float, default=20.0, help="timed seconds per row [20]")
    p.add_argument("--max-call", type=float, default=2.0, help="skip rows slower than this [s]")
    p.add_argument(
        "--baseline-max-samples",
        type=int,
        default=None,
        help="run the baselines only up to this N (default: all)",
    )
    p.add_argument(
        "--baseline-horizons",
        type=int,
        nargs="+",
        default=None,
        help="run the baselines only at these T (default: all)",
    )
    p.add_argument(
        "--unroll",
        type=int,
        default=1,
        help="ours: rollout steps per scan iteration (ControllerConfig.scan_unroll) [1]",
    )
    p.add_argument(
        "--sample-devices",
        type=int,
        default=1,
        help="ours: split the samples over this many devices (0: all) [1]",
    )
    p.add_argument(
        "--cpu-devices",
        type=int,
        default=None,
        help="expose this many CPU host devices (sets XLA_FLAGS before JAX starts)",
    )
    p.add_argument(
        "--no-cpu-tuning",
        action="store_true",
        help="keep XLA's default CPU threading (mppi_jax.runtime.tune_cpu is applied otherwise)",
    )
    p.add_argument("--threads", type=int, default=os.cpu_count(), help="mujoco.rollout threads")
    p.add_argument("--out", default="out/bench_mppi.json")
    p.add_argument("--plot", default="out/bench_mppi.png")
    return p.parse_args(argv)


# --------------------------------------------------------------------------- implementations


def _jax_impl(model: str, N: int, T: int, impl: str, unroll: int = 1, devices=1):
    """A tick function of our controller, on a robot with the dynamics options of ``impl``."""
    import jax

    import mppi_jax as mj
    from mppi_jax.robots import planar_leg

    # A fresh instance: its own compiled programs.
    robot = mj.load_robot(model, **_OPTIONS[impl])
    task = planar_leg.goal_task(robot)
    if impl == "ours_noloop":
        # No loop left in the program: the horizon unrolled and the held-joint path taken
        # always (no lax.cond).
        cfg = dict(num_samples=N, horizon=T, scan_unroll=T, joint_stops="always", rollout="scan")
    elif impl == "ours_scan":
        cfg = dict(num_samples=N, horizon=T, scan_unroll=unroll, rollout="scan")
    else:
        cfg = dict(num_samples=N, horizon=T, scan_unroll=unroll)
    ctrl = planar_leg.make_controller(robot, task, **cfg)
    x, z = planar_leg.stance(robot)
    params = ctrl.make_params(goal=(x + 0.03, z - 0.03))
    state = [ctrl.init(params, robot.q0, jax.random.PRNGKey(0))]

    def tick(q, qd):
        out, state[0] = ctrl.step(params, state[0], q, qd)
        return np.asarray(out.tau_star)

    # The options are static fields of the robot, so the first call (which compiles) needs
    # nothing set around it.
    return robot, tick, tick


class NativeMPPI:
    """The same MPPI in NumPy, rollouts by ``mujoco.rollout`` (soft contacts, model at ``dt``)."""

    def __init__(self, robot, xml, N: int, T: int, dt: float, threads: int, seed: int = 0):
        import mujoco
        from mujoco import rollout

        from mppi_jax.robots.planar_leg import defaults, planar_base

        spec = mujoco.MjSpec.from_file(str(xml))
        spec.option.timestep = dt
        # The net contact force of the sole on the floor and its point of application (the
        # centre of pressure = ZMP of a flat foot): found, force (3), pos (3), net force.
        s = spec.add_sensor(name="sole_contact", type=mujoco.mjtSensor.mjSENS_CONTACT)
        s.objtype = mujoco.mjtObj.mjOBJ_BODY
        s.objname = robot.mj_model.body(
            int(robot.mj_model.site_bodyid[robot.contact_sites[0]])
        ).name
        s.intprm[0], s.intprm[1], s.intprm[2] = 1 | 2 | 16, 3, 1
        self.m = spec.compile()
        self.rollout = rollout.Rollout(nthread=threads)
        self.datas = [mujoco.MjData(self.m) for _ in range(threads)]
        self.d = mujoco.MjData(self.m)
        self.mujoco = mujoco
        self.N, self.T, self.nu = N, T, robot.nu
        self.base = planar_base(robot)
        self.B = np.asarray(robot.B)
        self.lim = np.asarray(robot.tau_limits)
        self.sigma = 0.05 * np.max(np.abs(self.lim), axis=1)
        self.temperature = 0.5
        self.w = {**defaults.WEIGHTS, **defaults.SETTINGS}
        self.site = int(robot.contact_sites[0])
        self.rows = np.asarray(robot.contact_rows[0])
        self.heel_toe = robot.sole  # (heel, toe) along the foot's x axis from the site
        self.mean = np.zeros((T, robot.nu))
        self.rng = np.random.default_rng(seed)
        self.state_spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.nstate = mujoco.mj_stateSize(self.m, self.state_spec)
        self.s0 = np.zeros(self.nstate)
        self.jac = np.zeros((6, self.m.nv))
        self.goal = None
        self.out_state = np.zeros((N, T, self.nstate))
        self.out_sens = np.zeros((N, T, self.m.nsensordata))

    def _holding_torque(self, q):
        mj, m, d = self.mujoco, self.m, self.d
        d.qpos[:] = q
        d.qvel[:] = 0.0
        mj.mj_fwdPosition(m, d)
        mj.mj_fwdVelocity(m, d)
        mj.mj_jacSite(m, d, self.jac[:3], self.jac[3:], self.site)
        A = np.concatenate([self.B, self.jac[self.rows].T], axis=1)
        x = A.T @ np.linalg.solve(A @ A.T, d.qfrc_bias)
        return x[: self.nu], d.site_xpos[self.site].copy()

    def tick(self, q, qd):
        N, T, b, w = self.N, self.T, self.base, self.w
        tau_ff, foot = self._holding_torque(q)
        lo, hi = self.lim[:, 0] - tau_ff, self.lim[:, 1] - tau_ff
        mean = np.clip(self.mean, lo, hi)
        eps = self.rng.standard_normal((N, T, self.nu)) * self.sigma
        u = np.clip(mean + eps, lo, hi)
        eps = u - mean
        d = self.d
        d.qpos[:], d.qvel[:] = q, qd
        self.mujoco.mj_getState(self.m, d, self.s0, self.state_spec)
        states, sens = self.rollout.rollout(
            self.m,
            self.datas,
            self.s0[None],
            tau_ff + u,
            state=self.out_state,
            sensordata=self.out_sens,
        )
        nq = self.m.nq
        qpos = states[..., 1 : 1 + nq]
        qvel = states[..., 1 + nq : 1 + nq + self.m.nv]
        p = np.stack([qpos[..., b.x] + b.origin[0], qpos[..., b.z] + b.origin[1]], -1)
        v = np.stack([qvel[..., b.x], qvel[..., b.z]], -1)
        v_star = np.clip(-w["approach_gain"] * (p - self.goal), -w["max_speed"], w["max_speed"])
        track = w["goal"] * np.sum((p - self.goal) ** 2, -1) + w["velocity"] * np.sum(
            (v - v_star) ** 2, -1
        )
        if b.pitch >= 0:
            track = track + w["pitch"] * qpos[..., b.pitch] ** 2
        track[:, -1] *= 1.0 + w["terminal"]
        found, fz, cop_x = sens[..., 0], np.abs(sens[..., 1]), sens[..., 4]
        rel = cop_x - foot[0]
        dist = np.maximum(self.heel_toe[0] - rel, rel - self.heel_toe[1])
        zmp = np.maximum(dist + w["zmp_margin"], 0.0) / 0.01
        uni = np.maximum(w["fz_min"] - np.where(found > 0, fz, 0.0), 0.0) ** 2
        S = np.sum(track + w["zmp"] * zmp + w["unilateral"] * uni, axis=1)
        s_min = np.min(S)
        lam = self.temperature * max(np.median(S) - s_min, 1e-9)
        wts = np.exp(-(S - s_min) / lam)
        wts /= wts.sum()
        mean = np.clip(mean + np.tensordot(wts, eps, axes=1), lo, hi)
        tau = np.clip(tau_ff + mean[0], self.lim[:, 0], self.lim[:, 1])
        self.mean = np.concatenate([mean[1:], mean[-1:]])
        return tau


def _native_impl(model: str, N: int, T: int, threads: int):
    import mppi_jax as mj

    robot = mj.load_robot(model)
    nat = NativeMPPI(robot, mj.model_path(model), N, T, 0.005, threads)
    b = nat.base
    nat.goal = np.array([robot.q0[b.x] + b.origin[0] + 0.03, robot.q0[b.z] + b.origin[1] - 0.03])
    return robot, nat.tick, nat.tick


# --------------------------------------------------------------------------- timing


def _machine():
    import jax
    import mujoco

    try:
        from importlib.metadata import version

        mjx_v = version("mujoco-mjx")
    except Exception:  # pragma: no cover
        mjx_v = "?"
    dev = jax.devices()[0]
    info = {
        "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "mujoco": mujoco.__version__,
        "mujoco_mjx": mjx_v,
        "backend": jax.default_backend(),
        "device": getattr(dev, "device_kind", str(dev)),
        "device_count": jax.device_count(),
        "dtype": "float32",
        "sample_devices": None,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "command": " ".join(["python benchmarks/bench_mppi.py"] + sys.argv[1:]),
    }
    return info


def _stats(ts):
    ts = np.asarray(ts) * 1e3
    return {
        "median_ms": float(np.median(ts)),
        "p99_ms": float(np.percentile(ts, 99)),
        "mean_ms": float(np.mean(ts)),
        "min_ms": float(np.min(ts)),
        "calls": int(ts.size),
    }


def run_config(args, N: int, T: int, impls) -> list[dict]:
    """Times the implementations for one (N, T), their calls interleaved."""
    built, rows = {}, []
    q0 = None
    for name in impls:
        t0 = time.perf_counter()
        if name == "mujoco_rollout":
            robot, first, tick = _native_impl(args.model, N, T, args.threads)
        else:
            unroll = 1 if name == "straightforward" else args.unroll
            devices = 1 if name == "straightforward" else args.sample_devices
            robot, first, tick = _jax_impl(args.model, N, T, name, unroll, devices)
        q0 = np.asarray(robot.q0, dtype=np.float64)
        qd0 = np.zeros(robot.nv)
        tau = first(q0, qd0)
        compile_s = time.perf_counter() - t0
        t1 = time.perf_counter()
        tick(q0, qd0)
        one = time.perf_counter() - t1
        if one > args.max_call:
            rows.append(dict(impl=name, N=N, T=T, skipped=f"one call {one:.1f} s > --max-call"))
            continue
        assert np.all(np.isfinite(tau)), (name, tau)
        built[name] = dict(tick=tick, compile_s=compile_s, one=one, ts=[])
    if not built:
        return rows
    for _ in range(args.warmup):
        for b in built.values():
            b["tick"](q0, qd0)
    per_round = sum(b["one"] for b in built.values())
    n = int(min(args.steps, max(args.min_steps, args.budget / max(per_round, 1e-9))))
    for _ in range(n):
        for b in built.values():
            t = time.perf_counter()
            b["tick"](q0, qd0)
            b["ts"].append(time.perf_counter() - t)
    for name, b in built.items():
        s = _stats(b["ts"])
        rows.append(
            dict(
                impl=name,
                N=N,
                T=T,
                compile_s=b["compile_s"],
                **s,
                sample_steps_per_s=N * T / (s["median_ms"] * 1e-3),
            )
        )
    return rows


def _table(rows) -> str:
    ours = {(r["N"], r["T"]): r for r in rows if r["impl"] == "ours" and "median_ms" in r}
    lines = [
        "| impl | N | T | compile s | median ms | p99 ms | calls | sample-steps/s | x ours |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        if "skipped" in r:
            lines.append(
                f"| {r['impl']} | {r['N']} | {r['T']} | | skipped: {r['skipped']} | | | | |"
            )
            continue
        o = ours.get((r["N"], r["T"]))
        ratio = f"{r['median_ms'] / o['median_ms']:.2f}" if o else ""
        lines.append(
            f"| {r['impl']} | {r['N']} | {r['T']} | {r['compile_s']:.1f} | {r['median_ms']:.3f} "
            f"| {r['p99_ms']:.3f} | {r['calls']} | {r['sample_steps_per_s']:.3g} | {ratio} |"
        )
    return "\n".join(lines)


def _plot(rows, path, machine):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed: no plot (pip install 'mppi_jax[plot]')")
        return
    Ts = sorted({r["T"] for r in rows})
    fig, axes = plt.subplots(1, len(Ts), figsize=(4.5 * len(Ts), 3.8), squeeze=False)
    for ax, T in zip(axes[0], Ts):
        for impl in IMPLS:
            pts = sorted(
                (r["N"], r["median_ms"], r["p99_ms"])
                for r in rows
                if r["impl"] == impl and r["T"] == T and "median_ms" in r
            )
            if pts:
                n, med, p99 = map(np.asarray, zip(*pts))
                ax.loglog(n, med, "o-", label=f"{impl} median")
                ax.loglog(n, p99, ".:", color=ax.lines[-1].get_color(), alpha=0.6)
        ax.axhline(5.0, color="k", lw=0.8, ls="--")
        ax.set_title(f"T = {T}")
        ax.set_xlabel("samples N")
        ax.set_ylabel("control step latency [ms] (dotted: p99)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle(f"{machine['device']} ({machine['backend']}), jax {machine['jax']}", fontsize=9)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"plot: {path}")


def main(argv=None):
    args = _args(argv)
    if not args.no_cpu_tuning:
        from mppi_jax import runtime

        runtime.tune_cpu()  # as the CLI does; before JAX starts its backend
    if args.cpu_devices:
        flag = f"--xla_force_host_platform_device_count={args.cpu_devices}"
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + flag).strip()
    if args.sample_devices == 0:
        args.sample_devices = None
    machine = _machine()
    machine["sample_devices"] = args.sample_devices or machine["device_count"]
    print(json.dumps(machine))
    rows = []
    for T in args.horizons:
        for N in args.samples:
            impls = [
                i
                for i in args.impls
                if i == "ours"
                or (
                    (args.baseline_max_samples is None or N <= args.baseline_max_samples)
                    and (args.baseline_horizons is None or T in args.baseline_horizons)
                )
            ]
            got = run_config(args, N, T, impls)
            for r in got:
                print(json.dumps(r), flush=True)
            rows += got
    print(_table(rows))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"machine": machine, "rows": rows}, indent=1))
    print(f"json: {args.out}")
    if args.plot:
        _plot(rows, args.plot, machine)


if __name__ == "__main__":
    main()
