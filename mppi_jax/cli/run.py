"""``mppi-leg run``: one closed-loop episode, its summary, plot, log and (optionally) video."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import jax
import numpy as np

__all__ = ["run", "table", "jsonable"]


def fmt(v, scale=1.0, unit="", digits=2):
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    return f"{v * scale:.{digits}f}{unit}"


def table(s: dict) -> str:
    """The printed summary of an episode (:func:`mppi_jax.sim.summarize`'s dict)."""
    rows = [("success", fmt(s["success"]) + f" ({s['criteria']} criteria)")]
    if s["criteria"] == "track":
        rows += [
            ("tracking error RMS", fmt(s["track_rms"], 1e3, " mm")),
            ("tracking error max", fmt(s["track_max"], 1e3, " mm")),
        ]
    else:
        rows += [
            ("final error", fmt(s["final_error"], 1e3, " mm")),
            ("max error, last second", fmt(s["max_error_last_second"], 1e3, " mm")),
            ("time to 5 mm", fmt(s["time_to_5mm"], 1.0, " s")),
        ]
        if s["criteria"] == "unreachable":
            rows.append(
                (
                    "closest holdable point",
                    f"({s['closest_x']:.4f}, {s['closest_z']:.4f}) m, final base "
                    f"{s['final_dist_closest'] * 1e3:.1f} mm from it",
                )
            )
    rows += [
        ("contact kept", fmt(s["contact_kept"])),
        (
            "foot slip / lift",
            f"{fmt(s['total_slip'], 1e3, ' mm', 3)} / {fmt(s['max_lift'], 1e3, ' mm', 3)}",
        ),
        ("ZMP inside / margin", f"{fmt(s['zmp_inside'])} / {fmt(s['zmp_margin'], 1e3, ' mm')}"),
        ("compute/tick median", fmt(s["median_compute_ms"], 1.0, " ms")),
        ("compute/tick p99", fmt(s["p99_compute_ms"], 1.0, " ms")),
        ("compute/tick max", fmt(s["max_compute_ms"], 1.0, " ms")),
        ("real-time factor", fmt(s["realtime_factor"], 1.0, "x")),
        ("any NaN", "YES" if s["any_nan"] else "no"),
    ]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{w}}  {v}" for k, v in rows)


def jsonable(x):
    """``x`` for a strict JSON file: infinite floats as "inf" or "-inf", NaN as null."""
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return x


def split_named(pairs, parser, flag: str) -> dict:
    out = {}
    for name, vals in pairs:
        if len(vals) != 1:
            parser.error(f"{flag} {name}: one value for a run, got {vals}")
        out[name] = vals[0]
    return out


def run(args, parser) -> int:
    """Runs the ``run`` command; the exit code."""
    from mppi_jax import robots, sim
    from mppi_jax.plant import make_plant_params
    from mppi_jax.robots.planar_leg.governor import GOVERNOR_PARAMS

    if args.task == "custom" and args.goal is None:
        parser.error("--task custom needs --goal X Z")
    if args.task != "custom" and args.goal is not None:
        parser.error(f"--goal is only used with --task custom (got --task {args.task})")

    governor = {"auto": None, "on": True, "off": False}[args.governor]
    setup = robots.build(
        args.model,
        args.task,
        samples=args.samples,
        horizon=args.horizon,
        weighting=args.weighting,
        zmp=args.zmp,
        governor=governor,
    )
    robot, fam, controller = setup
    scen = fam.scenario(args.task)
    duration = args.duration if args.duration is not None else scen.duration
    task_kw = fam.scenario_params(args.task, fam.stance(robot), args.goal)
    weights = split_named(args.weight, parser, "--weight")
    settings = split_named(args.setting, parser, "--setting")
    gov = {k: settings.pop(k) for k in list(settings) if k in GOVERNOR_PARAMS}
    if weights:
        task_kw["weights"] = weights
    if settings:
        task_kw["settings"] = settings
    if gov and scen.kind == "goal":
        task_kw["governor"] = gov
    try:
        params = controller.make_params(sigma=args.sigma, temperature=args.temperature, **task_kw)
        plant = make_plant_params(robot, args.kp, args.kd)
    except ValueError as e:
        parser.error(str(e))

    target = task_kw.get("goal")
    where = f"goal ({target[0]:.3f}, {target[1]:.3f}) m" if target is not None else scen.help
    print(
        f"mppi-leg: {args.model}, task {args.task}, {where}, {duration:g} s on the "
        f"{args.plant} plant, N={args.samples} T={controller.config.horizon}",
        flush=True,
    )
    key = jax.random.key(args.seed)
    if args.plant == "mujoco":
        log = sim.run_mujoco(
            controller, params, plant, duration=duration, key=key, progress=args.progress
        )
    else:
        log = sim.run_mjx(controller, params, plant, duration=duration, key=key)
    summary = sim.summarize(log, robot, controller.task, params.task)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"{args.model}_{args.task}"
    png = sim.plot_episode(log, robot, out / f"{stem}.png", target=target)
    record = {
        "model": args.model,
        "task": args.task,
        "task_params": {
            k: np.asarray(v).tolist()
            for k, v in task_kw.items()
            if k not in ("weights", "settings", "governor")
        },
        "stance_base": [float(v) for v in fam.stance(robot)],
        "plant": args.plant,
        "duration": duration,
        "samples": args.samples,
        "horizon": controller.config.horizon,
        "sigma": [float(f"{v:.6g}") for v in np.asarray(params.sigma)],
        "temperature": float(f"{float(params.temperature):.6g}"),
        "weights": {k: float(v) for k, v in params.task.weights.items()},
        "settings": {k: float(v) for k, v in params.task.cost._asdict().items()},
        "kp": plant.kp.tolist(),
        "kd": plant.kd.tolist(),
        "seed": args.seed,
        "governor": args.governor,
        "summary": summary,
    }
    js = out / f"{stem}.json"
    js.write_text(json.dumps(jsonable(record), indent=2, allow_nan=False) + "\n")
    npz = out / f"{stem}.npz"
    np.savez_compressed(npz, **log._asdict())

    print(table(summary))
    print(f"wrote {png}\nwrote {js}\nwrote {npz} (the episode log)")
    if args.video:
        try:
            vid = sim.render_video(log, robot, out / f"{stem}.mp4")
        except RuntimeError as e:
            print(f"mppi-leg: no video: {e}", file=sys.stderr)
            return 3
        print(f"wrote {vid}")
    return 0
