"""The quadruped under the balance catalogue's disturbances (MuJoCo C plant).

Model error, sensing and actuation error (the trunk sent 3 cm forward; within 1 cm and
0.02 rad at the end) and pushes on the trunk during a hold in four horizontal directions
(the largest recovered impulse by bisection, beside the ankle strategy's bound of the four
feet): :mod:`mppi_jax.robots.quadruped.stress` has the cases and the success criteria.

``--criteria strict stands``: the pushes judged as the catalogue does (every foot loaded at
every tick) and also by whether the robot stands (a foot may come off for a moment if it
lands where it was). ``--jobs K`` runs the units in ``K`` processes (each compiles the
controller once); the rows are the same as one process's.

``--frozen``: instead, the counterfactual without a controller: the holding torque and Eq 4
about the stance held fixed through a push; the least fraction of the ankle bound (in 5 %
steps) at which some foot's load reaches zero within 100 ms of the push's start, for 20
and 100 ms pushes in each direction (MuJoCo C only; a second).

``--trace J --direction fwd --seeds 0``: instead, one push of ``J`` N s traced tick by tick
from its start: each foot's load in the plant beside Eq 3's load for the plant's own state
and the torque the plant applied (the model's contact condition: every foot held).

``--merge A.json B.json ...``: instead, one table of the rows of earlier runs (parts run on
different machines or at different times; their machines are listed).

Usage: ``python benchmarks/quadruped_stress.py [--seeds 0 1 2] [--groups model sensing push]
[--criteria strict] [--push-for 0.02] [--jobs 1] [--out benchmarks/results/quadruped/stress.md]``.
Writes a table (stdout and ``--out``) and the JSON beside it (atomically, after every unit).
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import multiprocessing as mp
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from mppi_jax.files import dumps, write_atomic  # noqa: E402
from mppi_jax.robots import quadruped as qp  # noqa: E402
from mppi_jax.robots.quadruped import stress as qs  # noqa: E402

_CTRL = None


def _controller(samples):
    global _CTRL
    if _CTRL is None:
        robot = qp.load_quadruped()
        _CTRL = qp.make_controller(robot, qp.pose_task(robot), num_samples=samples)
    return _CTRL


def _work(unit, samples):
    t0 = time.perf_counter()
    row = qs.run_unit(_controller(samples), qs.Unit(*unit))
    row["wall_s"] = time.perf_counter() - t0
    return row


def _kind(why: str) -> str:
    """A failure's kind, without its numbers."""
    for word, kind in (("fell", "fell"), ("slid", "a foot slid"), ("unloaded", "a foot unloaded")):
        if word in why:
            return kind
    return "off the goal at the end" if "off" in why else why


def table(doc: dict) -> str:
    """The tables of a run's rows."""
    rows = doc["rows"]
    length = doc.get("push_for", qs.PUSH_FOR)
    lengths = "several lengths" if length is None else f"{length * 1e3:.0f} ms"
    lines = [
        f"# Quadruped under the catalogue's disturbances ({doc['machine']}; N = "
        f"{doc['num_samples']}; seeds {doc['seeds']}; pushes of {lengths}; MuJoCo C plant)",
    ]
    if any(r["group"] != "push" for r in rows):
        lines += [
            "",
            "| case | group | passed | final pos err [mm] (max) | final angle err [mrad] (max) "
            "| max slip [mm] | min fz [N] |",
            "|---|---|---|---|---|---|---|",
        ]
    for group, cases in (("model", qs.MODEL_ERRORS), ("sensing", qs.SENSING)):
        for name in cases:
            rs = [r for r in rows if r["group"] == group and r["case"] == name]
            if not rs:
                continue
            lines.append(
                f"| {name} | {group} | {sum(r['success'] for r in rs)}/{len(rs)} | "
                f"{max(r['final_position_error'] for r in rs) * 1e3:.2f} | "
                f"{max(r['final_angle_error'] for r in rs) * 1e3:.1f} | "
                f"{max(r['max_slip'] for r in rs) * 1e3:.3f} | "
                f"{min(r['min_fz_down'] for r in rs):.1f} |"
            )
    pushes = [r for r in rows if r["group"] == "push"]
    if not pushes:
        return "\n".join(lines) + "\n"
    lines += [
        "",
        "| push | length [ms] | criterion | ankle bound [N s] (median) | recovered [N s] "
        "(min, median) | / bound (min, median, max) | >= 80 % | what failed above it |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def length_of(r):
        return r.get("push_for", qs.PUSH_FOR)  # rows of runs before the option: 20 ms

    for t in sorted({length_of(r) for r in pushes}):
        for name in qs.PUSH_DIRECTIONS:
            for crit in ("strict", "stands"):
                rs = [
                    r
                    for r in pushes
                    if r["case"] == name and r["criterion"] == crit and length_of(r) == t
                ]
                if not rs:
                    continue
                imp = [r["impulse"] for r in rs]
                fr = [r["fraction"] for r in rs]
                why = sorted({_kind(r["failure"]) for r in rs if r["failure"]})
                lines.append(
                    f"| {name} | {t * 1e3:.0f} | {crit} | "
                    f"{np.median([r['ankle_bound'] for r in rs]):.2f} | "
                    f"{min(imp):.2f}, {np.median(imp):.2f} | "
                    f"{min(fr):.0%}, {np.median(fr):.0%}, {max(fr):.0%} | "
                    f"{sum(f >= 0.8 for f in fr)}/{len(rs)} | {'; '.join(why)} |"
                )
    return "\n".join(lines) + "\n"


def frozen_unload(robot, tau, direction, impulse: float, duration: float) -> float:
    """The least foot load [N] within 100 ms of a push's start with no controller.

    The torque ``tau`` (the stance's holding torque) and Eq 4 about the stance are held
    fixed; the push starts at 1 s. MuJoCo C at its own timestep.
    """
    import mujoco

    import mppi_jax as mj
    from mppi_jax.robots.quadruped.episode import foot_forces, foot_geoms

    m = robot.mj_model
    plant = mj.make_plant_params(robot)
    feet, ground = foot_geoms(robot), set(np.flatnonzero(m.geom_bodyid == 0).tolist())
    body = mj.sim.disturb.base_body(robot)
    d = mujoco.MjData(m)
    d.qpos[:] = robot.q0
    mujoco.mj_forward(m, d)
    h, u = float(m.opt.timestep), np.asarray(direction, float) / np.linalg.norm(direction)
    least, buf = np.inf, np.zeros(6)
    for k in range(int(round(1.1 / h))):
        t = k * h
        d.xfrc_applied[:] = 0.0
        if 1.0 <= t < 1.0 + duration:
            d.xfrc_applied[body, :2] = impulse / duration * u
        d.ctrl[:] = mj.plant.to_ctrl(robot, mj.eq4(robot, tau, robot.q0, d.qpos, d.qvel, plant))
        mujoco.mj_step(m, d)
        if t >= 1.0:
            least = min(least, float(foot_forces(m, d, feet, ground, buf)[0].min()))
    return least


def _frozen(out: Path) -> None:
    import jax.numpy as jnp

    import mppi_jax as mj
    from mppi_jax.robots.quadruped.margins import ankle_bound

    with jax.enable_x64(True):
        robot = qp.load_quadruped()
        tau = np.asarray(mj.static_torques(robot, jnp.asarray(robot.q0))[0])
    lines = [
        "# Quadruped, no controller: the holding torque and Eq 4 about the stance held fixed",
        "",
        "| push | length [ms] | ankle bound [N s] | least fraction with a foot unloaded "
        "within 100 ms |",
        "|---|---|---|---|",
    ]
    rows = []
    for name, u in qs.PUSH_DIRECTIONS.items():
        bound = ankle_bound(robot, robot.q0, u)
        for duration in (0.02, 0.1):
            first = next(
                (
                    f
                    for f in np.arange(1, 21) * 0.05
                    if frozen_unload(robot, tau, u, f * bound, duration) <= 0.0
                ),
                None,
            )
            rows.append({"push": name, "push_for": duration, "bound": bound, "first": first})
            lines.append(
                f"| {name} | {duration * 1e3:.0f} | {bound:.2f} | "
                f"{'none up to 100 %' if first is None else f'{first:.0%}'} |"
            )
    text = "\n".join(lines) + "\n"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(out, text)
    write_atomic(out.with_suffix(".json"), dumps({"rows": rows}))
    print(text)


def _trace(impulse: float, direction: str, seed: int, ticks: int = 30) -> None:
    import jax.numpy as jnp

    import mppi_jax as mj
    from mppi_jax.sim import disturb

    robot = qp.load_quadruped()
    ctrl = qp.make_controller(robot, qp.pose_task(robot))
    u = np.asarray(qs.PUSH_DIRECTIONS[direction])
    push = disturb.Push(qs.PUSH_AT, (impulse * u[0], impulse * u[1], 0.0), qs.PUSH_FOR)
    log = qp.run_quadruped(
        ctrl,
        ctrl.make_params(),
        duration=qs.PUSH_AT + ticks * ctrl.config.dt,
        key=jax.random.key(seed),
        pushes=(push,),
    )
    dt = robot.dtype
    wrench = jax.jit(lambda q, qd, tau: mj.contact_dynamics(robot, q, qd, tau).wrench)
    print(f"| t [s] | plant fz {list(qp.LEGS)} [N] | Eq 3 fz at the plant's state and torque [N] |")
    print("|---|---|---|")
    for k in range(int(round(qs.PUSH_AT / ctrl.config.dt)) - 1, len(log.t)):
        args = (jnp.asarray(log.q[k], dt), jnp.asarray(log.qd[k], dt), jnp.asarray(log.tau[k], dt))
        model = np.asarray(wrench(*args)).reshape(-1, 3)[:, 2]
        print(
            f"| {log.t[k]:.3f} | {', '.join(f'{v:.1f}' for v in log.fz[k])} | "
            f"{', '.join(f'{v:.1f}' for v in model)} |"
        )


def _merge(paths, out: Path) -> None:
    docs = [json.loads(Path(f).read_text()) for f in paths]
    lengths = sorted({d.get("push_for", qs.PUSH_FOR) for d in docs})
    doc = {
        "machine": "; ".join(sorted({d["machine"] for d in docs})),
        "num_samples": docs[0]["num_samples"],
        "seeds": sorted({s for d in docs for s in d["seeds"]}),
        "push_for": lengths[0] if len(lengths) == 1 else None,
        "merged": [str(f) for f in paths],
        "rows": [r for d in docs for r in d["rows"]],
    }
    if len({d["num_samples"] for d in docs}) > 1:
        raise SystemExit("--merge: the runs have different N; tabulate them apart.")
    out.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(out.with_suffix(".json"), dumps(doc))
    text = table(doc)
    write_atomic(out, text)
    print(text)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    groups = ["model", "sensing", "push"]
    p.add_argument("--groups", nargs="+", default=groups, choices=groups)
    p.add_argument("--criteria", nargs="+", default=["strict"], choices=["strict", "stands"])
    p.add_argument("--push-for", type=float, default=qs.PUSH_FOR, help="a push's length [s]")
    p.add_argument("--cases", nargs="*", default=None, help="only these cases (names)")
    p.add_argument("--samples", type=int, default=None)
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/quadruped/stress.md"))
    p.add_argument("--merge", nargs="+", type=Path, default=None, help="tabulate these runs")
    p.add_argument("--frozen", action="store_true", help="instead: pushes with no controller")
    p.add_argument("--trace", type=float, default=None, help="instead: trace one push [N s]")
    p.add_argument("--direction", default="fwd", choices=list(qs.PUSH_DIRECTIONS))
    a = p.parse_args(argv)
    if a.trace is not None:
        _trace(a.trace, a.direction, a.seeds[0])
        return
    if a.frozen:
        _frozen(a.out)
        return
    if a.merge:
        _merge(a.merge, a.out)
        return
    if a.jobs < 1:
        p.error(f"--jobs {a.jobs}: give at least 1.")
    units = [
        u
        for u in qs.catalogue(a.seeds, a.criteria, a.push_for)
        if u.group in a.groups and (a.cases is None or u.case in a.cases)
    ]
    if not units:
        p.error("no unit of the catalogue matches --groups / --cases.")
    samples = _controller(a.samples).config.num_samples if a.jobs == 1 else a.samples
    doc = {
        "machine": f"{platform.processor() or platform.machine()}, {jax.devices()[0].platform}, "
        f"{a.jobs} process(es)",
        "jax": jax.__version__,
        "num_samples": samples or qp.default_config(qp.load_quadruped()).num_samples,
        "seeds": a.seeds,
        "push_for": a.push_for,
        "rows": [],
    }
    a.out.parent.mkdir(parents=True, exist_ok=True)
    path = a.out.with_suffix(".json")
    t0 = time.perf_counter()

    def keep(row):
        doc["rows"].append(row)
        what = f"{row['fraction']:.0%} of the bound" if row["group"] == "push" else row["success"]
        print(row["group"], row["case"], row["seed"], row.get("criterion", ""), what, flush=True)
        write_atomic(path, dumps(doc))

    if a.jobs == 1:
        for u in units:
            keep(_work(tuple(u), a.samples))
    else:
        ctx = mp.get_context("spawn")  # JAX does not survive a fork
        with cf.ProcessPoolExecutor(a.jobs, mp_context=ctx) as pool:
            # The push searches (several episodes each) first: the pool ends sooner.
            first = sorted(units, key=lambda u: u.group != "push")
            futures = [pool.submit(_work, tuple(u), a.samples) for u in first]
            for f in cf.as_completed(futures):
                keep(f.result())
    order = {tuple(u): i for i, u in enumerate(units)}
    doc["rows"].sort(
        key=lambda r: order[
            (
                r["group"],
                r["case"],
                r["seed"],
                r.get("criterion", "strict"),
                r.get("push_for", qs.PUSH_FOR),
            )
        ]
    )
    doc["wall_s"] = time.perf_counter() - t0
    write_atomic(path, dumps(doc))
    text = table(doc)
    write_atomic(a.out, text)
    print(text)


if __name__ == "__main__":
    main()
