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
arguments, and 3 when a requested video could not be made. Nothing outside this package
imports it: it is the top layer (``options``: argument types and shared options; ``run``,
``sweep_command``: the two commands).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mppi_jax import runtime
from mppi_jax.cli.options import add_shared, finite_float, positive

__all__ = ["main", "build_parser"]

PLANTS = ("mujoco", "mjx")


def build_parser() -> argparse.ArgumentParser:
    """The ``mppi-leg`` argument parser."""
    from mppi_jax.robot import MODELS
    from mppi_jax.robots.planar_leg import SCENARIOS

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
    add_shared(r, MODELS, many=False)
    r.add_argument(
        "--task",
        choices=tuple(SCENARIOS),
        default="reach",
        help="; ".join(f"{n}: {sc.help}" for n, sc in SCENARIOS.items()) + " [reach]",
    )
    r.add_argument(
        "--goal",
        nargs=2,
        type=finite_float,
        metavar=("X", "Z"),
        help="base goal, world x z [m] (only with --task custom)",
    )
    r.add_argument(
        "--duration",
        type=positive(float),
        default=None,
        help="seconds (default: the task's, 3 for reach)",
    )
    r.add_argument("--plant", choices=PLANTS, default="mujoco")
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
    r.add_argument("--progress", action="store_true", help="print progress (mujoco plant)")
    _add_sweep_parser(sub, MODELS, tuple(SCENARIOS))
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
    add_shared(s, models, many=True)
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
        type=finite_float,
        action="append",
        default=[],
        metavar=("X", "Z"),
        help="an explicit base goal (repeatable)",
    )
    s.add_argument("--seeds", type=int, nargs="+", default=[0])
    s.add_argument("--duration", type=positive(float), default=1.0, help="seconds [1]")
    s.add_argument(
        "--configs",
        type=Path,
        default=None,
        help="a JSON file with a list of configuration dicts (instead of the grid)",
    )
    s.add_argument(
        "--chunk",
        type=positive(int),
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
    d.add_argument("--num-processes", type=positive(int), default=None)
    d.add_argument("--process-id", type=int, default=None)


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
        from mppi_jax.cli.run import run

        return run(args, parser)
    if args.command == "sweep":
        from mppi_jax.cli.sweep_command import sweep

        return sweep(args, parser)
    parser.error(f"unknown command {args.command!r}")  # pragma: no cover
    return 2  # pragma: no cover
