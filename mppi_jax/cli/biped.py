"""``mppi-leg biped``: the planar biped's episodes on the MuJoCo C plant.

``--task lift`` (the default) shifts the weight onto ``--foot``, lifts the other foot, stands
``--stand`` seconds, sets it down and comes back to the middle; ``hold`` holds the stance on
both feet; ``reach`` moves the base 3 cm ahead on both feet. Prints each phase's end and the
episode's metrics; ``--out FILE`` writes them as JSON (atomically).
"""

from __future__ import annotations

import json

#: The biped's tasks.
TASKS = ("lift", "hold", "reach")


def add_parser(sub, models) -> None:
    """Adds the ``biped`` command to the subparsers ``sub``."""
    from mppi_jax.cli.options import model_arg, positive

    b = sub.add_parser(
        "biped",
        help="run the planar biped: stand on one foot, hold, or reach on both feet",
        description="The planar biped on the MuJoCo C plant with the library's defaults: "
        "lift (weight onto --foot, the other foot lifted and held up --stand s, set down, "
        "back to the middle), hold (the stance on both feet) or reach (the base 3 cm ahead "
        "on both feet). A controller per contact set, switched between ticks.",
    )
    b.add_argument(
        "--model",
        type=model_arg(models),
        default="planar_biped",
        metavar="MODEL",
        help="the shipped planar_biped or an MJCF biped whose feet have sites foot_<s>, "
        "heel_<s> and toe_<s> [planar_biped]",
    )
    b.add_argument("--task", choices=TASKS, default="lift", help="[lift]")
    b.add_argument("--foot", default=None, help="the foot to stand on (lift) [the first]")
    b.add_argument("--stand", type=positive(float), default=5.0, help="seconds on one foot [5]")
    b.add_argument(
        "--duration", type=positive(float), default=4.0, help="seconds (hold, reach) [4]"
    )
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--samples", type=positive(int), default=100, help="MPPI samples N [100]")
    b.add_argument("--out", default=None, metavar="FILE", help="write the metrics as JSON")


def biped(args) -> int:
    """Runs ``mppi-leg biped``; returns 0 once the episode is done (success or not)."""
    from mppi_jax.files import write_atomic
    from mppi_jax.robots import planar_biped as pb
    from mppi_jax.robots.planar_leg.base import base_xz, planar_base

    b = pb.load_biped(args.model)
    x, z = (float(v) for v in base_xz(planar_base(b.double), b.double.q0))
    if args.task == "lift":
        if args.foot is not None and args.foot not in b.feet:
            raise ValueError(f"--foot {args.foot!r}: the feet are {list(b.feet)}.")
        phases = pb.lift_phases(b, args.foot, stand=args.stand)
    else:
        goal = (x, z) if args.task == "hold" else (x + 0.03, z)
        phases = pb.goal_phases(b, goal, args.duration)
    print(f"{b.name}: {args.task}, {len(phases)} phases; compiling a controller per contact set")
    log = pb.run_biped(b, phases, seed=args.seed, num_samples=args.samples)
    for i, p in enumerate(phases):
        end = log.phase_end[i]
        when = f"ended at {end * 0.005:.3f} s" if end >= 0 else "not done"
        print(f"  phase {i} {p.name or p.support:6s} on {p.support:4s}: {when}")
    m = pb.biped_metrics(log, b, phases)
    lift = "-" if m["lift_min"] is None else f"{m['lift_min'] * 1e3:.1f} mm"
    print(
        f"success {m['success']}  contact kept {m['contact_kept']}  max slip "
        f"{m['max_slip'] * 1e3:.3f} mm  lifted foot's least clearance {lift}  "
        f"median tick {m['tick_median_ms']:.2f} ms" + (f"  ({m['failed']})" if m["failed"] else "")
    )
    for r in m["reach"]:
        t5 = "-" if r["time_to_5mm"] is None else f"{r['time_to_5mm']:.2f} s"
        err = r["final_error"] * 1e3
        print(f"  phase {r['phase']}: base {err:.2f} mm from its goal, within 5 mm after {t5}")
    if args.out:
        write_atomic(args.out, json.dumps(m, indent=1))
    return 0
