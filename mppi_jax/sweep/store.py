"""A sweep's folder: the rows files, resume by key, the multi-process gather, and run_sweep.

Results survive: every finished episode is appended at once to ``rows*.jsonl`` (the source
of truth) and ``rows*.csv`` as one row keyed by :meth:`EpisodeConfig.key` (a hash of the
configuration); a rerun into the same folder skips the keys already there.

Under ``jax.distributed.initialize`` (one process per host) process ``i`` of ``n`` takes the
configurations ``i, i + n, ...`` of the list, runs them on its own devices (no cross-process
collective) and writes its own rows file ``rows-p<i>.jsonl``; at the end the processes meet
at a barrier of JAX's coordination service, send their rows to process 0 through its
key-value store, and process 0 writes the merged ``rows.jsonl`` / ``rows.csv`` (:func:`merge`
does the same from the part files on disk).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import platform
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import NamedTuple

import jax

from mppi_jax.sweep.columns import COLUMNS
from mppi_jax.sweep.config import EpisodeConfig
from mppi_jax.sweep.report import report
from mppi_jax.sweep.run import run_configs

__all__ = ["SweepResult", "read_rows", "merge", "versions", "run_sweep"]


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


def read_rows(path) -> list[dict]:
    """Rows of a JSON-lines file (a truncated last line, from an interruption, is skipped)."""
    path = Path(path)
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(r, dict) and "key" in r:
            rows.append(r)
    return rows


def _csv_text(rows: Iterable[dict], header: bool) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, extrasaction="ignore", lineterminator="\n")
    if header:
        w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in COLUMNS})
    return buf.getvalue()


def _write_table(out: Path, stem: str, rows: list[dict]) -> None:
    (out / f"{stem}.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (out / f"{stem}.csv").write_text(_csv_text(rows, header=True))


def _sort_rows(rows: Iterable[dict]) -> list[dict]:
    by_key = {}
    for r in rows:
        by_key.setdefault(r["key"], r)
    return sorted(by_key.values(), key=lambda r: (r.get("index", 0), r["key"]))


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


def merge(out) -> list[dict]:
    """Merges the rows files in ``out`` (``rows*.jsonl``) into ``rows.jsonl`` / ``rows.csv``.

    Rows are de-duplicated by key and ordered by their index in the sweep's list. Use it
    after copying the part files of a multi-host sweep (``rows-p<i>.jsonl``) into one
    folder when the hosts do not share a file system.

    Returns:
      The merged rows.
    """
    out = Path(out)
    rows = []
    for p in sorted(out.glob("rows*.jsonl")):
        rows += read_rows(p)
    rows = _sort_rows(rows)
    _write_table(out, "rows", rows)
    return rows


def _kv_client():
    try:
        from jax._src import distributed

        return distributed.global_state.client
    except (ImportError, AttributeError):  # pragma: no cover - depends on the jax version
        return None


def _gather_to_zero(rows: list[dict], tag: str, timeout_s: float) -> list[dict] | None:
    """Sends every process's rows to process 0 via the coordination service's store.

    Returns the union on process 0, None elsewhere. Uses no device collective (CPU
    multi-process collectives need gloo and time out when processes finish far apart).
    """
    client = _kv_client()
    pid, n = jax.process_index(), jax.process_count()
    if client is None:
        raise RuntimeError(
            "this jax has no coordination-service client (jax._src.distributed); merge the "
            "part files with `mppi-leg sweep --merge-only --out DIR` instead."
        )
    ms = int(timeout_s * 1000)
    client.key_value_set(f"mppi_sweep/{tag}/rows/{pid}", json.dumps(rows))
    merged = None
    if pid == 0:
        merged = list(rows)
        for i in range(1, n):
            merged += json.loads(client.blocking_key_value_get(f"mppi_sweep/{tag}/rows/{i}", ms))
    client.wait_at_barrier(f"mppi_sweep/{tag}/done", ms)
    return merged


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
) -> SweepResult:
    """Runs a sweep into the folder ``out``, resuming from the rows already there.

    Writes (single process) ``out/rows.jsonl`` and ``out/rows.csv``, one row per episode,
    appended as each chunk finishes, and ``out/meta.json`` (versions, devices, sweep size);
    with ``plots``, :func:`mppi_jax.sweep.report`'s PNGs and ``summary.txt``. With several
    processes (``jax.distributed``), process ``i`` writes ``rows-p<i>.*`` and
    ``meta-p<i>.json`` and process 0 also writes the merged ``rows.*`` and ``meta.json``.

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

    Returns:
      A :class:`SweepResult`.

    Raises:
      ValueError: on an empty list, duplicate configurations, or a bad chunk / limit.
    """
    configs = list(configs)
    if not configs:
        raise ValueError(
            "no configurations: the sweep is empty (give at least one value per axis of the grid)."
        )
    keys = [c.key() for c in configs]
    if len(set(keys)) != len(keys):
        raise ValueError(
            "the sweep lists the same configuration twice; remove duplicates "
            "(e.g. repeated seeds or sigma values)."
        )
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 0):
        raise ValueError(f"limit={limit!r} must be an integer >= 0 (or None: no limit).")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pid, n_proc = jax.process_index(), jax.process_count()
    stem = "rows" if n_proc == 1 else f"rows-p{pid}"
    mine = [c for i, c in enumerate(configs) if i % n_proc == pid]

    # Resume: every row already in the folder, from any process.
    done = {}
    for p in sorted(out.glob("rows*.jsonl")):
        for r in read_rows(p):
            done.setdefault(r["key"], r)
    own = _sort_rows(read_rows(out / f"{stem}.jsonl"))
    _write_table(out, stem, own)  # drops a truncated last line; CSV rebuilt to match
    todo = [c for c in mine if c.key() not in done]
    group_sizes: dict = {}
    for c in mine:
        group_sizes[c.static()] = group_sizes.get(c.static(), 0) + 1

    meta = {
        "versions": versions(),
        "episodes": len(configs),
        "share": len(mine),
        "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "columns": list(COLUMNS),
    }
    (out / ("meta.json" if n_proc == 1 else f"meta-p{pid}.json")).write_text(
        json.dumps(meta, indent=2) + "\n"
    )

    bar = _Progress(len(mine), len(mine) - len(todo), progress)
    written = {"n": 0}
    jf = (out / f"{stem}.jsonl").open("a")
    cf = (out / f"{stem}.csv").open("a")

    def on_chunk(rows):
        for r in rows:
            if limit is not None and written["n"] >= limit:
                raise _Stop
            jf.write(json.dumps(r) + "\n")
            jf.flush()
            cf.write(_csv_text([r], header=False))
            cf.flush()
            written["n"] += 1
            bar.update(1, f"N={r['samples']} T={r['horizon']}")
            if on_row is not None:
                on_row(r)
        if limit is not None and written["n"] >= limit:
            raise _Stop

    try:
        if todo and (limit is None or limit > 0):
            run_configs(
                todo, chunk=chunk, devices=devices, on_chunk=on_chunk, group_sizes=group_sizes
            )
    except _Stop:
        pass
    finally:
        jf.close()
        cf.close()
        bar.close()

    # This process's share, from whichever file holds it (an earlier run may have had
    # another number of processes).
    mine_keys = {c.key() for c in mine}
    found = [r for p in sorted(out.glob("rows*.jsonl")) for r in read_rows(p)]
    own = _sort_rows(r for r in found if r["key"] in mine_keys)
    merged = None
    if n_proc == 1:
        merged = merge(out)
    else:
        # Every process takes part (also one stopped by ``limit``), or the others would wait
        # at the barrier; process 0 merges what there is with the merged table already there.
        _RUNS["n"] += 1
        tag = hashlib.sha256("".join(keys).encode()).hexdigest()[:12] + f"-{_RUNS['n']}"
        gathered = _gather_to_zero(own, tag, merge_timeout_s)
        if pid == 0:
            merged = _sort_rows(read_rows(out / "rows.jsonl") + gathered)
            _write_table(out, "rows", merged)
            meta_all = dict(meta, share=len(configs))
            (out / "meta.json").write_text(json.dumps(meta_all, indent=2) + "\n")
    if plots and merged is not None:
        report(merged, out)
    return SweepResult(own, written["n"], len(mine) - len(todo), out, merged)
