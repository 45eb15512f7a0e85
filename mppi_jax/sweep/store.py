"""A sweep's folder: its files, reading and merging the rows (a run: :mod:`.session`).

Files of a folder ``DIR`` (what survives what):

- ``rows.jsonl`` (one process) or ``rows-p<i>.jsonl`` (process ``i`` of a multi-process
  sweep): the source of truth, one JSON line per finished episode keyed by
  :meth:`EpisodeConfig.key` (a hash of the configuration). Only ever appended to, as each
  row is ready, and fsynced after each chunk: a kill loses at most the chunk in flight. A
  rerun into the folder skips the keys already there; a last line left incomplete by a kill
  is closed with a newline before new rows are appended.
- ``merged.jsonl`` and ``rows.csv``: the merged table (every source's rows and the previous
  table's, de-duplicated by key, in the sweep's order), written at the end of a sweep and by
  :func:`merge`; ``meta.json`` (and ``meta-p<i>.json`` per process): the list of the runs
  that wrote into the folder; ``summary.txt`` and the PNGs of the report. Each is replaced
  whole (temporary file, fsync, rename): an interruption leaves the old version.
- ``rows.rejected.jsonl``: lines of the sources that do not parse or are not rows
  (:func:`mppi_jax.sweep.columns.row_problem`: a stub, a foreign or damaged line), appended
  once each with the file, the line and the reason; they are skipped with a warning, never
  fatal.
- ``.sweep.lock``: :func:`mppi_jax.files.lock`. A sweep or a merge holds it
  exclusively while it works; another sweep or merge on the folder is refused at once
  (:class:`mppi_jax.files.FolderLocked`, naming the holder's pid), or waits up to
  ``lock_wait_s`` / ``wait_s`` seconds. The processes of one multi-process sweep share it
  (each holds its own ``.sweep-p<i>.lock`` exclusively).

Under ``jax.distributed.initialize`` (one process per host) process ``i`` of ``n`` takes the
configurations ``i, i + n, ...`` of the list, runs them on its own devices (no cross-process
collective) and appends to its own ``rows-p<i>.jsonl``; at the end the processes meet at a
barrier of JAX's coordination service, send their rows to process 0 through its key-value
store, and process 0 writes the merged table (:func:`merge` does the same from the part
files on disk).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import platform
import re
import time
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import NamedTuple

import jax

from mppi_jax.files import (
    LineAppender,
    atomic_open,
    check_folder,
    dumps,
    lock,
    remove_stale_temporaries,
)
from mppi_jax.provenance import git_commit, package_versions
from mppi_jax.sweep.columns import COLUMNS, row_problem
from mppi_jax.sweep.report import report

__all__ = [
    "MERGED",
    "META",
    "REJECTED",
    "TABLE",
    "RowsSkipped",
    "SweepResult",
    "merge",
    "read_rows",
    "note_problems",
    "now",
    "scan",
    "sort_rows",
    "write_table",
    "source_files",
    "versions",
]

#: The merged table, JSON lines (replaced whole).
MERGED = "merged.jsonl"
#: The merged table, CSV (replaced whole).
TABLE = "rows.csv"
#: Lines of the sources that are not rows, kept aside (appended).
REJECTED = "rows.rejected.jsonl"
#: The folder's list of runs (replaced whole).
META = "meta.json"
_SOURCE = re.compile(r"rows(-p[0-9]+)?\.jsonl")
_KEY_FIRST = re.compile(rb'\{"key": "([0-9a-f]{16})"')  # how a row written here starts


class RowsSkipped(UserWarning):
    """Lines of a rows file were skipped (they do not parse or are not rows)."""


class SweepResult(NamedTuple):
    """What :func:`run_sweep` did.

    Attributes:
      rows: every row of this process's share (resumed ones included), in list order.
      new_rows: how many episodes this call ran and wrote.
      skipped: how many were already in the folder.
      out: the output folder.
      merged: the merged rows (process 0 of a multi-process sweep, or a single process;
        None on the other processes).
    """

    rows: list
    new_rows: int
    skipped: int
    out: Path
    merged: list | None


def now() -> str:
    """The UTC time, ISO 8601 to the second (the run records' clock)."""
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def source_files(out) -> list[Path]:
    """The rows files (the source of truth) in ``out``: ``rows.jsonl``, ``rows-p<i>.jsonl``."""
    out = Path(out)
    if not out.is_dir():
        return []
    return sorted(p for p in out.iterdir() if _SOURCE.fullmatch(p.name) and p.is_file())


def _no_constant(name: str) -> None:
    """``NaN``, ``Infinity`` and ``-Infinity`` in a foreign line are read as None."""
    return None


def _parse(path: Path, skip: set | None = None) -> tuple[list[dict], list[dict]]:
    """The rows of a JSON-lines file, and its lines that are not rows (with the reason).

    A last line without its newline is a write in progress or one a kill cut short: a
    complete row there counts; anything else is reported as ``incomplete`` (not kept aside:
    it may still be being written). Lines that start as a row of a key in ``skip`` are
    passed over unparsed.
    """
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return [], []
    rows, problems = [], []
    offset = 0
    lines = data.split(b"\n")
    for n, raw in enumerate(lines, start=1):
        last = n == len(lines)
        at = offset
        offset += len(raw) + 1
        if not raw.strip():
            continue
        if skip and (m := _KEY_FIRST.match(raw)) and m.group(1).decode() in skip:
            continue
        try:
            row = json.loads(raw, parse_constant=_no_constant)
            why = row_problem(row)
        except (ValueError, RecursionError):  # UnicodeDecodeError is a ValueError
            row, why = None, "not JSON"
        if why is None:
            rows.append(row)
            continue
        problems.append(
            {
                "file": path.name,
                "line": n,
                "offset": at,
                "reason": "incomplete last line" if last else why,
                "text": raw.decode("utf-8", "replace"),
                "incomplete": last,
            }
        )
    return rows, problems


def _warn(where, problems: list[dict], kept: bool) -> None:
    if not problems:
        return
    first = "; ".join(f"{p['file']} line {p['line']}: {p['reason']}" for p in problems[:3])
    more = f"; and {len(problems) - 3} more" if len(problems) > 3 else ""
    fate = f", kept in {REJECTED}" if kept else ""
    warnings.warn(
        f"{where}: skipped {len(problems)} line(s) that are not sweep rows ({first}{more}){fate}.",
        RowsSkipped,
        stacklevel=3,
    )


def read_rows(path) -> list[dict]:
    """The rows of a JSON-lines rows file (none if it does not exist).

    Lines that do not parse or are not rows (:func:`mppi_jax.sweep.columns.row_problem`,
    e.g. a last line an interruption cut short) are skipped with a :class:`RowsSkipped`
    warning; :func:`merge` and :func:`run_sweep` also keep them in ``rows.rejected.jsonl``.
    """
    path = Path(path)
    rows, problems = _parse(path)
    _warn(path, problems, kept=False)
    return rows


def _identity(p: dict) -> tuple:
    return p["file"], p["offset"], hashlib.sha256(p["text"].encode()).hexdigest()


def note_problems(out: Path, problems: list[dict], keep: bool) -> None:
    """Keeps the new complete bad lines in :data:`REJECTED` (if ``keep``) and warns of them.

    Lines already kept there are passed over in silence.
    """
    known = set()
    if problems:
        for r in _parse_plain(out / REJECTED):
            if {"file", "offset", "text"} <= set(r):
                known.add(_identity(r))
    new = [p for p in problems if _identity(p) not in known]
    if not new:
        return
    whole = [p for p in new if not p["incomplete"]]
    if keep and whole:
        with LineAppender(out / REJECTED) as f:
            f.write(
                dumps({k: v for k, v in p.items() if k != "incomplete"} | {"kept": now()})
                for p in whole
            )
    _warn(out, new, kept=keep and bool(whole))


def _parse_plain(path: Path) -> list[dict]:
    """The JSON objects of a JSON-lines file (anything else ignored)."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return []
    out = []
    for raw in data.split(b"\n"):
        try:
            r = json.loads(raw)
        except ValueError:
            continue
        if isinstance(r, dict):
            out.append(r)
    return out


def scan(out: Path) -> tuple[list[dict], list[dict]]:
    """Every row of the folder (the sources, then the merged table) and the bad lines."""
    rows, problems = [], []
    for p in source_files(out):
        r, bad = _parse(p)
        rows += r
        problems += bad
    # The table's rows that no source holds (e.g. other hosts' on a multi-host sweep's
    # process 0); those of a known key are not even parsed.
    r, bad = _parse(out / MERGED, skip={row["key"] for row in rows})
    return rows + r, problems + bad


def _csv_text(rows: Iterable[dict], header: bool) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    if header:
        w.writerow(COLUMNS)
    w.writerows([("" if (v := r.get(k)) is None else v) for k in COLUMNS] for r in rows)
    return buf.getvalue()


def write_table(out: Path, rows: list[dict]) -> None:
    """Replaces the merged table (``merged.jsonl``, ``rows.csv``) by ``rows``."""
    block = 2048
    with atomic_open(out / MERGED) as f:
        for lo in range(0, len(rows), block):
            f.write("".join(dumps(r) + "\n" for r in rows[lo : lo + block]).encode())
    with atomic_open(out / TABLE) as f:
        f.write(_csv_text([], header=True).encode())
        for lo in range(0, len(rows), block):
            f.write(_csv_text(rows[lo : lo + block], header=False).encode())


def sort_rows(rows: Iterable[dict]) -> list[dict]:
    """Rows de-duplicated by key (the first kept), in the sweep's order (their index)."""
    by_key = {}
    for r in rows:
        by_key.setdefault(r["key"], r)
    return sorted(by_key.values(), key=lambda r: (r["index"], r["key"]))


def versions() -> dict:
    """Versions of the stack, the git commit and the devices (recorded in ``meta.json``).

    :func:`mppi_jax.provenance.package_versions`, ``git``
    (:func:`mppi_jax.provenance.git_commit`), and the platform and devices.
    """
    devs = jax.local_devices()
    return {
        **package_versions(),
        "git": git_commit(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "backend": jax.default_backend(),
        "local_devices": [f"{d.platform}:{getattr(d, 'device_kind', '')}:{d.id}" for d in devs],
        "device_count": jax.device_count(),
        "process_index": jax.process_index(),
        "process_count": jax.process_count(),
    }


def _merge_locked(out: Path) -> list[dict]:
    """Merges the folder's rows into the table; the caller holds the lock."""
    rows, problems = scan(out)
    note_problems(out, problems, keep=True)
    merged = sort_rows(rows)
    write_table(out, merged)
    return merged


def merge(out, *, plots: bool = False, wait_s: float = 0.0) -> list[dict]:
    """Merges the rows files of ``out`` into its table ``merged.jsonl`` / ``rows.csv``.

    The sources (``rows.jsonl``, ``rows-p<i>.jsonl``) and the table already there are read,
    never written; rows are de-duplicated by key (the first found wins) and ordered by
    their index in the sweep's list; lines that are not rows are skipped with a warning and
    kept in ``rows.rejected.jsonl``. Use it after copying the part files of a multi-host
    sweep (``rows-p<i>.jsonl``) into one folder when the hosts do not share a file system.
    It holds the folder's lock: it does not run while a sweep writes there.

    Args:
      out: the sweep folder.
      plots: also write the report (:func:`mppi_jax.sweep.report`).
      wait_s: how long to wait for a sweep that holds the folder [s]; 0: refuse at once.

    Returns:
      The merged rows.

    Raises:
      FileNotFoundError: if ``out`` does not exist.
      NotADirectoryError: if it is not a folder.
      FolderLocked: if a sweep or another merge holds the folder (after ``wait_s``).
    """
    out = Path(out)
    if not out.exists():
        raise FileNotFoundError(f"the sweep folder {out} does not exist.")
    check_folder(out)
    with lock(out, wait_s=wait_s, what="a merge"):
        remove_stale_temporaries(out)
        rows = _merge_locked(out)
        if plots and rows:
            report(rows, out)
    return rows
