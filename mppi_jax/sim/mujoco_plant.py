"""The closed loop on MuJoCo's C plant (``mujoco.mj_step``): a host loop, timed per tick.

Every controller tick (``controller.config.dt``, 200 Hz by default) the measured ``(q, qd)``
goes to ``controller.step``; every plant substep (the model's timestep, 1 ms -> 5 substeps a
tick) sends Eq 4 (:func:`mppi_jax.plant.eq4`) with the substep's own ``q``, ``qd``.

The loop can end early and keep what it did: ``stop`` (a callable asked before every tick)
returns the log of the ticks done, and a Ctrl-C raises
:class:`mppi_jax.sim.log.EpisodeInterrupted` with that log. ``on_tick`` (called after every
tick, outside its timing) sees the plant, the tick's answer and its row, and may hand the
controller new parameters (a viewer's goal: :mod:`mppi_jax.sim.viewer`).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable

import jax
import mujoco
import numpy as np

from mppi_jax.plant import PlantParams, eq4, make_plant_params, to_ctrl
from mppi_jax.sim.log import (
    FZ_EPS,
    EpisodeInterrupted,
    EpisodeLog,
    contact_geoms,
    finish_log,
    initial_q,
    num_substeps,
    num_ticks,
    sole_points,
    start_quantities,
)

__all__ = ["run_mujoco"]


def _measure_contacts(m, d, foot_set, ground_set, buf):
    """(fz total, fx total, CoP x, n contacts) of the foot-floor contacts of the last step."""
    fz = fx = mx = 0.0
    n = 0
    for i in range(d.ncon):
        c = d.contact[i]
        g1, g2 = int(c.geom[0]), int(c.geom[1])
        if g2 in foot_set and g1 in ground_set:
            sign = 1.0  # the force on geom2 (the foot) is along +normal
        elif g1 in foot_set and g2 in ground_set:
            sign = -1.0
        else:
            continue
        n += 1
        mujoco.mj_contactForce(m, d, i, buf)
        f = sign * (c.frame.reshape(3, 3).T @ buf[:3])
        fz += f[2]
        fx += f[0]
        mx += c.pos[0] * f[2]
    zmp = mx / fz if fz > FZ_EPS else math.nan
    return fz, fx, zmp, n


def run_mujoco(
    controller,
    params,
    plant: PlantParams | None = None,
    *,
    duration: float = 3.0,
    q0=None,
    key=None,
    substeps: int | None = None,
    progress: bool = False,
    stop: Callable[[int], bool] | None = None,
    on_compile: Callable[[float | None], None] | None = None,
    on_tick: Callable | None = None,
    plant_model: mujoco.MjModel | None = None,
    sense: Callable | None = None,
) -> EpisodeLog:
    """Runs the controller in closed loop on the MuJoCo C plant.

    The controller is compiled (one warm-up call, not logged) before the loop, so
    ``compute_time`` is the steady-state cost of a tick. The arguments are checked before
    the compile.

    Ending early: ``stop(k)`` is called before tick ``k`` (``k`` ticks done); when it
    returns True the episode ends there and the log of the ``k`` ticks done is returned (a
    wall-time limit: ``stop=lambda k: time.perf_counter() > deadline``). A Ctrl-C
    (``KeyboardInterrupt``) during the compile or the loop raises :class:`EpisodeInterrupted`
    instead, whose ``log`` holds the ticks finished before it (a tick cut short is left out).

    Args:
      controller: a :class:`mppi_jax.controller.Controller`.
      params: its :class:`mppi_jax.controller.ControllerParams`.
      plant: the Eq 4 gains (default :func:`mppi_jax.plant.make_plant_params`'s).
      duration: simulated time [s]; ``round(duration / dt)`` ticks.
      q0: initial position ``(nq,)``; default the robot's stance keyframe. Zero velocity.
      key: PRNG key of the controller (default ``jax.random.key(0)``).
      substeps: plant steps per tick; default ``dt / timestep`` (5 for 200 Hz and 1 ms).
      progress: print a line every 0.5 s of simulated time to stderr.
      stop: ``stop(k) -> bool``, asked before every tick; True ends the episode there.
      on_compile: called with None just before the warm-up call (the compile, unless the
        controller's step is already compiled for these shapes) and with its wall time [s]
        after it (a caller's progress message; nothing is printed here).
      on_tick: ``on_tick(k, data, out, state, row) -> params or None``, called after tick
        ``k`` (outside ``compute_time`` and ``tick_time``) with the plant's ``MjData`` (the
        state after the tick), the tick's ``ControlOutput`` (host arrays), the controller's
        new state and the tick's log row (``{field: value}``). Parameters it returns are
        used from the next tick on; they must have the same structure, shapes and dtypes
        (traced values: no recompile), e.g. ``params._replace(task=...)`` with a new goal.
      plant_model: the plant's own ``MjModel`` (default the robot's): the same structure,
        other numbers (model error: :func:`mppi_jax.sim.disturb.plant_model`).
      sense: ``sense(k, q, qd) -> (q, qd)``, what the controller measures at tick ``k`` from
        the plant's state (noise, delay: :func:`mppi_jax.sim.disturb.sensor`); Eq 4 and the
        log keep the true state.

    Returns:
      The :class:`EpisodeLog` (fewer than ``round(duration / dt)`` rows if ``stop`` ended it).

    Raises:
      ValueError: on a bad duration (not > 0, or shorter than a tick), q0 (its shape, a
        non-finite entry, the foot inside the floor) or substeps.
      EpisodeInterrupted: on a Ctrl-C, with the log of the ticks done.
    """
    robot, task = controller.robot, controller.task
    m = robot.mj_model if plant_model is None else plant_model
    if (m.nq, m.nv, m.nu, m.ngeom, m.nsite) != (
        robot.mj_model.nq,
        robot.mj_model.nv,
        robot.mj_model.nu,
        robot.mj_model.ngeom,
        robot.mj_model.nsite,
    ):
        raise ValueError(
            "plant_model must have the robot's structure (nq, nv, nu, ngeom, nsite): pass a "
            "copy of robot.mj_model with other numbers (mppi_jax.sim.disturb.plant_model)."
        )
    dt = float(controller.config.dt)
    n = num_ticks(dt, duration)
    sub = num_substeps(robot, dt, substeps)
    plant = make_plant_params(robot) if plant is None else plant
    q_init = initial_q(robot, q0)
    start = start_quantities(robot, q_init)
    contact_geoms(robot)  # checked before the compile
    key = jax.random.key(0) if key is None else key

    d = mujoco.MjData(m)
    d.qpos[:] = q_init
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)

    rows = {
        "q": np.zeros((n, robot.nq)),
        "qd": np.zeros((n, robot.nv)),
        "tau": np.zeros((n, robot.nu)),
        "tau_star": np.zeros((n, robot.nu)),
        "reference": None,  # (n, d): sized by the warm-up's answer
        "zmp": np.zeros(n),
        "normal_force": np.zeros(n),
        "tangential_force": np.zeros(n),
        "foot_slip": np.zeros(n),
        "foot_lift": np.zeros(n),
        "n_contacts": np.zeros(n, dtype=np.int32),
        "compute_time": np.zeros(n),
        "tick_time": np.zeros(n),
        "ok": np.zeros(n, dtype=bool),
        "pred_zmp": np.zeros(n),
        "ess": np.zeros(n),
        "best_cost": np.zeros(n),
        "mean_cost": np.zeros(n),
    }
    done = [0]  # ticks finished, for the log of an interrupted episode
    try:
        episode = (controller, params, plant, key, q_init, m, d, start, sub, n, rows, done)
        _loop(*episode, progress, stop, on_compile, on_tick, sense)
    except KeyboardInterrupt as e:
        k = done[0]
        log = finish_log(_head(rows, k), task, start, dt) if k else None
        raise EpisodeInterrupted(log, k, n) from e
    k = done[0]
    return finish_log(rows if k == n else _head(rows, k), task, start, dt)


def _head(rows: dict, k: int) -> dict:
    """The first ``k`` rows of every field."""
    return {name: v[:k] for name, v in rows.items()}


def _loop(
    controller,
    params,
    plant,
    key,
    q_init,
    m,
    d,
    start,
    sub,
    n,
    rows,
    done,
    progress,
    stop,
    on_compile,
    on_tick,
    sense,
):
    """Compiles the controller, then runs the ticks into ``rows``, counting them in ``done``."""
    robot, task = controller.robot, controller.task
    dt = float(controller.config.dt)
    foot_g, ground_g = contact_geoms(robot)
    foot_set, ground_set = set(foot_g.tolist()), set(ground_g.tolist())
    sid = int(robot.contact_sites[0])
    cdt = np.dtype(robot.dtype)
    bad_qacc = int(mujoco.mjtWarning.mjWARN_BADQACC)
    state = controller.init(params, q_init, key)
    # Warm-up: compile and run once; the result is discarded (the step is a pure function).
    if on_compile is not None:
        on_compile(None)
    t0 = time.perf_counter()
    warm, _ = jax.block_until_ready(
        controller.step(params, state, q_init.astype(cdt), np.zeros(robot.nv, cdt))
    )
    if on_compile is not None:
        on_compile(time.perf_counter() - t0)
    rows["reference"] = np.zeros((n, np.size(warm.reference)))

    nu = robot.nu
    buf = np.zeros(6)
    last_tau = np.zeros(nu)
    t_report = 0.0
    for k in range(n):
        if stop is not None and stop(k):
            return
        t_tick = time.perf_counter()
        q = d.qpos.copy()
        qd = d.qvel.copy()
        q_seen, qd_seen = (q, qd) if sense is None else sense(k, q, qd)
        out, state = controller.step(params, state, q_seen.astype(cdt), qd_seen.astype(cdt))
        jax.block_until_ready((out, state))
        compute = time.perf_counter() - t_tick
        out = jax.device_get(out)
        tau_star = np.asarray(out.tau_star, dtype=float)
        q_des = np.asarray(out.q_des, dtype=float)
        ok = bool(out.ok)
        warn0 = d.warning[bad_qacc].number
        for s in range(sub):
            tau = eq4(robot, tau_star, q_des, d.qpos, d.qvel, plant)
            if np.all(np.isfinite(tau)):
                last_tau = tau
            else:
                tau = last_tau
                ok = False
            d.ctrl[:] = to_ctrl(robot, tau)
            mujoco.mj_step(m, d)
            if s == 0:
                # After the step, d.contact / efc_force / site_xpos belong to the state q.
                fz, fx, zmp, nc = _measure_contacts(m, d, foot_set, ground_set, buf)
                pts = sole_points(robot, d.site_xpos[sid], d.site_xmat[sid])
                rows["tau"][k] = tau
                rows["zmp"][k] = zmp
                rows["normal_force"][k] = fz
                rows["tangential_force"][k] = fx
                rows["n_contacts"][k] = nc
                rows["foot_slip"][k] = d.site_xpos[sid][0] - start.foot_x
                rows["foot_lift"][k] = np.max(pts[:, 2] - start.sole_z)
        if d.warning[bad_qacc].number != warn0:
            ok = False
        rows["reference"][k] = np.asarray(out.reference, dtype=float).ravel()
        rows["q"][k] = q
        rows["qd"][k] = qd
        rows["tau_star"][k] = tau_star
        rows["ok"][k] = ok
        rows["pred_zmp"][k] = float(out.pred_zmp)
        rows["ess"][k] = float(out.ess)
        rows["best_cost"][k] = float(out.best_cost)
        rows["mean_cost"][k] = float(out.mean_cost)
        rows["compute_time"][k] = compute
        rows["tick_time"][k] = time.perf_counter() - t_tick
        if progress and (k * dt >= t_report or k == n - 1):
            p = np.asarray(task.observe(q), dtype=float)
            print(
                f"t={k * dt:6.3f} s  position={np.array2string(p, precision=4)}  "
                f"fz={rows['normal_force'][k]:6.1f} N  zmp={rows['zmp'][k] - start.foot_x:+.4f} m"
                f"  tick={compute * 1e3:5.2f} ms",
                file=sys.stderr,
            )
            t_report += 0.5
        done[0] = k + 1
        if on_tick is not None:
            new = on_tick(k, d, out, state, {name: v[k] for name, v in rows.items()})
            if new is not None:
                params = new
