"""A sweep's folder: the rows files, resume by key, the multi-process gather, and run_sweep.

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
- ``.sweep.lock``: :func:`mppi_jax.sweep.files.lock`. A sweep or a merge holds it
  exclusively while it works; another sweep or merge on the folder is refused at once
  (:class:`mppi_jax.sweep.files.FolderLocked`, naming the holder's pid), or waits up to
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

import contextlib
import csv
import hashlib
import io
import json
import math
import numbers
import os
import platform
import re
import socket
import sys
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import NamedTuple

import jax

from mppi_jax.sweep.columns import COLUMNS, row_problem
from mppi_jax.sweep.config import EpisodeConfig, check_unique
from mppi_jax.sweep.files import (
    LineAppender,
    atomic_open,
    check_folder,
    dumps,
    lock,
    remove_stale_temporaries,
    write_atomic,
)
from mppi_jax.sweep.report import report
from mppi_jax.sweep.run import run_configs

__all__ = [
    "MERGED",
    "META",
    "REJECTED",
    "TABLE",
    "RowsSkipped",
    "SweepResult",
    "merge",
    "read_rows",
    "run_sweep",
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


def _now() -> str:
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


def _note_problems(out: Path, problems: list[dict], keep: bool) -> None:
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
                dumps({k: v for k, v in p.items() if k != "incomplete"} | {"kept": _now()})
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


def _scan(out: Path) -> tuple[list[dict], list[dict]]:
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


def _write_table(out: Path, rows: list[dict]) -> None:
    """Replaces the merged table (``merged.jsonl``, ``rows.csv``) by ``rows``."""
    block = 2048
    with atomic_open(out / MERGED) as f:
        for lo in range(0, len(rows), block):
            f.write("".join(dumps(r) + "\n" for r in rows[lo : lo + block]).encode())
    with atomic_open(out / TABLE) as f:
        f.write(_csv_text([], header=True).encode())
        for lo in range(0, len(rows), block):
            f.write(_csv_text(rows[lo : lo + block], header=False).encode())


def _sort_rows(rows: Iterable[dict]) -> list[dict]:
    by_key = {}
    for r in rows:
        by_key.setdefault(r["key"], r)
    return sorted(by_key.values(), key=lambda r: (r["index"], r["key"]))


def versions() -> dict:
    """Versions of the stack and the devices (recorded in ``meta.json``)."""
    from importlib import metadata

    import mujoco

    import mppi_jax

    def ver(dist):
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return None

    devs = jax.local_devices()
    return {
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": ver("jaxlib"),
        "mujoco": mujoco.__version__,
        "mujoco_mjx": ver("mujoco-mjx"),
        "mppi_jax": mppi_jax.__version__,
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
    rows, problems = _scan(out)
    _note_problems(out, problems, keep=True)
    merged = _sort_rows(rows)
    _write_table(out, merged)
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


def _read_meta(path: Path) -> dict:
    """The folder's meta data (``{"columns": ..., "runs": [...]}``); an old one converted."""
    doc = {"columns": list(COLUMNS), "runs": []}
    try:
        text = path.read_text()
    except FileNotFoundError:
        return doc
    try:
        old = json.loads(text)
        if not isinstance(old, dict):
            raise ValueError("not a JSON object")
    except ValueError as e:
        keep = path.with_name(path.name + ".unreadable")
        write_atomic(keep, text)
        warnings.warn(
            f"{path} is not readable JSON ({e}): kept as {keep.name}; a new list of runs starts.",
            RowsSkipped,
            stacklevel=3,
        )
        return doc
    if isinstance(old.get("runs"), list):
        doc["runs"] = old["runs"]
    else:  # one run's meta data, as older versions wrote it
        doc["runs"] = [dict(old, status="unknown (written by an older version)")]
    return doc


class _RunLog:
    """This run's record in a meta file's list of runs, rewritten whole at each change.

    Records still ``"running"`` when the file is opened belong to runs that were killed
    (the caller holds the lock that a live one would hold): they are marked so.
    """

    def __init__(self, path: Path, record: dict):
        self.path = path
        self.doc = _read_meta(path)
        for r in self.doc["runs"]:
            if isinstance(r, dict) and r.get("status") == "running":
                r["status"] = "killed (no end recorded)"
        self.record = record
        self.doc["runs"].append(record)
        self.save()

    def update(self, **fields) -> None:
        self.record.update(fields)
        self.save()

    def save(self) -> None:
        write_atomic(self.path, dumps(self.doc, indent=2) + "\n")


def _configurations(configs: Sequence[EpisodeConfig]) -> dict:
    """A run's configurations in brief: how many, a digest of their keys, the compile groups."""
    groups: dict = {}
    for c in configs:
        groups[c.static()] = groups.get(c.static(), 0) + 1
    fields = ("model", "samples", "horizon", "duration", "weighting", "zmp", "kind")
    return {
        "count": len(configs),
        "keys_sha256": hashlib.sha256("".join(c.key() for c in configs).encode()).hexdigest(),
        "groups": [dict(zip(fields, k), episodes=n) for k, n in groups.items()],
    }


def _kv_client():
    try:
        from jax._src import distributed

        return distributed.global_state.client
    except (ImportError, AttributeError):  # pragma: no cover - depends on the jax version
        return None


def _gather_to_zero(payload: dict, tag: str, timeout_s: float) -> list[dict] | None:
    """Sends every process's ``payload`` (its rows and counts) to process 0.

    Through the coordination service's key-value store. Returns the payloads on process 0
    (in process order), None elsewhere. Uses no device collective (CPU multi-process
    collectives need gloo and time out when processes finish far apart).
    """
    client = _kv_client()
    pid, n = jax.process_index(), jax.process_count()
    if client is None:
        raise RuntimeError(
            "this jax has no coordination-service client (jax._src.distributed); merge the "
            "part files with `mppi-leg sweep --merge-only --out DIR` instead."
        )
    ms = int(timeout_s * 1000)
    client.key_value_set(f"mppi_sweep/{tag}/rows/{pid}", dumps(payload))
    gathered = None
    if pid == 0:
        gathered = [payload]
        for i in range(1, n):
            gathered.append(
                json.loads(client.blocking_key_value_get(f"mppi_sweep/{tag}/rows/{i}", ms))
            )
    client.wait_at_barrier(f"mppi_sweep/{tag}/done", ms)
    return gathered


class _Progress:
    """A plain-text progress bar on stderr (carriage returns on a terminal, else lines)."""

    def __init__(self, total: int, done: int, enabled: bool):
        self.total, self.done, self.enabled = total, done, enabled
        self.t0 = time.perf_counter()
        self.new = 0
        self.tty = enabled and sys.stderr.isatty()
        self.show("start")

    def update(self, k: int, note: str = "") -> None:
        self.done += k
        self.new += k
        self.show(note)

    def show(self, note: str) -> None:
        if not self.enabled:
            return
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(round(30 * frac))
        el = time.perf_counter() - self.t0
        rate = self.new / el if el > 0 and self.new else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        eta_s = f"eta {eta:5.0f} s" if math.isfinite(eta) else "eta    ? s"
        line = f"sweep [{bar:<30}] {self.done}/{self.total}  {rate:6.2f} ep/s  {eta_s}  {note}"
        sys.stderr.write(("\r" + line) if self.tty else line + "\n")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            sys.stderr.write("\n")


class _Stop(Exception):
    """Raised inside the row callback when ``limit`` rows have been written."""


_RUNS = {"n": 0}  # run_sweep calls in this process (the processes call it in step)


def run_sweep(
    configs: Sequence[EpisodeConfig],
    out,
    *,
    chunk: int | None = None,
    devices: Sequence | None = None,
    limit: int | None = None,
    on_row: Callable[[dict], None] | None = None,
    progress: bool = True,
    plots: bool = False,
    merge_timeout_s: float = 24 * 3600.0,
    lock_wait_s: float = 0.0,
) -> SweepResult:
    """Runs a sweep into the folder ``out``, resuming from the rows already there.

    Appends one row per episode to ``out/rows.jsonl`` as each chunk finishes (process ``i``
    of several: ``rows-p<i>.jsonl``), records the run in ``out/meta.json`` (versions,
    devices, configurations, new rows, how it ended; process ``i``: ``meta-p<i>.json``),
    and at the end writes the merged table ``merged.jsonl`` / ``rows.csv`` (a single
    process, or process 0) and with ``plots`` :func:`mppi_jax.sweep.report`'s PNGs and
    ``summary.txt``. The folder's lock is held throughout (see the module's notes).

    Args:
      configs: the episodes (:func:`mppi_jax.sweep.grid`,
        :func:`mppi_jax.sweep.configs_from_dicts`).
      out: output folder (created).
      chunk: episodes per compiled call (see :func:`mppi_jax.sweep.run_configs`).
      devices: this process's mesh devices (default all local devices).
      limit: stop after this many new episodes have been written (an interruption, for
        tests and for budgeted runs); rows beyond it in the last chunk are discarded.
      on_row: called after each row is written (an exception from it stops the sweep; the
        rows written so far stay).
      progress: show a progress bar on stderr.
      plots: write the report's PNGs and summary (process 0; PNGs need matplotlib).
      merge_timeout_s: how long process 0 waits for the others' rows.
      lock_wait_s: how long to wait for another sweep or merge that holds the folder [s];
        0 (the default): refuse at once.

    Returns:
      A :class:`SweepResult`.

    Raises:
      ValueError: on an empty list, duplicate configurations (naming them), a bad chunk /
        limit, or a chunk that would not fit a device's memory; all before any compile.
      NotADirectoryError: if ``out`` exists and is not a folder.
      PermissionError: if ``out`` cannot be made or written to.
      FolderLocked: if another sweep or a merge holds ``out`` (after ``lock_wait_s``).
    """
    started = _now()
    configs = list(configs)
    if not configs:
        raise ValueError(
            "no configurations: the sweep is empty (give at least one value per axis of the grid)."
        )
    check_unique(configs)
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 0):
        raise ValueError(f"limit={limit!r} must be an integer >= 0 (or None: no limit).")
    if chunk is not None and (
        isinstance(chunk, bool) or not isinstance(chunk, numbers.Integral) or chunk <= 0
    ):
        raise ValueError(f"chunk={chunk!r} must be a positive integer (e.g. chunk=32).")
    out = check_folder(out)
    pid, n_proc = jax.process_index(), jax.process_count()
    stem = "rows" if n_proc == 1 else f"rows-p{pid}"
    mine = [c for i, c in enumerate(configs) if i % n_proc == pid]
    with contextlib.ExitStack() as held:
        if n_proc == 1:
            held.enter_context(lock(out, wait_s=lock_wait_s, what="a sweep"))
            remove_stale_temporaries(out)
        else:
            what = f"process {pid} of a {n_proc}-process sweep"
            held.enter_context(lock(out, shared=True, wait_s=lock_wait_s, what=what))
            held.enter_context(lock(out, name=f".sweep-p{pid}.lock", wait_s=lock_wait_s, what=what))
        options = dict(chunk=chunk, devices=devices, limit=limit, on_row=on_row)
        return _run_locked(
            configs, mine, out, stem, started, options, progress, plots, merge_timeout_s
        )


def _run_locked(
    configs, mine, out, stem, started, options, progress, plots, timeout_s
) -> SweepResult:
    """:func:`run_sweep` once the folder's lock is held (``options``: its run options)."""
    chunk, devices, limit, on_row = (options[k] for k in ("chunk", "devices", "limit", "on_row"))
    pid, n_proc = jax.process_index(), jax.process_count()
    keep = n_proc == 1 or pid == 0  # who keeps bad lines aside (one writer of that file)
    jf = LineAppender(out / f"{stem}.jsonl")  # closes a line a kill left incomplete
    try:
        # Resume: every row already in the folder, from any process and the merged table.
        found, problems = _scan(out)
        _note_problems(out, problems, keep)
        done = {r["key"] for r in found}
        todo = [c for c in mine if c.key() not in done]
        group_sizes: dict = {}
        for c in mine:
            group_sizes[c.static()] = group_sizes.get(c.static(), 0) + 1
        vers = versions()
        record = {
            "started": started,
            "ended": None,
            "status": "running",
            "command": list(sys.argv),
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "process_index": pid,
            "process_count": n_proc,
            "versions": vers,
            "episodes": len(configs),
            "share": len(mine),
            "configurations": _configurations(mine),
            "skipped": len(mine) - len(todo),
            "new_rows": 0,
        }
        logs = [_RunLog(out / (META if n_proc == 1 else f"meta-p{pid}.json"), record)]
        if n_proc > 1 and pid == 0:
            logs.append(
                _RunLog(
                    out / META,
                    dict(record, share=len(configs), configurations=_configurations(configs)),
                )
            )

        bar = _Progress(len(mine), len(mine) - len(todo), progress)
        written = {"n": 0}
        new = []

        def on_chunk(rows):
            try:
                for r in rows:
                    if limit is not None and written["n"] >= limit:
                        raise _Stop
                    jf.write([dumps(r)])
                    new.append(r)
                    written["n"] += 1
                    bar.update(1, f"N={r['samples']} T={r['horizon']}")
                    if on_row is not None:
                        on_row(r)
            finally:
                jf.sync()
            if limit is not None and written["n"] >= limit:
                raise _Stop

        status = "running"
        try:
            if todo and limit == 0:
                raise _Stop
            if todo:
                run_configs(
                    todo, chunk=chunk, devices=devices, on_chunk=on_chunk, group_sizes=group_sizes
                )
            status = "complete"
        except _Stop:
            status = "complete" if len(new) == len(todo) else "stopped at the limit"
        except KeyboardInterrupt:
            status = "interrupted (KeyboardInterrupt)"
            raise
        except BaseException as e:
            status = f"error: {type(e).__name__}: {e}"[:400]
            raise
        finally:
            jf.close()
            bar.close()
            for log in logs:  # meta.json of several processes: completed after the gather
                log.update(ended=_now(), status=status, new_rows=written["n"])
    finally:
        jf.close()

    # This process's share, from whichever file holds it (an earlier run may have had
    # another number of processes). The lock kept the folder as it was read, but for the
    # rows this process (and, on a shared file system, its peers) appended since.
    mine_keys = {c.key() for c in mine}
    own = _sort_rows(r for r in [*found, *new] if r["key"] in mine_keys)
    merged = None
    if n_proc == 1:
        merged = _sort_rows([*found, *new])
        _write_table(out, merged)
    else:
        # Every process takes part (also one stopped by ``limit``), or the others would wait
        # at the barrier; process 0 merges what there is with the merged table already there.
        _RUNS["n"] += 1
        tag = hashlib.sha256("".join(c.key() for c in configs).encode()).hexdigest()[:12]
        payload = {"rows": own, "new_rows": written["n"], "status": status}
        gathered = _gather_to_zero(payload, f"{tag}-{_RUNS['n']}", timeout_s)
        if pid == 0:
            merged = _sort_rows([*found, *new, *(r for g in gathered for r in g["rows"])])
            _write_table(out, merged)
            logs[1].update(
                ended=_now(),
                status=status if all(g["status"] == status for g in gathered) else "mixed",
                new_rows=sum(g["new_rows"] for g in gathered),
                processes=[
                    {"process": i, "new_rows": g["new_rows"], "status": g["status"]}
                    for i, g in enumerate(gathered)
                ],
            )
    if merged is not None:
        logs[-1].update(rows_in_table=len(merged))
    if plots and merged is not None:
        report(merged, out)
    return SweepResult(own, written["n"], len(mine) - len(todo), out, merged)
