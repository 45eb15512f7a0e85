"""``mppi-leg run --config FILE``: a run's JSON read back as the settings of a new run.

A run's JSON (:func:`mppi_jax.cli.run.run` writes it) holds the run's full effective
configuration. :func:`read_record` reads and checks it; :func:`apply_record` fills every
option the command line did not give from it (the options given win); what is left takes
the command's defaults. :func:`provenance_notes` says what differs from the recorded run
(the model's XML, the package versions, the git commit): a replay on a changed model or
stack runs, with a warning, as its numbers may then differ.
"""

from __future__ import annotations

from pathlib import Path

from mppi_jax.cli.options import read_json

__all__ = ["REPLAYED", "read_record", "apply_record", "provenance_notes"]

#: The ``run`` options a run's JSON gives (their ``argparse`` dests): the parser's defaults
#: for them are None, "not given", and :func:`apply_record` resolves them.
REPLAYED = (
    "model",
    "task",
    "goal",
    "duration",
    "plant",
    "samples",
    "horizon",
    "sigma",
    "temperature",
    "kp",
    "kd",
    "weight",
    "setting",
    "weighting",
    "zmp",
    "governor",
    "seed",
)

_CHOICES = {
    "plant": ("mujoco", "mjx"),
    "weighting": ("trajectory", "per_step"),
    "zmp": ("smooth", "indicator"),
    "governor": ("auto", "on", "off"),
}


def _number(v) -> float | None:
    """A recorded number (``"inf"``/``"-inf"`` as the JSON file writes them); None if not one."""
    if isinstance(v, str) and v in ("inf", "-inf"):
        return float(v)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return float(v)


def read_record(path) -> dict:
    """The run's record in the JSON file ``path``, its fields checked.

    Raises:
      FileNotFoundError: if there is no such file.
      ValueError: if it is a folder, not JSON, not an object, or a field that a replay
        reads is missing or of the wrong kind (naming the file and the field).
    """
    from mppi_jax.robot import MODELS
    from mppi_jax.robots.planar_leg import SCENARIOS

    path = Path(path)
    rec = read_json(path, "--config", dict, "a run's JSON object")

    def bad(key, what):
        return ValueError(f"--config {path}: {key}={rec.get(key)!r} {what}.")

    for key in ("model", "task"):
        if key not in rec:
            raise ValueError(f"--config {path}: no {key!r}: not a run's JSON (mppi-leg run).")
    if not isinstance(rec["model"], str) or not (
        rec["model"] in MODELS or Path(rec["model"]).is_file()
    ):
        raise bad("model", f"is neither a shipped model (one of {sorted(MODELS)}) nor a file")
    if rec["task"] not in SCENARIOS:
        raise bad("task", f"is not a named task (one of {list(SCENARIOS)})")
    for key, choices in _CHOICES.items():
        if key in rec and rec[key] not in choices:
            raise bad(key, f"is not one of {list(choices)}")
    for key in ("samples", "horizon", "seed"):
        v = rec.get(key)
        if key in rec and (isinstance(v, bool) or not isinstance(v, int)):
            raise bad(key, "must be an integer")
    for key in ("duration", "temperature"):
        if key in rec and _number(rec[key]) is None:
            raise bad(key, "must be a number")
    for key in ("sigma", "kp", "kd"):
        v = rec.get(key)
        if key in rec and not (
            isinstance(v, list) and v and all(_number(x) is not None for x in v)
        ):
            raise bad(key, "must be a list of numbers, one per actuator")
    for key in ("weights", "settings", "governor_params", "task_params"):
        v = rec.get(key)
        if v is not None and not isinstance(v, dict):
            raise bad(key, "must be an object (name: value)")
        if v is not None and key != "task_params":
            for name, x in v.items():
                if _number(x) is None:
                    raise ValueError(f"--config {path}: {key} {name}={x!r} is not a number.")
    return rec


def _numbers(d) -> dict:
    return {k: _number(v) for k, v in (d or {}).items()}


def apply_record(args, record: dict | None) -> dict:
    """Fills the options of ``args`` that were not given from ``record``, then the defaults.

    ``args`` is ``run``'s namespace, whose :data:`REPLAYED` options are None where the
    command line did not give them, and whose ``replay_defaults`` holds the parser's
    defaults. An option given on the command line keeps its value; one the record has takes
    the recorded value; the rest their defaults. The recorded per-joint ``sigma``, the
    weights, settings, governor parameters and the task's parameters are returned (the
    command line's ``--sigma`` is a scale of the model's defaults, ``--weight`` and
    ``--setting`` override single names).

    Returns:
      ``{"sigma": [...] or None, "sigma_scale": float or None, "weights": {...},
      "settings": {...}, "task_params": {...} or None}``: what the record adds beyond the
      options; None and empty without a record, or where the command line overrides it
      (the task's parameters: when ``--model``, ``--task`` or ``--goal`` is given, they are
      those of the task named, recomputed).
    """
    defaults = args.replay_defaults
    out = {"sigma": None, "sigma_scale": None, "weights": {}, "settings": {}, "task_params": None}
    if record is not None:
        given = {d for d in REPLAYED if getattr(args, d) is not None}
        rec = dict(record)
        if "task" not in given and "task_params" in rec and rec["task"] == "custom":
            goal = (rec["task_params"] or {}).get("goal")
            rec["goal"] = goal if goal is None else [float(v) for v in goal]
        for key in ("kp", "kd"):
            if key in rec:
                rec[key] = tuple(_number(v) for v in rec[key])
        for key in ("duration", "temperature"):
            if key in rec:
                rec[key] = _number(rec[key])
        if rec.get("governor") == "auto":
            rec.pop("governor")
        for d in REPLAYED:
            if d not in given and d not in ("sigma", "weight", "setting") and d in rec:
                setattr(args, d, rec[d])
        if "sigma" not in given and "sigma" in rec:
            out["sigma"] = [_number(v) for v in rec["sigma"]]
            out["sigma_scale"] = _number(rec.get("sigma_scale"))
        out["weights"] = _numbers(rec.get("weights"))
        out["settings"] = {**_numbers(rec.get("settings")), **_numbers(rec.get("governor_params"))}
        if not given & {"model", "task", "goal"}:
            out["task_params"] = rec.get("task_params")
    for d in REPLAYED:
        if getattr(args, d) is None:
            setattr(args, d, defaults[d])
    return out


def provenance_notes(record: dict, model_sha256: str, versions: dict, git: dict | None) -> list:
    """What differs between the recorded run and this one, one sentence each.

    The model's XML (its SHA-256), the versions of the packages both recorded, and the git
    commits where both are known. Empty when nothing recorded differs.
    """
    notes = []
    old = record.get("model_sha256")
    if old is not None and old != model_sha256:
        notes.append(
            f"the model {record['model']!r} is not the recorded run's: its XML's sha256 was "
            f"{old[:12]}..., it is {model_sha256[:12]}... now"
        )
    rv = record.get("versions") or {}
    changed = [
        f"{k} {rv[k]} -> {versions[k]}"
        for k in versions
        if rv.get(k) is not None and versions[k] is not None and rv[k] != versions[k]
    ]
    if changed:
        notes.append("other versions than the recorded run's: " + ", ".join(changed))
    rg = record.get("git") or {}
    if git is not None and rg.get("commit") and rg["commit"] != git["commit"]:
        notes.append(f"another commit: {rg['commit'][:12]} recorded, {git['commit'][:12]} now")
    if rg.get("dirty"):
        notes.append("the recorded run had uncommitted changes in its checkout")
    return notes
