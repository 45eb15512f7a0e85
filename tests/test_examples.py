"""The examples run as a user runs them (a fresh process each, briefly)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(args, tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    run = subprocess.run(
        [sys.executable, *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    return run.stdout


@pytest.mark.slow
def test_quickstart(tmp_path):
    out = _run(
        [str(ROOT / "examples/quickstart.py"), "--duration", "0.3", "--out", "q.png"], tmp_path
    )
    assert "tau* at the stance" in out and "median tick" in out
    assert (tmp_path / "q.png").is_file()


@pytest.mark.slow
def test_custom_cost(tmp_path):
    out = _run([str(ROOT / "examples/custom_cost.py"), "0.3"], tmp_path)
    assert "peak base speed" in out
    assert "'speed': " in out and "'goal': " in out  # the new term, logged by name
