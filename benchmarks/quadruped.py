"""The quadruped on MuJoCo's C plant (or MJX's): trunk pose goals on four feet, a foot lifted.

Cases (the family's defaults, ``--seeds`` each):

- ``stand``: the stance goal;
- ``x+``, ``x-``, ``y+``, ``y-``, ``z+``, ``z-``: the trunk 3 cm along each axis;
- ``roll+`` ... ``yaw-``: the trunk turned 0.15 rad about each axis;
- ``z++``, ``x++``, ``x--``, ``y++``, ``y--``, ``roll++``, ``pitch++``, ``yaw++``: goals
  out of reach (15 cm up, 30 cm forward, back or sideways, 0.8 rad about each axis): the
  reference governor stops the reference where the feet can still hold the trunk, and
  the case succeeds when the trunk comes within tolerance of that final reference and
  holds it, with the same contact conditions;
- ``lift <leg>`` (``--lift``): the trunk shifts over the other three feet, the foot is
  unloaded, lifted 3 cm for ``--hold`` s and put back
  (:func:`mppi_jax.robots.quadruped.lift_schedule`).

A pose case succeeds when the trunk is within 1 cm and 0.02 rad of its goal from 3 s on at
the latest and stays there, no foot slides over 2 mm, every foot carries > 0 N, nothing but
the feet touches the floor and every tick is clean (:func:`pose_metrics`). A lift succeeds
when, over the hold, the lifted foot stays 3 cm +- 1 cm up, the feet down carry > 0 N
and slide < 2 mm, nothing else touches, and the foot is back down at the end.

With ``--plant mjx`` the pose cases run on the MJX plant instead, ``--batch`` episodes
(cases x seeds) at once in one program (:func:`mppi_jax.robots.quadruped.run_quadruped_mjx_batch`);
the lifts always run on the C plant (their schedule switches the contact set on the host).

``--tick``: instead, the controller's tick with the feet's load split by the task
(``--share-load``) and without (the default), interleaved call by call in one process on the
model's own prediction from the stance, the compile apart; writes ``tick.json`` beside
``--out``.

Usage: ``python benchmarks/quadruped.py [--seeds 0 1 2 3 4] [--cases ...] [--lift RR]
[--plant c|mjx] [--batch 65] [--share-load] [--tick]``.
Writes a table (stdout and ``--out`` .md) and the JSON beside it (atomically).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mppi_jax.files import dumps, write_atomic  # noqa: E402
from mppi_jax.robots import quadruped as qp  # noqa: E402
from mppi_jax.sim.mjx_plant import stack_params  # noqa: E402

#: The family's catalogue and its far goals.
POSES = {**qp.POSES, **qp.FAR_POSES}
#: The far cases: judged against the governor's final reference (the goal where in reach).
UNREACHABLE = tuple(qp.FAR_POSES)


def _metrics(log, name):
    track = "reference" if name in UNREACHABLE else "goal"
    return qp.pose_metrics(log, settle=3.0, track=track)


def _say_compile(seconds):
    print(
        "compiling the batch ..." if seconds is None else f"compiled in {seconds:.1f} s", flush=True
    )


def lift_metrics(log, foot: int, phases, height: float = 0.03) -> dict:
    """What the lift did: the lifted foot's height over the hold, the feet down, the end."""
    t = log.t
    start = {p.name: p.start for p in phases}
    hold = (t >= start["lift"] + 0.5) & (t < start["lower"])
    z0 = log.foot[0, foot, 2]
    up = log.foot[hold, foot, 2] - z0
    others = [i for i in range(log.fz.shape[1]) if i != foot]
    fz_down = np.min(log.fz[:, others])
    back = "down" in start and log.fz[-1, foot] > qp.episode.DOWN_FZ
    out = {
        "lift_min": float(up.min()) if up.size else None,
        "lift_max": float(up.max()) if up.size else None,
        "min_fz_others": float(fz_down),
        "max_slip": float(log.slip.max()),
        "other_contacts": int(log.other_contacts.max()),
        "back_down_at": start.get("down"),
        "clean": bool(log.ok.all()),
    }
    out["success"] = bool(
        up.size
        and abs(out["lift_min"] - height) < 0.01
        and abs(out["lift_max"] - height) < 0.01
        and fz_down > 0
        and out["max_slip"] < 0.002
        and out["other_contacts"] == 0
        and back
        and out["clean"]
    )
    return out


def _tick(robot, samples, out: Path, calls: int = 300, warm: int = 20) -> None:
    cdt = np.dtype(robot.dtype)
    runs = {}
    for share in (True, False):
        ctrl = qp.make_controller(robot, qp.pose_task(robot, share_load=share), num_samples=samples)
        params = ctrl.make_params()
        q, qd = robot.q0.astype(cdt), np.zeros(robot.nv, cdt)
        state = ctrl.init(params, q, jax.random.key(0))
        t0 = time.perf_counter()
        jax.block_until_ready(ctrl.step(params, state, q, qd))
        runs[share] = {"ctrl": ctrl, "params": params, "x": (state, q, qd), "times": []}
        runs[share]["compile_s"] = time.perf_counter() - t0
    for _ in range(warm + calls):
        for r in runs.values():
            state, q, qd = r["x"]
            t0 = time.perf_counter()
            o, state = r["ctrl"].step(r["params"], state, q, qd)
            jax.block_until_ready((o, state))
            r["times"].append(time.perf_counter() - t0)
            r["x"] = (state, np.asarray(o.q_des), np.asarray(o.qd_des))
    result = {"machine": f"{platform.processor() or platform.machine()}, {jax.devices()[0]}"}
    for share, r in runs.items():
        t = np.asarray(r["times"][warm:]) * 1e3
        result["shared" if share else "as_sampled"] = {
            "num_samples": r["ctrl"].config.num_samples,
            "median_ms": float(np.median(t)),
            "p99_ms": float(np.percentile(t, 99)),
            "compile_s": r["compile_s"],
            "calls": calls,
        }
        print(f"share_load={share}: {result['shared' if share else 'as_sampled']}", flush=True)
    path = out.parent / "tick.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, dumps(result))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument(
        "--cases",
        nargs="*",
        default=[c for c in POSES if c not in UNREACHABLE],
        choices=list(POSES),
    )
    p.add_argument("--lift", nargs="*", default=[], choices=list(qp.LEGS))
    p.add_argument("--hold", type=float, default=5.0, help="lift: time on three feet [s]")
    p.add_argument("--duration", type=float, default=4.0, help="pose cases [s]")
    p.add_argument("--samples", type=int, default=None)
    p.add_argument("--plant", default="c", choices=("c", "mjx"), help="the pose cases' plant")
    p.add_argument("--batch", type=int, default=65, help="mjx: episodes per program")
    p.add_argument(
        "--share-load",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="the pose task's least-squares split of the feet's loads (off: the torques as "
        "sampled, the family's default)",
    )
    p.add_argument("--out", default="benchmarks/results/quadruped/pose.md")
    p.add_argument("--tick", action="store_true", help="instead: the tick, split against not")
    a = p.parse_args(argv)
    if a.tick:
        _tick(qp.load_quadruped(), a.samples or 128, Path(a.out))
        return

    robot = qp.load_quadruped()
    task = qp.pose_task(robot, share_load=a.share_load)
    ctrl = qp.make_controller(robot, task, num_samples=a.samples)
    rows = []
    runs = []
    for name in a.cases:
        dx, dy, dz, r, pi, y = POSES[name]
        params = ctrl.make_params(goal=robot.q0[:3] + [dx, dy, dz], rpy=(r, pi, y))
        runs += [(name, seed, params) for seed in a.seeds]
    if a.plant == "c":
        for name, seed, params in runs:
            t0 = time.perf_counter()
            log = qp.run_quadruped(ctrl, params, duration=a.duration, key=jax.random.key(seed))
            m = _metrics(log, name)
            rows.append({"case": name, "seed": seed, "wall_s": time.perf_counter() - t0, **m})
            print(json.dumps({k: rows[-1][k] for k in ("case", "seed", "success")}), flush=True)
    for i in range(0, len(runs) if a.plant == "mjx" else 0, a.batch):
        chunk = runs[i : i + a.batch]
        batch = stack_params([p for _, _, p in chunk])
        keys = jax.numpy.stack([jax.random.key(seed) for _, seed, _ in chunk])
        t0 = time.perf_counter()
        logs = qp.run_quadruped_mjx_batch(
            ctrl, batch, keys, duration=a.duration, on_compile=_say_compile
        )
        wall = (time.perf_counter() - t0) / len(chunk)
        for (name, seed, _), log in zip(chunk, logs):
            m = _metrics(log, name)
            rows.append({"case": name, "seed": seed, "wall_s": wall, **m})
            print(json.dumps({k: rows[-1][k] for k in ("case", "seed", "success")}), flush=True)
    for leg in a.lift:
        foot = qp.LEGS.index(leg)
        for seed in a.seeds:
            params = ctrl.make_params()
            schedule, phases = qp.lift_schedule(robot, params, foot, t_hold=a.hold)
            dur = 1.5 + a.hold + 1.5
            t0 = time.perf_counter()
            log = qp.run_quadruped(
                ctrl, params, duration=dur, key=jax.random.key(seed), schedule=schedule
            )
            m = lift_metrics(log, foot, phases)
            m["tick_median_ms"] = float(np.median(log.compute_time) * 1e3)
            rows.append(
                {"case": f"lift {leg}", "seed": seed, "wall_s": time.perf_counter() - t0, **m}
            )
            print(json.dumps({k: rows[-1][k] for k in ("case", "seed", "success")}), flush=True)

    machine = f"{platform.processor() or platform.machine()}, {jax.devices()[0].platform}"
    lines = [
        f"# Quadruped on the {'MJX' if a.plant == 'mjx' else 'MuJoCo C'} plant ({machine}; "
        f"N = {ctrl.config.num_samples}, "
        f"T = {ctrl.config.horizon} x {ctrl.config.rollout_dt * 1e3:.0f} ms; "
        f"load split {'on' if a.share_load else 'off'})",
        "",
        "| case | passed | final pos err [mm] (max) | final angle err [mrad] (max) | "
        "within since [s] (max) | max slip [mm] | min fz down [N] | tick median [ms] | "
        "reference short of goal [mm, mrad] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name in [*a.cases, *[f"lift {leg}" for leg in a.lift]]:
        rs = [r for r in rows if r["case"] == name]
        ok = sum(r["success"] for r in rs)
        if name.startswith("lift"):
            lines.append(
                f"| {name} | {ok}/{len(rs)} | lifted "
                f"{min(r['lift_min'] or 0 for r in rs) * 1e3:.1f}.."
                f"{max(r['lift_max'] or 0 for r in rs) * 1e3:.1f} mm | | back down at "
                f"{[r['back_down_at'] for r in rs]} | {max(r['max_slip'] for r in rs) * 1e3:.2f} | "
                f"{min(r['min_fz_others'] for r in rs):.1f} | "
                f"{np.median([r['tick_median_ms'] for r in rs]):.1f} | |"
            )
            continue
        since = [r["within_since"] for r in rs]
        lines.append(
            f"| {name} | {ok}/{len(rs)} | {max(r['final_position_error'] for r in rs) * 1e3:.1f} | "
            f"{max(r['final_angle_error'] for r in rs) * 1e3:.1f} | "
            f"{'never' if None in since else f'{max(since):.2f}'} | "
            f"{max(r['max_slip'] for r in rs) * 1e3:.2f} | "
            f"{min(r['min_fz_down'] for r in rs):.1f} | "
            f"{np.median([r['tick_median_ms'] for r in rs]):.1f} | "
            f"{max(r['reference_gap'] for r in rs) * 1e3:.0f}, "
            f"{max(r['reference_angle_gap'] for r in rs) * 1e3:.0f} |"
        )
    table = "\n".join(lines) + "\n"
    print(table)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(out, table)
    config = {"share_load": a.share_load, "num_samples": ctrl.config.num_samples}
    write_atomic(
        out.with_suffix(".json"), dumps({"machine": machine, "config": config, "rows": rows})
    )


if __name__ == "__main__":
    main()
