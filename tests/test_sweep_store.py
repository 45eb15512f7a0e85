"""Sweep folders survive kills, concurrent writers and foreign lines; user errors are named.

Nothing here compiles an episode: the rows are synthetic (every column, made-up values),
written into a folder and read back through the store's functions (``merge``, ``read_rows``,
``run_sweep`` on a folder whose rows are all there, the lock and the appender). The other
processes are plain Python ones that use the same API.
"""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from mppi_jax import cli, files, sweep
from mppi_jax.cli import sweep_command
from mppi_jax.sweep import store
from mppi_jax.sweep.columns import config_row

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT), JAX_PLATFORMS="cpu")
GRID = dict(samples=[16], horizon=[5], sigma=[0.6, 1.0], tasks=["reach"], seeds=[0, 1])

_TEMPLATE = {c: None for c in sweep.COLUMNS} | {
    "model": "planar_leg",
    "task": "reach",
    "goal_x": 0.03,
    "goal_z": 0.6,
    "samples": 16,
    "horizon": 5,
    "sigma": 1.0,
    "sigma_joints": "0.05 0.05 0.05",
    "temperature": 0.5,
    "kp": "30 30 15",
    "kd": "1 1 0.5",
    "weights": "{}",
    "settings": "{}",
    "duration": 1.0,
    "weighting": "trajectory",
    "zmp": "smooth",
    "criteria": "reach",
    "success": True,
    "final_error": 0.0012,
    "final_x": 0.03,
    "final_z": 0.6,
    "any_nan": False,
    "all_ok": True,
    "ticks": 200,
    "compile_s": 0.0,
    "chunk_size": 4,
    "chunk_wall_s": 0.04,
    "wall_per_episode_s": 0.01,
    "device": "cpu:cpu",
    "n_devices": 1,
    "process": 0,
}


def fake_row(i: int, **kw) -> dict:
    """A synthetic row (every column) of index ``i``."""
    return _TEMPLATE | {"key": f"{i:016x}", "index": i, "seed": i, "success": i % 3 != 0} | kw


def row_of(config) -> dict:
    """A synthetic finished row of a real configuration (as if its episode had run)."""
    return _TEMPLATE | config_row(config)


def write_lines(path: Path, rows, extra: bytes = b"") -> None:
    with open(path, "ab") as f:
        f.write("".join(json.dumps(r) + "\n" for r in rows).encode() + extra)


def child(code: str, *args) -> subprocess.Popen:
    """A Python process running ``code`` (stdout piped: it says when it is ready)."""
    return subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(code), *map(str, args)],
        cwd=ROOT,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def wait_for(proc: subprocess.Popen, word: str, timeout=60) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        line = proc.stdout.readline()
        if line.strip() == word:
            return
        if not line and proc.poll() is not None:
            raise AssertionError(f"child exited {proc.returncode}: {proc.stderr.read()[-2000:]}")
    raise AssertionError(f"child did not say {word!r}")


@pytest.fixture(scope="module")
def configs():
    return sweep.grid(**GRID)


# Crash-safe files ------------------------------------------------------------------------


def test_atomic_write_leaves_old_file_on_error(tmp_path):
    p = tmp_path / "summary.txt"
    files.write_atomic(p, "old\n")
    with pytest.raises(RuntimeError), files.atomic_open(p) as f:
        f.write(b"new, half written")
        raise RuntimeError
    assert p.read_text() == "old\n"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["summary.txt"]  # no temporary left
    files.write_atomic(p, "new\n")
    assert p.read_text() == "new\n"


def test_json_files_hold_no_nan_or_infinity():
    text = files.dumps({"a": float("nan"), "b": [np.float32("inf"), 1.5], "c": np.int64(3)})
    assert json.loads(text) == {"a": None, "b": [None, 1.5], "c": 3}
    assert "NaN" not in text and "Infinity" not in text


def test_resumed_appender_closes_a_truncated_line(tmp_path):
    p = tmp_path / "rows.jsonl"
    fragment = json.dumps(fake_row(2))[:40].encode()
    write_lines(p, [fake_row(0), fake_row(1)], extra=fragment)  # a kill mid-line
    before = p.read_bytes()
    with pytest.warns(sweep.RowsSkipped, match="line 3: incomplete last line"):
        assert [r["index"] for r in sweep.read_rows(p)] == [0, 1]
    with files.LineAppender(p) as f:
        f.write([json.dumps(fake_row(2))])
    after = p.read_bytes()
    assert after.startswith(before) and after[len(before) : len(before) + 1] == b"\n"
    with pytest.warns(sweep.RowsSkipped, match="line 3: not JSON"):
        assert [r["index"] for r in sweep.read_rows(p)] == [0, 1, 2]


def test_stub_and_foreign_lines_are_kept_aside_not_fatal(tmp_path):
    good = [fake_row(i) for i in range(6)]
    nan_row = fake_row(6, final_error=float("nan"))  # a foreign writer's NaN
    no_success = {k: v for k, v in fake_row(7).items() if k != "success"}
    write_lines(tmp_path / "rows.jsonl", good[:3])
    with open(tmp_path / "rows.jsonl", "a") as f:
        f.write('{"key": "0123456789abcdef"}\n')  # a stub
        f.write("hello, not json\n")
        f.write(json.dumps(no_success) + "\n")
        f.write(json.dumps(nan_row) + "\n")
    write_lines(tmp_path / "rows-p1.jsonl", good[3:])
    write_lines(tmp_path / "rows-old.jsonl", [fake_row(99)])  # not a source: not read
    sources = {p.name: p.read_bytes() for p in store.source_files(tmp_path)}
    assert sorted(sources) == ["rows-p1.jsonl", "rows.jsonl"]
    with pytest.warns(sweep.RowsSkipped, match="skipped 3 line") as rec:
        merged = sweep.merge(tmp_path)
    text = str(rec[0].message)
    assert "rows.jsonl line 4: missing columns" in text and "line 5: not JSON" in text
    assert "line 6: missing columns ['success']" in text and store.REJECTED in text
    assert [r["index"] for r in merged] == [0, 1, 2, 3, 4, 5, 6]
    assert merged[6]["final_error"] is None  # a NaN read as None, written as null
    table = (tmp_path / store.MERGED).read_text()
    assert "NaN" not in table and json.loads(table.splitlines()[6])["final_error"] is None
    assert len((tmp_path / store.TABLE).read_text().splitlines()) == 8  # header + 7
    rejected = [json.loads(x) for x in (tmp_path / store.REJECTED).read_text().splitlines()]
    assert [(r["file"], r["line"]) for r in rejected] == [("rows.jsonl", n) for n in (4, 5, 6)]
    assert rejected[1]["text"] == "hello, not json" and rejected[1]["reason"] == "not JSON"
    # The sources are read, never written; a second merge keeps nothing twice, silently.
    assert {p.name: p.read_bytes() for p in store.source_files(tmp_path)} == sources
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert sweep.merge(tmp_path) == sweep.read_rows(tmp_path / store.MERGED)
    assert len((tmp_path / store.REJECTED).read_text().splitlines()) == 3


def test_resume_and_meta_list_of_runs_no_compile(tmp_path, configs):
    """Two sweeps into one folder whose rows are all there: nothing runs, both are listed."""
    out = tmp_path / "sweep"
    out.mkdir()
    rows = [row_of(c) for c in configs]
    write_lines(out / "rows.jsonl", rows[:2])
    with open(out / "rows.jsonl", "a") as f:
        f.write('{"key": "stub"}\n')
    write_lines(out / "rows.jsonl", rows[2:], extra=b'{"key": "f00')  # killed mid-line
    before = (out / "rows.jsonl").read_bytes()
    (out / ".merged.jsonl.12345.tmp").write_text("left by a killed merge")
    n0 = sweep.compile_count()
    with pytest.warns(sweep.RowsSkipped):
        res = sweep.run_sweep(configs, out, progress=False)
    assert res.new_rows == 0 and res.skipped == 4 and len(res.merged) == 4
    assert sweep.compile_count() == n0
    after = (out / "rows.jsonl").read_bytes()
    assert after == before + b"\n"  # appended to, closing the cut line; never rewritten
    rejected = (out / store.REJECTED).read_text().splitlines()
    assert [json.loads(x)["line"] for x in rejected] == [3, 6]
    assert not list(out.glob(".*.tmp"))
    again = sweep.run_sweep(configs, out, progress=False)
    assert again.new_rows == 0 and [r["key"] for r in again.merged] == [c.key() for c in configs]
    meta = json.loads((out / "meta.json").read_text())
    assert meta["columns"] == list(sweep.COLUMNS)
    runs = meta["runs"]
    assert len(runs) == 2
    for r in runs:
        assert r["status"] == "complete" and r["new_rows"] == 0 and r["skipped"] == 4
        assert r["ended"] >= r["started"] and r["pid"] == os.getpid()
        assert r["configurations"]["count"] == 4 and r["rows_in_table"] == 4
        assert r["versions"]["mppi_jax"] and r["process_count"] == 1
    assert len(list(out.glob("rows*.csv"))) == 1  # one table, no per-process CSV


def test_old_meta_and_killed_runs_are_recorded(tmp_path, configs):
    out = tmp_path
    write_lines(out / "rows.jsonl", [row_of(c) for c in configs])
    (out / "meta.json").write_text(json.dumps({"versions": {"jax": "0.4"}, "episodes": 4}))
    sweep.run_sweep(configs, out, progress=False)
    runs = json.loads((out / "meta.json").read_text())["runs"]
    assert runs[0]["status"].startswith("unknown") and runs[0]["episodes"] == 4
    # A run killed mid-way leaves "running"; the next one (holding the lock) marks it.
    doc = json.loads((out / "meta.json").read_text())
    doc["runs"][-1]["status"] = "running"
    (out / "meta.json").write_text(json.dumps(doc))
    sweep.run_sweep(configs, out, progress=False)
    runs = json.loads((out / "meta.json").read_text())["runs"]
    assert [r["status"] for r in runs[1:]] == ["killed (no end recorded)", "complete"]


# The lock ----------------------------------------------------------------------------------

HOLD = """
    import sys, time
    from pathlib import Path
    from mppi_jax import files
    with files.lock(Path(sys.argv[1]), what="a test sweep"):
        print("locked", flush=True)
        time.sleep(float(sys.argv[2]))
    print("released", flush=True)
"""


def test_second_sweep_on_a_folder_is_refused(tmp_path, configs):
    """A process holds the folder: a sweep and a merge are refused (or wait), naming it."""
    write_lines(tmp_path / "rows.jsonl", [row_of(c) for c in configs])
    p = child(HOLD, tmp_path, 2.0)
    try:
        wait_for(p, "locked")
        n0 = sweep.compile_count()
        who = re.escape(f"in use by a test sweep (pid {p.pid} on ")
        with pytest.raises(sweep.FolderLocked, match=re.escape(str(tmp_path)) + ".*" + who):
            sweep.run_sweep(configs, tmp_path, progress=False)
        with pytest.raises(sweep.FolderLocked, match=who):
            sweep.merge(tmp_path)
        assert sweep.compile_count() == n0 and not (tmp_path / "meta.json").exists()
        t0 = time.monotonic()
        merged = sweep.merge(tmp_path, wait_s=30)  # waits for the holder to finish
        assert time.monotonic() - t0 > 0.5 and len(merged) == 4
        assert p.wait(10) == 0
    finally:
        p.kill()
    # A holder that is killed leaves no stale lock: the kernel drops it.
    p = child(HOLD, tmp_path, 60)
    try:
        wait_for(p, "locked")
        with pytest.raises(sweep.FolderLocked):
            sweep.merge(tmp_path)
        p.send_signal(signal.SIGKILL)
        p.wait(10)
        assert len(sweep.merge(tmp_path)) == 4
    finally:
        p.kill()


def test_processes_of_one_sweep_share_the_lock(tmp_path):
    """Processes of one multi-process sweep share the folder; a lone sweep or merge does not."""

    def part(i):
        return files.lock(tmp_path, name=f".sweep-p{i}.lock", what=f"process {i} of 2")

    with files.lock(tmp_path, shared=True), part(0), files.lock(tmp_path, shared=True), part(1):
        with pytest.raises(sweep.FolderLocked, match=r"process 0 of 2 \(pid .*process 1 of 2"):
            with files.lock(tmp_path):
                pass
        with pytest.raises(sweep.FolderLocked, match="process 1 of 2"), part(1):
            pass
    with files.lock(tmp_path), pytest.raises(sweep.FolderLocked, match=f"pid {os.getpid()}"):
        with files.lock(tmp_path, shared=True):
            pass


APPEND = """
    import contextlib, json, sys, time
    from pathlib import Path
    from mppi_jax import files
    rows = json.loads(Path(sys.argv[1]).read_text())
    out, locked = Path(sys.argv[2]), sys.argv[3] == "1"
    hold = files.lock(out, what="an appending sweep") if locked else contextlib.nullcontext()
    with hold, files.LineAppender(out / "rows.jsonl") as f:
        print("started", flush=True)
        for lo in range(0, len(rows), 50):
            for r in rows[lo : lo + 50]:
                f.write([json.dumps(r)])
            f.sync()
            time.sleep(0.02)
    print("done", flush=True)
"""


@pytest.mark.parametrize("locked", [False, True])
def test_merge_while_a_process_appends_loses_nothing(tmp_path, locked):
    """A writer appends 2,000 rows while merges run: no row lost, none doubled.

    Unlocked (a writer that takes no lock): each merge sees a prefix and never touches the
    source. Locked (a sweep): a merge waits for it and then has every row.
    """
    rows = [fake_row(i) for i in range(2000)]
    (tmp_path / "in.json").write_text(json.dumps(rows))
    out = tmp_path / "out"
    out.mkdir()
    p = child(APPEND, tmp_path / "in.json", out, int(locked))
    try:
        wait_for(p, "started")
        if locked:
            merged = sweep.merge(out, wait_s=60)
        else:
            counts = []
            while p.poll() is None:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", sweep.RowsSkipped)  # a line in flight
                    merged = sweep.merge(out)
                assert [r["index"] for r in merged] == list(range(len(merged)))
                counts.append(len(merged))
            assert counts == sorted(counts) and len(counts) >= 2, counts
            print(f"merges while appending: {len(counts)}, rows seen {counts[0]} .. {counts[-1]}")
        assert p.wait(60) == 0, p.stderr.read()
    finally:
        p.kill()
    merged = sweep.merge(out)
    assert [r["index"] for r in merged] == list(range(2000))
    lines = (out / "rows.jsonl").read_text().splitlines()
    assert [json.loads(x)["index"] for x in lines] == list(range(2000))
    assert not (out / store.REJECTED).exists()


KILLABLE = """
    import sys
    from mppi_jax.sweep import merge
    print("ready", flush=True)
    merge(sys.argv[1])
    print("merged", flush=True)
"""


@pytest.fixture(scope="module")
def big_folder(tmp_path_factory):
    """50,000 rows in two sources; the merged table of 49,000 of them (the old version)."""
    base = tmp_path_factory.mktemp("big")
    out = base / "sweep"
    out.mkdir()
    write_lines(out / "rows.jsonl", (fake_row(i) for i in range(0, 50_000, 2)))
    write_lines(out / "rows-p1.jsonl", (fake_row(i) for i in range(1, 48_000, 2)))
    sweep.merge(out)
    old = {n: (out / n).read_bytes() for n in (store.MERGED, store.TABLE)}
    write_lines(out / "rows-p1.jsonl", (fake_row(i) for i in range(48_001, 50_000, 2)))
    shutil.copytree(out, base / "copy")
    t0 = time.perf_counter()
    assert len(sweep.merge(base / "copy")) == 50_000
    merge_s = time.perf_counter() - t0
    new = {n: (base / "copy" / n).read_bytes() for n in old}
    assert old != new
    sources = {p.name: p.read_bytes() for p in store.source_files(out)}
    return out, old, new, sources, merge_s


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT], ids=["SIGKILL", "SIGINT"])
def test_merge_killed_at_random_moments(big_folder, sig):
    """A merge of 50,000 rows killed at random moments: every file old or new, whole.

    No row of the sources is lost or doubled (they are never written); the table's files
    are each the old version or the new complete one; after SIGINT no temporary file is
    left; after SIGKILL the next merge removes them.
    """
    out, old, new, sources, merge_s = big_folder
    rng = np.random.default_rng(int(sig))
    outcomes = []
    for delay in rng.uniform(0.05, 1.1 * merge_s, size=3):
        for name, data in old.items():
            (out / name).write_bytes(data)
        p = child(KILLABLE, out)
        try:
            wait_for(p, "ready")
            time.sleep(delay)
            p.send_signal(sig)
            rc = p.wait(60)
        finally:
            p.kill()
        state = {n: "old" if (out / n).read_bytes() == old[n] else "new" for n in old}
        for n in old:
            assert (out / n).read_bytes() in (old[n], new[n]), (n, delay)
        assert {p.name: p.read_bytes() for p in store.source_files(out)} == sources
        left = sorted(x.name for x in out.glob(".*.tmp"))
        if sig == signal.SIGINT:
            assert not left, left
        outcomes.append((round(float(delay), 2), rc, state[store.MERGED], state[store.TABLE], left))
    print(f"merge of 50,000 rows in {merge_s:.2f} s here; {sig.name} at (delay, rc, merged,")
    print(f"  csv, temporaries left): {outcomes}")
    merged = sweep.merge(out)  # the lock is free; stale temporaries go
    assert not list(out.glob(".*.tmp"))
    keys = [r["key"] for r in merged]
    assert len(keys) == len(set(keys)) == 50_000
    assert {n: (out / n).read_bytes() for n in old} == new


# Validation: named, before anything compiles -------------------------------------------------


@pytest.mark.parametrize(
    "items, needle",
    [
        ([{}, {"sigma": True}], "configuration 1: sigma=True must be a number, not a bool"),
        ([{"sigma": "0.5"}], "configuration 0: sigma='0.5' must be a number, not a str"),
        ([{"kp": "30"}], "configuration 0: kp='30' must be a number or one number per"),
        ([{"kd": [1, 1, False]}], r"configuration 0: kd\[2\]=False must be a number"),
        ([{"temperature": "hot"}], "temperature='hot' must be a number, not a str"),
        ([{"duration": "1"}], "duration='1' must be a number, not a str"),
        ([{"goal": ["0.1", 0.6]}], r"goal\[0\]='0.1' must be a number"),
        ([{}, {"weights": {"goal": "abc"}}], "configuration 1: cost weight goal='abc' must be"),
        ([{"settings": {"max_speed": True}}], "setting max_speed=True must be a number"),
        ([{"seed": 2**31}], "configuration 0: seed=2147483648 must be an integer >= 0 and < 2"),
        ([{"seed": 1.0}], "seed=1.0 must be an integer"),
        ([{"duration": 0.001}], r"duration=0.001 s is shorter than one control tick \(dt=0.005"),
        ([{}, {"seed": 1}, {"seed": 0}], "same configuration twice: configurations 0 and 2"),
        ([{"model": ["planar_leg"]}], "model=\\['planar_leg'\\] must be a string"),
    ],
)
def test_configuration_values_are_not_coerced(items, needle):
    n0 = sweep.compile_count()
    with pytest.raises(ValueError, match=needle):
        sweep.configs_from_dicts(items)
    assert sweep.compile_count() == n0


def test_grid_values_are_not_coerced():
    with pytest.raises(ValueError, match="configuration 0: sigma=True must be a number"):
        sweep.grid(**{**GRID, "sigma": [True]})
    with pytest.raises(ValueError, match="configurations 0 and 1, 2 and 3 are equal"):
        sweep.grid(**{**GRID, "seeds": [0, 0]})
    with pytest.raises(ValueError, match="seed=2147483648"):
        sweep.grid(**{**GRID, "seeds": [2**31]})


def test_huge_chunk_refused_before_compiling(tmp_path, monkeypatch):
    """N x chunk past the memory: refused with the estimate and the N that fits."""
    import mppi_jax.controller as controller
    import mppi_jax.memory as memory

    monkeypatch.setattr(memory, "_device_memory", lambda device: 2**28)  # 256 MiB
    cfgs = sweep.grid(samples=[50_000], horizon=[5], seeds=list(range(8)))
    robot = sweep.config.model_info("planar_leg")[0]
    cc = controller.ControllerConfig(num_samples=50_000, horizon=5)
    assert memory.memory_estimate(robot, cc) < 0.5 * 2**28  # one episode fits ...
    n0 = sweep.compile_count()
    with pytest.raises(ValueError, match=r"N=50000, T=5, 8 episodes at once needs about .* GiB"):
        sweep.run_sweep(cfgs, tmp_path, progress=False)  # ... eight at once do not
    assert sweep.compile_count() == n0
    assert not (tmp_path / "rows.jsonl").read_bytes()
    run = json.loads((tmp_path / "meta.json").read_text())["runs"][-1]
    assert run["status"].startswith("error: ValueError: N=50000") and run["new_rows"] == 0


# The command line: every user error named, before anything compiles --------------------------


def _args(*argv):
    parser = cli.build_parser()
    return parser.parse_args(["sweep", "--no-progress", "--no-plots", *map(str, argv)]), parser


@pytest.mark.parametrize(
    "content, needle",
    [
        (None, "no such file"),
        ('[{"samples": 16},\n {"samples": 32,}\n]', r"not valid JSON: .* at line 2 column \d+"),
        ('{"samples": 16}', "expected a JSON list of configuration dicts, got a dict"),
        ('[{"samples": 16}, {"weights": {"goal": "x"}}]', "configuration 1: cost weight goal='x'"),
        ('[{"samples": 16}, {"samples": 16}]', "configurations 0 and 1 are equal"),
        (b"\xff\xfe[]", "not UTF-8 text"),
    ],
)
def test_cli_configs_file_errors_name_it(tmp_path, capsys, content, needle):
    path = tmp_path / "configs.json"
    if isinstance(content, str):
        path.write_text(content)
    elif content is not None:
        path.write_bytes(content)
    n0 = sweep.compile_count()
    with pytest.raises(SystemExit) as e:
        cli.main(["sweep", "--configs", str(path), "--out", str(tmp_path / "o")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and re.search(needle, err), err
    assert f"--configs {path}" in err  # the file named
    assert sweep.compile_count() == n0


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--seeds", "0", "2147483648"], "configuration 1: seed=2147483648"),
        (["--seeds", "3", "3"], "configurations 0 and 1 are equal"),
        (["--duration", "0.001"], "shorter than one control tick"),
        (["--weight", "goal=1,1"], "same configuration twice"),
    ],
)
def test_cli_bad_values_exit_2(tmp_path, capsys, argv, needle):
    with pytest.raises(SystemExit) as e:
        cli.main(["sweep", *argv, "--out", str(tmp_path)])
    assert e.value.code == 2 and needle in capsys.readouterr().err


def test_cli_bad_out_and_busy_out_raise_named_errors(tmp_path, configs):
    n0 = sweep.compile_count()
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    for out, kind, needle in [
        (a_file, NotADirectoryError, f"{a_file}: not a folder"),
        (a_file / "sub", NotADirectoryError, "cannot make the folder: .* is a file"),
    ]:
        with pytest.raises(kind, match=needle):
            sweep_command.sweep(*_args("--out", out))
    with pytest.raises(FileNotFoundError, match="does not exist"):
        sweep_command.sweep(*_args("--merge-only", "--out", tmp_path / "none"))
    busy = tmp_path / "busy"
    busy.mkdir()
    with files.lock(busy, what="another sweep"):
        with pytest.raises(sweep.FolderLocked, match=f"{busy} is in use by another sweep"):
            sweep_command.sweep(*_args("--samples", "16", "--out", busy))
    assert sweep.compile_count() == n0


def test_cli_unwritable_out(tmp_path):
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
    elif Path("/sys/kernel").is_dir():  # root writes anywhere but on a read-only kernel fs
        ro = Path("/sys/kernel")
    else:  # pragma: no cover
        pytest.skip("no folder this user cannot write")
    with pytest.raises(PermissionError, match=f"{ro}: cannot write there"):
        sweep_command.sweep(*_args("--samples", "16", "--out", ro))


def test_cli_huge_samples_refused_before_compiling(tmp_path):
    n0 = sweep.compile_count()
    with pytest.raises(ValueError, match=r"N=1000000000, T=5 needs about .* GiB .*use at most"):
        sweep_command.sweep(*_args("--samples", "1000000000", "--out", tmp_path))
    assert sweep.compile_count() == n0
