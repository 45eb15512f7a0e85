"""``mppi-leg run``: one closed-loop episode, its summary, plot, log and (optionally) video.

In order: the arguments (with ``--config``, a run's JSON fills those not given:
:mod:`.replay`), the output folder and the stem of the files (:mod:`.output`), the video's
and the plot's requirements, the controller (its memory estimate:
:func:`mppi_jax.memory.check_memory`), the duration and start; then the compile (announced
on stderr, then its time) and the episode; then the files: the log (``.npz``) and the JSON
record (the full effective configuration, provenance and summary) together, then the plot
(``.png``), then the video (``.mp4``), each written whole.

The record holds what a replay needs to give the same numbers: the model, its path and the
SHA-256 of its XML, the task and its parameters, the duration, the plant, N, T, the
per-joint sigma (and the scale given), the temperature, the weighting, the ZMP variant, the
governor on or off and its parameters, every cost weight and setting, the gains, the seed,
the package versions and the git commit. Floats are written as the shortest decimal that
gives back the same value in the robot's float type.
"""

from __future__ import annotations

import json
import math
import sys

import jax
import numpy as np

from mppi_jax import provenance
from mppi_jax.cli.options import EXIT_CODES, Unavailable
from mppi_jax.cli.output import (
    free_stem,
    prepare_folder,
    remove_files,
    stem_taken,
    write_files,
)

__all__ = ["run", "table", "jsonable", "plain"]


def fmt(v, scale=1.0, unit="", digits=2):
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "NO"
    return f"{v * scale:.{digits}f}{unit}"


def table(s: dict) -> str:
    """The printed summary of an episode (:func:`mppi_jax.sim.summarize`'s dict)."""
    rows = [("success", fmt(s["success"]) + f" ({s['criteria']} criteria)")]
    if s["criteria"] == "track":
        rows += [
            ("tracking error RMS", fmt(s["track_rms"], 1e3, " mm")),
            ("tracking error max", fmt(s["track_max"], 1e3, " mm")),
        ]
    else:
        rows += [
            ("final error", fmt(s["final_error"], 1e3, " mm")),
            ("max error, last second", fmt(s["max_error_last_second"], 1e3, " mm")),
            ("time to 5 mm", fmt(s["time_to_5mm"], 1.0, " s")),
        ]
        if s["criteria"] == "unreachable":
            rows.append(
                (
                    "closest holdable point",
                    f"({s['closest_x']:.4f}, {s['closest_z']:.4f}) m, final base "
                    f"{s['final_dist_closest'] * 1e3:.1f} mm from it",
                )
            )
    rows += [
        ("contact kept", fmt(s["contact_kept"])),
        (
            "foot slip / lift",
            f"{fmt(s['total_slip'], 1e3, ' mm', 3)} / {fmt(s['max_lift'], 1e3, ' mm', 3)}",
        ),
        ("ZMP inside / margin", f"{fmt(s['zmp_inside'])} / {fmt(s['zmp_margin'], 1e3, ' mm')}"),
        ("compute/tick median", fmt(s["median_compute_ms"], 1.0, " ms")),
        ("compute/tick p99", fmt(s["p99_compute_ms"], 1.0, " ms")),
        ("compute/tick max", fmt(s["max_compute_ms"], 1.0, " ms")),
        ("real-time factor", fmt(s["realtime_factor"], 1.0, "x")),
        ("any NaN", "YES" if s["any_nan"] else "no"),
    ]
    w = max(len(k) for k, _ in rows)
    return "\n".join(f"  {k:<{w}}  {v}" for k, v in rows)


def jsonable(x):
    """``x`` for a strict JSON file: infinite floats as "inf" or "-inf", NaN as null."""
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return x


def plain(x):
    """An array or scalar as Python floats, each the shortest decimal of its own float type.

    ``np.float32(0.6)`` becomes ``0.6`` (not ``0.6000000238418579``), and reads back as the
    same float32: a replayed run gets the same parameters bit for bit.
    """
    a = np.asarray(x)
    if a.ndim:
        return [plain(v) for v in a]
    return float(str(a[()])) if np.issubdtype(a.dtype, np.floating) else a.item()


def split_named(pairs, parser, flag: str) -> dict:
    out = {}
    for name, vals in pairs or ():
        if len(vals) != 1:
            parser.error(f"{flag} {name}: one value for a run, got {vals}")
        out[name] = vals[0]
    return out


def _have(module: str) -> bool:
    try:
        __import__(module)
    except ImportError:
        return False
    return True


def _check_video(sim) -> None:
    try:
        sim.check_video()
    except RuntimeError as e:
        raise Unavailable(f"no video: {e}") from None
    except ImportError as e:
        name = (e.name or "imageio").split(".")[0]
        raise Unavailable(
            f"no video: {name} is not installed: pip install 'mppi_jax[video]' (imageio, "
            "imageio-ffmpeg)"
        ) from None


def _check_viewer(sim) -> None:
    try:
        sim.check_viewer()
    except RuntimeError as e:
        raise Unavailable(f"no viewer: {e}") from None


def _moved_goal(target, params):
    """The goal the viewer left in ``params``, and whether it moved from ``target``."""
    from mppi_jax.sim.viewer import GOAL_TOL, goal_of

    last = goal_of(params)
    if target is None or last is None or np.allclose(last, target, rtol=0.0, atol=GOAL_TOL):
        return target, False
    print(
        f"mppi-leg: the goal was moved in the viewer, last to ({last[0]:.3f}, {last[-1]:.3f}) "
        "m: the summary and the plot are against it",
        file=sys.stderr,
        flush=True,
    )
    return last.tolist(), True


def run(args, parser) -> int:
    """Runs the ``run`` command; the exit code (0, or 3 without a plot, or 130 interrupted).

    Raises:
      ValueError, NotADirectoryError, PermissionError: a bad argument or output folder,
        before anything compiles (``main`` turns them into exit 2).
      FileNotFoundError, ValueError: a ``--config`` file that is missing or not a run's
        JSON (:func:`mppi_jax.cli.replay.read_record`), before anything compiles.
      Unavailable: ``--video`` without OpenGL or imageio, before anything compiles.
    """
    from mppi_jax import robots, sim
    from mppi_jax.cli.replay import apply_record, provenance_notes, read_record
    from mppi_jax.plant import make_plant_params
    from mppi_jax.robot import model_path
    from mppi_jax.robots.planar_leg.governor import GOVERNOR_PARAMS
    from mppi_jax.sim.log import num_ticks

    record = None if args.config is None else read_record(args.config)
    replayed = apply_record(args, record)
    if args.task == "custom" and args.goal is None:
        parser.error("--task custom needs --goal X Z")
    if args.task != "custom" and args.goal is not None:
        parser.error(f"--goal is only used with --task custom (got --task {args.task})")
    if args.viewer and args.plant != "mujoco":
        parser.error("--viewer runs the mujoco plant only (not --plant mjx)")
    weights = {**replayed["weights"], **split_named(args.weight, parser, "--weight")}
    settings = {**replayed["settings"], **split_named(args.setting, parser, "--setting")}

    out = prepare_folder(args.out, "--out")
    base = f"{robots.model_label(args.model)}_{args.task}"
    stem = free_stem(out, base, args.overwrite)
    if args.video:
        _check_video(sim)
    if args.viewer:
        _check_viewer(sim)
    plots = _have("matplotlib")

    governor = {"auto": None, "on": True, "off": False}[args.governor]
    xml = model_path(args.model)
    model_sha256 = provenance.file_sha256(xml)
    versions, git = provenance.package_versions(), provenance.git_commit()
    if record is not None:
        for note in provenance_notes(record, model_sha256, versions, git):
            print(
                f"mppi-leg: warning: replaying {args.config}: {note}; the numbers may differ",
                file=sys.stderr,
                flush=True,
            )
    setup = robots.build(  # check_memory: a tick that cannot fit is refused here
        args.model,
        args.task,
        samples=args.samples,
        horizon=args.horizon,
        weighting=args.weighting,
        zmp=args.zmp,
        governor=governor,
    )
    robot, fam, controller = setup
    scen = fam.scenario(args.task)
    duration = args.duration if args.duration is not None else scen.duration
    if args.viewer and args.duration is None:
        duration = sim.viewer.VIEWER_DURATION  # until the window is closed
    if replayed["task_params"] is not None:
        task_kw = dict(replayed["task_params"])
    else:
        task_kw = fam.scenario_params(args.task, fam.stance(robot), args.goal)
    gov = {k: settings.pop(k) for k in list(settings) if k in GOVERNOR_PARAMS}
    if weights:
        task_kw["weights"] = weights
    if settings:
        task_kw["settings"] = settings
    if gov and scen.kind == "goal":
        task_kw["governor"] = gov
    if replayed["sigma"] is not None:  # the recorded run's per-joint noise
        sigma, scale = replayed["sigma"], replayed["sigma_scale"]
    else:  # --sigma: a scale of the model's per-joint defaults
        scale = 1.0 if args.sigma is None else args.sigma
        sigma = np.asarray(fam.default_sigma(robot), float) * scale
    params = controller.make_params(sigma=sigma, temperature=args.temperature, **task_kw)
    plant = make_plant_params(robot, args.kp, args.kd)
    dt = float(controller.config.dt)
    n = num_ticks(dt, duration)  # at least one tick

    target = task_kw.get("goal")
    where = f"goal ({target[0]:.3f}, {target[1]:.3f}) m" if target is not None else scen.help
    print(
        f"mppi-leg: {args.model}, task {args.task}, {where}, {duration:g} s on the "
        f"{args.plant} plant, N={args.samples} T={controller.config.horizon}",
        flush=True,
    )
    if stem != base:
        print(
            f"mppi-leg: {out / base}.* exists: writing {out / stem}.* (--overwrite replaces it)",
            flush=True,
        )
    if not plots:
        print(
            "mppi-leg: matplotlib is not installed: no plot (pip install 'mppi_jax[plot]'); "
            "the run writes its log and summary and exits with 3",
            file=sys.stderr,
            flush=True,
        )
    key = jax.random.key(args.seed)
    what = "" if args.plant == "mujoco" else f"the {duration:g} s MJX episode, "
    shape = f"N={args.samples}, T={controller.config.horizon}"

    def on_compile(seconds):
        if seconds is None:
            text = f"compiling {what}{shape} (first call) ..."
        else:
            text = f"compiled in {seconds:.1f} s"
        print(f"mppi-leg: {text}", file=sys.stderr, flush=True)

    interrupted = moved = False
    # The host loops' options (the viewer runs the MuJoCo plant's loop).
    host_loop = dict(duration=duration, key=key, progress=args.progress, on_compile=on_compile)
    try:
        if args.viewer:
            print(f"mppi-leg: viewer: {sim.viewer.HELP}", file=sys.stderr, flush=True)
            log, params = sim.run_viewer(controller, params, plant, **host_loop)
            target, moved = _moved_goal(target, params)
        elif args.plant == "mujoco":
            log = sim.run_mujoco(controller, params, plant, **host_loop)
        else:
            log = sim.run_mjx(
                controller, params, plant, duration=duration, key=key, on_compile=on_compile
            )
    except sim.EpisodeInterrupted as e:
        if e.log is None:
            print("mppi-leg: interrupted before the first tick: nothing written", file=sys.stderr)
            return EXIT_CODES["interrupted"]
        log, interrupted = e.log, True
        print(
            f"mppi-leg: interrupted after {e.ticks} of {e.planned} ticks ({e.ticks * dt:g} s): "
            "writing the episode so far",
            file=sys.stderr,
            flush=True,
        )
    except KeyboardInterrupt:
        if args.plant != "mjx":
            raise
        print(
            "mppi-leg: interrupted: the MJX plant runs the episode as one program, nothing of "
            "it was kept; nothing written",
            file=sys.stderr,
        )
        return EXIT_CODES["interrupted"]
    summary = sim.summarize(log, robot, controller.task, params.task)
    ticks = len(log.t)
    if interrupted:
        summary["success"] = False  # the task's criteria are over the whole episode

    gov_on = scen.kind == "goal" and (fam.default_governor(robot) if governor is None else governor)
    record = {
        "model": args.model,
        "model_path": str(xml),
        "model_sha256": model_sha256,
        "task": args.task,
        "task_params": {
            k: np.asarray(v).tolist()
            for k, v in task_kw.items()
            if k not in ("weights", "settings", "governor")
        },
        "stance_base": [float(v) for v in fam.stance(robot)],
        "plant": args.plant,
        "duration": duration,
        "interrupted": interrupted,
        "ticks": ticks,
        "ticks_planned": n,
        "samples": args.samples,
        "horizon": controller.config.horizon,
        "sigma": plain(params.sigma),
        "sigma_scale": scale,
        "temperature": plain(params.temperature),
        "weighting": args.weighting,
        "zmp": args.zmp,
        "governor": "on" if gov_on else "off",
        "governor_params": (
            {k: plain(v) for k, v in params.task.governor._asdict().items()}
            if scen.kind == "goal"
            else None
        ),
        "weights": {k: plain(v) for k, v in params.task.weights.items()},
        "settings": {k: plain(v) for k, v in params.task.cost._asdict().items()},
        "kp": plain(plant.kp),
        "kd": plain(plant.kd),
        "seed": args.seed,
        "versions": versions,
        "git": git,
        "replayed_from": None if args.config is None else str(args.config),
        "summary": summary,
    }
    if args.viewer:  # the summary is against the goal the viewer left
        last = None if target is None else [float(v) for v in np.ravel(target)]
        record["viewer"] = {"goal_moved": moved, "last_goal": last}
    text = json.dumps(jsonable(record), indent=2, allow_nan=False) + "\n"

    print(table(summary))
    if interrupted:
        print(f"  {'interrupted':<22}  after {ticks} of {n} ticks ({ticks * dt:g} s)")
    if not args.overwrite and stem_taken(out, stem):  # by another run, during this one
        stem = free_stem(out, base)
        print(f"mppi-leg: another run took that name meanwhile: writing {out / stem}.*")
    path = {ext: out / f"{stem}.{ext}" for ext in ("npz", "json", "png", "mp4")}
    if args.overwrite:
        # Overwriting: an earlier run's plot and video go first, so that they are never left
        # beside this run's log (the new ones come after it).
        remove_files([path["png"], path["mp4"]])
    write_files(
        [
            (path["npz"], lambda p: np.savez_compressed(p, **log._asdict())),
            (path["json"], lambda p: p.write_text(text)),
        ]
    )
    print(f"wrote {path['npz']} (the episode log)\nwrote {path['json']}", flush=True)
    if plots:
        write_files([(path["png"], lambda p: sim.plot_episode(log, robot, p, target=target))])
        print(f"wrote {path['png']}", flush=True)
    if interrupted:
        return EXIT_CODES["interrupted"]
    if args.video:
        goal = None if moved else target  # a goal moved in the viewer is not in the log
        try:
            write_files([(path["mp4"], lambda p: sim.render_video(log, robot, p, target=goal))])
        except RuntimeError as e:
            raise Unavailable(f"no video: {e}") from None
        print(f"wrote {path['mp4']}")
    if not plots:
        raise Unavailable("no plot: matplotlib is not installed: pip install 'mppi_jax[plot]'")
    return EXIT_CODES["ok"]
