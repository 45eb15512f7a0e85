"""Command line: run the whole-body MPPI controller on a simulated leg and report.

Example::

    mppi-leg run --model planar_leg --task reach --duration 3 --out out/
    python scripts/run_leg.py run --task unreachable-up --plant mjx
    mppi-leg sweep --samples 32 64 --sigma 0.03 0.05 --seeds 0 1 --duration 1 --out out/sweep

(``sweep``: see :mod:`mppi_jax.sweep`.)

Writes ``DIR/<model>_<task>.png`` (base path, ZMP, torques), ``DIR/<model>_<task>.json``
(the run's settings and :func:`mppi_jax.sim.summarize`), ``DIR/<model>_<task>.npz`` (the
:class:`mppi_jax.sim.EpisodeLog` arrays and the goal) and, with ``--video``,
``DIR/<model>_<task>.mp4``. The exit code is 0 when the run finished (whether or not the
task was achieved), 2 on bad arguments, and 3 when a requested video could not be made.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
from pathlib import Path

import jax
import numpy as np

from mppi_jax import runtime

__all__ = ["main", "build_parser", "build_controller", "task_goal", "TASKS"]

#: Task names; their goals are relative to the base's stance position (see task_goal).
TASKS = ("reach", "unreachable-up", "unreachable-forward", "custom")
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
        help="reach: stance base + (0.03, -0.03); unreachable-up: (stance x, 0.85); "
        "unreachable-forward: (stance x + 0.6, 0.60); custom: --goal X Z",
    )
    r.add_argument(
        "--goal",
        nargs=2,
        type=_finite_float,
        metavar=("X", "Z"),
        help="base goal, world x z [m] (only with --task custom)",
    )
    r.add_argument("--duration", type=_positive(float), default=3.0, help="seconds [3]")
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
        help="noise std as a fraction of each torque limit (default: the controller's)",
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
        help="set a cost weight (repeatable; mppi_jax.cost.CostWeights), e.g. capture=5000 "
        "ref_speed=0.03",
    )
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
        help="reference governor: auto (on for the rail leg, off for the free-pitch leg), "
        "on or off [auto]",
    )
    r.add_argument(
        "--no-cpu-tuning",
        action="store_true",
        help="keep XLA's default CPU threading (see mppi_jax.runtime; default: tuned)",
    )
    r.add_argument("--progress", action="store_true", help="print progress (mujoco plant)")
    _add_sweep_parser(sub, MODELS)
    return p


def _add_sweep_parser(sub, models) -> None:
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
    s.add_argument("--sigma", type=_positive(float), nargs="+", default=[0.05])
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
        "--task",
        nargs="+",
        default=None,
        metavar="TASK",
        help="task names: reach, unreachable-up, unreachable-forward [reach]",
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


@functools.lru_cache(maxsize=8)
def build_controller(
    model: str,
    samples: int,
    horizon: int | None = None,
    weighting: str = "trajectory",
    zmp: str = "smooth",
    stop_path: str = "branch",
    governor: bool | None = None,
):
    """Loads the robot and builds its controller (cached: repeated runs compile once).

    Args:
      model: shipped model name.
      samples: MPPI samples ``N``.
      horizon: MPPI horizon ``T`` (``None``: the model's default,
        :func:`mppi_jax.controller.default_horizon`).
      weighting: MPPI weighting (see :class:`mppi_jax.controller.ControllerConfig`).
      zmp: ZMP penalty variant.
      stop_path: ``ControllerConfig.stop_path`` (``"always"`` for controllers vmapped over
        episodes).
      governor: ``ControllerConfig.governor`` (``None``: the model's default).

    Returns:
      ``(robot, controller)``.
    """
    from mppi_jax.controller import ControllerConfig, make_controller
    from mppi_jax.robot import load_robot

    robot = load_robot(model)
    cfg = ControllerConfig(
        num_samples=samples,
        horizon=horizon,
        weighting=weighting,
        zmp_penalty=zmp,
        stop_path=stop_path,
        governor=governor,
    )
    controller = make_controller(robot, cfg)
    return robot, controller


def task_goal(task: str, stance_xz, goal=None) -> np.ndarray:
    """The base goal world ``(x, z)`` of a task.

    Args:
      task: one of :data:`TASKS`.
      stance_xz: the base's world ``(x, z)`` at the stance keyframe.
      goal: the goal of the ``custom`` task.

    Returns:
      The goal ``(2,)`` [m].

    Raises:
      ValueError: for an unknown task, or ``custom`` without a goal.
    """
    x, z = (float(v) for v in stance_xz)
    if task == "reach":
        return np.array([x + 0.03, z - 0.03])
    if task == "unreachable-up":
        return np.array([x, 0.85])
    if task == "unreachable-forward":
        return np.array([x + 0.6, 0.60])
    if task == "custom":
        if goal is None:
            raise ValueError("--task custom needs --goal X Z.")
        return np.asarray(goal, dtype=float)
    raise ValueError(f"unknown task {task!r}: choose one of {TASKS}.")


def _fmt(v, scale=1.0, unit="", digits=2):
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    return f"{v * scale:.{digits}f}{unit}"


def _table(s: dict) -> str:
    rows = [
        ("final error", _fmt(s["final_error"], 1e3, " mm")),
        ("max error, last second", _fmt(s["max_error_last_second"], 1e3, " mm")),
        ("time to 5 mm", _fmt(s["time_to_5mm"], 1.0, " s")),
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


def _run(args, parser) -> int:
    from mppi_jax import sim

    if args.task == "custom" and args.goal is None:
        parser.error("--task custom needs --goal X Z")
    if args.task != "custom" and args.goal is not None:
        parser.error(f"--goal is only used with --task custom (got --task {args.task})")

    governor = {"auto": None, "on": True, "off": False}[args.governor]
    robot, controller = build_controller(
        args.model, args.samples, args.horizon, args.weighting, args.zmp, governor=governor
    )
    stance = sim.base_xz(controller.base, robot.q0)
    goal = task_goal(args.task, stance, args.goal)
    kw = {}
    if args.sigma is not None:
        kw["sigma"] = args.sigma
    if args.temperature is not None:
        kw["temperature"] = args.temperature
    if args.weight:
        from mppi_jax.controller import default_weights
        from mppi_jax.cost import CostWeights

        w = {}
        for name, vals in args.weight:
            if name not in CostWeights._fields:
                parser.error(f"--weight {name}: unknown cost weight; see mppi_jax.cost.CostWeights")
            if len(vals) != 1:
                parser.error(f"--weight {name}: one value (run), got {vals}")
            w[name] = vals[0]
        kw["weights"] = default_weights(robot)._replace(**w)  # the model's, overridden
    try:
        params = controller.make_params(goal=goal, **kw)
    except ValueError as e:
        parser.error(str(e))

    print(
        f"mppi-leg: {args.model}, task {args.task}, goal ({goal[0]:.3f}, {goal[1]:.3f}) m, "
        f"{args.duration:g} s on the {args.plant} plant, N={args.samples} "
        f"T={controller.config.horizon}",
        flush=True,
    )
    key = jax.random.key(args.seed)
    if args.plant == "mujoco":
        log = sim.run_mujoco(
            controller, params, duration=args.duration, key=key, progress=args.progress
        )
    else:
        log = sim.run_mjx(controller, params, duration=args.duration, key=key)
    summary = sim.summarize(log, robot, goal)
    closest = None
    if args.task.startswith("unreachable") or args.task == "custom":
        from mppi_jax.contact import SUPPORT_MARGIN
        from mppi_jax.reach import closest_reachable

        closest, _ = closest_reachable(robot, controller.base, goal, margin=SUPPORT_MARGIN)
        summary["closest_reachable"] = [float(v) for v in closest]
        summary["final_distance_to_closest"] = float(np.linalg.norm(log.base_pos[-1] - closest))

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"{args.model}_{args.task}"
    png = sim.plot_episode(log, robot, goal, out / f"{stem}.png")
    record = {
        "model": args.model,
        "task": args.task,
        "goal": [float(g) for g in goal],
        "stance_base": [float(s) for s in stance],
        "plant": args.plant,
        "duration": args.duration,
        "samples": args.samples,
        "horizon": controller.config.horizon,
        "sigma": [float(f"{v:.6g}") for v in np.asarray(params.sigma)],
        "temperature": float(f"{float(params.temperature):.6g}"),
        "weights": {name: vals[0] for name, vals in args.weight},
        "seed": args.seed,
        "governor": args.governor,
        "summary": summary,
    }
    js = out / f"{stem}.json"
    js.write_text(json.dumps(record, indent=2) + "\n")
    npz = out / f"{stem}.npz"
    np.savez_compressed(npz, goal=goal, **log._asdict())

    print(_table(summary))
    if closest is not None:
        print(
            f"  closest reachable       ({closest[0]:.4f}, {closest[1]:.4f}) m; final base "
            f"{summary['final_distance_to_closest'] * 1e3:.1f} mm from it"
        )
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
            weights = [{}]
            for name, vals in args.weight:
                weights = [dict(w, **{name: v}) for w in weights for v in vals]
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
