"""Command line: run the whole-body MPPI controller on a simulated leg and report.

Example::

    mppi-leg run --model planar_leg --task reach --duration 3 --out out/
    python scripts/run_leg.py run --task unreachable-up --plant mjx
    mppi-leg run --config out/planar_leg_reach.json --seed 1   # a run replayed, one change
    mppi-leg sweep --samples 32 64 --sigma 0.6 1 --seeds 0 1 --duration 1 --out out/sweep
    mppi-leg weights --model planar_leg_free
    mppi-leg check-model my_hopper.xml
    mppi-leg run --model my_hopper.xml --task hold
    mppi-leg biped --foot l --stand 5      # the planar biped stands on its left foot

(``sweep``: see :mod:`mppi_jax.sweep`; ``weights``: every cost weight, cost setting and
governor parameter with its default for a model; ``check-model``: what a model file has,
lacks, and what :func:`mppi_jax.prepare_model` infers; ``biped``: the planar biped's
episodes, :mod:`.biped`; ``--model`` takes a shipped model's
name or an MJCF file; ``mppi-leg`` alone prints the help, ``mppi-leg --version`` the
versions.)

``run`` writes ``DIR/<stem>.npz`` (the :class:`mppi_jax.sim.EpisodeLog` arrays),
``DIR/<stem>.json`` (the run's full effective configuration, the model's path and hash, the
versions and the git commit, and :func:`mppi_jax.sim.summarize`), then
``DIR/<stem>.png`` (base path, ZMP, torques) and, with ``--video``, ``DIR/<stem>.mp4``. The
stem is ``<model>_<task>`` with ``--overwrite``, otherwise the first of ``<model>_<task>``,
``<model>_<task>-2``, ``-3``, ... that no file in ``DIR`` uses. ``DIR`` is checked (created,
a folder, writable) before anything compiles; every file is written to a temporary file
beside it and moved into place (:mod:`.output`). A Ctrl-C during a MuJoCo-plant episode
writes the ticks done (the JSON says ``"interrupted": true`` and the number of ticks); the
MJX plant runs the episode as one program, and a Ctrl-C there loses it. ``--config FILE``
replays a run's JSON (:mod:`.replay`): its recorded values, each overridden by the options
given, and a warning where the model's XML or the versions differ from the recorded run's.
The compile (the first call) is announced on stderr, then its time.

Exit codes (:func:`main`):

- 0: the command finished (whether or not the task was achieved);
- 2: bad arguments or input files: argparse's errors (with the usage) and every
  ``ValueError``, ``FileNotFoundError``, ``NotADirectoryError``, ``IsADirectoryError``,
  ``PermissionError`` or ``FileExistsError`` a command raises, printed as
  ``mppi-leg: error: <message>`` on stderr, without a traceback;
- 3: a missing optional capability: a video without OpenGL or without imageio, a plot
  without matplotlib (:class:`Unavailable`, or a ``ModuleNotFoundError`` of those modules);
- 130: interrupted (Ctrl-C), after saving what there is;
- 1: a bug: any other exception, with its traceback.

Nothing outside this package imports it: it is the top layer (``options``: argument types
and shared options; ``output``: the output folder and its files; ``run``, ``replay``,
``sweep_command``, ``weights``, ``check_model``, ``biped``: the commands).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mppi_jax import provenance, runtime
from mppi_jax.cli.options import (
    EXIT_CODES,
    OPTIONAL_MODULES,
    USER_ERRORS,
    Unavailable,
    add_model,
    add_shared,
    finite_float,
    positive,
)
from mppi_jax.cli.replay import REPLAYED

__all__ = ["main", "build_parser", "version_text", "Unavailable", "EXIT_CODES", "USER_ERRORS"]

PLANTS = ("mujoco", "mjx")


def version_text() -> str:
    """What ``mppi-leg --version`` prints: mppi_jax's version, its stack's, the git commit."""
    v = provenance.package_versions()
    lines = [f"mppi_jax {v['mppi_jax']}"]
    for key, dist in (("jax", "jax"), ("jaxlib", "jaxlib"), ("mujoco", "mujoco")):
        lines.append(f"{dist} {v[key] or 'not installed'}")
    lines.append(f"mujoco-mjx {v['mujoco_mjx'] or 'not installed'}")
    lines.append(f"python {v['python']}")
    git = provenance.git_commit()
    if git is not None:
        lines.append(f"git {git['commit']}" + (" (uncommitted changes)" if git["dirty"] else ""))
    return "\n".join(lines)


class _Version(argparse.Action):
    """``--version``: prints :func:`version_text` as it is (argparse's own reflows it)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest, default=argparse.SUPPRESS, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        print(version_text())
        parser.exit()


def build_parser() -> argparse.ArgumentParser:
    """The ``mppi-leg`` argument parser."""
    from mppi_jax.robot import MODELS
    from mppi_jax.robots.planar_leg import SCENARIOS

    p = argparse.ArgumentParser(
        prog="mppi-leg",
        description="Whole-body MPPI control of a planar leg on a MuJoCo / MJX plant.",
    )
    p.add_argument(
        "--version", action=_Version, help="print the versions of mppi_jax and its stack"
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
    r.add_argument(
        "--plant",
        choices=PLANTS,
        default="mujoco",
        help="mujoco: MuJoCo's C plant, a host loop (Ctrl-C writes the ticks done); mjx: the "
        "episode one compiled MJX program (Ctrl-C loses it) [mujoco]",
    )
    r.add_argument(
        "--out",
        type=Path,
        default=Path("out"),
        metavar="DIR",
        help="output folder, checked before anything compiles; files DIR/<model>_<task>.*, "
        "or <model>_<task>-2.*, -3.*, ... when those exist [out/]",
    )
    r.add_argument(
        "--overwrite",
        action="store_true",
        help="write DIR/<model>_<task>.* even if a run's files of that name exist (replacing them)",
    )
    r.add_argument(
        "--video",
        action="store_true",
        help="also render an mp4 with the goal, reference, CoP and force drawn (needs OpenGL: "
        "without a display EGL or OSMesa is chosen; and the video extra: imageio, "
        "imageio-ffmpeg; checked before the run)",
    )
    r.add_argument(
        "--viewer",
        action="store_true",
        help="run in MuJoCo's viewer in real time (mujoco plant; needs a display): space "
        "pauses, -/= halve/double the speed, double-click the red sphere and ctrl+right-drag "
        "it to move the goal; closing the window ends the run (without --duration: runs until "
        "then, at most 600 s)",
    )
    r.add_argument("--seed", type=int, default=0, help="PRNG seed of the controller [0]")
    r.add_argument(
        "--governor",
        choices=("auto", "on", "off"),
        default="auto",
        help="reference governor of the goal tasks: auto (on for the rail leg, off for the "
        "free-pitch leg), on or off [auto]",
    )
    r.add_argument("--progress", action="store_true", help="print progress (mujoco plant)")
    r.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="FILE",
        help="replay a run: the settings of its JSON (DIR/<stem>.json), each overridden by "
        "the options given here; a warning if the model's XML or the versions differ",
    )
    # The options a run's JSON gives default to None, "not given": `run` resolves them from
    # the --config file, then from these defaults (cli.replay.apply_record).
    r.set_defaults(
        replay_defaults={d: r.get_default(d) for d in REPLAYED}, **dict.fromkeys(REPLAYED)
    )
    _add_sweep_parser(sub, MODELS, tuple(SCENARIOS))
    _add_weights_parser(sub, MODELS)
    c = sub.add_parser(
        "check-model",
        help="say what a model has, what is missing, and what mppi_jax.prepare_model infers",
        description="Read an MJCF file as the library would: its base, motors and torque "
        "limits, the foot, sole and stance that mppi_jax.prepare_model finds or infers, the "
        "plant step, the robot family that takes it and the defaults it gets. Exit 0 if the "
        "model is usable, 2 (with what to add) if not.",
    )
    c.add_argument("file", metavar="FILE", help="an MJCF file (or a shipped model's name)")
    c.add_argument("--foot-body", default=None, help="the body that stands on the ground")
    from mppi_jax.cli.biped import add_parser as _add_biped_parser

    _add_biped_parser(sub, MODELS)
    return p


def _add_weights_parser(sub, models) -> None:
    w = sub.add_parser(
        "weights",
        help="list every cost weight, cost setting and governor parameter with its default",
        description="Every cost weight (--weight NAME=V), cost setting and governor "
        "parameter (--setting NAME=V) of a model's task, with its default for that model "
        "and what it does; and the controller's defaults.",
    )
    add_model(w, models)
    w.add_argument(
        "--task",
        choices=("goal", "track"),
        default="goal",
        help="the kind of task: goal (reach, hold, unreachable-*, custom; with the governor's "
        "parameters) or track (track-*) [goal]",
    )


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
        help="only merge DIR/rows*.jsonl into DIR/merged.jsonl and DIR/rows.csv (and the report)",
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
    """Entry point of ``mppi-leg``: parses ``argv``, runs the command, maps its errors.

    Args:
      argv: arguments without the program name (default ``sys.argv[1:]``). None at all:
        the help is printed (exit 0). Options first (no command): the command is ``run``.

    Returns:
      The exit code: 0, 2, 3 or 130 (the module docstring). Bad arguments found by argparse
      exit via ``SystemExit(2)`` (``--help`` and ``--version``: ``SystemExit(0)``), with
      argparse's message naming the offending value; any exception other than those mapped
      propagates (exit 1 with its traceback).
    """
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv:
        parser.print_help()
        return EXIT_CODES["ok"]
    if argv[0].startswith("-") and argv[0] not in ("-h", "--help", "--version"):
        argv = ["run", *argv]  # `run` is the default command
    args = parser.parse_args(argv)
    try:
        return _command(args, parser)
    except KeyboardInterrupt:
        print("mppi-leg: interrupted", file=sys.stderr)
        return EXIT_CODES["interrupted"]
    except Unavailable as e:
        print(f"mppi-leg: {e}", file=sys.stderr)
        return EXIT_CODES["unavailable"]
    except ModuleNotFoundError as e:
        extra = OPTIONAL_MODULES.get((e.name or "").split(".")[0])
        if extra is None:
            raise
        print(
            f"mppi-leg: {e.name} is not installed: pip install 'mppi_jax[{extra}]'",
            file=sys.stderr,
        )
        return EXIT_CODES["unavailable"]
    except USER_ERRORS as e:
        print(f"mppi-leg: error: {_message(e)}", file=sys.stderr)
        return EXIT_CODES["usage"]


def _message(e: Exception) -> str:
    """An error's message; an OS error's as ``<file>: <reason>``."""
    if isinstance(e, OSError) and e.filename is not None and e.strerror:
        return f"{e.filename}: {e.strerror}"
    return str(e)


def _command(args, parser) -> int:
    if not getattr(args, "no_cpu_tuning", False):
        runtime.tune_cpu()  # before JAX starts its backend: XLA reads its flags once
    if args.command == "run":
        from mppi_jax.cli.run import run

        return run(args, parser)
    if args.command == "sweep":
        from mppi_jax.cli.sweep_command import sweep

        return sweep(args, parser)
    if args.command == "check-model":
        from mppi_jax.cli.check_model import check_model

        return check_model(args)
    if args.command == "biped":
        from mppi_jax.cli.biped import biped

        return biped(args)
    if args.command == "weights":
        from mppi_jax.cli.weights import weights

        return weights(args)
    parser.error(f"unknown command {args.command!r}")  # pragma: no cover
    return 2  # pragma: no cover
