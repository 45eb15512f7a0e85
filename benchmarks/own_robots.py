"""Robots as they come: hold the stance and reach a goal 3 cm away, with the library's defaults.

For each model (the two shipped legs, and planar models written by others that ship inside
Python packages, made ready by :func:`mppi_jax.prepare_model`), over several seeds, on the
MuJoCo C plant: a hold of the stance (``--hold`` s) and a reach of a base goal 3 cm ahead
(``--reach`` s). Success: contact kept at every tick, foot slip under 1 mm, no NaN, and the
base within 5 mm of the goal at the end. Writes a JSON file and a Markdown table.

Run: ``python benchmarks/own_robots.py [--seeds 0 1 2 3 4] [--out benchmarks/results/own_robots]``
(needs the models extra: ``pip install -e ".[models]"``).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import jax
import numpy as np

import mppi_jax as mj
from mppi_jax.files import write_atomic
from mppi_jax.robots import planar_leg

MODELS = {
    "planar_leg": None,
    "planar_leg_free": None,
    "dm_control hopper": ("dm_control", "dm_control/suite/hopper.xml"),
    "gymnasium hopper": ("gymnasium", "gymnasium/envs/mujoco/assets/hopper.xml"),
}


def robot_of(name: str):
    where = MODELS[name]
    if where is None:
        return mj.load_robot(name), []
    prep = mj.prepare_model(mj.prepare.packaged_model(*where))
    return mj.load_robot(prep), list(prep.notes)


def episode(controller, robot, task, goal, duration, seed):
    params = controller.make_params(goal=goal)
    log = mj.sim.run_mujoco(controller, params, duration=duration, key=jax.random.key(seed))
    s = mj.sim.summarize(log, robot, task, params.task)
    slip = float(s["total_slip"])
    ok = bool(s["contact_kept"] and slip < 1e-3 and not s["any_nan"] and not s["fell"])
    err = float(s["final_error"])
    return {
        "seed": seed,
        "final_error_mm": err * 1e3,
        "time_to_5mm": s["time_to_5mm"],
        "slip_mm": slip * 1e3,
        "contact_kept": bool(s["contact_kept"]),
        "median_tick_ms": float(s["median_compute_ms"]),
        "success": ok and err < 5e-3,
    }


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--hold", type=float, default=10.0)
    p.add_argument("--reach", type=float, default=4.0)
    p.add_argument("--models", nargs="+", default=list(MODELS))
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/own_robots"))
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    results = {
        "machine": f"{platform.processor() or platform.machine()}, {platform.system()}",
        "jax": jax.__version__,
        "mujoco": __import__("mujoco").__version__,
        "models": {},
    }
    for name in args.models:
        t0 = time.perf_counter()
        robot, notes = robot_of(name)
        task = planar_leg.goal_task(robot)
        controller = planar_leg.make_controller(robot, task)
        x, z = planar_leg.stance(robot)
        rows = {"hold": [], "reach": []}
        for seed in args.seeds:
            rows["hold"].append(episode(controller, robot, task, (x, z), args.hold, seed))
            rows["reach"].append(episode(controller, robot, task, (x + 0.03, z), args.reach, seed))
            print(name, seed, rows["hold"][-1], rows["reach"][-1], flush=True)
        results["models"][name] = {
            "robot": repr(robot),
            "prepared": notes,
            "config": str(controller.config),
            "rows": rows,
            "wall_s": time.perf_counter() - t0,
        }
        write_atomic(args.out / "own_robots.json", json.dumps(results, indent=1))
    lines = [
        "| model | hold 10 s: ok | hold: final error [mm] | reach 3 cm: ok | reach: final "
        "error [mm] | reach: time to 5 mm [s] | max slip [mm] | median tick [ms] |",
        "|---|---|---|---|---|---|---|---|",
    ]

    def span(rows):
        errs = [e["final_error_mm"] for e in rows]
        return f"{min(errs):.2f} to {max(errs):.2f}"

    for name, r in results["models"].items():
        h, g = r["rows"]["hold"], r["rows"]["reach"]
        n = len(h)
        t5 = [e["time_to_5mm"] for e in g if e["time_to_5mm"] is not None]
        lines.append(
            f"| {name} | {sum(e['success'] for e in h)}/{n} | {span(h)} "
            f"| {sum(e['success'] for e in g)}/{n} | {span(g)} "
            f"| {(f'{min(t5):.2f} to {max(t5):.2f}' if t5 else '-')} "
            f"| {max(e['slip_mm'] for e in h + g):.3f} "
            f"| {np.median([e['median_tick_ms'] for e in h + g]):.2f} |"
        )
    write_atomic(args.out / "own_robots.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
