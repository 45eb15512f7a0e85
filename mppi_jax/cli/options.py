"""The command line's contract (exit codes, errors), argument types and shared options."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

__all__ = [
    "EXIT_CODES",
    "USER_ERRORS",
    "OPTIONAL_MODULES",
    "Unavailable",
    "positive",
    "finite_float",
    "gain_list",
    "named_values",
    "add_shared",
    "read_json",
]

#: The exit codes of ``mppi-leg`` (see the module docstring).
EXIT_CODES = {"ok": 0, "bug": 1, "usage": 2, "unavailable": 3, "interrupted": 130}

#: What a command raises for a bad argument or input file (exit 2, the message only).
USER_ERRORS = (
    ValueError,
    FileNotFoundError,
    NotADirectoryError,
    IsADirectoryError,
    PermissionError,
    FileExistsError,
    BlockingIOError,  # a sweep folder locked by another sweep (sweep.FolderLocked)
)

#: Optional modules, and the extra of ``mppi_jax`` that installs each.
OPTIONAL_MODULES = {"matplotlib": "plot", "imageio": "video", "imageio_ffmpeg": "video"}


class Unavailable(Exception):
    """An optional capability a command needs is missing here (exit 3).

    The message says what is missing and how to get it (e.g. ``no video: ...``).
    """


def positive(kind):
    """An argparse type: a finite number of ``kind`` (int or float) > 0."""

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


def finite_float(s: str) -> float:
    """An argparse type: a finite float."""
    try:
        v = float(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number; got {s!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite; got {s!r}")
    return v


def model_arg(models):
    """An argparse type: a shipped model's name or an existing MJCF file."""

    def parse(s: str) -> str:
        if s in models:
            return s
        if Path(s).is_file():
            return str(Path(s).resolve())
        raise argparse.ArgumentTypeError(
            f"no model {s!r}: a shipped model ({', '.join(sorted(models))}) or an MJCF file"
        )

    parse.__name__ = "model"
    return parse


def add_model(p, models) -> None:
    """``--model NAME|FILE``."""
    p.add_argument(
        "--model",
        type=model_arg(models),
        default="planar_leg",
        metavar="MODEL",
        help=f"a shipped model ({', '.join(sorted(models))}) or an MJCF file, made ready by "
        "mppi_jax.prepare_model (mppi-leg check-model FILE says what it infers) [planar_leg]",
    )


def add_shared(p, models, many: bool) -> None:
    """The options ``run`` and ``sweep`` share; with ``many``, each takes one or more values."""
    n = {"nargs": "+"} if many else {}

    def one(v):
        return [v] if many else v

    vals = "values" if many else "value"
    add_model(p, models)
    p.add_argument(
        "--samples", type=positive(int), default=one(100), help="MPPI samples N [100]", **n
    )
    p.add_argument(
        "--horizon",
        type=positive(int),
        default=one(None),
        help="MPPI horizon T (default: the model's, 5 on the rail, 6 on a free-pitch base)",
        **n,
    )
    p.add_argument(
        "--sigma",
        type=positive(float),
        default=one(None),
        help="noise as a scale of the model's per-joint default noise: 1 is the defaults "
        "(0.05 of each torque limit; 0.015 on the free-pitch leg's hip), 0.5 half of them on "
        "every joint [1]",
        **n,
    )
    p.add_argument(
        "--temperature",
        type=positive(float),
        default=one(None),
        help="MPPI lambda, relative to the spread of the sample costs [the model's: 0.5; "
        "0.1 on the free-pitch leg]",
        **n,
    )
    for flag, what in (("--kp", "Eq 4 Kp [30,30,15]"), ("--kd", "Eq 4 Kd [1,1,0.5]")):
        p.add_argument(
            flag,
            type=gain_list,
            default=None,
            metavar=flag[2:].upper(),
            help=f"{what}: a number (all joints) or one per joint, comma-separated",
            **n,
        )
    meta = "NAME=V1,V2" if many else "NAME=V"
    p.add_argument(
        "--weight",
        action="append",
        type=named_values,
        default=[],
        metavar=meta,
        help=f"a cost-term weight, {vals} (repeatable; robots/planar_leg/defaults.py's "
        "WEIGHTS), e.g. capture=5000",
    )
    p.add_argument(
        "--setting",
        action="append",
        type=named_values,
        default=[],
        metavar=meta,
        help=f"a cost setting or a governor parameter, {vals} (repeatable; defaults.py's "
        "SETTINGS, governor.py's GOVERNOR_PARAMS), e.g. max_speed=0.1",
    )
    p.add_argument(
        "--weighting",
        choices=("trajectory", "per_step"),
        default="trajectory",
        help="MPPI weights: trajectory (standard) or per_step (the poster's Eq 1) [trajectory]",
    )
    p.add_argument(
        "--zmp",
        choices=("smooth", "indicator"),
        default="smooth",
        help="ZMP cost: smooth distance, or the poster's 1000 * 1[outside] [smooth]",
    )
    p.add_argument(
        "--no-cpu-tuning",
        action="store_true",
        help="keep XLA's default CPU threading (see mppi_jax.runtime; default: tuned)",
    )


def gain_list(s: str):
    """An argparse type: a gain >= 0, or comma-separated gains (one per joint)."""
    try:
        v = [float(x) for x in s.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a number or comma-separated numbers; got {s!r}"
        ) from None
    if not all(math.isfinite(x) and x >= 0 for x in v):
        raise argparse.ArgumentTypeError(f"gains must be finite and >= 0; got {s!r}")
    return v[0] if len(v) == 1 else tuple(v)


def named_values(s: str):
    """An argparse type: ``NAME=V1,V2,...`` -> ``(name, [values])``."""
    name, sep, vals = s.partition("=")
    if not sep or not vals:
        raise argparse.ArgumentTypeError(f"expected NAME=V1,V2,...; got {s!r}")
    try:
        v = [float(x) for x in vals.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers after {name}=; got {s!r}") from None
    return name.strip(), v


def read_json(path, flag: str, kind: type, what: str):
    """The JSON document of the file ``path`` (given as ``flag``), which must be a ``kind``.

    Args:
      path: the file.
      flag: the option that named it, for the messages (e.g. ``"--configs"``).
      kind: ``dict`` or ``list``: what the document must be.
      what: what it is, for the messages (e.g. "a JSON list of configuration dicts").

    Raises:
      FileNotFoundError: if there is no such file.
      PermissionError: if it cannot be read.
      ValueError: if it is a folder, not UTF-8, not JSON (naming the line and column) or not
        a ``kind``; each naming the file.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileNotFoundError(f"{flag} {path}: no such file.") from None
    except IsADirectoryError:
        raise ValueError(f"{flag} {path} is a folder, not {what}.") from None
    except PermissionError:
        raise PermissionError(f"{flag} {path}: permission denied.") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"{flag} {path}: not UTF-8 text ({e.reason} at byte {e.start}).") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(
            f"{flag} {path}: not valid JSON: {e.msg} at line {e.lineno} column {e.colno}."
        ) from None
    if not isinstance(doc, kind):
        raise ValueError(f"{flag} {path}: expected {what}, got a {type(doc).__name__}.")
    return doc
