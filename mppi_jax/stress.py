"""A stress catalogue for balance: pushes, goals all around, model error, sensing, long holds.

Every case is an episode (or, for a push, a bisection of episodes) of the goal task on the
MuJoCo C plant (:func:`mppi_jax.sim.run_mujoco`), disturbed by
:mod:`mppi_jax.sim.disturb`. One controller per robot and preset is compiled once; the
cases change only traced parameters and host-side disturbances, so nothing recompiles.

Success is the same for every case: the normal force > 0 at every tick, the foot's slip
under :data:`SLIP_TOL`, no NaN, no fall, and the case's own goal criterion:

- ``reach``: within :data:`REACH_TOL` of the goal by ``reach_time`` and to the end;
- ``settle`` (a goal the leg cannot hold): at the end within :data:`SETTLE_TOL` of the
  closest statically holdable point (:func:`mppi_jax.robots.planar_leg.closest_point`) and
  slower than :data:`SETTLE_SPEED`;
- ``near`` (under model error): within ``tol`` of the goal at the end;
- ``drift``: the base moves less than :data:`DRIFT_TOL` from where it was at ``t0``.

Pushes: the largest impulse from which the leg recovers (the ``reach`` criterion on the goal
it was holding or going to, 3 s after the push) is found by bisection and reported beside
the ankle-strategy bound of the state at the push (:func:`ankle_bound`).

The case list and its goals are the planar-leg family's (goals relative to its stance).
``benchmarks/robustness.py`` runs the catalogue and writes its table, JSON and figures;
:mod:`mppi_jax.stress_mjx` runs the cases that need nothing host-side in batches on the MJX
plant, into the same rows.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from typing import NamedTuple

import jax
import mujoco
import numpy as np

from mppi_jax.robot import Robot
from mppi_jax.robots import planar_leg
from mppi_jax.sim import disturb
from mppi_jax.sim.metrics import contact_metrics, time_to_within
from mppi_jax.sim.mujoco_plant import run_mujoco

__all__ = [
    "PRESETS",
    "REACH_TOL",
    "SETTLE_TOL",
    "SETTLE_SPEED",
    "SLIP_TOL",
    "DRIFT_TOL",
    "Case",
    "PushCase",
    "ankle_bound",
    "catalogue",
    "make_setup",
    "judge",
    "case_row",
    "push_episode",
    "push_row",
    "push_bound",
    "bisect_push",
    "run_case",
    "run_push",
]

REACH_TOL = 5e-3
SETTLE_TOL = 1e-2
SETTLE_SPEED = 5e-3
SLIP_TOL = 1e-3
DRIFT_TOL = 1e-3
#: The final speed is the base's displacement over this last window [s] (a mean speed: the
#: sampling's jitter of a few mm/s over one tick is not motion).
SPEED_WINDOW = 0.5
#: A base lower than this fraction of its start height (or of the goal point's) has fallen.
FALL_FRACTION = 0.5

#: The controller presets: the library's defaults, and the poster's literal setting.
PRESETS = ("defaults", "seed")


class Setup(NamedTuple):
    """One model's controller under one preset (compiled once, shared by every case).

    Attributes:
      robot, task, controller: the robot, its goal task and the controller.
      preset: the preset's name.
      stance: the base's stance ``(x, z)`` [m] (the cases' goals are relative to it).
      params_kw: what the preset passes to ``controller.make_params`` besides the goal.
    """

    robot: Robot
    task: object
    controller: object
    preset: str
    stance: np.ndarray
    params_kw: dict

    def params(self, offset):
        """The controller's parameters for the goal ``stance + offset``."""
        goal = self.stance + np.asarray(offset, float)
        return self.controller.make_params(goal=goal, **self.params_kw)


def make_setup(
    model: str,
    preset: str = "defaults",
    samples: int = 100,
    *,
    weights: dict | None = None,
    settings: dict | None = None,
    temperature: float | None = None,
    governor: bool | None = None,
    sigma_scale: float = 1.0,
    **config,
) -> Setup:
    """The robot, goal task and controller of ``preset`` for the shipped ``model``.

    ``"defaults"``: the family's (:func:`mppi_jax.robots.build`, cached: the same compiled
    controller as every other user of the defaults). ``"seed"``: the poster's literal
    setting, N = 100, T = 5, one model step a tick, sigma = 0.05 of every torque limit,
    per-step weighting, the indicator ZMP cost, no disturbance observer, a constant noise
    (``noise_floor`` 1; the rest as the defaults).

    ``config`` overrides fields of :class:`mppi_jax.ControllerConfig` (a new controller,
    compiled on its first tick). Traced, no new compile: ``weights`` and ``settings``
    override the goal task's by name, ``temperature`` MPPI's relative temperature, and
    ``sigma_scale`` multiplies the preset's noise. ``governor`` turns the goal task's
    reference governor on or off (``None``: the family's default).

    Raises:
      ValueError: for an unknown preset.
    """
    from mppi_jax import robots
    from mppi_jax.controller import SIGMA, ControllerConfig, make_controller

    if preset not in PRESETS:
        raise ValueError(f"preset={preset!r}: choose one of {list(PRESETS)}.")
    seed = preset == "seed"
    if seed:  # one model step a tick, as the poster: no longer lookahead, no observer,
        # the noise constant
        config = {"rollout_dt": ControllerConfig.dt, "observer_time": None, **config}
        settings = {"noise_floor": 1.0, **(settings or {})}
    if not config:
        robot, _, ctl = robots.build(model, "reach", samples=samples, governor=governor)
        task = ctl.task
    else:
        robot = robots.build(model, "reach")[0]
        task = planar_leg.goal_task(robot, zmp="indicator" if seed else "smooth", governor=governor)
        if seed:
            config = {"horizon": 5, "weighting": "per_step", **config}
        cfg = planar_leg.default_config(robot, num_samples=samples, **config)
        ctl = make_controller(
            robot,
            task,
            cfg,
            sigma=planar_leg.default_sigma(robot),
            temperature=planar_leg.default_temperature(robot),
        )
    sigma = np.full(robot.nu, SIGMA) if seed else np.asarray(planar_leg.default_sigma(robot))
    params_kw = {"sigma": sigma * sigma_scale} if seed or sigma_scale != 1.0 else {}
    if weights:
        params_kw["weights"] = dict(weights)
    if settings:
        params_kw["settings"] = dict(settings)
    if temperature is not None:
        params_kw["temperature"] = float(temperature)
    stance = np.asarray(planar_leg.stance(robot), float)
    return Setup(robot, task, ctl, preset, stance, params_kw)


class Case(NamedTuple):
    """One episode of the catalogue.

    Attributes:
      name: the case's name (the table's row).
      group: ``"hold"``, ``"rings"``, ``"model"``, ``"sensing"``, ``"goals"`` or ``"drift"``.
      goal: the base goal relative to the stance [m]; goals: ``((t, offset), ...)`` changes.
      duration: simulated time [s].
      criterion: ``"reach"``, ``"settle"``, ``"near"`` or ``"drift"`` (``"auto"``: reach if
        the goal is holdable, else settle).
      error: the plant's :class:`mppi_jax.sim.disturb.ModelError`.
      sensing: the measurement's :class:`mppi_jax.sim.disturb.Sensing` (its seed is the
        episode's).
      pushes: :class:`mppi_jax.sim.disturb.Push` es.
      tol: the ``near`` criterion's tolerance [m]; reach_time: the ``reach`` deadline [s];
        t0: the ``drift`` criterion's start [s].
    """

    name: str
    group: str
    goal: tuple = (0.0, 0.0)
    duration: float = 4.0
    criterion: str = "auto"
    error: disturb.ModelError | None = None
    sensing: disturb.Sensing | None = None
    pushes: tuple = ()
    goals: tuple = ()
    tol: float = 1e-2
    reach_time: float = 4.0
    t0: float = 5.0


class PushCase(NamedTuple):
    """A push bisection: the largest impulse along ``direction`` that the leg recovers from.

    Attributes:
      name: the row's name; phase: ``"hold"`` (goal the stance) or ``"reach"`` (Task 1).
      direction: +1 forward (+x), -1 backward.
      time: when the push starts [s]; duration: how long it lasts [s].
      goal: the goal relative to the stance [m].
      recover: seconds after the push by which the leg must be back within
        :data:`REACH_TOL` of the goal.
      iters: bisection steps (resolution: the bracket over ``2**iters``).
    """

    name: str
    phase: str
    direction: float
    time: float
    goal: tuple
    duration: float = 0.02
    recover: float = 3.0
    iters: int = 6


TASK1 = (0.03, -0.03)


def catalogue(quick: bool = False) -> tuple[list[Case], list[PushCase]]:
    """The cases (goals relative to the stance; ``quick``: a smaller ring and model set)."""
    cases = [Case("hold", "hold", (0.0, 0.0), 4.0, "reach"), Case("task1", "hold", TASK1)]
    radii = (0.03, 0.10, 0.40) if quick else (0.03, 0.06, 0.10, 0.25, 0.40)
    for r in radii:
        for a in range(0, 360, 45):
            off = (r * math.cos(math.radians(a)), r * math.sin(math.radians(a)))
            cases.append(Case(f"ring r={r * 100:.0f}cm {a:3d}deg", "rings", off, 6.0, "auto"))
    err = disturb.ModelError
    model = [
        ("base mass -20%", err(mass_scale={"base": 0.8})),
        ("base mass +20%", err(mass_scale={"base": 1.2})),
        ("payload 1 kg", err(payload=1.0)),
        ("ground mu 0.5", err(ground_friction=0.5)),
    ]
    if not quick:
        model += [
            ("link masses -20%", err(mass_scale={"thigh": 0.8, "shank": 0.8, "foot": 0.8})),
            ("link masses +20%", err(mass_scale={"thigh": 1.2, "shank": 1.2, "foot": 1.2})),
            ("inertia +20%", err(inertia_scale={"*": 1.2})),
            ("joint damping 0.5", err(damping=0.5)),
            ("joint friction 0.5 N m", err(frictionloss=0.5)),
            ("ground mu 1.0", err(ground_friction=1.0)),
        ]
    for name, e in model:
        cases.append(Case(name, "model", TASK1, 4.0, "near", error=e, tol=1e-2))
    sense = disturb.Sensing
    for name, s in (
        ("q noise 2 mrad", sense(q_noise=0.002)),
        ("qd noise 0.05 rad/s", sense(qd_noise=0.05)),
        ("delay 1 tick", sense(delay=1)),
    ):
        cases.append(Case(name, "sensing", TASK1, 4.0, "reach", sensing=s))
    cases.append(
        Case(
            "torque 70%", "sensing", TASK1, 4.0, "reach", error=disturb.ModelError(torque_scale=0.7)
        )
    )
    cases.append(
        Case(
            "goal changes",
            "goals",
            TASK1,
            7.0,
            "reach",
            goals=((2.0, (-0.02, 0.02)), (4.0, (0.0, 0.0))),
            reach_time=6.0,
        )
    )
    hold = 20.0 if quick else 60.0
    cases.append(Case(f"hold {hold:g} s", "drift", (0.0, 0.0), hold, "drift"))
    pushes = [
        PushCase("push hold fwd", "hold", +1.0, 1.0, (0.0, 0.0)),
        PushCase("push hold back", "hold", -1.0, 1.0, (0.0, 0.0)),
        PushCase("push reach fwd", "reach", +1.0, 0.5, TASK1),
        PushCase("push reach back", "reach", -1.0, 0.5, TASK1),
    ]
    return cases, pushes


def ankle_bound(robot: Robot, q) -> tuple[float, float]:
    """The ankle strategy's largest recoverable impulses (forward, backward) [N s] at ``q``.

    The linear inverted pendulum: an impulse ``J`` moves the capture point ``x + v / omega``
    by ``J / (m omega)``, ``omega = sqrt(g / z_com)``; the CoP can push it back only while
    it stays over the support, so ``J <= m omega d`` with ``d`` the CoM's horizontal
    distance to the foremost toe (forward) or the hindmost heel (backward) of the feet down
    (every contact site's sole: one foot, or both of a biped). Mass, CoM and ``omega`` from
    :func:`mppi_jax.robots.planar_leg.defaults.pendulum`, the soles from MuJoCo C at ``q``.
    """
    mass, com, omega = planar_leg.defaults.pendulum(robot, q)
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(q, float)
    mujoco.mj_kinematics(m, d)
    pts = []
    for i, sid in enumerate(robot.contact_sites):
        sole = robot.soles[i] if robot.soles else robot.sole  # the foot's own sole
        ex = d.site_xmat[int(sid)].reshape(3, 3)[:, 0]
        pts += [d.site_xpos[int(sid)] + s * ex for s in sole]
    pts = np.asarray(pts)
    return (
        mass * omega * float(pts[:, 0].max() - com[0]),
        mass * omega * float(com[0] - pts[:, 0].min()),
    )


def judge(log, setup: Setup, goal_abs, criterion: str, *, tol=1e-2, reach_time=4.0, t0=5.0):
    """The case's metrics and ``success``, with ``reason`` (the first criterion failed)."""
    robot = setup.robot
    cm = contact_metrics(log)
    t = np.asarray(log.t, float)
    pos = np.asarray(log.position, float)
    goal_abs = np.asarray(goal_abs, float)
    err = np.linalg.norm(pos - goal_abs, axis=-1)
    closest = planar_leg.closest_point(robot, goal_abs)
    z0 = min(pos[0, 1], closest[1])  # a low goal is no fall
    zmin = np.nanmin(np.where(np.isfinite(pos[:, 1]), pos[:, 1], -np.inf))
    fell = bool(zmin < FALL_FRACTION * z0)
    reachable = float(np.linalg.norm(closest - goal_abs)) < 1e-3
    if criterion == "auto":
        criterion = "reach" if reachable else "settle"
    dt = float(t[1] - t[0])
    k = max(1, int(round(SPEED_WINDOW / dt)))
    speed = float(np.linalg.norm(pos[-1] - pos[-1 - k]) / (k * dt)) if len(t) > k else math.nan
    out = {
        "criterion": criterion,
        "final_error": float(err[-1]),
        "dist_closest": float(np.linalg.norm(pos[-1] - closest)),
        "final_speed": speed,
        "time_to_5mm": time_to_within(t, err, REACH_TOL),
        "slip": cm["total_slip"],
        "contact_kept": cm["contact_kept"],
        "min_normal_force": float(np.nanmin(log.normal_force)),
        "any_nan": cm["any_nan"],
        "fell": fell,
    }
    if not cm["contact_kept"]:
        reason = "contact lost"
    elif not cm["total_slip"] < SLIP_TOL:
        reason = f"slip {cm['total_slip'] * 1e3:.2f} mm"
    elif cm["any_nan"]:
        reason = "NaN"
    elif fell:
        reason = "fell"
    elif criterion == "reach":
        t5 = out["time_to_5mm"]
        if t5 is None:
            reason = f"{err[-1] * 1e3:.1f} mm off at the end"
        elif t5 > reach_time:
            reason = f"within 5 mm only from {t5:.2f} s"
        else:
            reason = None
    elif criterion == "settle":
        ok = out["dist_closest"] < SETTLE_TOL and speed < SETTLE_SPEED
        reason = (
            None if ok else f"{out['dist_closest'] * 1e3:.1f} mm from point, {speed * 1e3:.1f} mm/s"
        )
    elif criterion == "near":
        reason = None if err[-1] < tol else f"{err[-1] * 1e3:.1f} mm off"
    elif criterion == "drift":
        i0 = int(np.searchsorted(t, t0))
        drift = float(np.max(np.linalg.norm(pos[i0:] - pos[i0], axis=-1)))
        out["drift"] = drift
        reason = None if drift < DRIFT_TOL else f"drift {drift * 1e3:.2f} mm"
    else:
        raise ValueError(f"criterion={criterion!r}: choose reach, settle, near, drift, auto.")
    out["success"] = reason is None
    out["reason"] = reason or ""
    return out


def _goal_hook(setup: Setup, params, goals: Iterable, dt: float) -> Callable | None:
    changes = {int(round(t / dt)) - 1: setup.params(g) for t, g in goals}
    if not changes:
        return None

    def on_tick(k, data, out, state, row):
        new = changes.get(k)
        return None if new is None else params._replace(task=new.task)

    return on_tick


def case_row(setup: Setup, case: Case, seed: int, log, wall_s: float, plant: str = "c") -> dict:
    """The catalogue's row of one finished episode of ``case`` (judged by :func:`judge`)."""
    final_goal = case.goals[-1][1] if case.goals else case.goal
    res = judge(
        log,
        setup,
        setup.stance + np.asarray(final_goal),
        case.criterion,
        tol=case.tol,
        reach_time=case.reach_time,
        t0=case.t0,
    )
    return {
        "robot": setup.robot.name,
        "preset": setup.preset,
        "case": case.name,
        "group": case.group,
        "seed": seed,
        "plant": plant,
        "goal": list(map(float, setup.stance + np.asarray(final_goal))),
        "offset": list(map(float, final_goal)),
        **res,
        "wall_s": wall_s,
    }


def run_case(setup: Setup, case: Case, seed: int = 0) -> dict:
    """One case's episode at ``seed`` (the controller's PRNG key, the sensing noise's)."""
    robot, ctl = setup.robot, setup.controller
    dt = float(ctl.config.dt)
    params = setup.params(case.goal)
    plant_m = None if case.error is None else disturb.plant_model(robot, case.error)
    sense = None
    if case.sensing is not None:
        sense = disturb.sensor(robot, case.sensing._replace(seed=seed))
    hook = disturb.chain_on_tick(
        disturb.push_on_tick(robot, case.pushes, dt) if case.pushes else None,
        _goal_hook(setup, params, case.goals, dt),
    )
    t0 = time.perf_counter()
    log = run_mujoco(
        ctl,
        params,
        duration=case.duration,
        key=jax.random.key(seed),
        on_tick=hook,
        plant_model=plant_m,
        sense=sense,
    )
    return case_row(setup, case, seed, log, time.perf_counter() - t0)


def push_episode(pc: PushCase, impulse: float) -> Case:
    """The episode of ``pc`` with a push of ``impulse`` [N s]: recovered if it reaches."""
    return Case(
        pc.name,
        "push",
        pc.goal,
        pc.time + pc.recover,
        "reach",
        pushes=(disturb.Push(pc.time, (pc.direction * impulse, 0.0), pc.duration),),
        reach_time=pc.time + pc.recover,
    )


def push_row(setup: Setup, pc: PushCase, seed: int, search: dict, bound: float, **extra) -> dict:
    """The catalogue's row of a finished push search.

    ``search`` holds ``impulse`` (the largest recovered [N s]), ``failed_at`` (the least
    failed, ``None`` if capped), ``failure`` (its reason) and ``capped``.
    """
    return {
        "robot": setup.robot.name,
        "preset": setup.preset,
        "case": pc.name,
        "group": "push",
        "seed": seed,
        **search,
        "ankle_bound": bound,
        "fraction": search["impulse"] / bound if bound > 0 else math.nan,
        **extra,
    }


def _push_q(setup: Setup, pc: PushCase, seed: int) -> np.ndarray:
    """The plant's state at the push time of an undisturbed episode (for the bound)."""
    params = setup.params(pc.goal)
    log = run_mujoco(setup.controller, params, duration=pc.time, key=jax.random.key(seed))
    return np.asarray(log.q[-1], float)


def push_bound(setup: Setup, pc: PushCase, seed: int) -> float:
    """The ankle-strategy bound [N s] along the push's direction at its time and seed."""
    fwd, back = ankle_bound(setup.robot, _push_q(setup, pc, seed))
    return fwd if pc.direction > 0 else back


def run_push(setup: Setup, pc: PushCase, seed: int = 0, hi: float | None = None) -> dict:
    """The bisection of one push case at ``seed``: the largest recovered impulse [N s].

    The bracket starts at ``[0, 1.5 x the ankle bound]`` (``hi`` overrides the top); if the
    top is recovered it is reported as a lower bound (``capped``).
    """
    bound = push_bound(setup, pc, seed)
    top = 1.5 * bound if hi is None else float(hi)

    def ok(j: float) -> tuple[bool, str]:
        r = run_case(setup, push_episode(pc, j), seed)  # sound throughout, within REACH_TOL
        return r["success"], r["reason"]

    t0 = time.perf_counter()
    search = bisect_push(ok, top, pc.iters)
    return push_row(setup, pc, seed, search, bound, plant="c", wall_s=time.perf_counter() - t0)


def bisect_push(ok: Callable[[float], tuple[bool, str]], top: float, iters: int) -> dict:
    """The largest impulse in ``[0, top]`` that ``ok`` recovers from, by bisection.

    ``ok(impulse) -> (recovered, why not)``. The top is tried first (recovered: ``capped``,
    a lower bound); then ``iters`` halvings of the bracket, which assume that a push is
    recovered below the least one that is not.

    Returns:
      ``impulse`` (the largest recovered), ``failed_at`` (the least failed; ``None`` if
      capped), ``failure`` (its reason) and ``capped``.
    """
    lo, hi, why = 0.0, float(top), ""
    good, why_top = ok(hi)
    if good:
        return {"impulse": hi, "failed_at": None, "failure": "", "capped": True}
    why = why_top
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        good, r = ok(mid)
        if good:
            lo = mid
        else:
            hi, why = mid, r
    return {"impulse": lo, "failed_at": hi, "failure": why, "capped": False}
