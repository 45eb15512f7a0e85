"""A sweep's configurations: one closed-loop episode each, plain hashable values, validated.

:func:`grid` (a Cartesian product) and :func:`configs_from_dicts` (a JSON list) build lists
of :class:`EpisodeConfig`. Every value is checked when the configuration is made, with a
message that names it: the names of tasks, cost weights and settings come from the robot
family's registries (``SCENARIOS``, ``defaults.WEIGHTS``, ``defaults.SETTINGS``,
``governor.GOVERNOR_PARAMS``), and the task's parameters are built once through the
controller's own ``make_params`` (the one set of rules). Nothing is coerced: a bool or a
string where a number goes is refused, as are a seed outside ``[0, 2**31)``, a duration
shorter than one control tick and a configuration listed twice.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import itertools
import json
import math
from collections.abc import Iterable, Sequence
from types import ModuleType

import numpy as np

from mppi_jax import costs, robots
from mppi_jax.controller import TEMPERATURE, ControllerConfig
from mppi_jax.plant import make_plant_params
from mppi_jax.robot import MODELS, Robot
from mppi_jax.robots.planar_leg.defaults import SETTINGS, WEIGHTS
from mppi_jax.robots.planar_leg.governor import GOVERNOR_PARAMS

__all__ = [
    "CONFIG_KEYS",
    "EpisodeConfig",
    "grid",
    "configs_from_dicts",
    "check_unique",
    "model_info",
    "joint_sigma",
    "task_kind",
    "task_kwargs",
]


@dataclasses.dataclass(frozen=True)
class EpisodeConfig:
    """One closed-loop episode of a sweep (hashable; plain Python values).

    Attributes:
      model: a shipped model's name (``mppi_jax.robot.MODELS``) or an MJCF file.
      samples: MPPI ``N`` (static: one compile per value).
      horizon: MPPI ``T`` (static).
      sigma: the noise as a scale of the model's per-joint default noise (traced; the
        family's ``default_sigma``: 0.05 of the torque limit on every joint of the rail
        leg, 0.015 on the hip of the free-pitch leg): 1.0 is the defaults, 0.5 half of them
        on every joint (:func:`joint_sigma`).
      temperature: MPPI lambda, relative (traced).
      kp: Eq 4 proportional gains, one per actuator (traced).
      kd: Eq 4 damping gains, one per actuator (traced).
      weights: overrides of the task's cost weights (``defaults.WEIGHTS``) as sorted
        ``(name, value)`` pairs (traced).
      settings: overrides of the cost settings (``defaults.SETTINGS``) and the reference
        governor's parameters (``governor.GOVERNOR_PARAMS``; goal tasks only, unused by a
        tracking task) as sorted ``(name, value)`` pairs (traced).
      task: a named task of the model's family (``SCENARIOS``); ``"custom"`` with ``goal``.
      goal: the base goal world ``(x, z)`` [m] of the ``custom`` task (traced); ``None``
        for a named task (its goal or path comes from the stance).
      seed: PRNG seed of the controller (traced).
      duration: simulated time [s] (static).
      weighting: MPPI weighting (static; :class:`mppi_jax.ControllerConfig`).
      zmp: ZMP cost variant, ``"smooth"`` or ``"indicator"`` (static).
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
    settings: tuple[tuple[str, float], ...]
    task: str
    goal: tuple[float, float] | None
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
        d["settings"] = dict(self.settings)
        return d

    def key(self) -> str:
        """Stable hash (16 hex digits) of the configuration, the rows' resume key."""
        text = json.dumps(self.identity(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def static(self) -> tuple:
        """What compiles: episodes with equal ``static()`` share one program.

        The model, ``N``, ``T``, the duration, the weighting, the ZMP variant and the kind
        of the task (``"goal"`` or ``"track"``: another task is another program).
        """
        return (
            self.model,
            self.samples,
            self.horizon,
            self.duration,
            self.weighting,
            self.zmp,
            task_kind(self.model, self.task),
        )


#: The keys a configuration dict may have (:func:`configs_from_dicts`): the fields of an
#: :class:`EpisodeConfig` but its ``index``.
CONFIG_KEYS = tuple(f.name for f in dataclasses.fields(EpisodeConfig) if f.name != "index")


@functools.lru_cache(maxsize=8)
def _default_temperature(robot: Robot, fam) -> float:
    """The family's default temperature for ``robot`` (:data:`TEMPERATURE` if it has none)."""
    get = getattr(fam, "default_temperature", None)
    return TEMPERATURE if get is None else get(robot)


def model_info(model: str) -> tuple[Robot, ModuleType]:
    """The robot of a shipped model or an MJCF file, and its family (cached).

    Raises:
      ValueError: for a name that is neither a shipped model nor a file, or a model that
        cannot be made ready (:func:`mppi_jax.robots.load`).
    """
    try:
        robot = robots.load(model)
    except FileNotFoundError:
        raise ValueError(
            f"unknown model {model!r}: choose one of {sorted(MODELS)} or an MJCF file."
        ) from None
    return robot, robots.family_of(robot)


def task_kind(model: str, task: str) -> str:
    """The kind (``"goal"``, ``"track"``) of the named task ``task`` of ``model``'s family."""
    return model_info(model)[1].scenario(task).kind


@functools.lru_cache(maxsize=8)
def _stance(model: str) -> tuple[float, ...]:
    robot, fam = model_info(model)
    return tuple(float(v) for v in fam.stance(robot))


def joint_sigma(model: str, scale: float) -> np.ndarray:
    """The per-joint noise ``(nu,)`` of a sigma ``scale``: the model's defaults times it.

    As fractions of the torque limits (``make_params``' ``sigma``), computed in float64 (the
    controller then rounds it once to the robot's float type).
    """
    robot, fam = model_info(model)
    return np.asarray(fam.default_sigma(robot), float) * float(scale)


def task_kwargs(config: EpisodeConfig) -> dict:
    """The task's ``make_params`` keywords of ``config``: the named task's, and overrides.

    The named task's goal or path from the model's stance (``scenario_params``), the
    ``weights`` overrides, the cost ``settings`` overrides and (goal tasks) the governor's.
    """
    fam = model_info(config.model)[1]
    kw = dict(fam.scenario_params(config.task, _stance(config.model), config.goal))
    settings = dict(config.settings)
    governor = {k: settings.pop(k) for k in list(settings) if k in GOVERNOR_PARAMS}
    if config.weights:
        kw["weights"] = dict(config.weights)
    if settings:
        kw["settings"] = settings
    if governor and task_kind(config.model, config.task) == "goal":
        kw["governor"] = governor
    return kw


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


def _is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _positive_int(name: str, v) -> int:
    if not _is_int(v) or v <= 0:
        raise ValueError(f"{name}={v!r} must be a positive integer (e.g. {name}=32).")
    return int(v)


def _number(name: str, v) -> float:
    """``v`` as a float; a bool, a string or anything else but a real number is refused."""
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}={v!r} must be a number, not a {type(v).__name__}.")
    return float(v)


def _positive_float(name: str, v) -> float:
    f = _number(name, v)
    if not (math.isfinite(f) and f > 0):
        raise ValueError(f"{name}={v!r} must be a finite number > 0.")
    return f


def _gains(name: str, v):
    """Gains as given (None, a number, or a number per actuator), each checked a number."""
    if v is None:
        return None
    if isinstance(v, (list, tuple, np.ndarray)):
        return tuple(_number(f"{name}[{i}]", x) for i, x in enumerate(v))
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ValueError(
            f"{name}={v!r} must be a number or one number per actuator, not a {type(v).__name__}."
        )
    return float(v)


def _string(name: str, v, example: str) -> str:
    if not isinstance(v, str):
        raise ValueError(f"{name}={v!r} must be a string, e.g. {example}.")
    return v


def _overrides(what: str, d, known, example: str) -> tuple[tuple[str, float], ...]:
    """Sorted ``(name, value)`` pairs of a dict of overrides, the names checked."""
    if d is None:
        return ()
    if not isinstance(d, dict):
        raise ValueError(f"{what}s={d!r} must be a dict of overrides, e.g. {example}.")
    out = []
    for k, v in sorted(d.items()):
        if k not in known:
            raise ValueError(f"unknown {what} {k!r}: choose among {list(known)}.")
        out.append((k, _number(f"{what} {k}", v)))
    return tuple(out)


def _goal(goal) -> tuple[float, float]:
    if not isinstance(goal, (list, tuple, np.ndarray)) or len(goal) != 2:
        got = f"{len(goal)} values" if isinstance(goal, (list, tuple, np.ndarray)) else "no list"
        raise ValueError(
            f"goal={goal!r} must be a finite base position (x, z) in metres, shape (2,); got {got}."
        )
    g = tuple(_number(f"goal[{i}]", v) for i, v in enumerate(goal))
    if not all(math.isfinite(v) for v in g):
        raise ValueError(f"goal={goal!r} must be finite.")
    return g


@functools.lru_cache(maxsize=4096)
def _check_params(model, task, goal, sigma, temperature, weights, settings) -> None:
    """Builds the episode's controller parameters once, for their checks (cached)."""
    cfg = EpisodeConfig(
        model, 1, 1, sigma, temperature, (), (), weights, settings, task, goal, 0, 1.0
    )
    controller = robots.build(model, task).controller  # the family's defaults; no compile
    controller.make_params(
        sigma=joint_sigma(model, sigma), temperature=temperature, **task_kwargs(cfg)
    )


#: The defaults of a configuration's fields (:func:`grid`'s, :func:`configs_from_dicts`'s).
_DEFAULTS = {
    "model": "planar_leg",
    "samples": 100,
    "horizon": None,
    "sigma": 1.0,
    "temperature": None,
    "kp": None,
    "kd": None,
    "weights": {},
    "settings": {},
    "task": None,
    "goal": None,
    "seed": 0,
    "duration": 1.0,
    "weighting": "trajectory",
    "zmp": "smooth",
}


#: Seeds are ``[0, SEED_END)`` (what ``jax.random.key`` takes without 64-bit integers).
SEED_END = 2**31


def _config(index: int, d: dict) -> EpisodeConfig:
    """The validated configuration of the values ``d`` (every key of ``_DEFAULTS``).

    Raises:
      ValueError: naming the configuration's index, the key and the value.
    """
    try:
        return _make_config(index, d)
    except ValueError as e:
        raise ValueError(f"configuration {index}: {e}") from None


def _make_config(index: int, d: dict) -> EpisodeConfig:
    model, samples, horizon, task, goal, seed = (
        d[k] for k in ("model", "samples", "horizon", "task", "goal", "seed")
    )
    model = _string("model", model, "'planar_leg'")
    weighting = _string("weighting", d["weighting"], "'trajectory'")
    zmp = _string("zmp", d["zmp"], "'smooth'")
    if task is not None:
        task = _string("task", task, "'reach'")
    robot, fam = model_info(model)
    samples = _positive_int("samples", samples)
    horizon = fam.default_horizon(robot) if horizon is None else _positive_int("horizon", horizon)
    static = ControllerConfig(num_samples=samples, horizon=horizon, weighting=weighting)
    if zmp not in costs.ZMP_PENALTIES:
        raise ValueError(f"zmp={zmp!r}: choose one of {list(costs.ZMP_PENALTIES)}.")
    if not _is_int(seed) or not 0 <= seed < SEED_END:
        raise ValueError(f"seed={seed!r} must be an integer >= 0 and < 2**31.")
    duration = _positive_float("duration", d["duration"])
    if duration < static.dt:
        raise ValueError(
            f"duration={duration:g} s is shorter than one control tick (dt={static.dt:g} s): "
            f"give at least {static.dt:g} s."
        )
    names = robots.task_names(fam)
    if goal is not None:
        if task not in (None, "custom"):
            raise ValueError(
                f"goal={goal!r} is the 'custom' task's; task {task!r} has its own goal: "
                "drop one of them."
            )
        task, goal = "custom", _goal(goal)
    elif task not in names or task == "custom":
        named = [n for n in names if n != "custom"]
        raise ValueError(
            f"unknown task {task!r}: choose one of {named} or give an explicit goal (x, z)."
            if task != "custom"
            else "task 'custom' needs a goal (x, z): give it in goals=[(x, z)] or 'goal'."
        )
    plant = make_plant_params(robot, _gains("kp", d["kp"]), _gains("kd", d["kd"]))
    cfg = EpisodeConfig(
        model=model,
        samples=samples,
        horizon=horizon,
        sigma=1.0 if d["sigma"] is None else _positive_float("sigma", d["sigma"]),
        temperature=(
            float(_default_temperature(robot, fam))
            if d["temperature"] is None
            else _positive_float("temperature", d["temperature"])
        ),
        kp=tuple(float(x) for x in plant.kp),
        kd=tuple(float(x) for x in plant.kd),
        weights=_overrides("cost weight", d["weights"], tuple(WEIGHTS), "{'goal': 2e4}"),
        settings=_overrides(
            "setting", d["settings"], (*SETTINGS, *GOVERNOR_PARAMS), "{'max_speed': 0.1}"
        ),
        task=task,
        goal=goal,
        seed=int(seed),
        duration=duration,
        weighting=weighting,
        zmp=zmp,
        index=index,
    )
    _check_params(model, task, goal, cfg.sigma, cfg.temperature, cfg.weights, cfg.settings)
    return cfg


def check_unique(configs: Sequence[EpisodeConfig]) -> None:
    """Refuses a list that holds the same configuration more than once.

    Raises:
      ValueError: naming the positions of the equal configurations (the first pairs).
    """
    first: dict = {}
    pairs = []
    for i, c in enumerate(configs):
        j = first.setdefault(c.key(), i)
        if j != i:
            pairs.append((j, i))
    if pairs:
        named = ", ".join(f"{j} and {i}" for j, i in pairs[:3])
        more = f" ({len(pairs)} repeats in all)" if len(pairs) > 3 else ""
        raise ValueError(
            f"the sweep lists the same configuration twice: configurations {named} are equal"
            f"{more}; remove the duplicates (e.g. a value repeated in a list, such as seeds "
            "[0, 0])."
        )


def grid(
    *,
    model: str = "planar_leg",
    samples: Sequence[int] = (100,),
    horizon: Sequence[int | None] = (None,),
    sigma: Sequence[float | None] = (1.0,),
    temperature: Sequence[float | None] = (None,),
    kp: Sequence = (None,),
    kd: Sequence = (None,),
    weights: Sequence[dict] = ({},),
    settings: Sequence[dict] = ({},),
    tasks: Sequence[str] = ("reach",),
    goals: Sequence = (),
    seeds: Sequence[int] = (0,),
    duration: float = 1.0,
    weighting: str = "trajectory",
    zmp: str = "smooth",
) -> list[EpisodeConfig]:
    """The Cartesian product of the values given, as a list of :class:`EpisodeConfig`.

    The order is ``samples, horizon, sigma, temperature, kp, kd, weights, settings, task,
    seed`` (the last varies fastest); the tasks are the named ones followed by one
    ``"custom"`` task per explicit goal.

    Args:
      model: a shipped model's name or an MJCF file.
      samples: MPPI N values (positive integers).
      horizon: MPPI T values (positive integers; ``None``: the model's default).
      sigma: noise scales (> 0) of the model's per-joint default noise: 1.0 (or
        ``None``) is the defaults, 0.5 half of them on every joint.
      temperature: MPPI lambda values (> 0; ``None``: the model's default).
      kp: Kp values, each a number or one per actuator (>= 0; ``None``: ``plant.KP``).
      kd: Kd values, as ``kp`` (``None``: ``plant.KD``).
      weights: dicts of overrides of the task's cost weights (``{}``: the defaults).
      settings: dicts of overrides of the cost settings and the governor's parameters.
      tasks: named tasks of the model's family (``mppi_jax.robots.task_names()``).
      goals: explicit base goals ``(x, z)`` [m] (task ``"custom"``).
      seeds: controller seeds (integers >= 0).
      duration: simulated time of every episode [s].
      weighting: MPPI weighting (``ControllerConfig.weighting``).
      zmp: ZMP cost variant, ``"smooth"`` or ``"indicator"``.

    Returns:
      The configurations.

    Raises:
      ValueError: naming the configuration's index and the bad value: an empty list (no
        task or goal at all included), a non-positive N, T, sigma, temperature or duration,
        a duration shorter than one control tick, a bool or a string where a number goes, a
        seed outside ``[0, 2**31)``, an unknown model, task, weight or setting, a goal that
        is not ``(x, z)``, gains of the wrong length; or a configuration listed twice
        (a value repeated in a list).
    """
    lists = {
        "samples": _values("samples", samples, "samples=[32, 64]"),
        "horizon": _values("horizon", horizon, "horizon=[5]"),
        "sigma": _values("sigma", sigma, "sigma=[0.6, 1.0]"),
        "temperature": _values("temperature", temperature, "temperature=[0.5]"),
        "kp": _values("kp", kp, "kp=[(30, 30, 15)]"),
        "kd": _values("kd", kd, "kd=[(1, 1, 0.5)]"),
        "weights": _values("weights", weights, "weights=[{}]"),
        "settings": _values("settings", settings, "settings=[{}]"),
        "seeds": _values("seeds", seeds, "seeds=[0, 1]"),
    }
    tasks = list(tasks) if not isinstance(tasks, str) else [tasks]
    task_list = [(t, None) for t in tasks] + [("custom", g) for g in goals]
    if not task_list:
        raise ValueError(
            "tasks and goals are both empty: give a task (e.g. tasks=['reach']) "
            "or an explicit goal (x, z)."
        )
    axes = ("samples", "horizon", "sigma", "temperature", "kp", "kd", "weights", "settings")
    prod = itertools.product(*(lists[k] for k in axes), task_list, lists["seeds"])
    fixed = {"model": model, "duration": duration, "weighting": weighting, "zmp": zmp}
    out = [
        _config(i, {**dict(zip(axes, v)), "task": tg[0], "goal": tg[1], "seed": seed, **fixed})
        for i, (*v, tg, seed) in enumerate(prod)
    ]
    check_unique(out)
    return out


def configs_from_dicts(items: Sequence[dict]) -> list[EpisodeConfig]:
    """Configurations from a list of dicts (e.g. a JSON file), missing fields defaulted.

    Keys: :data:`CONFIG_KEYS` (``model, samples, horizon, sigma, temperature, kp, kd,
    weights, settings, task`` or ``goal`` ``[x, z]``, ``seed, duration, weighting, zmp``);
    the defaults are :func:`grid`'s (N=100, the model's T, sigma scale 1.0: the model's
    per-joint noise, lambda 0.5, ``plant.KP``/``KD``, the task's weights and settings,
    task ``reach``, seed 0, 1 s).

    Raises:
      ValueError: on an empty list, an unknown key, a bad value (see :func:`grid`) or a
        configuration listed twice, naming the configurations' indices.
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
        values = {**_DEFAULTS, **d}
        if values["task"] is None:
            values["task"] = "reach" if values["goal"] is None else "custom"
        out.append(_config(i, values))
    check_unique(out)
    return out
