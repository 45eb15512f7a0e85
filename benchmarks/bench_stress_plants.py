"""The stress catalogue's episodes on the two plants, side by side in one run.

The same ring-goal episodes (:func:`mppi_jax.stress.catalogue`'s rings, seeds 0, 1, ...)
run on MuJoCo's C plant one by one and on the MJX plant in batches
(:mod:`mppi_jax.stress_mjx`); the table gives the wall time per episode (median and max
over the C episodes; per batch over the MJX ones), the MJX compile apart, and whether the
two plants judged each episode alike. Which plant the catalogue should use on a machine is
the faster one here.

Usage (not part of the test suite)::

    python benchmarks/bench_stress_plants.py                          # 24 episodes, both plants
    python benchmarks/bench_stress_plants.py --episodes 400 --c-episodes 16 --batch 400  # GPU

Writes ``--out`` (JSON, default ``out/bench_stress_plants.json``) and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mppi_jax import stress, stress_mjx  # noqa: E402
from mppi_jax.files import dumps, write_atomic  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", default="planar_leg_free")
    ap.add_argument("--episodes", type=int, default=24, help="ring episodes on MJX (default 24)")
    ap.add_argument(
        "--c-episodes", type=int, help="of them, how many also on the C plant (default all)"
    )
    ap.add_argument("--batch", type=int, default=24, help="MJX episodes per batch (default 24)")
    ap.add_argument("--duration", type=float, help="episode length [s] (default the rings')")
    ap.add_argument("--out", default="out/bench_stress_plants.json")
    args = ap.parse_args(argv)
    if args.episodes < 1 or args.batch < 1 or (args.c_episodes is not None and args.c_episodes < 1):
        raise SystemExit(
            f"--episodes {args.episodes} --c-episodes {args.c_episodes} --batch {args.batch}: "
            "give at least 1 of each."
        )
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    import jax

    setup = stress.make_setup(args.model)
    rings = [c for c in stress.catalogue()[0] if c.group == "rings"]
    if args.duration:
        rings = [c._replace(duration=args.duration) for c in rings]
    jobs = [(rings[i % len(rings)], i // len(rings)) for i in range(args.episodes)]
    n_c = len(jobs) if args.c_episodes is None else min(args.c_episodes, len(jobs))

    t0 = time.perf_counter()
    stress.run_case(setup, jobs[0][0]._replace(duration=0.05), 0)  # the controller's compile
    warm_s = time.perf_counter() - t0
    c_rows = [stress.run_case(setup, c, s) for c, s in jobs[:n_c]]
    c_wall = [r["wall_s"] for r in c_rows]

    stats: list = []
    m_rows = stress_mjx.run_cases_mjx(setup, jobs, batch=args.batch, stats=stats)
    per_ep = [b["run_s"] / b["episodes"] for b in stats]
    compiles = [b["compile_s"] for b in stats if b["compile_s"] > 0]
    size = stats[0]["size"]
    agree = sum(a["success"] == b["success"] for a, b in zip(c_rows, m_rows))
    doc = {
        "machine": f"{platform.machine()} {platform.node()}",
        "devices": [str(d) for d in jax.devices()],
        "jax": jax.__version__,
        "model": args.model,
        "duration_s": jobs[0][0].duration,
        "c": {"episodes": n_c, "wall_s": c_wall, "controller_compile_s": warm_s},
        "mjx": {
            "episodes": len(jobs),
            "batch": size,
            "batches": stats,
            "per_episode_s": per_ep,
        },
        "passed": {
            "c": sum(r["success"] for r in c_rows),
            "mjx": sum(r["success"] for r in m_rows),
        },
        "same_verdict": f"{agree}/{n_c}",
        "mjx_rows": [
            {k: r[k] for k in ("case", "seed", "success", "reason", "final_error", "dist_closest")}
            for r in m_rows
        ],
    }
    write_atomic(Path(args.out), dumps(doc, indent=1))
    print(f"{doc['machine']}, {doc['devices']}, {args.model}, {doc['duration_s']} s episodes")
    print("| plant | episodes | wall per episode [s] median (max) | compile [s] | passed |")
    print("|---|---|---|---|---|")
    print(
        f"| C | {n_c} | {np.median(c_wall):.2f} ({max(c_wall):.2f}) | {warm_s:.1f} (controller) "
        f"| {doc['passed']['c']}/{n_c} |"
    )
    print(
        f"| MJX, batches of {size} | {len(jobs)} | {np.median(per_ep):.2f} ({max(per_ep):.2f})"
        f" | {sum(compiles):.1f} | {doc['passed']['mjx']}/{len(jobs)} |"
    )
    print(f"same verdict on the {n_c} episodes both ran: {doc['same_verdict']}; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
