"""The planar biped with the library's defaults: hold, reach, and stand on one foot.

Over several seeds, on the MuJoCo C plant, the shipped ``planar_biped``: a hold of the
stance on both feet (``--hold`` s), a reach of a base goal 3 cm ahead on both feet
(``--reach`` s), and for each foot the lift episode of
:func:`mppi_jax.robots.planar_biped.lift_phases` (weight onto that foot, the other lifted
and held up for ``--stand`` s, set down, back to the middle on both). Success as
:func:`mppi_jax.robots.planar_biped.biped_metrics` judges it (contact kept by the feet that
should be down at every tick, their slip under 1 mm, the lifted foot off the floor and
carrying nothing, goals reached within 5 mm, nothing non-finite). Writes a JSON file and a
Markdown table.

Run: ``python benchmarks/biped.py [--seeds 0 1 2 3 4] [--out benchmarks/results/biped]``
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import jax
import numpy as np

from mppi_jax.files import write_atomic
from mppi_jax.robots import planar_biped as pb
from mppi_jax.robots.planar_leg.base import base_xz, planar_base


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--hold", type=float, default=10.0)
    p.add_argument("--reach", type=float, default=4.0)
    p.add_argument("--stand", type=float, default=5.0)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/biped"))
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    biped = pb.load_biped()
    x, z = (float(v) for v in base_xz(planar_base(biped.double), biped.double.q0))
    cases = {
        "hold": pb.goal_phases(biped, (x, z), args.hold),
        "reach": pb.goal_phases(biped, (x + 0.03, z), args.reach),
    }
    for foot in biped.feet:
        cases[f"stand on {foot}"] = pb.lift_phases(biped, foot, stand=args.stand)
    results = {
        "machine": f"{platform.processor() or platform.machine()}, {platform.system()}",
        "jax": jax.__version__,
        "mujoco": __import__("mujoco").__version__,
        "robots": {s: repr(biped.on(s)) for s in (pb.BOTH,) + biped.feet},
        "sigma": {s: pb.default_sigma(biped, s).tolist() for s in (pb.BOTH,) + biped.feet},
        "cases": {name: [] for name in cases},
    }
    t0 = time.perf_counter()
    for seed in args.seeds:
        for name, phases in cases.items():
            log = pb.run_biped(biped, phases, seed=seed)
            m = pb.biped_metrics(log, biped, phases)
            m["seed"] = seed
            m["phase_end_s"] = [float(e) * 0.005 if e >= 0 else None for e in log.phase_end]
            results["cases"][name].append(m)
            print(
                name,
                seed,
                {k: m[k] for k in ("success", "failed", "max_slip", "lift_min")},
                flush=True,
            )
        results["wall_s"] = time.perf_counter() - t0
        write_atomic(args.out / "biped.json", json.dumps(results, indent=1))
    lines = [
        "| case | ok | final error [mm] | time to 5 mm [s] | max slip [mm] "
        "| lifted foot's least clearance [mm] | median tick [ms] |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, rows in results["cases"].items():
        errs = [r["reach"][-1]["final_error"] * 1e3 for r in rows if r["reach"]]
        t5 = [r["reach"][-1]["time_to_5mm"] for r in rows if r["reach"]]
        t5 = [t for t in t5 if t is not None]
        lifts = [r["lift_min"] * 1e3 for r in rows if r["lift_min"] is not None]
        lines.append(
            f"| {name} | {sum(r['success'] for r in rows)}/{len(rows)} "
            f"| {f'{min(errs):.2f} to {max(errs):.2f}' if errs else '-'} "
            f"| {f'{min(t5):.2f} to {max(t5):.2f}' if t5 else '-'} "
            f"| {max(r['max_slip'] for r in rows) * 1e3:.3f} "
            f"| {f'{min(lifts):.1f} to {max(lifts):.1f}' if lifts else '-'} "
            f"| {np.median([r['tick_median_ms'] for r in rows]):.2f} |"
        )
    write_atomic(args.out / "biped.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
