"""The quadruped under the balance catalogue's disturbances (MuJoCo C plant).

Model error, sensing and actuation error (the trunk sent 3 cm forward; within 1 cm and
0.02 rad at the end) and pushes on the trunk during a hold in four horizontal directions
(the largest recovered impulse by bisection, beside the ankle strategy's bound of the four
feet): :mod:`mppi_jax.robots.quadruped.stress` has the cases and the success criteria.

``--criteria strict stands``: the pushes judged as the catalogue does (every foot loaded at
every tick) and also by whether the robot stands (a foot may come off for a moment if it
lands where it was). ``--jobs K`` runs the units in ``K`` processes (each compiles the
controller once); the rows are the same as one process's.

Usage: ``python benchmarks/quadruped_stress.py [--seeds 0 1 2] [--groups model sensing push]
[--criteria strict] [--jobs 1] [--out benchmarks/results/quadruped/stress.md]``.
Writes a table (stdout and ``--out``) and the JSON beside it (atomically, after every unit).
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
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


def table(doc: dict) -> str:
    """The tables of a run's rows."""
    rows = doc["rows"]
    lines = [
        f"# Quadruped under the catalogue's disturbances ({doc['machine']}; N = "
        f"{doc['num_samples']}; seeds {doc['seeds']}; pushes of {doc['push_for'] * 1e3:.0f} ms; "
        "MuJoCo C plant)",
        "",
        "| case | group | passed | final pos err [mm] (max) | final angle err [mrad] (max) | "
        "max slip [mm] | min fz [N] |",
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
    if pushes:
        lines += [
            "",
            "| push | criterion | ankle bound [N s] (median) | recovered [N s] (min, median) | "
            "/ bound (min, median, max) | >= 80 % | what failed above it |",
            "|---|---|---|---|---|---|---|",
        ]
        for name in qs.PUSH_DIRECTIONS:
            for crit in ("strict", "stands"):
                rs = [r for r in pushes if r["case"] == name and r["criterion"] == crit]
                if not rs:
                    continue
                imp = [r["impulse"] for r in rs]
                fr = [r["fraction"] for r in rs]
                why = sorted({r["failure"].split(" (")[0] for r in rs if r["failure"]})
                lines.append(
                    f"| {name} | {crit} | {np.median([r['ankle_bound'] for r in rs]):.2f} | "
                    f"{min(imp):.2f}, {np.median(imp):.2f} | "
                    f"{min(fr):.0%}, {np.median(fr):.0%}, {max(fr):.0%} | "
                    f"{sum(f >= 0.8 for f in fr)}/{len(rs)} | {'; '.join(why)} |"
                )
    return "\n".join(lines) + "\n"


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
    a = p.parse_args(argv)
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
