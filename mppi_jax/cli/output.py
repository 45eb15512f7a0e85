"""Where a command's files go: the folder checked first, free names, whole files only.

- :func:`prepare_folder`: the output folder is created, a folder and writable, or the
  command is refused (before anything compiles);
- :func:`free_stem`: the first stem ``S``, ``S-2``, ``S-3``, ... that no file in the folder
  uses, so a new run does not overwrite an old one (``overwrite``: ``S`` itself);
- :func:`write_files`: each file is written to a temporary file beside it (a hidden name)
  and moved into place with ``os.replace``, so a file is either the old one or the whole
  new one, never half of either.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Callable, Iterable
from pathlib import Path

from mppi_jax.files import check_folder

__all__ = ["prepare_folder", "free_stem", "stem_taken", "remove_files", "write_files"]


def prepare_folder(path, flag: str = "--out") -> Path:
    """Creates the output folder if needed and checks that it is a folder one can write to.

    Args:
      path: the folder.
      flag: the option that named it, for the messages.

    Returns:
      The folder, as a :class:`~pathlib.Path`.

    Raises:
      NotADirectoryError: if it, or a folder above it, is a file.
      PermissionError: if it cannot be created or written to.
    """
    return check_folder(path, label=f"{flag} {path}")


def _taken(names: set[str], stem: str) -> bool:
    return any(n.startswith(stem + ".") for n in names) or f"{stem}_frames" in names


def stem_taken(folder: Path, stem: str) -> bool:
    """Whether a file ``stem.*`` (or a frames folder ``stem_frames``) is in ``folder``."""
    return _taken(set(os.listdir(folder)), stem)


def free_stem(folder: Path, stem: str, overwrite: bool = False) -> str:
    """The stem of a new set of files in ``folder``.

    Args:
      folder: the output folder.
      stem: the preferred stem, e.g. ``planar_leg_reach``.
      overwrite: reuse ``stem`` even if files of that stem exist.

    Returns:
      ``stem`` with ``overwrite`` or when no file ``stem.*`` exists; else the first of
      ``stem-2``, ``stem-3``, ... that no file uses.
    """
    if overwrite:
        return stem
    names = set(os.listdir(folder))
    k, cand = 1, stem
    while _taken(names, cand):
        k += 1
        cand = f"{stem}-{k}"
    return cand


def remove_files(paths: Iterable[Path]) -> None:
    """Removes the files that exist of ``paths`` (an earlier run's, before overwriting it)."""
    for p in paths:
        Path(p).unlink(missing_ok=True)


def _temp_beside(path: Path) -> Path:
    # Hidden, and ending in the real suffix: matplotlib and imageio pick the format from it,
    # and np.savez does not append ".npz" to it.
    return path.with_name(f".{path.stem}.tmp-{os.getpid()}-{secrets.token_hex(4)}{path.suffix}")


def write_files(items: Iterable[tuple[Path, Callable[[Path], object]]]) -> list[Path]:
    """Writes files whole: each to a temporary file beside it, then all moved into place.

    Args:
      items: ``(path, write)`` pairs; ``write(tmp)`` writes the file's content to ``tmp``.

    Returns:
      The paths written. If a ``write`` fails (or is interrupted), none of the files is
      replaced and the temporary files are removed.
    """
    items = list(items)
    tmps: list[Path] = []
    try:
        for path, write in items:
            tmps.append(_temp_beside(Path(path)))
            write(tmps[-1])
        for (path, _), tmp in zip(items, tmps):
            os.replace(tmp, path)
    finally:
        for tmp in tmps:
            tmp.unlink(missing_ok=True)
    return [Path(p) for p, _ in items]
