"""Hyperparameter sweeps (mppi_jax.sweep, `mppi-leg sweep`).

One small grid (N=16, T=5, two sigma scales, the reach task and the goal above the leg, two
seeds, 1 s episodes: 8 episodes in two chunks of 4) is compiled once in this process (or
reused from examples/sweep_from_python.py's test, the same static configuration) and shared by
the tests through module-scoped fixtures. The tracking tasks compile a program of their own
(another task is another program), so they have a separate test (slow). The multi-device
and multi-process runs need their own processes (XLA_FLAGS must be set before jax is
imported; jax.distributed once per process): two processes with two CPU devices each,
started when the first test that needs the sweep runs, so that they compile while this
process does; their rows must equal this process's one-device rows bit for bit. Each
compiled episode takes one to two minutes to build on this 2-core CPU.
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

from mppi_jax import cli, robots, sim, sweep
from mppi_jax.plant import make_plant_params
from mppi_jax.robots import planar_leg
from mppi_jax.robots.planar_leg.tasks import REACH_TIME, SETTLE_TOL, SLIP_TOL
from mppi_jax.sim.metrics import LIFT_TICK, SLIP_TICK
from mppi_jax.sweep import session
from mppi_jax.sweep.columns import config_row
from mppi_jax.sweep.run import controller_for, episode_inputs

ROOT = Path(__file__).resolve().parents[1]
GRID = dict(
    samples=[16],
    horizon=[5],
    sigma=[0.6, 1.0],  # scales of the rail leg's 0.05: 0.03 and 0.05 on every joint
    tasks=["reach", "unreachable-up"],
    seeds=[0, 1],
    duration=1.0,
)
CHUNK = 4
CLI_GRID = [
    "--samples",
    "16",
    "--horizon",
    "5",
    "--sigma",
    "0.6",
    "1",
    "--task",
    "reach",
    "unreachable-up",
    "--seeds",
    "0",
    "1",
    "--duration",
    "1",
]
# The two-device runs take chunks of 8 (4 episodes per device, as this process's chunks of
# 4 on one device): XLA's CPU code for a per-device batch of 2 rounds differently from a
# batch of 4 (seen: rows differed with chunks of 4 over two devices), and a closed loop
# amplifies the last bit.
TWO_DEVICE_CHUNK = 8
# Columns that depend on the run (timing, devices, processes), not on the episode.
RUN_ONLY = set(sweep.RUN_COLUMNS)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _launch(out: Path, n_proc: int, n_dev: int, chunk: int) -> list[subprocess.Popen]:
    env = dict(os.environ, PYTHONPATH=str(ROOT), JAX_PLATFORMS="cpu")
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={n_dev}"
    cmd = [
        sys.executable,
        "-m",
        "mppi_jax.cli",
        "sweep",
        *CLI_GRID,
        "--chunk",
        str(chunk),
        "--out",
        str(out),
        "--no-progress",
        "--no-plots",
    ]
    if n_proc > 1:
        port = _free_port()
        cmd += [
            "--distributed",
            "--coordinator",
            f"127.0.0.1:{port}",
            "--num-processes",
            str(n_proc),
        ]
    procs = []
    for i in range(n_proc):
        extra = ["--process-id", str(i)] if n_proc > 1 else []
        log = open(out.parent / f"{out.name}-{i}.log", "w")  # noqa: SIM115
        procs.append(
            subprocess.Popen(cmd + extra, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
        )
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
    """Two processes (jax.distributed), each with two CPU devices, started in the background.

    One run covers both the multi-device path (each process shards its chunks over its two
    devices) and the multi-process one: a separate two-device run would be one more
    compilation of the episode (about a minute here).
    """
    out = tmp_path_factory.mktemp("bg") / "two_by_two"
    out.mkdir()
    procs = _launch(out, n_proc=2, n_dev=2, chunk=TWO_DEVICE_CHUNK)
    yield out, procs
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
    assert {c.static() for c in configs} == {
        ("planar_leg", 16, 5, 1.0, "trajectory", "smooth", "goal")
    }
    # A named task's goal comes from the stance (Task 1: the stance + (0.03, -0.03) m).
    stance = planar_leg.stance(robots.build("planar_leg").robot)
    assert configs[0].task == "reach" and configs[0].goal is None
    np.testing.assert_allclose(sweep.task_kwargs(configs[0])["goal"], stance + [0.03, -0.03])
    assert configs[2].task == "unreachable-up"
    assert sweep.task_kwargs(configs[2])["goal"][1] == pytest.approx(0.85)
    cfg = sweep.configs_from_dicts([{"samples": 16, "goal": [0.1, 0.6], "seed": 3}])[0]
    assert cfg.task == "custom" and cfg.goal == (0.1, 0.6) and cfg.kp == (30.0, 30.0, 15.0)
    assert cfg.sigma == 1.0  # a scale of the model's per-joint default noise
    # Every named task of the family's one registry is a sweep task (custom: with a goal).
    named = [t for t in robots.task_names() if t != "custom"]
    assert {c.task for c in sweep.grid(samples=[16], tasks=named)} == set(named)
    kinds = {c.static()[-1] for c in sweep.grid(samples=[16], tasks=named)}
    assert kinds == {"goal", "track"}
    # Settings and governor parameters are traced overrides: the same static part.
    s = sweep.grid(**{**GRID, "settings": [{"ref_speed": 0.05, "max_speed": 0.1}]})[0]
    assert s.settings == (("max_speed", 0.1), ("ref_speed", 0.05))
    assert s.static() == configs[0].static() and s.key() != configs[0].key()
    assert sweep.task_kwargs(s)["governor"] == {"ref_speed": 0.05}
    assert sweep.task_kwargs(s)["settings"] == {"max_speed": 0.1}


def test_sigma_scales_the_models_per_joint_noise():
    """A swept sigma scales the model's per-joint noise; what is not swept is the model's."""
    free = sweep.grid(model="planar_leg_free", samples=[16], sigma=[1.0, 0.5], tasks=["reach"])
    rows = [config_row(c) for c in free]
    assert [r["sigma"] for r in rows] == [1.0, 0.5]
    assert [r["sigma_joints"] for r in rows] == ["0.015 0.05 0.05", "0.0075 0.025 0.025"]
    controller = controller_for(free[0])
    params = [episode_inputs(controller, c)[0] for c in free]
    # Not swept (scale 1): the defaults, the hip's 0.015 included, as `mppi-leg run`'s.
    np.testing.assert_allclose(params[0].sigma, controller.defaults["sigma"])
    np.testing.assert_allclose(params[0].sigma, [0.015, 0.05, 0.05], rtol=1e-6)
    np.testing.assert_allclose(params[1].sigma, [0.0075, 0.025, 0.025], rtol=1e-6)
    assert float(params[0].task.weights["capture"]) == 5000.0  # the free leg's own default
    assert float(params[0].task.weights["zmp_edge"]) == 50000.0  # 10 x the free leg's capture
    # None is the defaults too: the same configuration, the same key.
    assert sweep.grid(samples=[16], sigma=[None])[0].key() == sweep.grid(samples=[16])[0].key()
    # On the rail leg (0.05 on every joint) the scales 0.6 and 1 are 0.03 and 0.05.
    rail = sweep.grid(**GRID)
    assert {config_row(c)["sigma_joints"] for c in rail} == {"0.03 0.03 0.03", "0.05 0.05 0.05"}


def test_progress_counts_warm_chunks_only(monkeypatch, capsys):
    """The compile is announced, then its time; the rate and the ETA leave it out."""
    clock = {"t": 100.0}
    monkeypatch.setattr(session.time, "perf_counter", lambda: clock["t"])
    cfgs = sweep.grid(**GRID)
    other = sweep.grid(**{**GRID, "samples": [32]})
    groups = {c.key(): c.static() for c in [*cfgs, *other]}
    bar = session._Progress(16, 0, True, groups)
    bar.compiling(cfgs[0].static(), 4, None)
    clock["t"] += 30.0  # the compile
    bar.compiling(cfgs[0].static(), 4, 30.0)
    clock["t"] += 2.0  # the first chunk, warm
    bar.update(4, "N=16 T=5", cfgs[0].key())
    err = capsys.readouterr().err.splitlines()
    assert (
        "sweep: compiling N=16, T=5 (planar_leg, goal task, 1 s episodes, 4 per call; "
        "first call) ..." in err
    )
    assert "sweep: compiled in 30.0 s" in err
    # 4 episodes in the 2 s after the compile: 2 episodes/s, 12 more in 6 s, one more compile.
    assert "4/16    2.00 ep/s  eta     6 s + 1 compile" in err[-1], err[-1]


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
        ({"tasks": [], "goals": [(0.1, 0.2, 0.3)]}, r"goal=\(0.1, 0.2, 0.3\) must .* \(2,\)"),
        ({"tasks": [], "goals": []}, "tasks and goals are both empty"),
        ({"weights": [{"gaol": 1.0}]}, "unknown cost weight 'gaol'"),
        ({"weights": [{"goal": -1.0}]}, "weight goal=-1.0 must be finite and >= 0"),
        ({"settings": [{"mu_": 1.0}]}, "unknown setting 'mu_'"),
        ({"settings": [{"mu": float("nan")}]}, "mu=nan must be finite"),
        ({"tasks": ["custom"]}, "task 'custom' needs a goal"),
        ({"seeds": [-1]}, "seed=-1 must be an integer >= 0"),
        ({"zmp": "box"}, "zmp='box': choose one of"),
        ({"kp": [(1.0, 2.0)]}, "kp=.*one per actuator"),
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


@pytest.mark.slow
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
        assert r["contact_violations"] >= max(
            r["ticks_no_contact"], r["ticks_slip"], r["ticks_lift"]
        )
        assert r["contact_violations"] <= r["ticks_no_contact"] + r["ticks_slip"] + r["ticks_lift"]
        if r["ticks_no_contact"] or r["zmp_violations"]:
            assert not r["success"]
        assert 0 < r["peak_torque_frac"] <= 1.0 + 1e-6
        assert r["peak_torque"] > 10.0  # holding the leg takes tens of N m
        assert r["cost_per_tick"] is not None and r["cost_per_tick"] > 0
        assert r["mean_cost_per_tick"] >= r["cost_per_tick"]
        assert (r["total_slip"] >= SLIP_TICK) == (r["ticks_slip"] > 0)
        assert (r["max_lift"] >= LIFT_TICK) == (r["ticks_lift"] > 0)
        # Goal rows: the goal resolved from the stance; no tracking metrics.
        assert r["goal_x"] is not None and r["goal_z"] is not None
        assert r["track_rms"] is None and r["track_max"] is None
        assert r["settings"] == "{}" and r["weights"] == "{}"
    reach = [r for r in rows if r["task"] == "reach"]
    up = [r for r in rows if r["task"] == "unreachable-up"]
    assert all(r["criteria"] == "reach" for r in reach)
    assert all(r["criteria"] == "unreachable" for r in up)

    # The goal task's criteria (its evaluate, through sim.summarize): contact kept, slip
    # below 1 mm, the plant's ZMP inside the sole, no NaN, every tick ok; and then ...
    def sound(r):
        return (
            r["ticks_no_contact"] == 0
            and r["total_slip"] < SLIP_TOL
            and r["zmp_violations"] == 0
            and not r["any_nan"]
            and r["all_ok"]
        )

    # ... reach: within 5 mm by REACH_TIME and from then on. The reach goal is 42 mm from
    # the stance; within 1 s the base gets close to it.
    for r in reach:
        assert r["final_error"] < 0.01, r
        if r["success"]:
            assert r["total_slip"] < 1e-3 and r["time_to_converge"] <= 1.0
        assert r["success"] == (
            sound(r) and r["time_to_converge"] is not None and r["time_to_converge"] <= REACH_TIME
        )
    # ... unreachable: the last second within 1 cm of the closest point the leg can hold
    # with the 2 cm support margin (planar_leg.SUPPORT_MARGIN); above the leg the margin
    # does not move it: (0, 0.7465), the knee on its stop (test_reach.py).
    for r in up:
        assert r["closest_x"] == pytest.approx(0.0, abs=2e-3)
        assert r["closest_z"] == pytest.approx(0.7465, abs=2e-3)
        assert r["final_error"] > 0.09  # the goal cannot be reached
        assert r["success"] == (
            sound(r) and not r["fell"] and r["max_dist_closest_last_second"] < SETTLE_TOL
        )
    # The CSV holds the same rows as the JSON lines.
    import csv

    with open(swept["out"] / "rows.csv") as f:
        table = list(csv.DictReader(f))
    assert [t["key"] for t in table] == [r["key"] for r in rows]
    assert list(table[0]) == list(sweep.COLUMNS)


@pytest.mark.slow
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


@pytest.mark.slow
def test_meta_lists_every_run(swept):
    """The interrupted sweep and its resumption: two runs in meta.json, each as it ended."""
    runs = json.loads((swept["out"] / "meta.json").read_text())["runs"]
    first, second = runs[:2]
    assert first["status"].startswith("error: Interrupt") and first["new_rows"] == 3
    assert first["skipped"] == 0 and first["ended"] >= first["started"]
    assert second["status"] == "complete" and second["new_rows"] == 5
    assert second["skipped"] == 3 and second["rows_in_table"] == 8
    for r in runs[:2]:
        assert r["episodes"] == 8 and r["process_count"] == 1 and r["pid"] == os.getpid()
        assert r["configurations"]["count"] == 8
        assert r["configurations"]["groups"] == [
            {
                "model": "planar_leg",
                "samples": 16,
                "horizon": 5,
                "duration": 1.0,
                "weighting": "trajectory",
                "zmp": "smooth",
                "kind": "goal",
                "episodes": 8,
            }
        ]
        assert r["versions"]["local_devices"][0].startswith("cpu")


@pytest.mark.slow
def test_second_call_does_not_recompile(swept):
    """New traced values (sigma, lambda, gains, goal, weights, settings, seed): the same program."""
    n0 = sweep.compile_count()
    cfgs = sweep.grid(
        samples=[16],
        sigma=[0.8],
        temperature=[0.7],
        kp=[20.0],
        kd=[0.5],
        weights=[{"goal": 2e4}],
        settings=[{"max_speed": 0.1, "ref_speed": 0.05}],
        tasks=[],
        goals=[(0.02, 0.65)],
        seeds=[5],
        duration=1.0,
    )
    assert cfgs[0].static() == sweep.grid(**GRID)[0].static()
    rows = sweep.run_configs(cfgs, chunk=CHUNK)
    assert sweep.compile_count() == n0
    assert len(rows) == 1 and rows[0]["compile_s"] == 0.0 and rows[0]["chunk_size"] == CHUNK
    assert rows[0]["kp"] == "20 20 20" and json.loads(rows[0]["weights"]) == {"goal": 20000.0}
    assert json.loads(rows[0]["settings"]) == {"max_speed": 0.1, "ref_speed": 0.05}
    assert rows[0]["task"] == "custom" and (rows[0]["goal_x"], rows[0]["goal_z"]) == (0.02, 0.65)
    assert not rows[0]["any_nan"]


@pytest.mark.slow
def test_report(swept):
    out = swept["out"]
    for name in ("heatmap_N_sigma.png", "heatmap_N_T.png", "compute_vs_N.png"):
        p = out / name
        assert p.is_file() and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    text = (out / "summary.txt").read_text()
    assert text.startswith("8 episodes")
    rows = swept["result"].merged
    for task in ("reach", "unreachable-up"):
        best = sweep.cheapest([r for r in rows if r["task"] == task])
        if best is None:
            assert f"{task}: no configuration met the task criteria" in text
        else:
            c = best["config"]
            assert f"{task}: cheapest configuration" in text
            assert f"N={c['samples']} T=5 sigma={c['sigma']:g}" in text
    meta = json.loads((out / "meta.json").read_text())
    v = meta["runs"][-1]["versions"]
    assert v["jax"] == jax.__version__ and v["mujoco"] and v["mujoco_mjx"] and v["mppi_jax"]
    assert v["local_devices"][0].startswith("cpu")


def test_cheapest_picks_lowest_NT_then_time():
    def row(N, T, ok, wall, sigma=1.0):
        return {
            "model": "m",
            "samples": N,
            "horizon": T,
            "sigma": sigma,
            "temperature": 0.5,
            "kp": "30",
            "kd": "1",
            "weights": "{}",
            "settings": "{}",
            "duration": 1.0,
            "weighting": "trajectory",
            "zmp": "smooth",
            "success": ok,
            "wall_per_episode_s": wall,
        }

    rows = [
        row(16, 5, False, 0.1),
        row(16, 5, True, 0.1),  # one failed seed: not eligible
        row(32, 5, True, 0.3),
        row(32, 5, True, 0.3),
        row(16, 10, True, 0.2, sigma=0.6),
        row(16, 10, True, 0.2, sigma=0.6),
        row(32, 5, True, 0.25, sigma=0.6),
    ]
    best = sweep.cheapest(rows)
    # Three settings have N*T = 160 and all their episodes succeeded; N=16 T=10 is fastest.
    assert best["config"]["samples"] == 16 and best["config"]["horizon"] == 10
    assert best["config"]["sigma"] == 0.6 and best["wall_per_episode_s"] == 0.2
    assert best["episodes"] == 2
    assert sweep.cheapest([row(16, 5, False, 0.1)]) is None


@pytest.mark.slow
def test_cli_sweep_limit_then_rest(swept, tmp_path, capsys):
    """`mppi-leg sweep --limit 2` stops after 2 rows; the rerun adds the other 2 only."""
    out = tmp_path / "cli"
    n0 = sweep.compile_count()
    args = ["sweep", *CLI_GRID, "--sigma", "0.6", "--chunk", str(CHUNK), "--out", str(out)]
    assert cli.main([*args, "--limit", "2", "--no-plots"]) == 0
    assert len(sweep.read_rows(out / "rows.jsonl")) == 2
    assert cli.main(args) == 0
    text = capsys.readouterr()
    assert "2 episodes run, 2 already done" in text.out
    assert "reach: cheapest configuration" in text.out or "reach: no configuration" in text.out
    assert "sweep [" in text.err  # the progress bar
    assert (out / "heatmap_N_sigma.png").is_file()
    rows = sweep.read_rows(out / "rows.jsonl")
    assert len(rows) == 4 and sweep.compile_count() == n0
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
        (["--setting", "nope=1"], "unknown setting 'nope'"),
        (["--setting", "max_speed"], "expected NAME=V1,V2"),
        (["--kp", "30,30"], "kp=.*one per actuator"),
    ],
)
def test_cli_sweep_bad_args(args, needle, capsys, tmp_path):
    with pytest.raises(SystemExit) as e:
        cli.main(["sweep", "--out", str(tmp_path), *args])
    assert e.value.code == 2
    assert needle.split(".*")[0] in capsys.readouterr().err


# Reach (sigma x0.6 seed 1, x1 seed 0) and the goal above the leg (sigma x0.6 seed 1).
@pytest.mark.slow
@pytest.mark.parametrize("index", [1, 4, 3])
def test_cross_check_mujoco_plant(swept, configs, index):
    """The MJX-plant row against the MuJoCo C plant's episode of the same configuration.

    Both plants are built from the same MjModel (the same soft contacts); they differ in
    float precision and solver details and the controller's sampling then diverges. Stated
    tolerance: the same success and criteria, no tick without contact; final base positions
    within 2 mm on the reach task (as test_sim.py's check; the base has converged) and within
    1 cm on the goal above the leg, where after 1 s the base is still moving up along the
    knee-stop arc (seen: 5.3 mm apart).
    """
    cfg = configs[index]
    tol = 2e-3 if cfg.task == "reach" else 1e-2
    row = _by_key(swept["result"].merged)[cfg.key()]
    # The C plant's controller is the CLI's (joint stops "branch"; the sweep's is "always").
    robot, fam, controller = robots.build(cfg.model, cfg.task, samples=16, horizon=5)
    goal = fam.scenario_params(cfg.task, fam.stance(robot))["goal"]
    np.testing.assert_allclose((row["goal_x"], row["goal_z"]), goal)
    sigma = sweep.joint_sigma(cfg.model, cfg.sigma)  # the scale times the defaults
    params = controller.make_params(sigma=sigma, temperature=cfg.temperature, goal=goal)
    plant = make_plant_params(robot, cfg.kp, cfg.kd)
    key = jax.random.key(cfg.seed)
    log = sim.run_mujoco(controller, params, plant, duration=cfg.duration, key=key)
    ref = sweep.metrics_from_log(log, cfg)
    # The row's metrics are summarize's (the task's evaluate), NaN and inf as None.
    direct = sim.summarize(log, robot, controller.task, params.task)
    assert ref["success"] == direct["success"] and ref["final_x"] == direct["final_x"]
    assert ref["criteria"] == row["criteria"]
    assert ref["success"] == row["success"], (ref, row)
    assert ref["final_error"] == pytest.approx(row["final_error"], abs=tol)
    gap = np.hypot(ref["final_x"] - row["final_x"], ref["final_z"] - row["final_z"])
    assert gap < tol, gap
    assert ref["ticks_no_contact"] == row["ticks_no_contact"] == 0


@pytest.mark.slow
def test_two_processes_two_devices_each(swept, background):
    """Two processes x two devices: the same rows as one device in one process, bit for bit."""
    out, procs = background
    _wait(procs, out)
    parts = [sweep.read_rows(out / f"rows-p{i}.jsonl") for i in range(2)]
    assert [len(p) for p in parts] == [4, 4]
    for i in range(2):
        # Process i took the configurations i, i + 2, ... and ran them on its two devices.
        assert [r["index"] for r in parts[i]] == [i, i + 2, i + 4, i + 6]
        assert all(r["process"] == i and r["n_devices"] == 2 for r in parts[i])
        assert all(r["chunk_size"] == TWO_DEVICE_CHUNK for r in parts[i])
    merged = sweep.read_rows(out / "merged.jsonl")  # written by process 0
    assert [r["index"] for r in merged] == list(range(8))
    ref = _by_key(swept["result"].merged)
    assert {r["key"] for r in merged} == set(ref)
    for r in merged:
        _same_episode_values(r, ref[r["key"]], rtol=0, atol=0)  # bit-identical
    # The merge step from the part files gives the same table.
    again = sweep.merge(out)
    assert [r["key"] for r in again] == [r["key"] for r in merged]
    meta = json.loads((out / "meta-p1.json").read_text())["runs"][-1]["versions"]
    assert meta["process_count"] == 2 and meta["process_index"] == 1
    assert meta["device_count"] == 4 and len(meta["local_devices"]) == 2
    run = json.loads((out / "meta.json").read_text())["runs"][-1]
    assert run["share"] == 8 and run["process_count"] == 2 and run["status"] == "complete"
    assert run["new_rows"] == 8 and [p["new_rows"] for p in run["processes"]] == [4, 4]


@pytest.mark.slow
def test_tracking_tasks_in_one_chunk():
    """A circle and step goals: one program (one chunk of 2), tracking columns filled.

    1.5 s, not 1 s: the tracking task scores the ticks from 1 s after the start on
    (tracking.SETTLE_AFTER), so a 1 s episode has no scored tick and no RMS.
    """
    cfgs = sweep.grid(
        samples=[16], horizon=[5], tasks=["track-circle", "track-steps"], duration=1.5
    )
    assert len({c.static() for c in cfgs}) == 1 and cfgs[0].static()[-1] == "track"
    n0 = sweep.compile_count()
    calls = []
    rows = sweep.run_configs(cfgs, chunk=2, on_compile=lambda *a: calls.append(a))
    assert sweep.compile_count() == n0 + 1
    # The compile announced (seconds None), then its time.
    assert [c[:2] for c in calls] == [(cfgs[0].static(), 2)] * 2
    assert calls[0][2] is None and calls[1][2] == pytest.approx(rows[0]["compile_s"], abs=1e-3)
    assert [r["task"] for r in rows] == ["track-circle", "track-steps"]
    for r in rows:
        assert list(r) == list(sweep.COLUMNS)
        assert r["criteria"] == "track" and r["ticks"] == 300 and r["chunk_size"] == 2
        assert isinstance(r["success"], bool) and not r["any_nan"]
        assert 0 < r["track_rms"] <= r["track_max"] < 0.05, r
        assert r["final_error"] is not None and r["final_x"] is not None
        # The goal task's columns are None for a tracking row.
        for k in (
            "goal_x",
            "goal_z",
            "time_to_converge",
            "closest_x",
            "closest_z",
            "final_dist_closest",
            "max_dist_closest_last_second",
            "fell",
        ):
            assert r[k] is None, k
