"""The command line (mppi_jax.cli): `mppi-leg run`, its files and its exit codes.

In-process runs reuse the cached controller of the other tests (`robots.build("planar_leg",
"reach")`, N=100: compiled once per session) with episodes of 0.05 to 0.2 s; so do the
replays (`run --config`), whose explicit N, T and governor are that controller's. The one
subprocess test (Ctrl-C) compiles the controller again (about 10 s on 2 cores).
"""

import hashlib
import importlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

import jax
import mujoco
import numpy as np
import pytest

import mppi_jax
from mppi_jax import cli, robots, sim
from mppi_jax.cli import output
from mppi_jax.robots.planar_leg import defaults
from mppi_jax.robots.planar_leg.governor import GOVERNOR_PARAMS

ROOT = Path(mppi_jax.__file__).resolve().parents[1]
RUN_MODULE = importlib.import_module("mppi_jax.cli.run")


@pytest.fixture(scope="module")
def setup():
    robot, fam, controller = robots.build("planar_leg", "reach")
    return robot, fam, controller


def _cli(argv, capsys):
    """``cli.main(argv)`` as a process would end: (exit code, stdout, stderr)."""
    try:
        rc = cli.main(argv)
    except SystemExit as e:  # argparse's errors and --help
        rc = e.code
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.fixture
def no_build(monkeypatch):
    """Fails a test that builds a controller (the step to a compile)."""

    def build(*a, **k):
        raise AssertionError("robots.build was called: the check came after the controller")

    monkeypatch.setattr(robots, "build", build)


def test_cli_run(setup, tmp_path, capsys):
    rc, out, err = _cli(
        ["run", "--duration", "0.2", "--out", str(tmp_path), "--weight", "zmp=2000"], capsys
    )
    assert rc == 0, err
    png = tmp_path / "planar_leg_reach.png"
    js = tmp_path / "planar_leg_reach.json"
    assert png.is_file() and png.stat().st_size > 0
    rec = json.loads(js.read_text())
    assert rec["task"] == "reach" and rec["samples"] == 100
    stance = setup[1].stance(setup[0])
    np.testing.assert_allclose(rec["task_params"]["goal"], np.asarray(stance) + [0.03, -0.03])
    # The run's full effective configuration: every weight and setting, the gains, ...
    assert rec["weights"]["zmp"] == 2000.0 and rec["weights"]["goal"] == 1e4
    assert rec["settings"]["max_speed_x"] == "inf" and rec["kp"] == [30.0, 30.0, 15.0]
    assert set(rec["weights"]) == set(defaults.WEIGHTS)
    assert set(rec["settings"]) == set(defaults.SETTINGS)
    assert rec["governor"] == "on" and rec["governor_params"] == {
        "com_margin": 0.02,
        "ref_speed": "inf",
    }
    assert rec["sigma"] == [0.05, 0.05, 0.05] and rec["sigma_scale"] == 1.0
    assert (rec["temperature"], rec["weighting"], rec["zmp"]) == (0.5, "trajectory", "smooth")
    assert (rec["seed"], rec["plant"], rec["duration"], rec["horizon"]) == (0, "mujoco", 0.2, 5)
    # ... the model's path and hash, the versions and the commit.
    xml = mppi_jax.model_path("planar_leg")
    assert rec["model_path"] == str(xml)
    assert rec["model_sha256"] == hashlib.sha256(xml.read_bytes()).hexdigest()
    v = rec["versions"]
    assert v["jax"] == jax.__version__ and v["mujoco"] == mujoco.__version__
    assert v["mppi_jax"] == mppi_jax.__version__ and v["mujoco_mjx"] and v["jaxlib"]
    assert rec["git"] is None or re.fullmatch("[0-9a-f]{40}", rec["git"]["commit"])
    assert rec["replayed_from"] is None
    # The compile is announced on stderr, then its time.
    assert "mppi-leg: compiling N=100, T=5 (first call) ..." in err
    assert re.search(r"mppi-leg: compiled in \d+\.\d s", err)
    assert rec["interrupted"] is False and rec["ticks"] == rec["ticks_planned"] == 40
    for k in ("success", "final_error", "contact_kept", "zmp_margin", "median_compute_ms"):
        assert k in rec["summary"]
    log = np.load(tmp_path / "planar_leg_reach.npz")
    assert set(log.files) == set(sim.EpisodeLog._fields) and log["q"].shape == (40, 5)
    assert "final error" in out and "real-time factor" in out and "success" in out
    # Only the three files: no temporary file is left behind.
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "planar_leg_reach.json",
        "planar_leg_reach.npz",
        "planar_leg_reach.png",
    ]


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--samples", "0"], "--samples: must be > 0; got '0'"),
        (["--horizon", "-3"], "--horizon: must be > 0; got '-3'"),
        (["--sigma", "0"], "--sigma: must be > 0; got '0'"),
        (["--duration", "nan"], "--duration: must be > 0; got 'nan'"),
        (["--samples", "ten"], "got 'ten'"),
        (["--task", "custom"], "--goal"),
        (["--goal", "0", "1"], "only used with --task custom"),
        (["--model", "nope"], "no model 'nope': a shipped model"),
        (["--weight", "gaol=1"], "unknown cost weights ['gaol']"),
        (["--setting", "mu=-1"], "mu=-1.0 must be finite and >= 0"),
        (["--kp", "30,30"], "kp=(30.0, 30.0) must be"),
        (["--duration", "0.004"], "shorter than one control tick (dt=0.005 s)"),
    ],
)
def test_cli_bad_args(args, needle, capsys, tmp_path):
    rc, _, err = _cli(["run", "--out", str(tmp_path), *args], capsys)
    assert rc == 2
    assert needle in err
    assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # refused before anything was written


def test_samples_beyond_memory(capsys, tmp_path):
    """`--samples 1000000000`: the memory estimate refuses it before compiling (exit 2)."""
    t0 = time.perf_counter()
    rc, out, err = _cli(["run", "--samples", "1000000000", "--out", str(tmp_path)], capsys)
    assert rc == 2 and time.perf_counter() - t0 < 5.0
    assert "mppi-leg: error: N=1000000000, T=5 needs about" in err
    assert "GiB for its arrays" in err and "use at most about N=" in err
    assert "Traceback" not in err and "mppi-leg:" not in out  # refused before the run began


@pytest.mark.parametrize("where", ["file", "below a file"])
def test_bad_out_refused_before_compiling(where, tmp_path, capsys, no_build):
    f = tmp_path / "f"
    f.write_text("not a folder")
    out = f if where == "file" else f / "sub"
    t0 = time.perf_counter()
    rc, _, err = _cli(["run", "--out", str(out)], capsys)
    assert rc == 2 and time.perf_counter() - t0 < 2.0
    assert f"mppi-leg: error: --out {out}: " in err
    assert ("not a folder" if where == "file" else f"{f} is a file") in err
    assert "Traceback" not in err
    assert f.read_text() == "not a folder"


def test_unwritable_out_refused(tmp_path, capsys, monkeypatch, no_build):
    ro = tmp_path / "ro"
    ro.mkdir()
    if os.geteuid() == 0:  # root writes anywhere: refuse the write probe instead
        real_open = Path.open

        def open_(self, *a, **k):
            if self.name.startswith(".write-test"):
                raise PermissionError(13, "Permission denied", str(self))
            return real_open(self, *a, **k)

        monkeypatch.setattr(Path, "open", open_)
    ro.chmod(0o500)
    try:
        rc, _, err = _cli(["run", "--out", str(ro)], capsys)
    finally:
        ro.chmod(0o700)
    assert rc == 2 and "Traceback" not in err
    assert f"mppi-leg: error: --out {ro}: cannot write there (Permission denied)" in err


def test_prepare_folder(tmp_path):
    deep = tmp_path / "a" / "b"
    assert output.prepare_folder(deep) == deep and deep.is_dir()
    assert list(deep.iterdir()) == []  # the write probe is gone
    (tmp_path / "file").write_text("")
    with pytest.raises(NotADirectoryError, match="--out .*file: not a folder"):
        output.prepare_folder(tmp_path / "file")
    with pytest.raises(NotADirectoryError, match="--dir .*: cannot make the folder: .*is a file"):
        output.prepare_folder(tmp_path / "file" / "a" / "b", "--dir")


def test_stems_and_overwrite(setup, tmp_path, capsys):
    """A second run gets the next stem; --overwrite reuses the first and drops its stale files."""
    args = ["run", "--duration", "0.05", "--out", str(tmp_path)]
    assert _cli(args, capsys)[0] == 0
    first = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert sorted(first) == [f"planar_leg_reach.{e}" for e in ("json", "npz", "png")]
    rc, out, _ = _cli(args, capsys)
    assert rc == 0
    first_stem, second_stem = tmp_path / "planar_leg_reach", tmp_path / "planar_leg_reach-2"
    assert f"{first_stem}.* exists: writing {second_stem}.*" in out
    assert f"wrote {tmp_path / 'planar_leg_reach-2.npz'}" in out
    # The first run's files are untouched; the second's are a set of their own.
    assert {n: (tmp_path / n).read_bytes() for n in first} == first
    assert {p.name for p in tmp_path.iterdir()} == set(first) | {
        f"planar_leg_reach-2.{e}" for e in ("json", "npz", "png")
    }
    # An old video of the first stem: --overwrite replaces the set and removes it.
    (tmp_path / "planar_leg_reach.mp4").write_bytes(b"an old video")
    rc, out, _ = _cli([*args[:2], "0.1", *args[3:], "--overwrite"], capsys)
    assert rc == 0 and "exists: writing" not in out
    names = {p.name for p in tmp_path.iterdir()}
    assert "planar_leg_reach.mp4" not in names and not any("-3" in n for n in names)
    assert json.loads((tmp_path / "planar_leg_reach.json").read_text())["ticks"] == 20
    assert np.load(tmp_path / "planar_leg_reach.npz")["t"].shape == (20,)
    assert not any(n.startswith(".") for n in names)  # no temporary file left


def test_free_stem(tmp_path):
    assert output.free_stem(tmp_path, "m_t") == "m_t"
    (tmp_path / "m_t.npz").write_bytes(b"")
    (tmp_path / "m_t-2_frames").mkdir()
    (tmp_path / "m_t-3.json").write_text("")
    (tmp_path / "m_t-4x.json").write_text("")  # another stem
    assert output.free_stem(tmp_path, "m_t") == "m_t-4"
    assert output.free_stem(tmp_path, "m_t", overwrite=True) == "m_t"
    assert output.stem_taken(tmp_path, "m_t-3") and not output.stem_taken(tmp_path, "m_t-4")


def test_write_files_whole(tmp_path):
    """A write that fails replaces none of the files and leaves no temporary file."""
    a, b = tmp_path / "x.json", tmp_path / "x.npz"
    a.write_text("old")

    def fail(p):
        p.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        output.write_files([(a, lambda p: p.write_text("new")), (b, fail)])
    assert a.read_text() == "old" and not b.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["x.json"]
    assert output.write_files([(a, lambda p: p.write_text("new"))]) == [a]
    umask = os.umask(0)
    os.umask(umask)
    assert a.read_text() == "new" and a.stat().st_mode & 0o777 == 0o666 & ~umask


def test_failure_halfway_no_mixed_set(setup, tmp_path, capsys, monkeypatch):
    """The plot failing after the log: the new log and summary, and no old plot beside them."""
    args = ["run", "--duration", "0.05", "--out", str(tmp_path)]
    assert _cli(args, capsys)[0] == 0
    old_png = (tmp_path / "planar_leg_reach.png").read_bytes()
    assert old_png

    def broken(log, robot, path, target=None):
        Path(path).write_bytes(b"half a png")
        raise RuntimeError("the plot broke")

    monkeypatch.setattr(sim, "plot_episode", broken)
    with pytest.raises(RuntimeError, match="the plot broke"):  # a bug: exit 1, its traceback
        cli.main([*args[:2], "0.1", *args[3:], "--overwrite"])
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "planar_leg_reach.json",
        "planar_leg_reach.npz",
    ]
    assert json.loads((tmp_path / "planar_leg_reach.json").read_text())["ticks"] == 20


ERRORS = [
    (ValueError("sigma=-1 must be > 0"), "mppi-leg: error: sigma=-1 must be > 0"),
    (FileNotFoundError(2, "No such file or directory", "c.json"), "error: c.json: No such file"),
    (NotADirectoryError(20, "Not a directory", "out/x"), "error: out/x: Not a directory"),
    (PermissionError(13, "Permission denied", "/ro"), "error: /ro: Permission denied"),
    (FileExistsError("out/a exists"), "mppi-leg: error: out/a exists"),
]


@pytest.mark.parametrize("exc, needle", ERRORS, ids=[type(e).__name__ for e, _ in ERRORS])
def test_exit_2_for_user_errors(exc, needle, monkeypatch, capsys):
    def command(args, parser):
        raise exc

    monkeypatch.setattr(RUN_MODULE, "run", command)
    rc, _, err = _cli(["run"], capsys)
    assert rc == 2 and needle in err and "Traceback" not in err


def test_exit_codes_of_the_rest(monkeypatch, capsys):
    """3: a missing capability; 130: Ctrl-C; a bug propagates with its traceback (exit 1)."""
    raised = {}

    def command(args, parser):
        raise raised["e"]

    monkeypatch.setattr(RUN_MODULE, "run", command)
    for exc, code, needle in [
        (cli.Unavailable("no video: no GL"), 3, "mppi-leg: no video: no GL"),
        (ModuleNotFoundError("no", name="matplotlib"), 3, "pip install 'mppi_jax[plot]'"),
        (ModuleNotFoundError("no", name="imageio"), 3, "pip install 'mppi_jax[video]'"),
        (KeyboardInterrupt(), 130, "mppi-leg: interrupted"),
    ]:
        raised["e"] = exc
        rc, _, err = _cli(["run"], capsys)
        assert rc == code and needle in err, (exc, err)
    for bug in (RuntimeError("a bug"), ModuleNotFoundError("no", name="numpyy"), KeyError("k")):
        raised["e"] = bug
        with pytest.raises(type(bug)):
            cli.main(["run"])
    assert _cli(["--help"], capsys)[0] == 0


def test_video_without_gl_exit_3(tmp_path, capsys, monkeypatch, no_build):
    def no_gl(*a, **k):
        raise mujoco.FatalError("an OpenGL platform library has not been loaded")

    monkeypatch.setattr(mujoco, "Renderer", no_gl)
    rc, _, err = _cli(["run", "--video", "--out", str(tmp_path)], capsys)
    assert rc == 3 and "mppi-leg: no video:" in err and "MUJOCO_GL=egl" in err
    assert "Traceback" not in err and list(tmp_path.iterdir()) == []  # before the run


def test_video_without_imageio_exit_3(tmp_path, capsys, monkeypatch, no_build):
    class Renderer:
        def __init__(self, *a, **k):
            pass

        def close(self):
            pass

    monkeypatch.setattr(mujoco, "Renderer", Renderer)
    monkeypatch.setitem(sys.modules, "imageio", None)
    monkeypatch.setitem(sys.modules, "imageio.v2", None)
    rc, _, err = _cli(["run", "--video", "--out", str(tmp_path)], capsys)
    assert rc == 3 and "no video: imageio is not installed" in err
    assert "pip install 'mppi_jax[video]'" in err and "Traceback" not in err


def test_no_matplotlib_writes_the_log_and_exits_3(setup, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    rc, _, err = _cli(["run", "--duration", "0.05", "--out", str(tmp_path)], capsys)
    assert rc == 3 and "no plot: matplotlib is not installed" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "planar_leg_reach.json",
        "planar_leg_reach.npz",
    ]


@pytest.mark.slow
def test_sigint_writes_the_ticks_done(tmp_path):
    """Ctrl-C during the episode: exit 130, a valid truncated log and summary."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    # The child installs Python's SIGINT handler itself: a parent (a shell's background job)
    # may have left SIGINT ignored, which Python would keep.
    code = (
        "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
        "from mppi_jax.cli import main; sys.exit(main())"
    )
    out = tmp_path / "out"
    err = tmp_path / "stderr.txt"
    cmd = [sys.executable, "-c", code, "run", "--duration", "60", "--out", str(out)]
    with open(err, "w") as ferr:
        proc = subprocess.Popen(
            [*cmd, "--progress"], env=env, stdout=subprocess.PIPE, stderr=ferr, text=True
        )
        try:
            deadline = time.monotonic() + 120
            while "t= 0.500 s" not in err.read_text():  # compiled, and 0.5 s simulated
                assert proc.poll() is None and time.monotonic() < deadline, err.read_text()
                time.sleep(0.1)
            proc.send_signal(signal.SIGINT)
            stdout, _ = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
    text = err.read_text()
    assert proc.returncode == 130, text
    assert "interrupted after" in text and "Traceback" not in text
    rec = json.loads((out / "planar_leg_reach.json").read_text())
    assert rec["interrupted"] is True and rec["ticks_planned"] == 12000
    assert 100 <= rec["ticks"] < 12000 and rec["summary"]["ticks"] == rec["ticks"]
    assert rec["summary"]["success"] is False
    log = np.load(out / "planar_leg_reach.npz")
    assert set(log.files) == set(sim.EpisodeLog._fields)
    for name in log.files:
        assert log[name].shape[0] == rec["ticks"], name
    assert np.all(np.isfinite(log["q"])) and np.all(log["n_contacts"] > 0)
    np.testing.assert_allclose(np.diff(log["t"]), 0.005)
    assert f"wrote {out / 'planar_leg_reach.npz'}" in stdout


def test_name_taken_during_the_run(setup, tmp_path, capsys, monkeypatch):
    """Another run's files appearing under the chosen stem meanwhile: the next stem is used."""
    real = sim.run_mujoco

    def run_mujoco(*a, **k):
        (tmp_path / "planar_leg_reach.json").write_text("another run's")
        return real(*a, **k)

    monkeypatch.setattr(sim, "run_mujoco", run_mujoco)
    rc, out, _ = _cli(["run", "--duration", "0.05", "--out", str(tmp_path)], capsys)
    assert rc == 0 and "another run took that name meanwhile" in out
    assert (tmp_path / "planar_leg_reach.json").read_text() == "another run's"
    assert json.loads((tmp_path / "planar_leg_reach-2.json").read_text())["ticks"] == 10


def test_interrupted_episode_is_written(setup, tmp_path, capsys, monkeypatch):
    """What `run` does with an EpisodeInterrupted (no signal): the ticks done, exit 130."""
    real = sim.run_mujoco

    def run_mujoco(*a, **k):
        log = real(*a, **{**k, "stop": lambda i: i == 7})
        raise sim.EpisodeInterrupted(log, 7, 40)

    monkeypatch.setattr(sim, "run_mujoco", run_mujoco)
    rc, out, err = _cli(["run", "--duration", "0.2", "--out", str(tmp_path)], capsys)
    assert rc == 130 and "interrupted after 7 of 40 ticks (0.035 s)" in err
    rec = json.loads((tmp_path / "planar_leg_reach.json").read_text())
    assert rec["interrupted"] and (rec["ticks"], rec["ticks_planned"]) == (7, 40)
    assert not rec["summary"]["success"] and rec["summary"]["ticks"] == 7
    assert np.load(tmp_path / "planar_leg_reach.npz")["q"].shape == (7, 5)
    assert (tmp_path / "planar_leg_reach.png").is_file()

    # Before the first tick (e.g. during the compile) there is nothing to write.
    def during_compile(*a, **k):
        raise sim.EpisodeInterrupted(None, 0, 40)

    monkeypatch.setattr(sim, "run_mujoco", during_compile)
    rc, _, err = _cli(["run", "--out", str(tmp_path / "b")], capsys)
    assert rc == 130 and "before the first tick: nothing written" in err
    assert list((tmp_path / "b").iterdir()) == []


def test_mjx_interrupted(tmp_path, capsys, monkeypatch):
    def run_mjx(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(sim, "run_mjx", run_mjx)
    rc, _, err = _cli(["run", "--plant", "mjx", "--out", str(tmp_path)], capsys)
    assert rc == 130 and "the MJX plant runs the episode as one program" in err
    assert list(tmp_path.iterdir()) == []


def _record(path: Path) -> dict:
    return json.loads(path.read_text())


CONFIG_FIELDS = (
    "model",
    "model_sha256",
    "task",
    "task_params",
    "plant",
    "duration",
    "samples",
    "horizon",
    "sigma",
    "sigma_scale",
    "temperature",
    "weighting",
    "zmp",
    "governor",
    "governor_params",
    "weights",
    "settings",
    "kp",
    "kd",
    "seed",
)


def test_replay_gives_the_same_numbers(setup, tmp_path, capsys):
    """A 0.2 s run with changed values, replayed from its JSON: identical q and tau."""
    first = tmp_path / "first"
    args = ["--sigma", "0.8", "--temperature", "0.4", "--weight", "zmp=2000"]
    args += ["--setting", "max_speed=0.1", "--setting", "ref_speed=0.5", "--kp", "25,30,15"]
    rc, _, err = _cli(
        ["run", "--duration", "0.2", "--seed", "3", "--out", str(first), *args], capsys
    )
    assert rc == 0, err
    js = first / "planar_leg_reach.json"
    rec = _record(js)
    assert rec["sigma"] == [0.04, 0.04, 0.04] and rec["sigma_scale"] == 0.8
    assert rec["settings"]["max_speed"] == 0.1 and rec["governor_params"]["ref_speed"] == 0.5
    assert rec["kp"] == [25.0, 30.0, 15.0] and rec["temperature"] == 0.4 and rec["seed"] == 3

    # The recorded N, T and governor are the cached controller's (no second compile).
    assert robots.build("planar_leg", "reach", horizon=5, governor=True).controller is setup[2]
    again = tmp_path / "again"
    rc, _, err = _cli(["run", "--config", str(js), "--out", str(again)], capsys)
    assert rc == 0, err
    assert "is not the recorded run's" not in err and "other versions" not in err
    a, b = np.load(first / "planar_leg_reach.npz"), np.load(again / "planar_leg_reach.npz")
    for name in ("q", "tau", "qd", "tau_star", "reference"):
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    rec2 = _record(again / "planar_leg_reach.json")
    assert {k: rec2[k] for k in CONFIG_FIELDS} == {k: rec[k] for k in CONFIG_FIELDS}
    assert (
        rec2["replayed_from"] == str(js) and rec2["summary"]["final_x"] == rec["summary"]["final_x"]
    )

    # The options given override the recorded values; the rest stay the recorded ones.
    over = tmp_path / "over"
    argv = ["run", "--config", str(js), "--seed", "4", "--duration", "0.05", "--weight", "goal=2e4"]
    rc, _, err = _cli([*argv, "--out", str(over)], capsys)
    assert rc == 0, err
    rec3 = _record(over / "planar_leg_reach.json")
    assert rec3["seed"] == 4 and rec3["duration"] == 0.05 and rec3["ticks"] == 10
    assert rec3["weights"] == {**rec["weights"], "goal": 20000.0}
    for k in ("sigma", "temperature", "settings", "governor_params", "kp", "task_params"):
        assert rec3[k] == rec[k], k


def test_replay_warns_of_a_changed_model(setup, tmp_path, capsys):
    rc, _, _ = _cli(["run", "--duration", "0.05", "--out", str(tmp_path)], capsys)
    assert rc == 0
    js = tmp_path / "planar_leg_reach.json"
    rec = _record(js)
    rec["model_sha256"] = "0" * 64
    rec["versions"]["mujoco"] = "0.0.1"
    js.write_text(json.dumps(rec))
    rc, _, err = _cli(["run", "--config", str(js), "--out", str(tmp_path / "b")], capsys)
    assert rc == 0
    assert f"mppi-leg: warning: replaying {js}: the model 'planar_leg' is not the recorded" in err
    assert "its XML's sha256 was 000000000000..." in err and "the numbers may differ" in err
    assert f"other versions than the recorded run's: mujoco 0.0.1 -> {mujoco.__version__}" in err


@pytest.mark.parametrize(
    "content, needle",
    [
        (None, "--config {}: no such file"),
        ("[1, 2]", "expected a run's JSON object"),
        ("{", "not valid JSON: Expecting property name"),
        ('{"task": "reach"}', "no 'model': not a run's JSON"),
        ('{"model": "m", "task": "reach"}', "model='m' is neither a shipped model"),
        ('{"model": "planar_leg", "task": "reach", "seed": 1.5}', "seed=1.5 must be an integer"),
        ('{"model": "planar_leg", "task": "reach", "sigma": 0.05}', "sigma=0.05 must be a list"),
        ('{"model": "planar_leg", "task": "reach", "plant": "x"}', "plant='x' is not one of"),
    ],
)
def test_bad_config_refused_before_compiling(content, needle, tmp_path, capsys, no_build):
    path = tmp_path / "run.json"
    if content is not None:
        path.write_text(content)
    rc, _, err = _cli(["run", "--config", str(path), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and needle.format(path) in err and "Traceback" not in err


@pytest.mark.parametrize("model", ["planar_leg", "planar_leg_free"])
def test_weights_lists_every_name_with_the_models_default(model, capsys):
    rc, out, err = _cli(["weights", "--model", model], capsys)
    assert rc == 0, err
    robot = robots.build(model).robot
    lines = {
        line.split()[0]: line.split()[1:] for line in out.splitlines() if line.startswith("  ")
    }
    expected = {
        **defaults.default_weights(robot),
        **defaults.default_settings(robot),
        **GOVERNOR_PARAMS,
    }
    docs = {**defaults.WEIGHT_DOCS, **defaults.SETTING_DOCS}
    for name, value in expected.items():
        default, used, *doc = lines[name]
        assert float(default) == pytest.approx(value, rel=1e-5), name  # printed to 6 digits
        assert used == (
            "no" if model == "planar_leg" and name in defaults.FREE_PITCH_ONLY else "yes"
        )
        if name in docs:
            assert " ".join(doc) == docs[name]
    free = model == "planar_leg_free"
    assert lines["capture"][0] == ("5000" if free else "1000")
    assert lines["zmp_edge"][0] == ("50000" if free else "10000")  # 10 x capture
    assert lines["pitch_rate"][0] == "62.5"  # pitch / pitch_gain**2
    assert lines["max_speed_x"][0] == "inf"
    assert "sigma 0.015 0.05 0.05" in out if free else "sigma 0.05 0.05 0.05" in out
    assert f"T={6 if free else 5} steps of {20 if free else 5} ms" in out
    assert f"lambda {0.1 if free else 0.5}," in out and "governor on" in out
    # The tracking task has no governor.
    rc, out, _ = _cli(["weights", "--model", model, "--task", "track"], capsys)
    assert rc == 0 and "capture" in out and "governor" not in out and "com_margin" not in out


def test_bare_command_prints_help_and_version(capsys):
    rc, out, _ = _cli([], capsys)
    assert rc == 0 and out.startswith("usage: mppi-leg") and "weights" in out and "sweep" in out
    rc, out, _ = _cli(["--version"], capsys)
    assert rc == 0
    lines = out.splitlines()
    assert lines[0] == f"mppi_jax {mppi_jax.__version__}"
    for dist in ("jax", "jaxlib", "mujoco", "mujoco-mjx"):
        assert f"{dist} {metadata.version(dist)}" in lines, dist
    # The help says what --sigma means.
    rc, out, _ = _cli(["run", "--help"], capsys)
    assert rc == 0 and "scale of the model's per-joint default noise" in " ".join(out.split())
