"""Hyperparameter sweeps over batched closed-loop MJX episodes, sharded over devices.

A sweep is a list of :class:`EpisodeConfig` (from :func:`grid` or :func:`configs_from_dicts`).
Each one is a closed-loop episode of the whole-body MPPI controller on the MJX plant (the
same episode function as :func:`mppi_jax.sim.run_mjx`: controller and ``mjx.step`` plant in
one ``lax.scan``). The configurations are grouped by what changes shapes or code (model,
N, T, duration, weighting, ZMP variant): each group compiles once (cached in this process)
and the traced values (goal, sigma, lambda, Kp, Kd, cost weights, seed) of its episodes are
batched with ``vmap`` inside that one program, in chunks of a fixed size.

Devices: a chunk is sharded over a 1-D mesh of this process's devices
(``jax.local_devices()``: one CPU, one GPU or several) with a ``NamedSharding``, the chunk
padded to a multiple of the device count (the padding episodes are dropped). Under
``jax.distributed.initialize`` (one process per host) process ``i`` of ``n`` takes the
configurations ``i, i + n, ...`` of the list, runs them on its own devices (no cross-process
collective), writes its own rows file ``rows-p<i>.jsonl``; at the end the processes meet at a
barrier of JAX's coordination service, send their rows to process 0 through its key-value
store, and process 0 writes the merged ``rows.jsonl`` / ``rows.csv`` (:func:`merge` does the
same from the part files on disk).

Results survive: every finished episode is appended at once to ``rows*.jsonl`` (the source
of truth) and ``rows*.csv`` as one row keyed by :meth:`EpisodeConfig.key` (a hash of the
configuration); a rerun into the same folder skips the keys already there.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import hashlib
import io
import itertools
import json
import math
import platform
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from mppi_jax import mppi, sim
from mppi_jax.controller import ControllerState, check_weight
from mppi_jax.cost import CostWeights

__all__ = [
    "COLUMNS",
    "TASK_NAMES",
    "EpisodeConfig",
    "SweepResult",
    "grid",
    "configs_from_dicts",
    "run_sweep",
    "run_configs",
    "episode_metrics",
    "metrics_from_log",
    "cheapest",
    "read_rows",
    "merge",
    "report",
    "versions",
    "compile_count",
]

#: Task names (goals relative to the stance, :func:`mppi_jax.cli.task_goal`).
TASK_NAMES = ("reach", "unreachable-up", "unreachable-forward")

#: Success radius of the reach task [m], and the time within which it must be reached [s].
REACH_TOL = 5e-3
REACH_TIME = 3.0
#: Total foot slip allowed [m]; a tick with ``|slip|`` or lift at or above this is a violation.
SLIP_TOL = 1e-3
LIFT_TOL = 1e-3
#: Unreachable goals: distance to the closest reachable point over the last second [m].
SETTLE_TOL = 1e-2
#: A goal whose closest reachable point is farther than this is judged unreachable [m].
REACHABLE_TOL = 1e-3
#: The robot has fallen when its base is lower than this fraction of its start height.
FALL_FRACTION = 0.5

#: Columns of the rows table, in order: configuration, metrics, run.
CONFIG_COLUMNS = (
    "key",
    "index",
    "model",
    "task",
    "goal_x",
    "goal_z",
    "samples",
    "horizon",
    "sigma",
    "temperature",
    "kp",
    "kd",
    "weights",
    "seed",
    "duration",
    "weighting",
    "zmp",
)
METRIC_COLUMNS = (
    "criteria",
    "success",
    "final_error",
    "final_x",
    "final_z",
    "time_to_converge",
    "closest_x",
    "closest_z",
    "final_dist_closest",
    "max_dist_closest_last_second",
    "contact_violations",
    "ticks_no_contact",
    "ticks_slip",
    "ticks_lift",
    "total_slip",
    "max_lift",
    "zmp_violations",
    "zmp_margin",
    "peak_torque",
    "peak_torque_frac",
    "cost_per_tick",
    "mean_cost_per_tick",
    "any_nan",
    "all_ok",
    "fell",
    "ticks",
)
RUN_COLUMNS = (
    "compile_s",
    "chunk_size",
    "chunk_wall_s",
    "wall_per_episode_s",
    "device",
    "n_devices",
    "process",
)
COLUMNS = CONFIG_COLUMNS + METRIC_COLUMNS + RUN_COLUMNS

_WEIGHT_NAMES = CostWeights._fields
_KP = (30.0, 30.0, 15.0)
_KD = (1.0, 1.0, 0.5)


# --------------------------------------------------------------------------------------
# Configurations
# --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class EpisodeConfig:
    """One closed-loop episode of a sweep (hashable; plain Python values).

    Attributes:
      model: shipped model name (``mppi_jax.robot.MODELS``).
      samples, horizon: MPPI ``N`` and ``T`` (static: one compile per value).
      sigma: noise std as a fraction of each torque limit (traced).
      temperature: MPPI lambda, relative (traced).
      kp, kd: Eq 4 gains, one per actuator (traced).
      weights: overrides of the model's cost weights as sorted ``(name, value)``
        pairs (traced).
      task: a name of :data:`TASK_NAMES`, or ``"custom"`` for an explicit goal.
      goal: base goal world ``(x, z)`` [m] (traced).
      seed: PRNG seed of the controller (traced).
      duration: simulated time [s] (static).
      weighting, zmp: controller variants (static; see
        :class:`mppi_jax.controller.ControllerConfig`).
      index: position in the sweep's list (for ordering; not part of the key).
    """

    model: str
    samples: int
    horizon: int
    sigma: float
    temperature: float
    kp: tuple[float, ...]
    kd: tuple[float, ...]
    weights: tuple[tuple[str, float], ...]
    task: str
    goal: tuple[float, float]
    seed: int
    duration: float
    weighting: str = "trajectory"
    zmp: str = "smooth"
    index: int = dataclasses.field(default=0, compare=False)

    def identity(self) -> dict:
        """The configuration as a JSON-ready dict, without ``index``."""
        d = dataclasses.asdict(self)
        d.pop("index")
        d["weights"] = dict(self.weights)
        return d

    def key(self) -> str:
        """Stable hash (16 hex digits) of the configuration, the rows' resume key."""
        text = json.dumps(self.identity(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def static(self) -> tuple:
        """What compiles: episodes with equal ``static()`` share one program."""
        return (self.model, self.samples, self.horizon, self.duration, self.weighting, self.zmp)


#: The keys a configuration dict may have (:func:`configs_from_dicts`): the fields of an
#: :class:`EpisodeConfig` but its ``index``.
CONFIG_KEYS = tuple(f.name for f in dataclasses.fields(EpisodeConfig) if f.name != "index")


@functools.lru_cache(maxsize=8)
def _robot_and_base(model: str):
    from mppi_jax.controller import planar_base
    from mppi_jax.robot import MODELS, load_robot

    if model not in MODELS:
        raise ValueError(f"unknown model {model!r}: choose one of {sorted(MODELS)}.")
    robot = load_robot(model)
    return robot, planar_base(robot)


def _stance(model: str) -> np.ndarray:
    robot, base = _robot_and_base(model)
    return sim.base_xz(base, robot.q0)


def _values(name: str, values, example: str) -> list:
    vals = list(values) if isinstance(values, Iterable) and not isinstance(values, str) else None
    if vals is None:
        raise ValueError(f"{name}={values!r} must be a list of values, e.g. {example}.")
    if not vals:
        raise ValueError(
            f"{name} is empty: the grid would have no episode; give at least one "
            f"value, e.g. {example}."
        )
    return vals


def _positive_int(name: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v <= 0:
        raise ValueError(f"{name}={v!r} must be a positive integer (e.g. {name}=32).")
    return int(v)


def _positive_float(name: str, v) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        f = float("nan")
    if not (math.isfinite(f) and f > 0):
        raise ValueError(f"{name}={v!r} must be a finite number > 0.")
    return f


def _gains(name: str, v, nu: int) -> tuple[float, ...]:
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        a = np.full(nu, float(a))
    if a.shape != (nu,) or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(
            f"{name}={v!r} must be a finite number >= 0 or {nu} of them (one per actuator)."
        )
    return tuple(float(x) for x in a)


def _weights(w) -> tuple[tuple[str, float], ...]:
    if w is None:
        return ()
    if not isinstance(w, dict):
        raise ValueError(
            f"weights={w!r} must be a dict of CostWeights overrides, e.g. {{'goal': 2e4}}."
        )
    out = []
    for k, v in sorted(w.items()):
        if k not in _WEIGHT_NAMES:
            raise ValueError(f"unknown cost weight {k!r}: choose among {list(_WEIGHT_NAMES)}.")
        out.append((k, check_weight(k, v)))
    return tuple(out)


def _goal(task: str, goal, model: str) -> tuple[str, tuple[float, float]]:
    from mppi_jax.cli import task_goal

    if goal is not None:
        g = np.asarray(goal, dtype=float)
        if g.shape != (2,) or not np.all(np.isfinite(g)):
            raise ValueError(
                f"goal={goal!r} must be a finite base position (x, z) in metres, shape (2,); "
                f"got shape {g.shape}."
            )
        return "custom", (float(g[0]), float(g[1]))
    if task not in TASK_NAMES:
        raise ValueError(
            f"unknown task {task!r}: choose one of {list(TASK_NAMES)} or give an explicit goal "
            "(x, z)."
        )
    g = task_goal(task, _stance(model))
    return task, (float(g[0]), float(g[1]))


def _config(
    index,
    model,
    samples,
    horizon,
    sigma,
    temperature,
    kp,
    kd,
    weights,
    task,
    goal,
    seed,
    duration,
    weighting,
    zmp,
) -> EpisodeConfig:
    from mppi_jax.controller import ControllerConfig, default_horizon

    robot, _ = _robot_and_base(model)
    samples = _positive_int("samples", samples)
    horizon = default_horizon(robot) if horizon is None else _positive_int("horizon", horizon)
    ControllerConfig(
        num_samples=samples, horizon=horizon, weighting=weighting, zmp_penalty=zmp
    )  # validates the variants
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed={seed!r} must be an integer >= 0.")
    task, goal = _goal(task, goal, model)
    return EpisodeConfig(
        model=model,
        samples=samples,
        horizon=horizon,
        sigma=_positive_float("sigma", sigma),
        temperature=_positive_float("temperature", temperature),
        kp=_gains("kp", kp, robot.nu),
        kd=_gains("kd", kd, robot.nu),
        weights=_weights(weights),
        task=task,
        goal=goal,
        seed=int(seed),
        duration=_positive_float("duration", duration),
        weighting=weighting,
        zmp=zmp,
        index=index,
    )


def grid(
    *,
    model: str = "planar_leg",
    samples: Sequence[int] = (100,),
    horizon: Sequence[int | None] = (None,),
    sigma: Sequence[float] = (0.05,),
    temperature: Sequence[float] = (0.5,),
    kp: Sequence = (_KP,),
    kd: Sequence = (_KD,),
    weights: Sequence[dict] = ({},),
    tasks: Sequence[str] = ("reach",),
    goals: Sequence = (),
    seeds: Sequence[int] = (0,),
    duration: float = 1.0,
    weighting: str = "trajectory",
    zmp: str = "smooth",
) -> list[EpisodeConfig]:
    """The Cartesian product of the values given, as a list of :class:`EpisodeConfig`.

    The order is ``samples, horizon, sigma, temperature, kp, kd, weights, goal, seed`` (the
    last varies fastest); the goals are the tasks' (named, :data:`TASK_NAMES`) followed by the
    explicit ``goals`` (task ``"custom"``).

    Args:
      model: shipped model name.
      samples: MPPI N values (positive integers).
      horizon: MPPI T values (positive integers; ``None``: the model's,
        :func:`mppi_jax.controller.default_horizon`).
      sigma: noise values, fractions of the torque limits (> 0).
      temperature: MPPI lambda values (> 0).
      kp: Kp values, each a number or one per actuator (>= 0).
      kd: Kd values, as ``kp``.
      weights: dicts of overrides of the model's cost weights
        (:func:`mppi_jax.controller.default_weights`; ``{}``: those).
      tasks: task names.
      goals: explicit base goals ``(x, z)`` [m].
      seeds: controller seeds (integers >= 0).
      duration: simulated time of every episode [s].
      weighting: MPPI weighting (``ControllerConfig.weighting``).
      zmp: ZMP penalty variant (``ControllerConfig.zmp_penalty``).

    Returns:
      The configurations.

    Raises:
      ValueError: naming the bad value: an empty list (no goal at all included), a
        non-positive N, T, sigma, temperature or duration, an unknown task or weight name,
        a goal that is not ``(x, z)``.
    """
    lists = {
        "samples": _values("samples", samples, "samples=[32, 64]"),
        "horizon": _values("horizon", horizon, "horizon=[5]"),
        "sigma": _values("sigma", sigma, "sigma=[0.03, 0.05]"),
        "temperature": _values("temperature", temperature, "temperature=[0.5]"),
        "kp": _values("kp", kp, "kp=[(30, 30, 15)]"),
        "kd": _values("kd", kd, "kd=[(1, 1, 0.5)]"),
        "weights": _values("weights", weights, "weights=[{}]"),
        "seeds": _values("seeds", seeds, "seeds=[0, 1]"),
    }
    tasks = list(tasks) if not isinstance(tasks, str) else [tasks]
    goal_list = [(t, None) for t in tasks] + [("custom", g) for g in goals]
    if not goal_list:
        raise ValueError(
            "tasks and goals are both empty: give a task (e.g. tasks=['reach']) "
            "or an explicit goal (x, z)."
        )
    out = []
    prod = itertools.product(
        lists["samples"],
        lists["horizon"],
        lists["sigma"],
        lists["temperature"],
        lists["kp"],
        lists["kd"],
        lists["weights"],
        goal_list,
        lists["seeds"],
    )
    for i, (n, t, s, lam, p, d, w, (task, g), seed) in enumerate(prod):
        out.append(
            _config(i, model, n, t, s, lam, p, d, w, task, g, seed, duration, weighting, zmp)
        )
    return out


def configs_from_dicts(items: Sequence[dict]) -> list[EpisodeConfig]:
    """Configurations from a list of dicts (e.g. a JSON file), missing fields defaulted.

    Keys: ``model, samples, horizon, sigma, temperature, kp, kd, weights, task`` (or ``goal``
    ``[x, z]``), ``seed, duration, weighting, zmp``; the defaults are the controller's
    (N=100, the model's T and cost weights, sigma 0.05, lambda 0.5, the README's gains), task
    ``reach``, seed 0, 1 s.

    Raises:
      ValueError: on an empty list, an unknown key or a bad value (see :func:`grid`).
    """
    items = list(items)
    if not items:
        raise ValueError(
            "the list of configurations is empty: give at least one, e.g. "
            '[{"samples": 32, "task": "reach"}].'
        )
    known = set(CONFIG_KEYS)
    out = []
    for i, d in enumerate(items):
        if not isinstance(d, dict):
            raise ValueError(f"configuration {i} is {d!r}; expected a dict.")
        bad = set(d) - known
        if bad:
            raise ValueError(
                f"configuration {i}: unknown keys {sorted(bad)}; known: {sorted(known)}."
            )
        out.append(
            _config(
                i,
                d.get("model", "planar_leg"),
                d.get("samples", 100),
                d.get("horizon"),
                d.get("sigma", 0.05),
                d.get("temperature", 0.5),
                d.get("kp", _KP),
                d.get("kd", _KD),
                d.get("weights", {}),
                d.get("task", "reach"),
                d.get("goal"),
                d.get("seed", 0),
                d.get("duration", 1.0),
                d.get("weighting", "trajectory"),
                d.get("zmp", "smooth"),
            )
        )
    return out


# --------------------------------------------------------------------------------------
# The compiled, batched, sharded episode
# --------------------------------------------------------------------------------------

_COMPILED: dict = {}
_COMPILES = {"n": 0}


def compile_count() -> int:
    """How many batched episode programs this process has compiled (for tests)."""
    return _COMPILES["n"]


def _controller(cfg: EpisodeConfig):
    from mppi_jax.cli import build_controller

    # Vmapped over episodes, a cond on the joint-stop state would run (and compile) both
    # rollout paths; "always" takes the held-joint one, which gives the same result.
    return build_controller(
        cfg.model, cfg.samples, cfg.horizon, cfg.weighting, cfg.zmp, stop_path="always"
    )[1]


def _batched_episode(controller, n_ticks: int, substeps: int, q0: np.ndarray):
    """``(params (B,...), seeds (B,), start) -> per-tick arrays (B, n)``: vmapped episodes."""
    robot, base = controller.robot, controller.base
    episode = sim._mjx_episode_fn(controller, n_ticks, substeps)
    q0_dev = q0.astype(robot.dtype)
    lim = np.max(np.abs(robot.tau_limits), axis=1).astype(robot.dtype)

    mcfg = controller.config.mppi(robot.nu)
    T = controller.config.horizon

    def one(params, seed, start_arr):
        # As controller.init (which checks a concrete q on the host), for a traced seed.
        q = jnp.asarray(q0_dev)
        cstate = ControllerState(
            mppi=mppi.init(mcfg, jnp.zeros((T, robot.nu), robot.dtype), jax.random.key(seed)),
            last_q=q,
            last_qd=jnp.zeros(robot.nv, robot.dtype),
            ref_angles=(
                controller.projector.angles0(q)
                if controller.projector is not None
                else jnp.zeros(2, robot.dtype)
            ),
            ref_point=jnp.stack([q[base.x] + base.origin[0], q[base.z] + base.origin[1]]),
        )
        r = episode(params, cstate, q, start_arr)
        q = r["q"]
        finite = (
            jnp.all(jnp.isfinite(q), -1)
            & jnp.all(jnp.isfinite(r["qd"]), -1)
            & jnp.all(jnp.isfinite(r["tau_star"]), -1)
            & jnp.all(jnp.isfinite(r["tau"]), -1)
        )
        return {
            "base_pos": jnp.stack(
                [q[:, base.x] + base.origin[0], q[:, base.z] + base.origin[1]], -1
            ),
            "normal_force": r["normal_force"],
            "n_contacts": r["n_contacts"],
            "foot_slip": r["foot_slip"],
            "foot_lift": r["foot_lift"],
            "zmp": r["zmp"],
            "tau_abs": jnp.max(jnp.abs(r["tau"]), -1),
            "tau_frac": jnp.max(jnp.abs(r["tau"]) / lim, -1),
            "finite": finite,
            "ok": r["ok"],
            "best_cost": r["best_cost"],
            "mean_cost": r["mean_cost"],
        }

    return jax.vmap(one, in_axes=(0, 0, None))


def _compiled(controller, n_ticks: int, substeps: int, chunk: int, devices: tuple, q0):
    """The AOT-compiled program of one chunk (cached per controller, shapes and devices)."""
    key = (controller, n_ticks, substeps, chunk, devices, q0.tobytes())
    hit = _COMPILED.get(key)
    if hit is not None:
        return hit, 0.0
    robot = controller.robot
    mesh = Mesh(np.asarray(devices, dtype=object), ("batch",))
    batch = NamedSharding(mesh, PartitionSpec("batch"))
    repl = NamedSharding(mesh, PartitionSpec())
    p1 = controller.make_params(goal=np.zeros(2))

    def spec(x):
        x = jnp.asarray(x)
        return jax.ShapeDtypeStruct((chunk, *x.shape), x.dtype, sharding=batch)

    args = (
        jax.tree.map(spec, p1),
        jax.ShapeDtypeStruct((chunk,), jnp.int32, sharding=batch),
        jax.ShapeDtypeStruct((3,), robot.dtype, sharding=repl),
    )
    fn = jax.jit(
        _batched_episode(controller, n_ticks, substeps, q0),
        in_shardings=(batch, batch, repl),
        out_shardings=batch,
    )
    t0 = time.perf_counter()
    compiled = fn.lower(*args).compile()
    dt = time.perf_counter() - t0
    _COMPILES["n"] += 1
    _COMPILED[key] = (compiled, batch, repl)
    return _COMPILED[key], dt


def _batch_params(configs: Sequence[EpisodeConfig], dtype):
    """Host arrays of the traced values, stacked over episodes."""
    from mppi_jax.controller import ControllerParams, default_weights

    base_w = default_weights(_robot_and_base(configs[0].model)[0])  # one model per batch
    w = {
        n: np.array([dict(c.weights).get(n, getattr(base_w, n)) for c in configs], dtype)
        for n in _WEIGHT_NAMES
    }
    nu = len(configs[0].kp)
    params = ControllerParams(
        goal=np.array([c.goal for c in configs], dtype),
        sigma=np.repeat(np.array([[c.sigma] for c in configs], dtype), nu, axis=1),
        temperature=np.array([c.temperature for c in configs], dtype),
        kp=np.array([c.kp for c in configs], dtype),
        kd=np.array([c.kd for c in configs], dtype),
        weights=CostWeights(**w),
    )
    seeds = np.array([c.seed for c in configs], np.int32)
    return params, seeds


# --------------------------------------------------------------------------------------
# Metrics
# --------------------------------------------------------------------------------------


def _time_within(t: np.ndarray, err: np.ndarray, tol: float) -> np.ndarray:
    """Per episode, the first time after which ``err < tol`` to the end (NaN if never)."""
    bad = ~(err < tol)  # NaN counts as bad
    n = err.shape[1]
    any_bad = bad.any(axis=1)
    last_bad = n - 1 - np.argmax(bad[:, ::-1], axis=1)
    out = np.where(
        any_bad, np.where(last_bad == n - 1, np.nan, t[np.minimum(last_bad + 1, n - 1)]), t[0]
    )
    return out.astype(float)


_CLOSEST: dict = {}


def _closest(model: str, goal: tuple[float, float]) -> np.ndarray:
    """:func:`mppi_jax.reach.closest_reachable`, once per distinct goal (host)."""
    from mppi_jax.reach import closest_reachable

    k = (model, goal)
    if k not in _CLOSEST:
        robot, base = _robot_and_base(model)
        _CLOSEST[k] = np.asarray(closest_reachable(robot, base, np.asarray(goal))[0], float)
    return _CLOSEST[k]


def episode_metrics(out: dict, configs: Sequence[EpisodeConfig], dt: float, start) -> list:
    """Per-episode metrics from a chunk's per-tick arrays (host, NumPy, vectorised).

    Args:
      out: the compiled chunk's outputs, arrays ``(B, n, ...)`` (the first ``len(configs)``
        episodes are used).
      configs: the episodes' configurations.
      dt: control period [s].
      start: :func:`mppi_jax.sim.mjx_start`'s host quantities (support band).

    Returns:
      One dict of :data:`METRIC_COLUMNS` per episode (JSON-ready: floats, ints, bools,
      None for undefined values such as a time never reached).
    """
    B = len(configs)
    o = {k: np.asarray(v)[:B] for k, v in out.items()}
    n = o["zmp"].shape[1]
    t = np.arange(n) * dt
    goals = np.array([c.goal for c in configs], float)
    closest = np.array([_closest(c.model, c.goal) for c in configs])
    bp = o["base_pos"].astype(float)
    err = np.linalg.norm(bp - goals[:, None], axis=-1)
    dist_c = np.linalg.norm(bp - closest[:, None], axis=-1)
    last = t > t[-1] - 1.0
    fz, nc = o["normal_force"], o["n_contacts"]
    slip, lift = np.abs(o["foot_slip"]), o["foot_lift"]
    no_contact = ~(fz > 0) | (nc <= 0)
    slipping = ~(slip < SLIP_TOL)
    lifting = ~(lift < LIFT_TOL)
    sup = start.support
    zmp = o["zmp"].astype(float)
    margin = np.minimum(zmp - sup[0], sup[1] - zmp)
    zmp_bad = ~(margin >= -sim.ZMP_TOL)  # NaN (no load) counts as outside
    any_nan = ~o["finite"].all(axis=1)
    start_z = bp[:, 0, 1]
    fell = np.nanmin(np.where(np.isfinite(bp[..., 1]), bp[..., 1], -np.inf), axis=1) < (
        FALL_FRACTION * start_z
    )
    t5 = _time_within(t, err, REACH_TOL)
    tsettle = _time_within(t, dist_c, SETTLE_TOL)
    rows = []
    for i in range(B):
        reachable = float(np.linalg.norm(closest[i] - goals[i])) < REACHABLE_TOL
        kept = not no_contact[i].any()
        if reachable:
            ttc = t5[i]
            success = (
                bool(np.isfinite(ttc) and ttc <= REACH_TIME)
                and kept
                and float(np.nanmax(slip[i])) < SLIP_TOL
                and not zmp_bad[i].any()
                and not any_nan[i]
            )
        else:
            ttc = tsettle[i]
            success = (
                kept
                and not any_nan[i]
                and not fell[i]
                and bool(np.all(dist_c[i][last] < SETTLE_TOL))
            )
        fin_m = margin[i][np.isfinite(margin[i])]
        cost = o["best_cost"][i][np.isfinite(o["best_cost"][i])]
        mcost = o["mean_cost"][i][np.isfinite(o["mean_cost"][i])]
        rows.append(
            {
                "criteria": "reach" if reachable else "unreachable",
                "success": bool(success),
                "final_error": _f(err[i, -1]),
                "final_x": _f(bp[i, -1, 0]),
                "final_z": _f(bp[i, -1, 1]),
                "time_to_converge": _f(ttc),
                "closest_x": _f(closest[i, 0]),
                "closest_z": _f(closest[i, 1]),
                "final_dist_closest": _f(dist_c[i, -1]),
                "max_dist_closest_last_second": _f(np.max(dist_c[i][last])),
                "contact_violations": int(np.sum(no_contact[i] | slipping[i] | lifting[i])),
                "ticks_no_contact": int(np.sum(no_contact[i])),
                "ticks_slip": int(np.sum(slipping[i])),
                "ticks_lift": int(np.sum(lifting[i])),
                "total_slip": _f(np.max(slip[i])),
                "max_lift": _f(np.max(lift[i])),
                "zmp_violations": int(np.sum(zmp_bad[i])),
                "zmp_margin": _f(np.min(fin_m)) if fin_m.size else None,
                "peak_torque": _f(np.max(o["tau_abs"][i])),
                "peak_torque_frac": _f(np.max(o["tau_frac"][i])),
                "cost_per_tick": _f(np.mean(cost)) if cost.size else None,
                "mean_cost_per_tick": _f(np.mean(mcost)) if mcost.size else None,
                "any_nan": bool(any_nan[i]),
                "all_ok": bool(o["ok"][i].all()),
                "fell": bool(fell[i]),
                "ticks": int(n),
            }
        )
    return rows


def metrics_from_log(log: sim.EpisodeLog, config: EpisodeConfig) -> dict:
    """:func:`episode_metrics` of one :class:`mppi_jax.sim.EpisodeLog` (any plant).

    For the cross-check of a sweep's MJX row against :func:`mppi_jax.sim.run_mujoco`. The
    log has no controller cost, so ``cost_per_tick`` and ``mean_cost_per_tick`` are None.

    Args:
      log: one episode (no batch axis) of ``config``'s model, started at the stance.
      config: its configuration (goal, model).

    Returns:
      The metrics dict (:data:`METRIC_COLUMNS`).
    """
    robot, _ = _robot_and_base(config.model)
    lim = np.max(np.abs(robot.tau_limits), axis=1)
    tau = np.abs(np.asarray(log.tau, float))
    finite = np.all(np.isfinite(log.q), -1) & np.all(np.isfinite(log.qd), -1)
    finite &= np.all(np.isfinite(log.tau_star), -1) & np.all(np.isfinite(log.tau), -1)
    n = len(log.t)
    out = {
        "base_pos": log.base_pos,
        "normal_force": log.normal_force,
        "n_contacts": log.n_contacts,
        "foot_slip": log.foot_slip,
        "foot_lift": log.foot_lift,
        "zmp": log.zmp,
        "tau_abs": tau.max(-1),
        "tau_frac": (tau / lim).max(-1),
        "finite": finite,
        "ok": log.ok,
        "best_cost": np.full(n, np.nan),
        "mean_cost": np.full(n, np.nan),
    }
    out = {k: np.asarray(v)[None] for k, v in out.items()}
    start = sim.mjx_start(robot, np.asarray(log.q[0], float))[0]
    dt = float(log.t[1] - log.t[0]) if n > 1 else 1.0
    return episode_metrics(out, [config], dt, start)[0]


def _f(x):
    """A JSON-ready float (None for NaN or inf)."""
    x = float(x)
    return x if math.isfinite(x) else None


# --------------------------------------------------------------------------------------
# Running
# --------------------------------------------------------------------------------------


def _device_label(devices) -> str:
    d = devices[0]
    kind = getattr(d, "device_kind", d.platform)
    return f"{d.platform}:{kind}"


def _default_chunk(group_size: int, n_dev: int, cap: int = 256) -> int:
    c = min(group_size, cap)
    return int(math.ceil(c / n_dev) * n_dev)


def run_configs(
    configs: Sequence[EpisodeConfig],
    *,
    chunk: int | None = None,
    devices: Sequence | None = None,
    on_chunk: Callable[[list[dict]], None] | None = None,
    group_sizes: dict | None = None,
) -> list[dict]:
    """Runs episodes (no files): group by static config, compile once each, run in chunks.

    Args:
      configs: the episodes.
      chunk: episodes per compiled call (rounded up to a multiple of the device count);
        default ``min(group size, 256)`` rounded up.
      devices: the devices of the 1-D mesh (default ``jax.local_devices()``).
      on_chunk: called with each chunk's rows as soon as they are ready.
      group_sizes: sizes to base the default chunk on, per ``EpisodeConfig.static()``
        (a resumed sweep passes the full groups' sizes so that its chunks, hence its
        compiled programs, are those of the first run).

    Returns:
      The rows (dicts of :data:`COLUMNS`), in the order of ``configs`` within each group.

    Raises:
      ValueError: if ``chunk`` is not a positive integer or ``devices`` is empty.
    """
    devices = tuple(jax.local_devices() if devices is None else devices)
    if not devices:
        raise ValueError("devices is empty: pass None (all local devices) or a list of them.")
    if chunk is not None:
        chunk = _positive_int("chunk", chunk)
    n_dev = len(devices)
    label = _device_label(devices)
    groups: dict = {}
    for c in configs:
        groups.setdefault(c.static(), []).append(c)
    rows = []
    for static, members in groups.items():
        controller = _controller(members[0])
        robot = controller.robot
        n_ticks = sim._num_ticks(controller, members[0].duration)
        sub = sim._num_substeps(controller, None)
        q0 = np.asarray(robot.q0, float)
        start, start_arr = sim.mjx_start(robot, q0)
        size = (group_sizes or {}).get(static, len(members))
        c_size = (
            _default_chunk(size, n_dev) if chunk is None else int(math.ceil(chunk / n_dev) * n_dev)
        )
        (fn, batch, repl), compile_s = _compiled(controller, n_ticks, sub, c_size, devices, q0)
        start_dev = jax.device_put(start_arr, repl)
        dt = float(controller.config.dt)
        for lo in range(0, len(members), c_size):
            part = members[lo : lo + c_size]
            padded = list(part) + [part[-1]] * (c_size - len(part))
            params, seeds = _batch_params(padded, robot.dtype)
            params, seeds = jax.device_put((params, seeds), batch)
            t0 = time.perf_counter()
            out = jax.block_until_ready(fn(params, seeds, start_dev))
            wall = time.perf_counter() - t0
            out = jax.device_get(out)
            metrics = episode_metrics(out, part, dt, start)
            chunk_rows = []
            for c, m in zip(part, metrics):
                row = _config_row(c)
                row.update(m)
                row.update(
                    {
                        "compile_s": round(compile_s, 3),
                        "chunk_size": c_size,
                        "chunk_wall_s": round(wall, 4),
                        "wall_per_episode_s": wall / c_size,
                        "device": label,
                        "n_devices": n_dev,
                        "process": jax.process_index(),
                    }
                )
                chunk_rows.append(row)
            compile_s = 0.0
            rows.extend(chunk_rows)
            if on_chunk is not None:
                on_chunk(chunk_rows)
    return rows


def _config_row(c: EpisodeConfig) -> dict:
    return {
        "key": c.key(),
        "index": c.index,
        "model": c.model,
        "task": c.task,
        "goal_x": c.goal[0],
        "goal_z": c.goal[1],
        "samples": c.samples,
        "horizon": c.horizon,
        "sigma": c.sigma,
        "temperature": c.temperature,
        "kp": " ".join(f"{v:g}" for v in c.kp),
        "kd": " ".join(f"{v:g}" for v in c.kd),
        "weights": json.dumps(dict(c.weights), sort_keys=True),
        "seed": c.seed,
        "duration": c.duration,
        "weighting": c.weighting,
        "zmp": c.zmp,
    }


class _Progress:
    """A plain-text progress bar on stderr (carriage returns on a terminal, else lines)."""

    def __init__(self, total: int, done: int, enabled: bool):
        self.total, self.done, self.enabled = total, done, enabled
        self.t0 = time.perf_counter()
        self.new = 0
        self.tty = enabled and sys.stderr.isatty()
        self.show("start")

    def update(self, k: int, note: str = "") -> None:
        self.done += k
        self.new += k
        self.show(note)

    def show(self, note: str) -> None:
        if not self.enabled:
            return
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * int(round(30 * frac))
        el = time.perf_counter() - self.t0
        rate = self.new / el if el > 0 and self.new else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        eta_s = f"eta {eta:5.0f} s" if math.isfinite(eta) else "eta    ? s"
        line = f"sweep [{bar:<30}] {self.done}/{self.total}  {rate:6.2f} ep/s  {eta_s}  {note}"
        sys.stderr.write(("\r" + line) if self.tty else line + "\n")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled and self.tty:
            sys.stderr.write("\n")


class SweepResult:
    """What :func:`run_sweep` did.

    Attributes:
      rows: every row of this process's share (resumed ones included), in list order.
      new_rows: how many episodes this call ran and wrote.
      skipped: how many were already in the folder.
      out: the output folder.
      merged: the merged rows (process 0 of a multi-process sweep, or a single process).
    """

    def __init__(self, rows, new_rows, skipped, out, merged):
        self.rows, self.new_rows, self.skipped, self.out, self.merged = (
            rows,
            new_rows,
            skipped,
            out,
            merged,
        )


def read_rows(path) -> list[dict]:
    """Rows of a JSON-lines file (a truncated last line, from an interruption, is skipped)."""
    path = Path(path)
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(r, dict) and "key" in r:
            rows.append(r)
    return rows


def _csv_text(rows: Iterable[dict], header: bool) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, extrasaction="ignore", lineterminator="\n")
    if header:
        w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in COLUMNS})
    return buf.getvalue()


def _write_table(out: Path, stem: str, rows: list[dict]) -> None:
    (out / f"{stem}.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (out / f"{stem}.csv").write_text(_csv_text(rows, header=True))


def versions() -> dict:
    """Versions of the stack and the devices (recorded in ``meta.json``)."""
    from importlib import metadata

    import mujoco

    import mppi_jax

    def ver(dist):
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return None

    devs = jax.local_devices()
    return {
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": ver("jaxlib"),
        "mujoco": mujoco.__version__,
        "mujoco_mjx": ver("mujoco-mjx"),
        "mppi_jax": mppi_jax.__version__,
        "platform": platform.platform(),
        "machine": platform.machine(),
        "backend": jax.default_backend(),
        "local_devices": [f"{d.platform}:{getattr(d, 'device_kind', '')}:{d.id}" for d in devs],
        "device_count": jax.device_count(),
        "process_index": jax.process_index(),
        "process_count": jax.process_count(),
    }


def _sort_rows(rows: Iterable[dict]) -> list[dict]:
    by_key = {}
    for r in rows:
        by_key.setdefault(r["key"], r)
    return sorted(by_key.values(), key=lambda r: (r.get("index", 0), r["key"]))


def merge(out) -> list[dict]:
    """Merges the rows files in ``out`` (``rows*.jsonl``) into ``rows.jsonl`` / ``rows.csv``.

    Rows are de-duplicated by key and ordered by their index in the sweep's list. Use it
    after copying the part files of a multi-host sweep (``rows-p<i>.jsonl``) into one
    folder when the hosts do not share a file system.

    Returns:
      The merged rows.
    """
    out = Path(out)
    rows = []
    for p in sorted(out.glob("rows*.jsonl")):
        rows += read_rows(p)
    rows = _sort_rows(rows)
    _write_table(out, "rows", rows)
    return rows


def _kv_client():
    try:
        from jax._src import distributed

        return distributed.global_state.client
    except (ImportError, AttributeError):  # pragma: no cover - depends on the jax version
        return None


def _gather_to_zero(rows: list[dict], tag: str, timeout_s: float) -> list[dict] | None:
    """Sends every process's rows to process 0 via the coordination service's store.

    Returns the union on process 0, None elsewhere. Uses no device collective (CPU
    multi-process collectives need gloo and time out when processes finish far apart).
    """
    client = _kv_client()
    pid, n = jax.process_index(), jax.process_count()
    if client is None:
        raise RuntimeError(
            "this jax has no coordination-service client (jax._src.distributed); merge the "
            "part files with `mppi-leg sweep --merge-only --out DIR` instead."
        )
    ms = int(timeout_s * 1000)
    client.key_value_set(f"mppi_sweep/{tag}/rows/{pid}", json.dumps(rows))
    merged = None
    if pid == 0:
        merged = list(rows)
        for i in range(1, n):
            merged += json.loads(client.blocking_key_value_get(f"mppi_sweep/{tag}/rows/{i}", ms))
    client.wait_at_barrier(f"mppi_sweep/{tag}/done", ms)
    return merged


_RUNS = {"n": 0}  # run_sweep calls in this process (the processes call it in step)


def run_sweep(
    configs: Sequence[EpisodeConfig],
    out,
    *,
    chunk: int | None = None,
    devices: Sequence | None = None,
    limit: int | None = None,
    on_row: Callable[[dict], None] | None = None,
    progress: bool = True,
    plots: bool = False,
    merge_timeout_s: float = 24 * 3600.0,
) -> SweepResult:
    """Runs a sweep into the folder ``out``, resuming from the rows already there.

    Writes (single process) ``out/rows.jsonl`` and ``out/rows.csv``, one row per episode,
    appended as each chunk finishes, and ``out/meta.json`` (versions, devices, sweep size);
    with ``plots``, :func:`report`'s PNGs and ``summary.txt``. With several processes
    (``jax.distributed``), process ``i`` writes ``rows-p<i>.*`` and ``meta-p<i>.json`` and
    process 0 also writes the merged ``rows.*`` and ``meta.json``.

    Args:
      configs: the episodes (:func:`grid`, :func:`configs_from_dicts`).
      out: output folder (created).
      chunk: episodes per compiled call (see :func:`run_configs`).
      devices: this process's mesh devices (default all local devices).
      limit: stop after this many new episodes have been written (an interruption, for
        tests and for budgeted runs); rows beyond it in the last chunk are discarded.
      on_row: called after each row is written (an exception from it stops the sweep; the
        rows written so far stay).
      progress: show a progress bar on stderr.
      plots: write :func:`report`'s PNGs and summary (process 0; needs matplotlib).
      merge_timeout_s: how long process 0 waits for the others' rows.

    Returns:
      A :class:`SweepResult`.

    Raises:
      ValueError: on an empty list, duplicate configurations, or a bad chunk / limit.
    """
    configs = list(configs)
    if not configs:
        raise ValueError(
            "no configurations: the sweep is empty (give at least one value per axis of the grid)."
        )
    keys = [c.key() for c in configs]
    if len(set(keys)) != len(keys):
        raise ValueError(
            "the sweep lists the same configuration twice; remove duplicates "
            "(e.g. repeated seeds or sigma values)."
        )
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 0):
        raise ValueError(f"limit={limit!r} must be an integer >= 0 (or None: no limit).")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pid, n_proc = jax.process_index(), jax.process_count()
    stem = "rows" if n_proc == 1 else f"rows-p{pid}"
    mine = [c for i, c in enumerate(configs) if i % n_proc == pid]

    # Resume: every row already in the folder, from any process.
    done = {}
    for p in sorted(out.glob("rows*.jsonl")):
        for r in read_rows(p):
            done.setdefault(r["key"], r)
    own = _sort_rows(r for r in read_rows(out / f"{stem}.jsonl"))
    _write_table(out, stem, own)  # drops a truncated last line; CSV rebuilt to match
    todo = [c for c in mine if c.key() not in done]
    group_sizes: dict = {}
    for c in mine:
        group_sizes[c.static()] = group_sizes.get(c.static(), 0) + 1

    meta = {
        "versions": versions(),
        "episodes": len(configs),
        "share": len(mine),
        "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "columns": list(COLUMNS),
    }
    (out / ("meta.json" if n_proc == 1 else f"meta-p{pid}.json")).write_text(
        json.dumps(meta, indent=2) + "\n"
    )

    bar = _Progress(len(mine), len(mine) - len(todo), progress)
    written = {"n": 0}

    class _Stop(Exception):
        pass

    jf = (out / f"{stem}.jsonl").open("a")
    cf = (out / f"{stem}.csv").open("a")

    def on_chunk(rows):
        for r in rows:
            if limit is not None and written["n"] >= limit:
                raise _Stop
            jf.write(json.dumps(r) + "\n")
            jf.flush()
            cf.write(_csv_text([r], header=False))
            cf.flush()
            written["n"] += 1
            bar.update(1, f"N={r['samples']} T={r['horizon']}")
            if on_row is not None:
                on_row(r)
        if limit is not None and written["n"] >= limit:
            raise _Stop

    try:
        if todo and (limit is None or limit > 0):
            run_configs(
                todo, chunk=chunk, devices=devices, on_chunk=on_chunk, group_sizes=group_sizes
            )
    except _Stop:
        pass
    finally:
        jf.close()
        cf.close()
        bar.close()

    # This process's share, from whichever file holds it (an earlier run may have had
    # another number of processes).
    mine_keys = {c.key() for c in mine}
    found = [r for p in sorted(out.glob("rows*.jsonl")) for r in read_rows(p)]
    own = _sort_rows(r for r in found if r["key"] in mine_keys)
    merged = None
    if n_proc == 1:
        merged = merge(out)
    else:
        # Every process takes part (also one stopped by ``limit``), or the others would wait
        # at the barrier; process 0 merges what there is with the merged table already there.
        _RUNS["n"] += 1
        tag = hashlib.sha256("".join(keys).encode()).hexdigest()[:12] + f"-{_RUNS['n']}"
        gathered = _gather_to_zero(own, tag, merge_timeout_s)
        if pid == 0:
            merged = _sort_rows(read_rows(out / "rows.jsonl") + gathered)
            _write_table(out, "rows", merged)
            meta_all = dict(meta, share=len(configs))
            (out / "meta.json").write_text(json.dumps(meta_all, indent=2) + "\n")
    if plots and merged is not None:
        report(merged, out)
    return SweepResult(own, written["n"], len(mine) - len(todo), out, merged)


# --------------------------------------------------------------------------------------
# Report: pictures and summary
# --------------------------------------------------------------------------------------

#: The keys that tell configurations apart in the report (all but the task, goal and seed).
_HYPER = tuple(k for k in CONFIG_KEYS if k not in ("task", "goal", "seed"))


def cheapest(rows: Sequence[dict]) -> dict | None:
    """The cheapest hyperparameter setting whose every episode (goals, seeds) succeeded.

    Cheapest: lowest ``N * T``, then lowest median ``wall_per_episode_s``. The report
    applies it to each task (goal) apart.

    Returns:
      ``{"config": {...}, "episodes": k, "wall_per_episode_s": ...}`` or None.
    """
    groups: dict = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in _HYPER), []).append(r)
    best = None
    for k, rs in groups.items():
        if not all(r["success"] for r in rs):
            continue
        wall = float(np.median([r["wall_per_episode_s"] for r in rs]))
        cand = (rs[0]["samples"] * rs[0]["horizon"], wall)
        if best is None or cand < best[0]:
            best = (
                cand,
                {"config": dict(zip(_HYPER, k)), "episodes": len(rs), "wall_per_episode_s": wall},
            )
    return None if best is None else best[1]


def _summary_text(rows: Sequence[dict]) -> str:
    n = len(rows)
    ok = sum(bool(r["success"]) for r in rows)
    lines = [f"{n} episodes, {ok} met the task criteria ({100.0 * ok / max(n, 1):.0f} %)."]

    def label_of(r):
        return r["task"] if r["task"] != "custom" else f"goal ({r['goal_x']:g}, {r['goal_z']:g})"

    by_nt: dict = {}
    for r in rows:
        by_nt.setdefault((label_of(r), r["samples"], r["horizon"]), []).append(r)
    w = max([len(k[0]) for k in by_nt] + [4])
    lines.append(
        f"{'task':<{w}}  N     T   episodes  success  median final error  median wall/episode"
    )
    for (label, N, T), rs in sorted(by_nt.items()):
        fe = [r["final_error"] for r in rs if r["final_error"] is not None]
        rate = np.mean([r["success"] for r in rs])
        lines.append(
            f"{label:<{w}}  {N:<5} {T:<3} {len(rs):>8}  {rate:7.0%}  "
            f"{(np.median(fe) * 1e3 if fe else float('nan')):15.2f} mm  "
            f"{np.median([r['wall_per_episode_s'] for r in rs]):15.3f} s"
        )
    by_task: dict = {}
    for r in rows:
        by_task.setdefault(label_of(r), []).append(r)
    for label, rs in by_task.items():
        best = cheapest(rs)
        if best is None:
            lines.append(f"{label}: no configuration met the task criteria in all its episodes.")
            continue
        c = best["config"]
        lines.append(
            f"{label}: cheapest configuration meeting the task criteria (all "
            f"{best['episodes']} of its episodes): N={c['samples']} T={c['horizon']} "
            f"sigma={c['sigma']:g} lambda={c['temperature']:g} kp={c['kp']} kd={c['kd']} "
            f"weights={c['weights']} ({best['wall_per_episode_s']:.3f} s wall per episode)."
        )
    return "\n".join(lines) + "\n"


def _heat(ax, rows, xk, yk, value, title, fmt):
    xs = sorted({r[xk] for r in rows})
    ys = sorted({r[yk] for r in rows})
    z = np.full((len(ys), len(xs)), np.nan)
    for i, y in enumerate(ys):
        for j, x in enumerate(xs):
            v = [value(r) for r in rows if r[xk] == x and r[yk] == y]
            v = [a for a in v if a is not None]
            if v:
                z[i, j] = np.mean(v) if title.startswith("success") else np.median(v)
    rate = title.startswith("success")
    im = ax.imshow(
        z,
        origin="lower",
        aspect="auto",
        cmap="viridis",
        vmin=0.0 if rate else None,
        vmax=1.0 if rate else None,
    )
    ax.set_xticks(range(len(xs)), [f"{x:g}" for x in xs])
    ax.set_yticks(range(len(ys)), [f"{y:g}" for y in ys])
    ax.set_xlabel(xk)
    ax.set_ylabel(yk)
    ax.set_title(title)
    for i in range(len(ys)):
        for j in range(len(xs)):
            if np.isfinite(z[i, j]):
                ax.text(j, i, fmt(z[i, j]), ha="center", va="center", color="w", fontsize=8)
    ax.figure.colorbar(im, ax=ax)


def report(rows: Sequence[dict], out) -> list[Path]:
    """Writes the sweep's pictures and text summary into ``out``.

    ``heatmap_N_sigma.png`` and ``heatmap_N_T.png`` (per task, the success rate and the
    median final error over all other parameters), ``compute_vs_N.png`` (median wall time
    per episode against N, one line per T) and ``summary.txt`` (counts, a table per task and
    (N, T), and per task the cheapest setting whose episodes all met the task criteria:
    lowest N*T, then wall time). matplotlib (the ``plot`` extra) is imported here only;
    without it only ``summary.txt`` is written.

    Returns:
      The paths written.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = list(rows)
    paths = [out / "summary.txt"]
    paths[0].write_text(_summary_text(rows))
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        print(
            "mppi-leg sweep: matplotlib is not installed (pip install '.[plot]'): no PNGs.",
            file=sys.stderr,
        )
        return paths
    tasks: dict = {}
    for r in rows:
        label = r["task"] if r["task"] != "custom" else f"goal ({r['goal_x']:g}, {r['goal_z']:g})"
        tasks.setdefault(label, []).append(r)
    for yk, name in (("sigma", "heatmap_N_sigma.png"), ("horizon", "heatmap_N_T.png")):
        # One row of panels per task: final errors of different goals do not mix.
        fig = Figure(figsize=(11, 3.6 * len(tasks)), layout="constrained")
        FigureCanvasAgg(fig)
        axes = np.atleast_2d(fig.subplots(len(tasks), 2))
        for (label, rs), (a1, a2) in zip(tasks.items(), axes):
            _heat(
                a1,
                rs,
                "samples",
                yk,
                lambda r: float(r["success"]),
                f"success rate: {label}",
                lambda v: f"{v:.0%}",
            )
            _heat(
                a2,
                rs,
                "samples",
                yk,
                lambda r: None if r["final_error"] is None else r["final_error"] * 1e3,
                f"median final error [mm]: {label}",
                lambda v: f"{v:.1f}",
            )
        fig.savefig(out / name, dpi=100)
        paths.append(out / name)
    fig = Figure(figsize=(6, 4), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for T in sorted({r["horizon"] for r in rows}):
        Ns = sorted({r["samples"] for r in rows if r["horizon"] == T})
        w = [
            np.median(
                [r["wall_per_episode_s"] for r in rows if r["horizon"] == T and r["samples"] == N]
            )
            for N in Ns
        ]
        ax.plot(Ns, w, "o-", label=f"T={T}")
    ax.set_xlabel("N (samples)")
    ax.set_ylabel("wall time per episode in a batch [s]")
    dev = rows[0]["device"] if rows else ""
    ax.set_title(f"compute time against N ({dev})")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.savefig(out / "compute_vs_N.png", dpi=100)
    paths.append(out / "compute_vs_N.png")
    return paths
