"""Command line: run the whole-body MPPI controller on a simulated leg and report.

Example::

    mppi-leg run --model planar_leg --task reach --duration 3 --out out/
    python scripts/run_leg.py run --task unreachable-up --plant mjx
    mppi-leg sweep --samples 32 64 --sigma 0.03 0.05 --seeds 0 1 --duration 1 --out out/sweep

(``sweep``: see :mod:`mppi_jax.sweep`.)

Writes ``DIR/<model>_<task>.png`` (base path, ZMP, torques), ``DIR/<model>_<task>.json``
(the run's settings and :func:`mppi_jax.sim.summarize`), ``DIR/<model>_<task>.npz`` (the
:class:`mppi_jax.sim.EpisodeLog` arrays) and, with ``--video``, ``DIR/<model>_<task>.mp4``.
The exit code is 0 when the run finished (whether or not the task was achieved), 2 on bad
arguments, and 3 when a requested video could not be made. Nothing imports this module.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import jax
import numpy as np

from mppi_jax import runtime

__all__ = ["main", "build_parser"]

PLANTS = ("mujoco", "mjx")


def _positive(kind):
    def parse(s: str):
        try:
            v = kind(s)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected a positive {kind.__name__}; got {s!r}"
            ) from None
        if not (math.isfinite(v) and v > 0):
            raise argparse.ArgumentTypeError(f"must be > 0; got {s!r}")
        return v

    parse.__name__ = f"positive {kind.__name__}"
    return parse


def _finite_float(s: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number; got {s!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite; got {s!r}")
    return v


def build_parser() -> argparse.ArgumentParser:
    """The ``mppi-leg`` argument parser."""
    from mppi_jax.robot import MODELS
    from mppi_jax.robots.planar_leg import SCENARIOS

    TASKS = tuple(SCENARIOS)
    p = argparse.ArgumentParser(
        prog="mppi-leg",
        description="Whole-body MPPI control of a planar leg on a MuJoCo / MJX plant.",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    r = sub.add_parser(
        "run",
        help="run one closed-loop episode and write a plot, a JSON summary (and a video)",
        description="Run one closed-loop episode and write a plot, a JSON summary (and a video).",
    )
    r.add_argument("--model", choices=sorted(MODELS), default="planar_leg")
    r.add_argument(
        "--task",
        choices=TASKS,
        default="reach",
        help="; ".join(f"{n}: {sc.help}" for n, sc in SCENARIOS.items()) + " [reach]",
    )
    r.add_argument(
        "--goal",
        nargs=2,
        type=_finite_float,
        metavar=("X", "Z"),
        help="base goal, world x z [m] (only with --task custom)",
    )
    r.add_argument(
        "--duration",
        type=_positive(float),
        default=None,
        help="seconds (default: the task's, 3 for reach)",
    )
    r.add_argument("--samples", type=_positive(int), default=100, help="MPPI samples N [100]")
    r.add_argument(
        "--horizon",
        type=_positive(int),
        default=None,
        help="MPPI horizon T (default: the model's, 5 on the rail, 6 on a free-pitch base)",
    )
    r.add_argument(
        "--sigma",
        type=_positive(float),
        default=None,
        help="noise std as a fraction of each torque limit (default: the model's)",
    )
    r.add_argument(
        "--temperature",
        type=_positive(float),
        default=None,
        help="MPPI lambda, relative (default: the controller's)",
    )
    r.add_argument(
        "--weight",
        action="append",
        type=_weight_values,
        default=[],
        metavar="NAME=V",
        help="set a cost-term weight (repeatable; mppi_jax.robots.planar_leg.defaults.WEIGHTS), "
        "e.g. capture=5000",
    )
    r.add_argument(
        "--setting",
        action="append",
        type=_weight_values,
        default=[],
        metavar="NAME=V",
        help="set a cost setting or a governor parameter (repeatable; defaults.SETTINGS, "
        "governor.GOVERNOR_PARAMS), e.g. max_speed=0.1 ref_speed=0.03",
    )
    r.add_argument("--kp", type=_gain_list, default=None, metavar="KP", help="Eq 4 Kp [30,30,15]")
    r.add_argument("--kd", type=_gain_list, default=None, metavar="KD", help="Eq 4 Kd [1,1,0.5]")
    r.add_argument("--plant", choices=PLANTS, default="mujoco")
    r.add_argument(
        "--weighting",
        choices=("trajectory", "per_step"),
        default="trajectory",
        help="MPPI weights: trajectory (standard) or per_step (the poster's Eq 1) [trajectory]",
    )
    r.add_argument(
        "--zmp",
        choices=("smooth", "indicator"),
        default="smooth",
        help="ZMP cost: smooth distance, or the poster's 1000 * 1[outside] [smooth]",
    )
    r.add_argument("--out", type=Path, default=Path("out"), help="output folder [out/]")
    r.add_argument("--video", action="store_true", help="also render an mp4 (needs OpenGL)")
    r.add_argument("--seed", type=int, default=0, help="PRNG seed of the controller [0]")
    r.add_argument(
        "--governor",
        choices=("auto", "on", "off"),
        default="auto",
        help="reference governor of the goal tasks: auto (on for the rail leg, off for the "
        "free-pitch leg), on or off [auto]",
    )
    r.add_argument(
        "--no-cpu-tuning",
        action="store_true",
        help="keep XLA's default CPU threading (see mppi_jax.runtime; default: tuned)",
    )
    r.add_argument("--progress", action="store_true", help="print progress (mujoco plant)")
    _add_sweep_parser(sub, MODELS, TASKS)
    return p


def _add_sweep_parser(sub, models, tasks) -> None:
    s = sub.add_parser(
        "sweep",
        help="run a grid of closed-loop MJX episodes (batched, sharded over devices) into a "
        "resumable table",
        description="Hyperparameter sweep: the grid of the values given (each option takes "
        "one or more values), batched MJX episodes, one row per episode in DIR/rows.csv and "
        "DIR/rows.jsonl (a rerun skips the rows already there), DIR/meta.json, heat maps and "
        "DIR/summary.txt.",
    )
    s.add_argument("--model", choices=sorted(models), default="planar_leg")
    s.add_argument("--samples", type=_positive(int), nargs="+", default=[100], help="N values")
    s.add_argument(
        "--horizon",
        type=_positive(int),
        nargs="+",
        default=[None],
        help="T values (default: the model's, 5 on the rail, 6 on a free-pitch base)",
    )
    s.add_argument(
        "--sigma",
        type=_positive(float),
        nargs="+",
        default=[None],
        help="noise values, each a fraction of every torque limit (default: the model's "
        "per-joint noise)",
    )
    s.add_argument(
        "--temperature", type=_positive(float), nargs="+", default=[0.5], help="lambda values"
    )
    s.add_argument(
        "--kp",
        type=_gain_list,
        nargs="+",
        default=None,
        metavar="KP",
        help="Kp values: a number (all joints) or comma-separated per joint, e.g. "
        "30,30,15 [30,30,15]",
    )
    s.add_argument(
        "--kd",
        type=_gain_list,
        nargs="+",
        default=None,
        metavar="KD",
        help="Kd values, as --kp [1,1,0.5]",
    )
    s.add_argument(
        "--weight",
        action="append",
        type=_weight_values,
        default=[],
        metavar="NAME=V1,V2",
        help="grid over a cost weight (repeatable), e.g. goal=1e4,2e4",
    )
    s.add_argument(
        "--setting",
        action="append",
        type=_weight_values,
        default=[],
        metavar="NAME=V1,V2",
        help="grid over a cost setting or a governor parameter (repeatable; defaults.SETTINGS, "
        "governor.GOVERNOR_PARAMS), e.g. max_speed=0.1,0.15",
    )
    s.add_argument(
        "--task",
        nargs="+",
        default=None,
        metavar="TASK",
        help="named tasks: "
        + ", ".join(t for t in tasks if t != "custom")
        + " (an explicit goal: --goal) [reach]",
    )
    s.add_argument(
        "--goal",
        nargs=2,
        type=_finite_float,
        action="append",
        default=[],
        metavar=("X", "Z"),
        help="an explicit base goal (repeatable)",
    )
    s.add_argument("--seeds", type=int, nargs="+", default=[0])
    s.add_argument("--duration", type=_positive(float), default=1.0, help="seconds [1]")
    s.add_argument("--weighting", choices=("trajectory", "per_step"), default="trajectory")
    s.add_argument("--zmp", choices=("smooth", "indicator"), default="smooth")
    s.add_argument(
        "--configs",
        type=Path,
        default=None,
        help="a JSON file with a list of configuration dicts (instead of the grid)",
    )
    s.add_argument(
        "--chunk",
        type=_positive(int),
        default=None,
        help="episodes per compiled call [min(group size, 256)]",
    )
    s.add_argument(
        "--limit",
        type=int,
        default=None,
        help="stop after this many new episodes (the rest on a rerun)",
    )
    s.add_argument("--out", type=Path, default=Path("out/sweep"), help="folder [out/sweep]")
    s.add_argument(
        "--no-cpu-tuning",
        action="store_true",
        help="keep XLA's default CPU threading (see mppi_jax.runtime; default: tuned)",
    )
    s.add_argument("--no-plots", action="store_true", help="skip the PNGs and summary")
    s.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    s.add_argument(
        "--merge-only",
        action="store_true",
        help="only merge DIR/rows*.jsonl into DIR/rows.* (and the report)",
    )
    d = s.add_argument_group("multi-process (one process per host)")
    d.add_argument(
        "--distributed",
        action="store_true",
        help="call jax.distributed.initialize (arguments below, or auto-detected)",
    )
    d.add_argument("--coordinator", default=None, help="HOST:PORT of process 0")
    d.add_argument("--num-processes", type=_positive(int), default=None)
    d.add_argument("--process-id", type=int, default=None)


def _gain_list(s: str):
    try:
        v = [float(x) for x in s.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a number or comma-separated numbers; got {s!r}"
        ) from None
    if not all(math.isfinite(x) and x >= 0 for x in v):
        raise argparse.ArgumentTypeError(f"gains must be finite and >= 0; got {s!r}")
    return v[0] if len(v) == 1 else tuple(v)


def _weight_values(s: str):
    name, sep, vals = s.partition("=")
    if not sep or not vals:
        raise argparse.ArgumentTypeError(f"expected NAME=V1,V2,...; got {s!r}")
    try:
        v = [float(x) for x in vals.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers after {name}=; got {s!r}") from None
    return name.strip(), v


def _fmt(v, scale=1.0, unit="", digits=2):
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    return f"{v * scale:.{digits}f}{unit}"


def _table(s: dict) -> str:
    rows = [("success", _fmt(s["success"]) + f" ({s['criteria']} criteria)")]
    if s["criteria"] == "track":
        rows += [
            ("tracking error RMS", _fmt(s["track_rms"], 1e3, " mm")),
            ("tracking error max", _fmt(s["track_max"], 1e3, " mm")),
        ]
    else:
        rows += [
            ("final error", _fmt(s["final_error"], 1e3, " mm")),
            ("max error, last second", _fmt(s["max_error_last_second"], 1e3, " mm")),
            ("time to 5 mm", _fmt(s["time_to_5mm"], 1.0, " s")),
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
        ("contact kept", _fmt(s["contact_kept"])),
        (
            "foot slip / lift",
            f"{_fmt(s['total_slip'], 1e3, ' mm', 3)} / {_fmt(s['max_lift'], 1e3, ' mm', 3)}",
        ),
        ("ZMP inside / margin", f"{_fmt(s['zmp_inside'])} / {_fmt(s['zmp_margin'], 1e3, ' mm')}"),
        ("compute/tick median", _fmt(s["median_compute_ms"], 1.0, " ms")),
        ("compute/tick p99", _fmt(s["p99_compute_ms"], 1.0, " ms")),
        ("compute/tick max", _fmt(s["max_compute_ms"], 1.0, " ms")),
        ("real-time factor", _fmt(s["realtime_factor"], 1.0, "x")),
        ("any NaN", "YES" if s["any_nan"] else "no"),
    ]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{w}}  {v}" for k, v in rows)


def _jsonable(x):
    """``x`` for a strict JSON file: infinite floats as "inf" or "-inf", NaN as null."""
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return x


def _split_named(pairs, parser, flag: str) -> dict:
    out = {}
    for name, vals in pairs:
        if len(vals) != 1:
            parser.error(f"{flag} {name}: one value for a run, got {vals}")
        out[name] = vals[0]
    return out


def _run(args, parser) -> int:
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
    weights = _split_named(args.weight, parser, "--weight")
    settings = _split_named(args.setting, parser, "--setting")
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
    js.write_text(json.dumps(_jsonable(record), indent=2, allow_nan=False) + "\n")
    npz = out / f"{stem}.npz"
    np.savez_compressed(npz, **log._asdict())

    print(_table(summary))
    print(f"wrote {png}\nwrote {js}\nwrote {npz} (the episode log)")
    if args.video:
        try:
            vid = sim.render_video(log, robot, out / f"{stem}.mp4")
        except RuntimeError as e:
            print(f"mppi-leg: no video: {e}", file=sys.stderr)
            return 3
        print(f"wrote {vid}")
    return 0


def _sweep(args, parser) -> int:
    if args.distributed:
        kw = {
            k: v
            for k, v in (
                ("coordinator_address", args.coordinator),
                ("num_processes", args.num_processes),
                ("process_id", args.process_id),
            )
            if v is not None
        }
        jax.distributed.initialize(**kw)
    from mppi_jax import sweep

    if args.merge_only:
        rows = sweep.merge(args.out)
        if not args.no_plots and rows:
            sweep.report(rows, args.out)
        print(f"merged {len(rows)} rows into {args.out / 'rows.csv'} and rows.jsonl")
        return 0
    try:
        if args.configs is not None:
            items = json.loads(Path(args.configs).read_text())
            if not isinstance(items, list):
                parser.error(f"--configs {args.configs}: expected a JSON list of dicts")
            configs = sweep.configs_from_dicts(items)
        else:
            weights, settings = [{}], [{}]
            for name, vals in args.weight:
                weights = [dict(w, **{name: v}) for w in weights for v in vals]
            for name, vals in args.setting:
                settings = [dict(w, **{name: v}) for w in settings for v in vals]
            kw = {}
            if args.kp is not None:
                kw["kp"] = args.kp
            if args.kd is not None:
                kw["kd"] = args.kd
            tasks = args.task if args.task is not None else ([] if args.goal else ["reach"])
            configs = sweep.grid(
                model=args.model,
                samples=args.samples,
                horizon=args.horizon,
                sigma=args.sigma,
                temperature=args.temperature,
                weights=weights,
                settings=settings,
                tasks=tasks,
                goals=args.goal,
                seeds=args.seeds,
                duration=args.duration,
                weighting=args.weighting,
                zmp=args.zmp,
                **kw,
            )
        if args.limit is not None and args.limit < 0:
            raise ValueError(f"--limit {args.limit} must be >= 0.")
    except ValueError as e:
        parser.error(str(e))
    res = sweep.run_sweep(
        configs,
        args.out,
        chunk=args.chunk,
        limit=args.limit,
        progress=not args.no_progress,
        plots=not args.no_plots,
    )
    pid = jax.process_index()
    print(
        f"mppi-leg sweep (process {pid}): {res.new_rows} episodes run, {res.skipped} already "
        f"done; {len(res.rows)} rows of this process's share in {res.out}"
    )
    if res.merged is not None:
        print(f"wrote {res.out / 'rows.csv'} and rows.jsonl ({len(res.merged)} rows)")
        summary = res.out / "summary.txt"
        if summary.is_file():
            print(summary.read_text(), end="")
    return 0


def main(argv=None) -> int:
    """Entry point of ``mppi-leg``.

    Args:
      argv: arguments without the program name (default ``sys.argv[1:]``).

    Returns:
      The exit code (0: the run finished). Bad arguments exit via ``SystemExit(2)`` with a
      message naming the offending value.
    """
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0].startswith("-") and argv[0] not in ("-h", "--help"):
        argv = ["run", *argv]  # `run` is the default command
    args = parser.parse_args(argv)
    if not args.no_cpu_tuning:
        runtime.tune_cpu()  # before JAX starts its backend: XLA reads its flags once
    if args.command == "run":
        return _run(args, parser)
    if args.command == "sweep":
        return _sweep(args, parser)
    parser.error(f"unknown command {args.command!r}")  # pragma: no cover
    return 2  # pragma: no cover


if __name__ == "__main__":
    sys.exit(main())
