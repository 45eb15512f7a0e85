"""A sweep's run: the lock, resume, the run log in ``meta.json``, the multi-process gather.

:func:`run_sweep` runs a list of configurations into a folder (:mod:`.store` holds the files'
layout and what survives what): it takes the folder's lock, skips the keys already there,
runs the rest (:func:`mppi_jax.sweep.run.run_configs`), appends each row as it is ready,
records the run in ``meta.json``, and merges the table at the end. Under
``jax.distributed.initialize`` (one process per host) process ``i`` of ``n`` takes the
configurations ``i, i + n, ...``, appends to its own ``rows-p<i>.jsonl``; at the end the
processes meet at a barrier of JAX's coordination service, send their rows to process 0
through its key-value store, and process 0 writes the merged table.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import numbers
import os
import socket
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path

import jax

from mppi_jax.files import (
    LineAppender,
    check_folder,
    dumps,
    lock,
    remove_stale_temporaries,
    write_atomic,
)
from mppi_jax.sweep.columns import COLUMNS
from mppi_jax.sweep.config import EpisodeConfig, check_unique
from mppi_jax.sweep.report import report
from mppi_jax.sweep.run import run_configs
from mppi_jax.sweep.store import (
    META,
    RowsSkipped,
    SweepResult,
    note_problems,
    now,
    scan,
    sort_rows,
    versions,
    write_table,
)

__all__ = ["run_sweep"]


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
    """A plain-text progress bar on stderr (carriage returns on a terminal, else lines).

    The compiles are announced on lines of their own (:meth:`compiling`), and the rate and
    the ETA count the warm chunks only: the time spent compiling is left out of the rate,
    and the ETA says how many groups are still to compile (their compile comes on top).
    """

    def __init__(self, total: int, done: int, enabled: bool, groups: dict | None = None):
        self.total, self.done, self.enabled = total, done, enabled
        self.t0 = time.perf_counter()
        self.new = 0
        self.compile_s = 0.0
        self.groups = dict(groups or {})  # key -> static part, of the episodes to run
        self.seen: set = set()  # the groups compiled or run so far
        self.tty = enabled and sys.stderr.isatty()
        self.open = False  # a bar is on the terminal's current line
        self.show("start")

    def update(self, k: int, note: str = "", key: str | None = None) -> None:
        self.done += k
        self.new += k
        if key in self.groups:
            self.seen.add(self.groups[key])
        self.show(note)

    def compiling(self, static: tuple, chunk: int, seconds: float | None) -> None:
        """Announces a group's compile (``seconds`` None) and then its time."""
        self.seen.add(static)
        if seconds is None:
            model, n, t, duration, _, _, kind = static
            self.line(
                f"sweep: compiling N={n}, T={t} ({model}, {kind} task, {duration:g} s "
                f"episodes, {chunk} per call; first call) ..."
            )
        else:
            self.compile_s += seconds
            self.line(f"sweep: compiled in {seconds:.1f} s")

    def line(self, text: str) -> None:
        if not self.enabled:
            return
        sys.stderr.write(("\n" if self.open else "") + text + "\n")
        sys.stderr.flush()
        self.open = False

    def show(self, note: str) -> None:
        if not self.enabled:
            return
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(round(30 * frac))
        warm = time.perf_counter() - self.t0 - self.compile_s
        rate = self.new / warm if warm > 0 and self.new else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        eta_s = f"eta {eta:5.0f} s" if math.isfinite(eta) else "eta    ? s"
        left = len(set(self.groups.values()) - self.seen)
        if left and self.done < self.total:
            eta_s += f" + {left} compile{'s' if left > 1 else ''}"
        line = f"sweep [{bar:<30}] {self.done}/{self.total}  {rate:6.2f} ep/s  {eta_s}  {note}"
        sys.stderr.write(("\r" + line) if self.tty else line + "\n")
        sys.stderr.flush()
        self.open = self.tty

    def close(self) -> None:
        if self.enabled and self.tty:
            sys.stderr.write("\n")
        self.open = False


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
      progress: show a progress bar on stderr, and a line before and after each compile
        (the rate and the ETA count the warm chunks only).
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
    started = now()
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
        found, problems = scan(out)
        note_problems(out, problems, keep)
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

        bar = _Progress(
            len(mine), len(mine) - len(todo), progress, {c.key(): c.static() for c in todo}
        )
        written = {"n": 0}
        new = []

        def on_chunk(rows):
            k = 0
            try:
                for r in rows:
                    if limit is not None and written["n"] >= limit:
                        raise _Stop
                    jf.write([dumps(r)])
                    new.append(r)
                    written["n"] += 1
                    k += 1
                    if on_row is not None:
                        on_row(r)
            finally:
                jf.sync()
                if k:  # the chunk's rows came together: one step of the bar
                    bar.update(k, f"N={rows[0]['samples']} T={rows[0]['horizon']}", rows[0]["key"])
            if limit is not None and written["n"] >= limit:
                raise _Stop

        status = "running"
        try:
            if todo and limit == 0:
                raise _Stop
            if todo:
                run_configs(
                    todo,
                    chunk=chunk,
                    devices=devices,
                    on_chunk=on_chunk,
                    group_sizes=group_sizes,
                    on_compile=bar.compiling,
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
                log.update(ended=now(), status=status, new_rows=written["n"])
    finally:
        jf.close()

    # This process's share, from whichever file holds it (an earlier run may have had
    # another number of processes). The lock kept the folder as it was read, but for the
    # rows this process (and, on a shared file system, its peers) appended since.
    mine_keys = {c.key() for c in mine}
    own = sort_rows(r for r in [*found, *new] if r["key"] in mine_keys)
    merged = None
    if n_proc == 1:
        merged = sort_rows([*found, *new])
        write_table(out, merged)
    else:
        # Every process takes part (also one stopped by ``limit``), or the others would wait
        # at the barrier; process 0 merges what there is with the merged table already there.
        _RUNS["n"] += 1
        tag = hashlib.sha256("".join(c.key() for c in configs).encode()).hexdigest()[:12]
        payload = {"rows": own, "new_rows": written["n"], "status": status}
        gathered = _gather_to_zero(payload, f"{tag}-{_RUNS['n']}", timeout_s)
        if pid == 0:
            merged = sort_rows([*found, *new, *(r for g in gathered for r in g["rows"])])
            write_table(out, merged)
            logs[1].update(
                ended=now(),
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
