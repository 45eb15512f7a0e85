"""Where a result came from: package versions, the git commit, a file's hash.

What the run records (``mppi-leg run``'s JSON) and the sweeps' ``meta.json`` store, and what
``mppi-leg --version`` prints. Nothing here starts JAX's backends (``--version`` and the
recorded versions must not wait for a device).
"""

from __future__ import annotations

import hashlib
import platform
import subprocess
from importlib import metadata
from pathlib import Path

__all__ = ["DISTRIBUTIONS", "package_versions", "git_commit", "file_sha256"]

#: The distributions whose versions are recorded, as ``package_versions``' keys.
DISTRIBUTIONS = {
    "jax": "jax",
    "jaxlib": "jaxlib",
    "mujoco": "mujoco",
    "mujoco_mjx": "mujoco-mjx",
    "optax": "optax",
    "numpy": "numpy",
}


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def package_versions() -> dict:
    """The versions of Python, ``mppi_jax`` and its dependencies (None where not installed).

    Keys: ``python``, ``mppi_jax`` (the imported package's ``__version__``) and those of
    :data:`DISTRIBUTIONS` (from the installed distributions' metadata).
    """
    import mppi_jax

    out = {"python": platform.python_version(), "mppi_jax": mppi_jax.__version__}
    out.update({k: _version(d) for k, d in DISTRIBUTIONS.items()})
    return out


def git_commit(timeout_s: float = 5.0) -> dict | None:
    """The git commit of the checkout the imported ``mppi_jax`` runs from, best effort.

    Only where the package's parent folder is the top of a git work tree (a clone or an
    editable install of one; not an installed wheel, even inside another repository).

    Returns:
      ``{"commit": <40 hex digits>, "dirty": <uncommitted changes to tracked files>}``, or
      None (not a checkout, no ``git``, or it failed or took longer than ``timeout_s``).
    """
    import mppi_jax

    root = Path(mppi_jax.__file__).resolve().parents[1]
    if not (root / ".git").exists():
        return None

    def git(*args) -> str:
        return subprocess.run(
            ["git", "-C", str(root), *args],
            capture_output=True,
            text=True,
            timeout=timeout_s,
            check=True,
        ).stdout.strip()

    try:
        if Path(git("rev-parse", "--show-toplevel")).resolve() != root:
            return None
        commit = git("rev-parse", "HEAD")
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit, "dirty": dirty}


def file_sha256(path) -> str:
    """The SHA-256 of a file's bytes, as 64 hex digits."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()
