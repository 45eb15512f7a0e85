"""Crash-safe files: whole-file replacement, append-only lines, a folder's lock, its check.

Three ways a sweep's files are written, chosen so that an interruption at any moment (a
kill, Ctrl-C, a full disk) leaves every file either as it was or complete:

- :func:`atomic_open` / :func:`write_atomic`: a table, the meta data, a summary or a picture
  is written to a temporary file in the same folder, flushed, fsynced and renamed over the
  old one (``os.replace``): a reader sees the old file or the new one, never a mix.
- :class:`LineAppender`: the rows files (the source of truth) are only ever appended to,
  one JSON line per row, fsynced after each batch; a file whose last line an interrupted
  write left incomplete gets a newline first, so that the new rows stay whole.
- :func:`lock`: an ``fcntl.flock`` on ``DIR/.sweep.lock`` keeps two sweeps (or a sweep and a
  merge) out of one folder; the kernel drops it when its holder dies, so a killed sweep
  leaves no stale lock.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import math
import os
import socket
import time
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

__all__ = [
    "LOCK",
    "FolderLocked",
    "LineAppender",
    "atomic_open",
    "check_folder",
    "dumps",
    "finite",
    "lock",
    "remove_stale_temporaries",
    "write_atomic",
]

#: The lock file of a sweep folder.
LOCK = ".sweep.lock"
_TMP_SUFFIX = ".tmp"


class FolderLocked(BlockingIOError):
    """Another process holds the sweep folder's lock (the message names it and its pid)."""


def finite(obj):
    """``obj`` with every NaN or infinity replaced by None and NumPy scalars made Python ones.

    Dicts, lists and tuples are mapped recursively (tuples become lists, as in JSON).
    """
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def dumps(obj, **kw) -> str:
    """``json.dumps`` of :func:`finite` ``(obj)``: never ``NaN`` or ``Infinity`` in a file."""
    try:  # the common case (plain finite values) without the copy
        return json.dumps(obj, allow_nan=False, **kw)
    except (ValueError, TypeError):
        return json.dumps(finite(obj), allow_nan=False, **kw)


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover - a platform without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - some file systems refuse fsync on a directory
        pass
    finally:
        os.close(fd)


def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}{_TMP_SUFFIX}")


@contextlib.contextmanager
def atomic_open(path) -> Iterator:
    """A binary file that replaces ``path`` when the ``with`` block ends without an error.

    The data goes to a temporary file in the same folder (``.<name>.<pid>.tmp``), which is
    flushed, fsynced and renamed over ``path``; on an exception (``KeyboardInterrupt``
    included) it is removed and ``path`` is untouched. A killed process can leave the
    temporary file behind (:func:`remove_stale_temporaries`), never a partial ``path``.
    """
    path = Path(path)
    tmp = _tmp_path(path)
    try:
        with open(tmp, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    _fsync_dir(path.parent)


def write_atomic(path, data: str | bytes) -> None:
    """Replaces the file ``path`` by ``data`` (text as UTF-8) through :func:`atomic_open`."""
    with atomic_open(path) as f:
        f.write(data.encode() if isinstance(data, str) else data)


def remove_stale_temporaries(folder) -> list[Path]:
    """Removes the temporary files of :func:`atomic_open` left by killed processes.

    Call it only while holding the folder's exclusive :func:`lock`: then no other process
    is writing one.

    Returns:
      The files removed.
    """
    removed = []
    for p in Path(folder).glob(f".*{_TMP_SUFFIX}"):
        with contextlib.suppress(OSError):
            p.unlink()
            removed.append(p)
    return removed


class LineAppender:
    """Appends lines to a file that is never truncated or rewritten.

    If the file's last line is incomplete (an interrupted write), a newline is appended
    first so that it stays one (bad) line of its own and the next line is whole.

    Args:
      path: the file (created if missing).
    """

    def __init__(self, path):
        self.path = Path(path)
        self.f = open(self.path, "ab")  # noqa: SIM115 - closed by close()
        try:
            if self.f.tell() > 0:
                with open(self.path, "rb") as r:
                    r.seek(-1, os.SEEK_END)
                    if r.read(1) != b"\n":
                        self.f.write(b"\n")
                        self.sync()
        except BaseException:
            self.f.close()
            raise

    def write(self, lines: Iterable[str]) -> None:
        """Appends the lines (without their newline) in one write, and flushes."""
        data = "".join(line + "\n" for line in lines)
        if data:
            self.f.write(data.encode())
            self.f.flush()

    def sync(self) -> None:
        """Flushes and fsyncs what was written."""
        self.f.flush()
        os.fsync(self.f.fileno())

    def close(self) -> None:
        """Syncs and closes the file."""
        if not self.f.closed:
            try:
                self.sync()
            finally:
                self.f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def check_folder(out, label: str | None = None) -> Path:
    """Makes the output folder ``out`` and checks that files can be created in it.

    Args:
      out: the folder.
      label: how the messages name it (e.g. ``"--out out/run"``; default "the output folder
        ``out``").

    Returns:
      ``out`` as a :class:`~pathlib.Path`.

    Raises:
      NotADirectoryError: if ``out`` (or a folder above it) exists and is not a folder.
      PermissionError: if it cannot be made or written to.
    """
    out = Path(out)
    label = label or f"the output folder {out}"
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"{label}: not a folder (a file of that name exists).")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except (NotADirectoryError, FileExistsError):
        above = next((a for a in out.parents if a.exists() and not a.is_dir()), None)
        raise NotADirectoryError(
            f"{label}: cannot make the folder: {above or 'a folder above it'} is a file."
        ) from None
    except OSError as e:
        raise PermissionError(f"{label}: cannot make the folder ({e.strerror}).") from None
    probe = out / f".write-test.{os.getpid()}{_TMP_SUFFIX}"
    try:
        probe.open("x").close()
    except OSError as e:
        raise PermissionError(f"{label}: cannot write there ({e.strerror}).") from None
    finally:
        probe.unlink(missing_ok=True)
    return out


def _holder(path: Path) -> dict | None:
    try:
        text = path.read_text()
        return json.loads(text) if text.strip() else None
    except (OSError, ValueError):
        return None


def _is_locked(path: Path) -> bool:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        return False
    except BlockingIOError:
        return True
    finally:
        os.close(fd)


def _holders(folder: Path, name: str) -> list[dict]:
    """Who holds ``folder/name``: the note in it.

    For the main lock held shared (a multi-process sweep): the notes of the processes' own
    locks that are held (the main lock's note is then a former holder's).
    """
    if name == LOCK:
        live = [
            h
            for p in sorted(folder.glob(".sweep-p*.lock"))
            if _is_locked(p) and (h := _holder(p)) is not None
        ]
        if live:
            return live
    h = _holder(folder / name)
    return [h] if h else []


def _describe(h: dict) -> str:
    what, pid, host, since = (h.get(k) for k in ("what", "pid", "host", "since"))
    return f"{what or 'a process'} (pid {pid} on {host}, since {since})"


@contextlib.contextmanager
def lock(
    folder,
    *,
    shared: bool = False,
    wait_s: float = 0.0,
    name: str = LOCK,
    what: str = "a sweep",
) -> Iterator[None]:
    """Holds the folder's lock (``fcntl.flock`` on ``folder/name``) for the ``with`` block.

    An exclusive lock (a sweep of one process, a merge) writes its holder (pid, host, what,
    since) into the lock file; a shared one is what the processes of one multi-process
    sweep take together (each also holds its own ``.sweep-p<i>.lock`` exclusively). The
    kernel drops the lock when the holder exits or is killed.

    Args:
      folder: the sweep folder (must exist).
      shared: take a shared lock.
      wait_s: how long to wait for the lock [s]; 0 (the default): refuse at once.
      name: the lock file's name.
      what: who is taking it, for the message another process gets.

    Raises:
      FolderLocked: if another process holds it (after ``wait_s``), naming the folder and
        the holder's pid.
    """
    folder = Path(folder)
    path = folder / name
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        mode = fcntl.LOCK_SH if shared else fcntl.LOCK_EX
        deadline = time.monotonic() + max(0.0, float(wait_s))
        while True:
            try:
                fcntl.flock(fd, mode | fcntl.LOCK_NB)
                break
            except OSError as e:
                if e.errno not in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EACCES):
                    raise
                if time.monotonic() >= deadline:
                    who = "; ".join(_describe(h) for h in _holders(folder, name)) or "a process"
                    waited = f" (waited {wait_s:g} s)" if wait_s > 0 else ""
                    raise FolderLocked(
                        f"the sweep folder {folder} is in use by {who}{waited}: wait for it to "
                        "finish (a rerun then resumes where it stopped) or use another folder."
                    ) from None
                time.sleep(0.05)
        if not shared:
            note = dumps(
                {
                    "pid": os.getpid(),
                    "host": socket.gethostname(),
                    "what": what,
                    "since": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                }
            )
            os.ftruncate(fd, 0)
            os.pwrite(fd, note.encode(), 0)
        try:
            yield
        finally:
            if not shared:
                with contextlib.suppress(OSError):
                    os.ftruncate(fd, 0)
    finally:
        os.close(fd)  # releases the lock
