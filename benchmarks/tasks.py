"""The planar legs' named tasks on MuJoCo's C plant: the README's results table.

For each model and named task (``reach`` 3 s, ``unreachable-up`` and ``unreachable-forward``
6 s, ``track-circle`` 6 s, ``track-steps`` 8 s), over seeds, with the family's defaults
(N = 100): the task's own metrics and success (``Task.evaluate``: the final error, the
distance from the closest holdable point, the tracking RMS and maximum). Writes one JSON
file per model (replaced whole) and prints a line per episode.

Run: ``python benchmarks/tasks.py [--models planar_leg planar_leg_free] [--seeds 0 1 2]
[--out benchmarks/results/tasks]``.
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path

import jax

from mppi_jax import robots
from mppi_jax.files import dumps, write_atomic
from mppi_jax.robots.planar_leg import scenarios
from mppi_jax.sim import run_mujoco

DURATIONS = {
    "reach": 3.0,
    "unreachable-up": 6.0,
    "unreachable-forward": 6.0,
    "track-circle": 6.0,
    "track-steps": 8.0,
}


def run(model: str, seeds, samples: int = 100) -> dict:
    """``{"<task> s<seed>": metrics}`` of every named task and seed for ``model``."""
    out = {}
    for name, duration in DURATIONS.items():
        robot, fam, ctl = robots.build(model, name, samples=samples)
        for seed in seeds:
            params = ctl.make_params(**scenarios.scenario_params(name, fam.stance(robot)))
            log = run_mujoco(ctl, params, duration=duration, key=jax.random.key(seed))
            m = ctl.task.evaluate(log, params.task)
            out[f"{name} s{seed}"] = {
                k: v for k, v in m.items() if v is None or isinstance(v, (bool, int, float, str))
            }
            print(model, name, seed, json.dumps(out[f"{name} s{seed}"]), flush=True)
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=["planar_leg", "planar_leg_free"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--samples", type=int, default=100)
    ap.add_argument("--out", default="benchmarks/results/tasks")
    args = ap.parse_args(argv)
    folder = Path(args.out)
    folder.mkdir(parents=True, exist_ok=True)
    for model in args.models:
        rows = run(model, args.seeds, args.samples)
        meta = {"machine": f"{platform.machine()} {platform.node()}", "samples": args.samples}
        path = folder / f"tasks_{model.removeprefix('planar_leg').strip('_') or 'rail'}.json"
        write_atomic(path, dumps({"meta": meta, "rows": rows}, indent=1))
        print("wrote", path)


if __name__ == "__main__":
    main()
