"""Hyperparameter sweeps (mppi_jax.sweep, `mppi-leg sweep`).

One small grid (N=16, T=5, two sigmas, the reach task and the goal above the leg, two seeds,
1 s episodes: 8 episodes in two chunks of 4) is compiled once in this process and shared by
the tests through module-scoped fixtures. The multi-device and multi-process runs need their
own processes (XLA_FLAGS must be set before jax is imported; jax.distributed once per
process); they are started as soon as the module's first test runs, so that they compile
while this process does. Each compiled episode takes about a minute to build on a 2-core
CPU.
"""

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from mppi_jax import cli, sim, sweep

ROOT = Path(__file__).resolve().parents[1]
GRID = dict(samples=[16], horizon=[5], sigma=[0.03, 0.05], tasks=["reach", "unreachable-up"],
            seeds=[0, 1], duration=1.0)
CHUNK = 4
CLI_GRID = ["--samples", "16", "--horizon", "5", "--sigma", "0.03", "0.05", "--task", "reach",
            "unreachable-up", "--seeds", "0", "1", "--duration", "1", "--chunk", str(CHUNK)]
# Columns that depend on the run (timing, devices, processes), not on the episode.
RUN_ONLY = set(sweep.RUN_COLUMNS)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _launch(out: Path, n_proc: int, n_dev: int) -> list[subprocess.Popen]:
    env = dict(os.environ, PYTHONPATH=str(ROOT), JAX_PLATFORMS="cpu")
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={n_dev}"
    cmd = [sys.executable, "-m", "mppi_jax.cli", "sweep", *CLI_GRID, "--out", str(out),
           "--no-progress", "--no-plots"]
    if n_proc > 1:
        port = _free_port()
        cmd += ["--distributed", "--coordinator", f"127.0.0.1:{port}", "--num-processes",
                str(n_proc)]
    procs = []
    for i in range(n_proc):
        extra = ["--process-id", str(i)] if n_proc > 1 else []
        log = open(out.parent / f"{out.name}-{i}.log", "w")  # noqa: SIM115
        procs.append(subprocess.Popen(cmd + extra, cwd=ROOT, env=env, stdout=log,
                                      stderr=subprocess.STDOUT))
    return procs


def _wait(procs, out: Path, timeout=600):
    for i, p in enumerate(procs):
        try:
            rc = p.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            for q in procs:
                q.kill()
            raise
        log = (out.parent / f"{out.name}-{i}.log").read_text()
        assert rc == 0, f"process {i} exited {rc}:\n{log[-4000:]}"


@pytest.fixture(scope="module")
def background(tmp_path_factory):
    """The two-device run and the two-process run, started in the background."""
    base = tmp_path_factory.mktemp("bg")
    runs = {}
    for name, n_proc, n_dev in (("two_devices", 1, 2), ("two_processes", 2, 1)):
        out = base / name
        out.mkdir()
        runs[name] = (out, _launch(out, n_proc, n_dev))
    yield runs
    for _, procs in runs.values():
        for p in procs:
            if p.poll() is None:
                p.kill()


@pytest.fixture(scope="module")
def configs():
    return sweep.grid(**GRID)


class Interrupt(Exception):
    pass


@pytest.fixture(scope="module")
def swept(background, configs, tmp_path_factory):
    """The grid, interrupted after 3 rows (an exception from the row callback), then resumed."""
    out = tmp_path_factory.mktemp("sweep")
    seen = []

    def stop_after_three(row):
        seen.append(row["key"])
        if len(seen) == 3:
            raise Interrupt

    n0 = sweep.compile_count()
    with pytest.raises(Interrupt):
        sweep.run_sweep(configs, out, chunk=CHUNK, on_row=stop_after_three, progress=False)
    first = sweep.read_rows(out / "rows.jsonl")
    second = sweep.run_sweep(configs, out, chunk=CHUNK, progress=False, plots=True)
    return {
        "out": out,
        "first": first,
        "result": second,
        "compiles": sweep.compile_count() - n0,
    }


def _by_key(rows):
    return {r["key"]: r for r in rows}


def _same_episode_values(a: dict, b: dict, rtol=1e-5, atol=1e-7):
    for k in sweep.CONFIG_COLUMNS + sweep.METRIC_COLUMNS:
        va, vb = a[k], b[k]
        if isinstance(va, float) and isinstance(vb, float):
            assert va == pytest.approx(vb, rel=rtol, abs=atol), (k, va, vb)
        else:
            assert va == vb, (k, va, vb)


def test_grid_and_keys(configs):
    assert len(configs) == 8
    assert [c.index for c in configs] == list(range(8))
    keys = [c.key() for c in configs]
    assert len(set(keys)) == 8 and all(len(k) == 16 for k in keys)
    # Stable: the same values give the same key in a new grid; the index is not in it.
    again = sweep.grid(**GRID)
    assert [c.key() for c in again] == keys
    assert {c.static() for c in configs} == {("planar_leg", 16, 5, 1.0, "trajectory", "smooth")}
    stance = sim.base_xz(cli.build_controller("planar_leg", 16, 5)[1].base,
                         sweep._robot_and_base("planar_leg")[0].q0)
    np.testing.assert_allclose(configs[0].goal, cli.task_goal("reach", stance))
    assert configs[2].task == "unreachable-up" and configs[2].goal[1] == pytest.approx(0.85)
    cfg = sweep.configs_from_dicts([{"samples": 16, "goal": [0.1, 0.6], "seed": 3}])[0]
    assert cfg.task == "custom" and cfg.goal == (0.1, 0.6) and cfg.kp == (30.0, 30.0, 15.0)


@pytest.mark.parametrize(
    "kw, needle",
    [
        ({"samples": []}, "samples is empty"),
        ({"samples": [0]}, "samples=0 must be a positive integer"),
        ({"horizon": [-5]}, "horizon=-5 must be a positive integer"),
        ({"sigma": [0.0]}, "sigma=0.0 must be a finite number > 0"),
        ({"temperature": [float("nan")]}, "temperature=nan"),
        ({"duration": 0.0}, "duration=0.0"),
        ({"tasks": ["jump"]}, "unknown task 'jump'"),
        ({"tasks": [], "goals": [(0.1, 0.2, 0.3)]}, r"goal=\(0.1, 0.2, 0.3\) must be .* shape \(2,\)"),
        ({"tasks": [], "goals": []}, "tasks and goals are both empty"),
        ({"weights": [{"gaol": 1.0}]}, "unknown cost weight 'gaol'"),
        ({"kp": [(1.0, 2.0)]}, "kp=.* one per actuator"),
        ({"model": "nope"}, "unknown model 'nope'"),
    ],
)
def test_bad_input(kw, needle):
    with pytest.raises(ValueError, match=needle):
        sweep.grid(**{**GRID, **kw})


def test_bad_run_arguments(configs, tmp_path):
    with pytest.raises(ValueError, match="no configurations"):
        sweep.run_sweep([], tmp_path)
    with pytest.raises(ValueError, match="same configuration twice"):
        sweep.run_sweep([configs[0], configs[0]], tmp_path)
    with pytest.raises(ValueError, match="limit=-1"):
        sweep.run_sweep(configs, tmp_path, limit=-1)
    with pytest.raises(ValueError, match="the list of configurations is empty"):
        sweep.configs_from_dicts([])
    with pytest.raises(ValueError, match=r"unknown keys \['sample'\]"):
        sweep.configs_from_dicts([{"sample": 16}])


def test_rows(swept, configs):
    res = swept["result"]
    rows = res.merged
    assert len(rows) == 8 and [r["index"] for r in rows] == list(range(8))
    assert {r["key"] for r in rows} == {c.key() for c in configs}
    for r in rows:
        assert list(r) == list(sweep.COLUMNS)
        assert r["ticks"] == 200 and r["samples"] == 16 and r["horizon"] == 5
        assert r["device"].startswith("cpu") and r["n_devices"] == 1 and r["process"] == 0
        assert r["chunk_size"] == CHUNK and r["wall_per_episode_s"] > 0
        assert not r["any_nan"] and not r["fell"] and r["all_ok"]
        assert r["ticks_no_contact"] == 0 and r["contact_violations"] >= 0
        assert 0 < r["peak_torque_frac"] <= 1.0 + 1e-6
        assert r["peak_torque"] > 10.0  # holding the leg takes tens of N m
        assert r["cost_per_tick"] is not None and r["cost_per_tick"] > 0
        assert r["mean_cost_per_tick"] >= r["cost_per_tick"]
        assert r["total_slip"] < 1e-3 and r["max_lift"] < 1e-3
    reach = [r for r in rows if r["task"] == "reach"]
    up = [r for r in rows if r["task"] == "unreachable-up"]
    assert all(r["criteria"] == "reach" for r in reach)
    assert all(r["criteria"] == "unreachable" for r in up)
    # The reach goal is 42 mm from the stance; within 1 s the base gets close to it.
    for r in reach:
        assert r["final_error"] < 0.01, r
        assert r["success"] == (r["time_to_converge"] is not None and r["zmp_violations"] == 0)
    # The goal above the leg: the closest point it can hold is (0, 0.7465) (test_reach.py).
    for r in up:
        assert r["closest_x"] == pytest.approx(0.0, abs=2e-3)
        assert r["closest_z"] == pytest.approx(0.7465, abs=2e-3)
        assert r["final_error"] > 0.09  # the goal cannot be reached
        assert r["success"] == (r["max_dist_closest_last_second"] < sweep.SETTLE_TOL)
    # The CSV holds the same rows as the JSON lines.
    import csv

    with open(swept["out"] / "rows.csv") as f:
        table = list(csv.DictReader(f))
    assert [t["key"] for t in table] == [r["key"] for r in rows]
    assert list(table[0]) == list(sweep.COLUMNS)


def test_resume_loses_nothing_redoes_nothing(swept, configs):
    first, res = swept["first"], swept["result"]
    assert len(first) == 3  # the interrupted run kept the rows it had finished
    assert res.skipped == 3 and res.new_rows == 5
    assert len(res.rows) == 8
    done_first = {r["key"] for r in first}
    # The rerun ran exactly the missing five: the first three rows are untouched.
    for r in first:
        assert _by_key(res.rows)[r["key"]] == r
    assert len(done_first | {r["key"] for r in res.rows}) == 8
    # Resumed chunks are the first run's shapes: one program for both runs.
    assert swept["compiles"] <= 1
    # A third run finds everything done and runs nothing, compiling nothing.
    n0 = sweep.compile_count()
    again = sweep.run_sweep(configs, swept["out"], chunk=CHUNK, progress=False)
    assert again.new_rows == 0 and again.skipped == 8 and sweep.compile_count() == n0


def test_second_call_does_not_recompile(swept):
    """New traced values (sigma, lambda, gains, goal, weights, seed): the same program."""
    n0 = sweep.compile_count()
    cfgs = sweep.grid(samples=[16], sigma=[0.04], temperature=[0.7], kp=[20.0], kd=[0.5],
                      weights=[{"goal": 2e4}], tasks=[], goals=[(0.02, 0.65)], seeds=[5],
                      duration=1.0)
    rows = sweep.run_configs(cfgs, chunk=CHUNK)
    assert sweep.compile_count() == n0
    assert len(rows) == 1 and rows[0]["compile_s"] == 0.0
    assert rows[0]["kp"] == "20 20 20" and json.loads(rows[0]["weights"]) == {"goal": 20000.0}
    assert not rows[0]["any_nan"]
    (fn, _, _), = [v for k, v in sweep._COMPILED.items() if k[3] == CHUNK]
    assert callable(fn)


def test_report(swept):
    out = swept["out"]
    for name in ("heatmap_N_sigma.png", "heatmap_N_T.png", "compute_vs_N.png"):
        p = out / name
        assert p.is_file() and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    text = (out / "summary.txt").read_text()
    assert text.startswith("8 episodes")
    rows = swept["result"].merged
    best = sweep.cheapest(rows)
    if best is None:
        assert "No configuration met the task criteria" in text
    else:
        assert f"N={best['config']['samples']} T=5" in text
    meta = json.loads((out / "meta.json").read_text())
    v = meta["versions"]
    assert v["jax"] == jax.__version__ and v["mujoco"] and v["mujoco_mjx"] and v["mppi_jax"]
    assert v["local_devices"][0].startswith("cpu")


def test_cheapest_picks_lowest_NT_then_time():
    def row(N, T, ok, wall, sigma=0.05):
        return {"model": "m", "samples": N, "horizon": T, "sigma": sigma, "temperature": 0.5,
                "kp": "30", "kd": "1", "weights": "{}", "duration": 1.0,
                "weighting": "trajectory", "zmp": "smooth", "success": ok,
                "wall_per_episode_s": wall}

    rows = [row(16, 5, False, 0.1), row(16, 5, True, 0.1),  # one failed seed: not eligible
            row(32, 5, True, 0.3), row(32, 5, True, 0.3),
            row(16, 10, True, 0.2, sigma=0.03), row(16, 10, True, 0.2, sigma=0.03),
            row(32, 5, True, 0.25, sigma=0.03)]
    best = sweep.cheapest(rows)
    assert best["config"]["samples"] * best["config"]["horizon"] == 160
    assert best["config"]["sigma"] == 0.03 and best["config"]["samples"] == 32  # faster
    assert sweep.cheapest([row(16, 5, False, 0.1)]) is None


def test_cli_sweep_limit_then_rest(swept, tmp_path, capsys):
    """`mppi-leg sweep --limit 2` stops after 2 rows; the rerun adds the other 6 only."""
    out = tmp_path / "cli"
    n0 = sweep.compile_count()
    assert cli.main(["sweep", *CLI_GRID, "--limit", "2", "--out", str(out), "--no-plots"]) == 0
    assert len(sweep.read_rows(out / "rows.jsonl")) == 2
    assert cli.main(["sweep", *CLI_GRID, "--out", str(out), "--no-plots"]) == 0
    text = capsys.readouterr()
    assert "6 episodes run, 2 already done" in text.out
    assert "sweep [" in text.err  # the progress bar
    rows = sweep.read_rows(out / "rows.csv".replace("csv", "jsonl"))
    assert len(rows) == 8 and sweep.compile_count() == n0
    ref = _by_key(swept["result"].merged)
    for r in rows:
        _same_episode_values(r, ref[r["key"]], rtol=0, atol=0)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--samples", "0"], "--samples: must be > 0; got '0'"),
        (["--sigma", "-1"], "--sigma: must be > 0"),
        (["--task", "jump"], "unknown task 'jump'"),
        (["--weight", "gaol=1"], "unknown cost weight 'gaol'"),
        (["--kp", "30,30"], "kp=.*one per actuator"),
    ],
)
def test_cli_sweep_bad_args(args, needle, capsys, tmp_path):
    with pytest.raises(SystemExit) as e:
        cli.main(["sweep", "--out", str(tmp_path), *args])
    assert e.value.code == 2
    assert needle.split(".*")[0] in capsys.readouterr().err


def test_two_devices_same_rows(swept, background):
    out, procs = background["two_devices"]
    _wait(procs, out)
    rows = sweep.read_rows(out / "rows.jsonl")
    ref = _by_key(swept["result"].merged)
    assert len(rows) == 8 and {r["key"] for r in rows} == set(ref)
    for r in rows:
        assert r["n_devices"] == 2 and r["chunk_size"] == CHUNK
        _same_episode_values(r, ref[r["key"]])


def test_two_processes(swept, background):
    out, procs = background["two_processes"]
    _wait(procs, out)
    parts = [sweep.read_rows(out / f"rows-p{i}.jsonl") for i in range(2)]
    assert [len(p) for p in parts] == [4, 4]
    assert all(r["process"] == i for i in range(2) for r in parts[i])
    # Process i took the configurations i, i + 2, ...
    assert [r["index"] for r in parts[1]] == [1, 3, 5, 7]
    merged = sweep.read_rows(out / "rows.jsonl")  # written by process 0
    assert [r["index"] for r in merged] == list(range(8))
    ref = _by_key(swept["result"].merged)
    for r in merged:
        _same_episode_values(r, ref[r["key"]])
    # The merge step from the part files gives the same table.
    again = sweep.merge(out)
    assert [r["key"] for r in again] == [r["key"] for r in merged]
    assert json.loads((out / "meta-p1.json").read_text())["versions"]["process_count"] == 2


@pytest.mark.parametrize("index", [1, 3])  # reach sigma 0.03 seed 1; goal above, seed 1
def test_cross_check_mujoco_plant(swept, configs, index):
    """The MJX-plant row against the MuJoCo C plant's episode of the same configuration.

    Both plants are built from the same MjModel (the same soft contacts); they differ in
    float precision and solver details and the controller's sampling then diverges. Stated
    tolerance: the same success and criteria, final base positions within 2 mm (as
    test_sim.py's reach check), final errors within 2 mm.
    """
    cfg = configs[index]
    row = _by_key(swept["result"].merged)[cfg.key()]
    _, controller = cli.build_controller(cfg.model, cfg.samples, cfg.horizon)
    params = controller.make_params(goal=cfg.goal, sigma=cfg.sigma,
                                    temperature=cfg.temperature, kp=cfg.kp, kd=cfg.kd)
    log = sim.run_mujoco(controller, params, duration=cfg.duration,
                         key=jax.random.key(cfg.seed))
    ref = sweep.metrics_from_log(log, cfg)
    assert ref["criteria"] == row["criteria"]
    assert ref["success"] == row["success"], (ref, row)
    assert ref["final_error"] == pytest.approx(row["final_error"], abs=2e-3)
    gap = np.hypot(ref["final_x"] - row["final_x"], ref["final_z"] - row["final_z"])
    assert gap < 2e-3, gap
    assert ref["ticks_no_contact"] == row["ticks_no_contact"] == 0
