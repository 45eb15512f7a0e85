"""The examples run as a user runs them (a fresh process each, briefly).

But the sweep's, run in this process: its grid is tests/test_sweep.py's static configuration
(N = 16, T = 5, 1 s, a goal task, chunks of 4), so the two share one compiled program.
"""

import os
import runpy
import subprocess
import sys
from pathlib import Path

import pytest

from mppi_jax import sweep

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


@pytest.mark.slow
def test_many_goals(tmp_path):
    out = _run([str(ROOT / "examples/many_goals.py"), "5"], tmp_path)
    lines = [x for x in out.splitlines() if x.startswith("goal (")]
    assert len(lines) == 6 and all(x.endswith("ok True") for x in lines)
    assert "compiled programs: 1" in out  # six goals, one program


@pytest.mark.slow
def test_sweep_from_python(tmp_path, monkeypatch, capsys):
    pytest.importorskip("pandas")
    out = tmp_path / "sweep"
    n0 = sweep.compile_count()
    script = str(ROOT / "examples/sweep_from_python.py")
    monkeypatch.setattr(sys, "argv", [script, str(out)])
    runpy.run_path(script, run_name="__main__")
    assert sweep.compile_count() - n0 <= 1  # none if test_sweep.py's grid compiled it first
    text = capsys.readouterr().out
    assert "4 episodes run, 0 already done" in text
    assert "success rate" in text and "median error [mm]" in text
    rows = sweep.read_rows(out / "rows.jsonl")
    assert sorted((r["sigma"], r["seed"]) for r in rows) == [(0.6, 0), (0.6, 1), (1.0, 0), (1.0, 1)]
    # The printed table: one row (N = 16), the success rate and median error of each sigma.
    last = text.strip().splitlines()[-1].split()
    assert last[0] == "16" and len(last) == 5
    for sigma, err, rate in zip((0.6, 1.0), last[1:3], last[3:5]):
        mine = [r for r in rows if r["sigma"] == sigma]
        assert float(rate) == pytest.approx(sum(r["success"] for r in mine) / 2)
        errs = sorted(r["final_error"] * 1e3 for r in mine)
        assert float(err) == pytest.approx(sum(errs) / 2, abs=0.006)
    # A rerun runs nothing.
    runpy.run_path(script, run_name="__main__")
    assert "0 episodes run, 4 already done" in capsys.readouterr().out
