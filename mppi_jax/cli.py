"""Command line: run the whole-body MPPI controller on a simulated leg and report.

Example::

    mppi-leg run --model planar_leg --task reach --duration 3 --out out/
    python scripts/run_leg.py run --task unreachable-up --plant mjx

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
    r.add_argument("--horizon", type=_positive(int), default=5, help="MPPI horizon T [5]")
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
    r.add_argument("--progress", action="store_true", help="print progress (mujoco plant)")
    return p


@functools.lru_cache(maxsize=8)
def build_controller(
    model: str, samples: int, horizon: int, weighting: str = "trajectory", zmp: str = "smooth"
):
    """Loads the robot and builds its controller (cached: repeated runs compile once).

    Args:
      model: shipped model name.
      samples: MPPI samples ``N``.
      horizon: MPPI horizon ``T``.
      weighting: MPPI weighting (see :class:`mppi_jax.controller.ControllerConfig`).
      zmp: ZMP penalty variant.

    Returns:
      ``(robot, controller)``.
    """
    from mppi_jax.controller import ControllerConfig, make_controller
    from mppi_jax.robot import load_robot

    robot = load_robot(model)
    cfg = ControllerConfig(
        num_samples=samples, horizon=horizon, weighting=weighting, zmp_penalty=zmp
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

    robot, controller = build_controller(
        args.model, args.samples, args.horizon, args.weighting, args.zmp
    )
    stance = sim.base_xz(controller.base, robot.q0)
    goal = task_goal(args.task, stance, args.goal)
    kw = {}
    if args.sigma is not None:
        kw["sigma"] = args.sigma
    if args.temperature is not None:
        kw["temperature"] = args.temperature
    try:
        params = controller.make_params(goal=goal, **kw)
    except ValueError as e:
        parser.error(str(e))

    print(
        f"mppi-leg: {args.model}, task {args.task}, goal ({goal[0]:.3f}, {goal[1]:.3f}) m, "
        f"{args.duration:g} s on the {args.plant} plant, N={args.samples} T={args.horizon}",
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
        "horizon": args.horizon,
        "sigma": [float(f"{v:.6g}") for v in np.asarray(params.sigma)],
        "temperature": float(f"{float(params.temperature):.6g}"),
        "seed": args.seed,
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
    if args.command == "run":
        return _run(args, parser)
    parser.error(f"unknown command {args.command!r}")  # pragma: no cover
    return 2  # pragma: no cover


if __name__ == "__main__":
    sys.exit(main())
