"""Closed-loop simulation of the whole-body MPPI controller on a MuJoCo plant.

Two plants run the same loop::

    every controller tick (controller.config.dt, 200 Hz by default):
        (q, qd) measured  -->  controller.step  -->  tau*, q_des
        every plant substep (the model's timestep, 1 ms -> 5 substeps per tick):
            tau = clip(tau* + Kp (q_des - q) - Kd qd)        (Eq 4, with the current q, qd)
            plant step with real (soft) contacts

* :func:`run_mujoco`: the MuJoCo C plant (``mujoco.mj_step``), host loop, timed per tick.
* :func:`run_mjx`: an MJX plant (``mjx.step`` on ``robot.model``, built from the same
  MjModel), the whole episode one jitted ``lax.scan``; :func:`run_mjx_batch` vmaps it over
  episodes (e.g. goals and keys).

Logging convention (both plants): row ``k`` of the :class:`EpisodeLog` is tick ``k``, at
time ``t = k dt``. ``q``, ``qd``, ``base_pos``, ``base_error``, ``foot_slip`` and
``foot_lift`` are the state the controller measured at ``t``; ``tau_star`` its answer and
``tau`` the Eq 4 torque sent during the tick's first substep; the contact quantities
(``zmp``, forces, ``n_contacts``) are the plant's contact solution of that first substep,
i.e. at the state ``q`` under the torque ``tau``. The state after the last tick is not
logged (so ``base_error[-1]`` is the error one tick before the end of the episode).

The plant's centre of pressure is computed from the contacts between the foot's geoms (the
body of the robot's first contact site, e.g. the sole box) and the world's geoms (the
floor): ``zmp = sum_i p_i fz_i / sum_i fz_i`` with contact points ``p_i`` and world-z
forces ``fz_i`` on the robot (NaN when ``sum fz <= 1e-6`` N, i.e. no load).
"""

from __future__ import annotations

import math
import os
import sys
import time
import warnings
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from mppi_jax.control import pd_feedforward
from mppi_jax.robot import Robot

__all__ = [
    "EpisodeLog",
    "base_xz",
    "run_mujoco",
    "run_mjx",
    "run_mjx_batch",
    "summarize",
    "plot_episode",
    "render_video",
]

#: Total normal force [N] below which the foot counts as unloaded (the CoP is then NaN).
FZ_EPS = 1e-6

#: Tolerance [m] of the "CoP inside the support" test of :func:`summarize`: the plant's CoP
#: cannot leave its contact points, which sit on the sole's edges; when the load is all on
#: one edge it reads a few micrometres outside the start's support band.
ZMP_TOL = 1e-4


class EpisodeLog(NamedTuple):
    """One closed-loop episode, one row per control tick (see the module docstring).

    All arrays are NumPy; ``n`` ticks (a batch from :func:`run_mjx_batch` has a leading
    batch axis in front of every field).

    Attributes:
      t: tick start time ``(n,)`` [s].
      q, qd: measured plant state at ``t``, ``(n, nq)``, ``(n, nv)``.
      tau: Eq 4 torque sent during the tick's first substep ``(n, nu)`` [N m] (always finite).
      tau_star: the controller's feedforward torque ``(n, nu)`` [N m] (as returned).
      base_pos: world ``(x, z)`` of the base ``(n, 2)`` [m].
      base_error: ``|base_pos - goal|`` ``(n,)`` [m].
      zmp: the plant's centre of pressure x in the world ``(n,)`` [m] (NaN without load).
      zmp_local: ``zmp`` minus the foot site's world x at the start ``(n,)`` [m].
      support: world x of the support region ``(heel, toe)`` at the start, ``(n, 2)`` [m]
        (the same on every row).
      normal_force: total world-z contact force on the foot ``(n,)`` [N].
      tangential_force: total world-x contact force on the foot ``(n,)`` [N].
      foot_slip: foot site world x minus its start value (signed) ``(n,)`` [m].
      foot_lift: max over the sole's heel and toe points of their height above their start
        height ``(n,)`` [m].
      n_contacts: active foot-floor contact points ``(n,)``.
      compute_time: host wall time of the controller step, ``block_until_ready`` included
        ``(n,)`` [s]. For the MJX plant: the whole episode's wall time (controller and
        plant, compilation excluded) divided by the number of ticks, on every row.
      tick_time: host wall time of the whole tick (controller, plant substeps, logging)
        ``(n,)`` [s]; for the MJX plant equal to ``compute_time``.
      ok: the tick was clean: the controller's finiteness flag was set, every Eq 4 command
        of the tick was finite (otherwise the last finite command was sent instead) and (C
        plant) MuJoCo reported no unstable step ``(n,)`` bool.
      pred_zmp: the controller's predicted ZMP in the foot frame ``(n,)`` [m].
      ess: the controller's effective sample size ``(n,)``.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    tau_star: np.ndarray
    base_pos: np.ndarray
    base_error: np.ndarray
    zmp: np.ndarray
    zmp_local: np.ndarray
    support: np.ndarray
    normal_force: np.ndarray
    tangential_force: np.ndarray
    foot_slip: np.ndarray
    foot_lift: np.ndarray
    n_contacts: np.ndarray
    compute_time: np.ndarray
    tick_time: np.ndarray
    ok: np.ndarray
    pred_zmp: np.ndarray
    ess: np.ndarray


# --------------------------------------------------------------------------------------
# Shared set-up
# --------------------------------------------------------------------------------------


class _Start(NamedTuple):
    """Reference quantities of the foot at the episode's initial state (host, float64)."""

    foot_x: float
    support: np.ndarray  # (2,) world x of (heel, toe)
    sole_z: np.ndarray  # (2,) world z of (heel, toe)


def _foot_site(robot: Robot) -> int:
    return int(robot.contact_sites[0])


def _sole_points(robot: Robot, site_xpos: np.ndarray, site_xmat: np.ndarray) -> np.ndarray:
    """World positions ``(2, 3)`` of the sole's heel and toe points (on the foot's x axis)."""
    R = site_xmat.reshape(3, 3)
    ex = R[:, 0]
    return np.stack([site_xpos + s * ex for s in robot.sole])


def _start_quantities(robot: Robot, q0: np.ndarray) -> _Start:
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = q0
    mujoco.mj_kinematics(m, d)
    sid = _foot_site(robot)
    pts = _sole_points(robot, d.site_xpos[sid], d.site_xmat[sid])
    return _Start(
        foot_x=float(d.site_xpos[sid][0]),
        support=np.sort(pts[:, 0]),
        sole_z=pts[:, 2].copy(),
    )


def _contact_geoms(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """Geom ids of the foot (body of the first contact site) and of the world (the floor)."""
    m = robot.mj_model
    foot_body = int(m.site_bodyid[_foot_site(robot)])
    foot = np.flatnonzero(m.geom_bodyid == foot_body)
    ground = np.flatnonzero(m.geom_bodyid == 0)
    if foot.size == 0 or ground.size == 0:
        raise ValueError(
            f"{robot.name}: need geoms on the foot body ({m.body(foot_body).name!r}) and on the "
            "world body (a floor) to measure the plant's contact forces."
        )
    return foot, ground


def _initial_q(robot: Robot, q0) -> np.ndarray:
    q = np.array(robot.q0 if q0 is None else q0, dtype=float)
    if q.shape != (robot.nq,) or not np.all(np.isfinite(q)):
        raise ValueError(f"q0 must be finite with shape ({robot.nq},); got {q0!r}.")
    return q


def _num_ticks(controller, duration: float) -> int:
    dt = float(controller.config.dt)
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration={duration!r} must be a finite number > 0 [s].")
    return max(1, int(round(duration / dt)))


def _num_substeps(controller, substeps: int | None) -> int:
    dt = float(controller.config.dt)
    h = float(controller.robot.mj_model.opt.timestep)
    if substeps is None:
        ratio = dt / h
        substeps = int(round(ratio))
        if substeps < 1 or abs(ratio - substeps) > 1e-6 * ratio:
            raise ValueError(
                f"the control period {dt} s is not a whole number of plant steps of {h} s; "
                "pass substeps= explicitly."
            )
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps={substeps!r} must be a positive integer.")
    return int(substeps)


def _default_key(key):
    return jax.random.key(0) if key is None else key


def base_xz(base, q) -> np.ndarray:
    """World ``(x, z)`` of the base for positions ``q`` ``(..., nq)``.

    Args:
      base: the controller's :class:`mppi_jax.controller.PlanarBase`.
      q: positions ``(..., nq)``.

    Returns:
      ``(..., 2)`` [m].
    """
    q = np.asarray(q)
    return np.stack(
        [q[..., base.x] + base.origin[0], q[..., base.z] + base.origin[1]],
        axis=-1,
    )


# --------------------------------------------------------------------------------------
# MuJoCo C plant
# --------------------------------------------------------------------------------------


def _measure_contacts_c(m, d, foot_set, ground_set, buf):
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
    *,
    duration: float = 3.0,
    q0=None,
    key=None,
    substeps: int | None = None,
    progress: bool = False,
) -> EpisodeLog:
    """Runs the controller in closed loop on the MuJoCo C plant.

    The controller is compiled (one warm-up call, not logged) before the loop, so
    ``compute_time`` is the steady-state cost of a tick.

    Args:
      controller: a :class:`mppi_jax.controller.Controller`.
      params: its :class:`mppi_jax.controller.ControllerParams` (the goal among them).
      duration: simulated time [s]; ``round(duration / dt)`` ticks.
      q0: initial position ``(nq,)``; default the robot's stance keyframe. Zero velocity.
      key: PRNG key of the controller (default ``jax.random.key(0)``).
      substeps: plant steps per tick; default ``dt / timestep`` (5 for 200 Hz and 1 ms).
      progress: print a line every 0.5 s of simulated time to stderr.

    Returns:
      The :class:`EpisodeLog`.

    Raises:
      ValueError: on a bad duration, q0 or substeps.
    """
    robot = controller.robot
    base = controller.base
    m = robot.mj_model
    dt = float(controller.config.dt)
    n = _num_ticks(controller, duration)
    sub = _num_substeps(controller, substeps)
    q_init = _initial_q(robot, q0)
    start = _start_quantities(robot, q_init)
    foot_g, ground_g = _contact_geoms(robot)
    foot_set, ground_set = set(foot_g.tolist()), set(ground_g.tolist())
    sid = _foot_site(robot)
    act = np.asarray(robot.actuated_dofs)
    lo, hi = robot.tau_limits[:, 0], robot.tau_limits[:, 1]
    kp = np.asarray(params.kp, dtype=float)
    kd = np.asarray(params.kd, dtype=float)
    goal = np.asarray(params.goal, dtype=float)
    cdt = np.dtype(robot.dtype)
    bad_qacc = int(mujoco.mjtWarning.mjWARN_BADQACC)

    d = mujoco.MjData(m)
    d.qpos[:] = q_init
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)

    state = controller.init(params, q_init, _default_key(key))
    # Warm-up: compile and run once; the result is discarded (the step is a pure function).
    jax.block_until_ready(
        controller.step(params, state, q_init.astype(cdt), np.zeros(robot.nv, cdt))
    )

    nq, nv, nu = robot.nq, robot.nv, robot.nu
    log = {
        "q": np.zeros((n, nq)),
        "qd": np.zeros((n, nv)),
        "tau": np.zeros((n, nu)),
        "tau_star": np.zeros((n, nu)),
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
    }
    buf = np.zeros(6)
    last_tau = np.zeros(nu)
    t_report = 0.0
    for k in range(n):
        t_tick = time.perf_counter()
        q = d.qpos.copy()
        qd = d.qvel.copy()
        out, state = controller.step(params, state, q.astype(cdt), qd.astype(cdt))
        jax.block_until_ready((out, state))
        compute = time.perf_counter() - t_tick
        out = jax.device_get(out)
        tau_star = np.asarray(out.tau_star, dtype=float)
        q_des = np.asarray(out.q_des, dtype=float)
        ok = bool(out.ok)
        warn0 = d.warning[bad_qacc].number
        for s in range(sub):
            tau = np.clip(
                tau_star + kp * (q_des[act] - d.qpos[act]) - kd * d.qvel[act],
                lo,
                hi,
            )
            if np.all(np.isfinite(tau)):
                last_tau = tau
            else:
                tau = last_tau
                ok = False
            d.ctrl[:] = tau
            mujoco.mj_step(m, d)
            if s == 0:
                # After the step, d.contact / efc_force / site_xpos belong to the state q.
                fz, fx, zmp, nc = _measure_contacts_c(m, d, foot_set, ground_set, buf)
                pts = _sole_points(robot, d.site_xpos[sid], d.site_xmat[sid])
                log["tau"][k] = tau
                log["zmp"][k] = zmp
                log["normal_force"][k] = fz
                log["tangential_force"][k] = fx
                log["n_contacts"][k] = nc
                log["foot_slip"][k] = d.site_xpos[sid][0] - start.foot_x
                log["foot_lift"][k] = np.max(pts[:, 2] - start.sole_z)
        if d.warning[bad_qacc].number != warn0:
            ok = False
        log["q"][k] = q
        log["qd"][k] = qd
        log["tau_star"][k] = tau_star
        log["ok"][k] = ok
        log["pred_zmp"][k] = float(out.pred_zmp)
        log["ess"][k] = float(out.ess)
        log["compute_time"][k] = compute
        log["tick_time"][k] = time.perf_counter() - t_tick
        if progress and (k * dt >= t_report or k == n - 1):
            p = base_xz(base, q)
            print(
                f"t={k * dt:6.3f} s  base=({p[0]:+.4f}, {p[1]:.4f})  "
                f"err={np.linalg.norm(p - goal) * 1e3:7.2f} mm  fz={log['normal_force'][k]:6.1f} N"
                f"  zmp={log['zmp'][k] - start.foot_x:+.4f} m  tick={compute * 1e3:5.2f} ms",
                file=sys.stderr,
            )
            t_report += 0.5
    return _finish_log(log, base, goal, start, n, dt)


def _finish_log(log: dict, base, goal, start: _Start, n: int, dt: float) -> EpisodeLog:
    base_pos = base_xz(base, log["q"])
    return EpisodeLog(
        t=np.arange(n) * dt,
        base_pos=base_pos,
        base_error=np.linalg.norm(base_pos - goal, axis=-1),
        zmp_local=log["zmp"] - start.foot_x,
        support=np.broadcast_to(start.support, (n, 2)).copy(),
        **log,
    )


# --------------------------------------------------------------------------------------
# MJX plant
# --------------------------------------------------------------------------------------


def _mjx_contact(d: mjx.Data):
    impl = getattr(d, "_impl", None)
    return impl.contact if impl is not None and hasattr(impl, "contact") else d.contact


def _mjx_contact_forces(m: mjx.Model, d: mjx.Data, ncon: int) -> jax.Array:
    """World-frame contact forces ``(ncon, 3)`` (force of geom1 on geom2, along +normal)."""
    try:
        from mujoco.mjx._src.support import contact_force
    except ImportError as e:  # pragma: no cover - depends on the MJX version
        raise RuntimeError(
            "this MJX version has no mujoco.mjx._src.support.contact_force; the MJX plant "
            "cannot measure contact forces."
        ) from e
    return jnp.stack([contact_force(m, d, i, to_world_frame=True)[:3] for i in range(ncon)])


def _mjx_measure(robot: Robot, foot_g, ground_g, d: mjx.Data, start_arr):
    """Per-step contact and foot quantities of an MJX data after ``mjx.step``."""
    m = robot.model
    c = _mjx_contact(d)
    ncon = int(c.dist.shape[0])
    dtype = d.qpos.dtype
    sid = _foot_site(robot)
    foot_x0, sole_z0 = start_arr[0], start_arr[1:3]
    R = d.site_xmat[sid].reshape(3, 3)
    pts_z = d.site_xpos[sid][2] + jnp.asarray(robot.sole, dtype) * R[2, 0]
    slip = d.site_xpos[sid][0] - foot_x0
    lift = jnp.max(pts_z - sole_z0)
    if ncon == 0:
        z = jnp.zeros((), dtype)
        return z, z, jnp.full((), jnp.nan, dtype), jnp.zeros((), jnp.int32), slip, lift
    g1, g2 = c.geom[:, 0], c.geom[:, 1]
    foot1 = jnp.isin(g1, jnp.asarray(foot_g))
    foot2 = jnp.isin(g2, jnp.asarray(foot_g))
    gr1 = jnp.isin(g1, jnp.asarray(ground_g))
    gr2 = jnp.isin(g2, jnp.asarray(ground_g))
    sign = jnp.where(foot2 & gr1, 1.0, jnp.where(foot1 & gr2, -1.0, 0.0)).astype(dtype)
    active = (c.dist < c.includemargin) & (sign != 0)
    f = _mjx_contact_forces(m, d, ncon) * (sign * active)[:, None]
    fz = jnp.sum(f[:, 2])
    fx = jnp.sum(f[:, 0])
    zmp = jnp.where(fz > FZ_EPS, jnp.sum(c.pos[:, 0] * f[:, 2]) / jnp.maximum(fz, FZ_EPS), jnp.nan)
    return fz, fx, zmp, jnp.sum(active).astype(jnp.int32), slip, lift


def _mjx_episode_fn(controller, n_ticks: int, substeps: int):
    """The (un-jitted) MJX episode ``(params, cstate, q0, start) -> dict of per-tick arrays``.

    The dict has the per-tick fields of :class:`EpisodeLog` that the plant measures (``q``,
    ``qd``, ``tau``, ``tau_star``, ``zmp``, ``normal_force``, ``tangential_force``,
    ``foot_slip``, ``foot_lift``, ``n_contacts``, ``ok``, ``pred_zmp``, ``ess``) and the
    controller's ``best_cost`` and ``mean_cost`` (not in the log; :mod:`mppi_jax.sweep` uses
    them). ``start`` is :func:`mjx_start`'s array.
    """
    robot = controller.robot
    model = robot.model
    foot_g, ground_g = _contact_geoms(robot)
    dtype = robot.dtype

    def episode(params, cstate, q0, start_arr):
        q0 = q0.astype(dtype)
        d0 = robot.data0.replace(
            qpos=q0,
            qvel=jnp.zeros(robot.nv, dtype),
            ctrl=jnp.zeros(robot.nu, dtype),
        )

        def tick(carry, _):
            d, cs, last_tau = carry
            q, qd = d.qpos, d.qvel
            out, cs = controller.step(params, cs, q, qd)

            def substep(c2, s):
                d, last, ok = c2
                tau = pd_feedforward(
                    robot, out.tau_star, out.q_des, d.qpos, d.qvel, params.kp, params.kd
                )
                fin = jnp.all(jnp.isfinite(tau))
                tau = jnp.where(fin, tau, last)
                d = mjx.step(model, d.replace(ctrl=tau))
                meas = _mjx_measure(robot, foot_g, ground_g, d, start_arr)
                return (d, tau, ok & fin), (tau, meas)

            (d, last_tau, ok), (taus, meas) = jax.lax.scan(
                substep, (d, last_tau, out.ok), jnp.arange(substeps)
            )
            fz, fx, zmp, nc, slip, lift = (x[0] for x in meas)
            row = {
                "q": q,
                "qd": qd,
                "tau": taus[0],
                "tau_star": out.tau_star,
                "zmp": zmp,
                "normal_force": fz,
                "tangential_force": fx,
                "foot_slip": slip,
                "foot_lift": lift,
                "n_contacts": nc,
                "ok": ok,
                "pred_zmp": out.pred_zmp,
                "ess": out.ess,
                "best_cost": out.best_cost,
                "mean_cost": out.mean_cost,
            }
            return (d, cs, last_tau), row

        carry0 = (d0, cstate, jnp.zeros(robot.nu, dtype))
        _, rows = jax.lax.scan(tick, carry0, None, length=n_ticks)
        return rows

    return episode


_MJX_CACHE: dict = {}


def _compiled_episode(controller, n_ticks, substeps, batched: bool, args):
    """AOT-compiled (and cached) MJX episode for these argument shapes."""
    shapes = jax.tree.map(lambda x: (jnp.shape(x), jnp.result_type(x)), args)
    cache_key = (controller, n_ticks, substeps, batched, str(shapes))
    fn = _MJX_CACHE.get(cache_key)
    if fn is None:
        ep = _mjx_episode_fn(controller, n_ticks, substeps)
        if batched:
            ep = jax.vmap(ep, in_axes=(0, 0, None, None))
        fn = jax.jit(ep).lower(*args).compile()
        _MJX_CACHE[cache_key] = fn
    return fn


def mjx_start(robot: Robot, q0) -> tuple[_Start, np.ndarray]:
    """Reference quantities of the foot at ``q0`` for the MJX episode.

    Returns:
      The host quantities (foot x, support band, sole heights) and the array
      ``(foot x, heel z, toe z)`` in the robot's float type that the episode function takes.
    """
    start = _start_quantities(robot, np.asarray(q0, dtype=float))
    arr = np.concatenate([[start.foot_x], start.sole_z]).astype(robot.dtype)
    return start, arr


def _mjx_run(controller, params, cstate, q_init, n, sub, batched):
    robot = controller.robot
    start, start_arr = mjx_start(robot, q_init)
    start_arr = jnp.asarray(start_arr)
    args = (params, cstate, jnp.asarray(q_init, robot.dtype), start_arr)
    fn = _compiled_episode(controller, n, sub, batched, args)
    t0 = time.perf_counter()
    rows = jax.block_until_ready(fn(*args))
    wall = time.perf_counter() - t0
    rows = jax.device_get(rows)
    for k in ("best_cost", "mean_cost"):  # controller diagnostics, not EpisodeLog fields
        rows.pop(k)
    rows = {
        k: np.asarray(v, dtype=float) if np.issubdtype(np.asarray(v).dtype, np.floating) else v
        for k, v in rows.items()
    }
    lead = rows["zmp"].shape  # (n,) or (B, n)
    rows["compute_time"] = np.full(lead, wall / n)
    rows["tick_time"] = np.full(lead, wall / n)
    goal = np.asarray(params.goal, dtype=float)
    dt = float(controller.config.dt)
    if not batched:
        return _finish_log(rows, controller.base, goal, start, n, dt)
    B = lead[0]
    base_pos = base_xz(controller.base, rows["q"])
    return EpisodeLog(
        t=np.broadcast_to(np.arange(n) * dt, (B, n)).copy(),
        base_pos=base_pos,
        base_error=np.linalg.norm(base_pos - goal[:, None, :], axis=-1),
        zmp_local=rows["zmp"] - start.foot_x,
        support=np.broadcast_to(start.support, (B, n, 2)).copy(),
        **rows,
    )


def run_mjx(controller, params, *, duration: float = 3.0, q0=None, key=None) -> EpisodeLog:
    """Runs the closed loop on an MJX plant, the whole episode one jitted ``lax.scan``.

    The plant is ``mjx.step`` on ``robot.model`` (the MJX model built from the same MjModel,
    so the same soft contacts, solver and integrator, in the robot's float type), stepped at
    the model's timestep, with Eq 4 applied at every substep (the NaN guard as in
    :func:`run_mujoco`). Contact forces come from MJX's constraint forces
    (``mujoco.mjx._src.support.contact_force``) of the foot-floor contacts.

    The compiled episode is cached per controller, number of ticks and argument shapes; the
    first call compiles (not timed). ``compute_time`` and ``tick_time`` are the episode's
    wall time (controller and plant together) divided by the number of ticks.

    Args:
      controller: a :class:`mppi_jax.controller.Controller`.
      params: its :class:`mppi_jax.controller.ControllerParams`.
      duration: simulated time [s].
      q0: initial position ``(nq,)``; default the stance keyframe. Zero velocity.
      key: PRNG key of the controller (default ``jax.random.key(0)``).

    Returns:
      The :class:`EpisodeLog` (NumPy arrays).
    """
    robot = controller.robot
    n = _num_ticks(controller, duration)
    sub = _num_substeps(controller, None)
    q_init = _initial_q(robot, q0)
    cstate = controller.init(params, q_init, _default_key(key))
    return _mjx_run(controller, params, cstate, q_init, n, sub, batched=False)


def run_mjx_batch(controller, params_batch, keys, duration: float = 3.0, q0=None) -> EpisodeLog:
    """Runs a batch of MJX episodes at once: the jitted episode vmapped over episodes.

    Args:
      controller: a :class:`mppi_jax.controller.Controller`.
      params_batch: :class:`mppi_jax.controller.ControllerParams` whose every leaf has a
        leading batch axis ``B`` (e.g. ``jax.tree.map(lambda *x: jnp.stack(x), *params)``).
      keys: ``(B,)`` PRNG keys, one per episode.
      duration: simulated time [s].
      q0: initial position ``(nq,)`` shared by all episodes; default the stance keyframe.

    Returns:
      An :class:`EpisodeLog` whose fields have a leading batch axis ``(B, n, ...)``.
      ``compute_time`` is the batch's wall time divided by the number of ticks (the time
      of one tick of all ``B`` episodes together).

    Raises:
      ValueError: if the batch sizes of ``params_batch`` and ``keys`` differ.
    """
    robot = controller.robot
    n = _num_ticks(controller, duration)
    sub = _num_substeps(controller, None)
    q_init = _initial_q(robot, q0)
    B = int(jnp.shape(params_batch.goal)[0])
    if len(keys) != B:
        raise ValueError(f"got {len(keys)} keys for a batch of {B} params.")
    states = [
        controller.init(jax.tree.map(lambda x, i=i: x[i], params_batch), q_init, keys[i])
        for i in range(B)
    ]
    cstate = jax.tree.map(lambda *x: jnp.stack(x), *states)
    return _mjx_run(controller, params_batch, cstate, q_init, n, sub, batched=True)


# --------------------------------------------------------------------------------------
# Summary, plots, video
# --------------------------------------------------------------------------------------


def _time_to_within(t: np.ndarray, err: np.ndarray, tol: float):
    """First time after which ``err`` stays below ``tol`` to the end, or None."""
    bad = np.flatnonzero(~(err < tol))
    if bad.size == 0:
        return float(t[0])
    if bad[-1] == len(err) - 1:
        return None
    return float(t[bad[-1] + 1])


def _finite_stats_ms(x: np.ndarray):
    x = x[np.isfinite(x)]
    if x.size == 0:
        return None, None, None
    return (
        float(np.median(x) * 1e3),
        float(np.percentile(x, 99) * 1e3),
        float(np.max(x) * 1e3),
    )


def summarize(log: EpisodeLog, robot: Robot, goal) -> dict:
    """Scalar summary of one episode (JSON-serialisable: floats, ints, bools, None).

    Args:
      log: one episode (no batch axis).
      robot: the robot (for its torque limits).
      goal: base goal world ``(x, z)`` [m]; the errors are recomputed from ``base_pos``.

    Returns:
      A dict with
      ``final_error`` [m] (at the last logged tick),
      ``max_error_last_second`` [m] (over ticks with ``t > t_last - 1 s``),
      ``time_to_5mm`` [s] (first time after which the error stays below 5 mm to the end;
      None if it does not end below 5 mm),
      ``contact_kept`` (every tick has ``normal_force > 0`` and ``n_contacts > 0``),
      ``total_slip`` [m] (max ``|foot_slip|``), ``max_lift`` [m],
      ``zmp_inside`` (every tick's plant CoP is defined and inside the support region, to
      :data:`ZMP_TOL`),
      ``zmp_margin`` [m] (min over ticks of the CoP's distance to the nearer support edge,
      negative if outside; over ticks with a defined CoP, None if none),
      ``median_compute_ms``, ``p99_compute_ms``, ``max_compute_ms`` (controller step),
      ``realtime_factor`` (simulated time / wall time of the loop; > 1 is faster than real
      time), ``any_nan`` (a non-finite q, qd, tau* or sent torque), ``all_ok`` (every tick's
      ``ok``), ``max_abs_tau_frac`` (largest ``|tau|`` as a fraction of its limit),
      ``duration`` [s] and ``ticks``.
    """
    goal = np.asarray(goal, dtype=float)
    t = np.asarray(log.t)
    if t.ndim != 1:
        raise ValueError(f"summarize takes one episode; got t of shape {t.shape}.")
    n = t.size
    dt = float(t[1] - t[0]) if n > 1 else float("nan")
    err = np.linalg.norm(np.asarray(log.base_pos) - goal, axis=-1)
    last = t > t[-1] - 1.0
    zmp = np.asarray(log.zmp)
    sup = np.asarray(log.support)
    margin = np.minimum(zmp - sup[:, 0], sup[:, 1] - zmp)
    fin = np.isfinite(margin)
    med, p99, mx = _finite_stats_ms(np.asarray(log.compute_time, dtype=float))
    wall = np.asarray(log.tick_time, dtype=float)
    wall_total = float(np.sum(wall)) if np.all(np.isfinite(wall)) else float("nan")
    sim_time = n * dt if n > 1 else float("nan")
    lim = np.max(np.abs(robot.tau_limits), axis=1)
    tau = np.asarray(log.tau)
    return {
        "final_error": float(err[-1]),
        "max_error_last_second": float(np.max(err[last])),
        "time_to_5mm": _time_to_within(t, err, 5e-3),
        "contact_kept": bool(
            np.all(np.asarray(log.normal_force) > 0) and np.all(np.asarray(log.n_contacts) > 0)
        ),
        "total_slip": float(np.max(np.abs(log.foot_slip))),
        "max_lift": float(np.max(log.foot_lift)),
        "zmp_inside": bool(np.all(fin) and np.all(margin[fin] >= -ZMP_TOL)),
        "zmp_margin": float(np.min(margin[fin])) if np.any(fin) else None,
        "median_compute_ms": med,
        "p99_compute_ms": p99,
        "max_compute_ms": mx,
        "realtime_factor": (
            float(sim_time / wall_total)
            if np.isfinite(sim_time) and np.isfinite(wall_total) and wall_total > 0
            else None
        ),
        "any_nan": bool(
            not all(np.all(np.isfinite(x)) for x in (log.q, log.qd, log.tau_star, log.tau))
        ),
        "all_ok": bool(np.all(log.ok)),
        "max_abs_tau_frac": float(np.max(np.abs(tau) / lim)) if tau.size else 0.0,
        "duration": float(n * dt) if n > 1 else 0.0,
        "ticks": int(n),
    }


def plot_episode(log: EpisodeLog, robot: Robot, goal, path) -> Path:
    """Plots an episode to a PNG: base path, plant ZMP against the support, joint torques.

    Uses matplotlib's Agg canvas directly (no global backend is changed).

    Args:
      log: one episode.
      robot: the robot (actuator names and torque limits).
      goal: base goal world ``(x, z)`` [m].
      path: output PNG path (its folder is created).

    Returns:
      The path written.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    goal = np.asarray(goal, dtype=float)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(15, 4.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax1, ax2, ax3 = fig.subplots(1, 3)
    t = np.asarray(log.t)
    bp = np.asarray(log.base_pos)

    ax1.plot(bp[:, 0], bp[:, 1], "-", color="C0", lw=1.5, label="base path")
    ax1.plot(*bp[0], "o", color="C2", label="start")
    ax1.plot(*goal, "*", color="C3", ms=14, label="goal")
    circ = np.linspace(0, 2 * np.pi, 100)
    ax1.plot(goal[0] + 5e-3 * np.cos(circ), goal[1] + 5e-3 * np.sin(circ), ":", color="C3")
    ax1.set_xlabel("base x [m]")
    ax1.set_ylabel("base z [m]")
    ax1.set_title(f"base path (final error {np.linalg.norm(bp[-1] - goal) * 1e3:.1f} mm)")
    ax1.set_aspect("equal", adjustable="datalim")
    ax1.legend(loc="best", fontsize=8)
    ax1.grid(alpha=0.3)

    sup = np.asarray(log.support)
    ax2.fill_between(t, sup[:, 0], sup[:, 1], color="0.85", label="support (heel..toe)")
    ax2.plot(t, log.zmp, color="C0", lw=1.2, label="plant CoP")
    foot_x0 = np.asarray(log.zmp) - np.asarray(log.zmp_local)
    off = float(np.nanmean(foot_x0)) if np.any(np.isfinite(foot_x0)) else 0.0
    if not np.isfinite(off):
        off = 0.0
    ax2.plot(t, np.asarray(log.pred_zmp) + off, "--", color="C1", lw=1, label="controller ZMP")
    # The controller's ZMP of an unloaded foot is far off (its fz is clamped): keep the view
    # on the support band and mark the ticks without a plant CoP (no load).
    heel, toe = float(np.min(sup[:, 0])), float(np.max(sup[:, 1]))
    pad = max(0.05, 0.5 * (toe - heel))
    ax2.set_ylim(heel - pad, toe + pad)
    unloaded = ~np.isfinite(np.asarray(log.zmp, dtype=float))
    if np.any(unloaded):
        ax2.plot(
            t[unloaded],
            np.full(int(unloaded.sum()), heel - 0.9 * pad),
            "|",
            color="C3",
            label="no load (no plant CoP)",
        )
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("ZMP x (world) [m]")
    ax2.set_title("ZMP")
    ax2.legend(loc="best", fontsize=8)
    ax2.grid(alpha=0.3)

    m = robot.mj_model
    tau = np.asarray(log.tau)
    for i in range(tau.shape[1]):
        name = m.actuator(i).name or f"actuator {i}"
        ax3.plot(t, tau[:, i], color=f"C{i}", lw=1, label=name)
        for lim in robot.tau_limits[i]:
            if np.isfinite(lim):
                ax3.axhline(lim, color=f"C{i}", ls=":", lw=0.8)
    ax3.set_xlabel("t [s]")
    ax3.set_ylabel("torque sent (Eq 4) [N m]")
    ax3.set_title("joint torques")
    ax3.legend(loc="best", fontsize=8)
    ax3.grid(alpha=0.3)

    fig.savefig(path, dpi=100)
    return path


_GL_HELP = (
    "MuJoCo could not create an OpenGL context for offscreen rendering (MUJOCO_GL={gl!r}). "
    "On a headless machine set MUJOCO_GL=egl (GPU/EGL; apt-get install libegl1) or "
    "MUJOCO_GL=osmesa (software; apt-get install libosmesa6) in the environment before "
    "Python starts (it must be set before mujoco is imported). Original error: {err}"
)


def render_video(
    log: EpisodeLog,
    robot: Robot,
    path,
    fps: int = 30,
    *,
    width: int = 640,
    height: int = 480,
) -> Path:
    """Renders the logged positions offscreen with ``mujoco.Renderer`` to an mp4.

    Writes an mp4 with imageio (needs ``imageio`` and ``imageio-ffmpeg``). Without imageio
    it writes PNG frames into the folder ``<path without suffix>_frames/`` instead, warns,
    and returns that folder.

    Args:
      log: one episode.
      robot: the robot.
      path: output ``.mp4`` path (its folder is created).
      fps: target frames per second (a frame every ``round(1 / (fps dt))`` ticks; the video
        plays back in real time at the resulting rate).
      width: frame width in pixels (at most the model's offscreen buffer width).
      height: frame height in pixels (at most the model's offscreen buffer height).

    Returns:
      The mp4 path, or the frames folder.

    Raises:
      RuntimeError: when no OpenGL context is available (set MUJOCO_GL=egl or osmesa).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    m = robot.mj_model
    width = min(width, int(m.vis.global_.offwidth))
    height = min(height, int(m.vis.global_.offheight))
    try:
        renderer = mujoco.Renderer(m, height=height, width=width)
    except Exception as e:  # FatalError, AttributeError, ImportError, depending on MUJOCO_GL
        raise RuntimeError(_GL_HELP.format(gl=os.environ.get("MUJOCO_GL"), err=e)) from e
    t = np.asarray(log.t)
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0 / fps
    stride = max(1, int(round(1.0 / (fps * dt))))
    idx = np.arange(0, t.size, stride)
    d = mujoco.MjData(m)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.azimuth = 90.0
    cam.elevation = -8.0
    cam.distance = 1.8
    frames = []
    try:
        for i in idx:
            d.qpos[:] = log.q[i]
            mujoco.mj_forward(m, d)
            cam.lookat[:] = [d.subtree_com[0][0], 0.0, 0.35]
            renderer.update_scene(d, camera=cam)
            frames.append(renderer.render().copy())
    finally:
        renderer.close()
    try:
        import imageio.v2 as imageio
    except ImportError:
        folder = path.parent / f"{path.stem}_frames"
        folder.mkdir(parents=True, exist_ok=True)
        from matplotlib.image import imsave

        for j, img in enumerate(frames):
            imsave(folder / f"frame_{j:05d}.png", img)
        warnings.warn(
            f"imageio is not installed: wrote {len(frames)} PNG frames to {folder} instead of "
            f"{path} (pip install imageio imageio-ffmpeg for mp4).",
            stacklevel=2,
        )
        return folder
    # Frames are every ``stride`` ticks: play them back in real time.
    imageio.mimwrite(path, frames, fps=1.0 / (stride * dt))
    return path
