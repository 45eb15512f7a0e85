"""The biped's closed loop on MuJoCo's C plant: phases, each on its own contact set.

An episode is a list of :class:`Phase`: which feet are down (the controller of that contact
set runs), the base goal, which foot is unloaded or where the lifted foot goes, and when the
phase ends (after its time, once the foot to lift carries almost nothing, or once the
lowered foot touches down). The controllers share one state layout, so the state goes on
from one to the next; at every phase change the MPPI mean (after a switch its corrections
were about the other contact set's holding torque) starts again from zero and the
disturbance observer skips
the tick whose prediction came from the other model.

What the plant measures per foot each tick (its contact forces with the floor, where its
contact site is, its sole's height) is logged, and :func:`biped_metrics` judges an episode:
the feet that should be down kept their contact and did not slip, the lifted foot was up,
the base did not fall, and where each phase's goal was reached.
"""

from __future__ import annotations

import functools
import math
import time
from typing import NamedTuple

import jax
import mujoco
import numpy as np

from mppi_jax.plant import eq4, make_plant_params, to_ctrl
from mppi_jax.robots.planar_biped.biped import BOTH, Biped
from mppi_jax.robots.planar_biped.defaults import make_controller
from mppi_jax.robots.planar_biped.tasks import biped_task
from mppi_jax.robots.planar_leg import defaults as leg_defaults
from mppi_jax.robots.planar_leg.base import base_xz, planar_base
from mppi_jax.sim import disturb
from mppi_jax.sim.log import num_substeps, num_ticks

__all__ = [
    "LIFT_HEIGHT",
    "UNLOADED",
    "TOUCHDOWN",
    "TOUCHDOWN_TIME",
    "TOUCHDOWN_DEPTH",
    "Phase",
    "BipedLog",
    "controllers",
    "lift_phases",
    "goal_phases",
    "run_biped",
    "biped_metrics",
]

#: How high a lifted foot's contact site goes above where it stood [m].
LIFT_HEIGHT = 0.03
#: A foot counts as unloaded, ready to lift, below this fraction of the robot's weight ...
UNLOADED = 0.05
#: ... held for this long [s].
UNLOADED_TIME = 0.0
#: A lowered foot has touched down above this fraction of the weight ...
TOUCHDOWN = 0.05
#: ... held for this long [s] (a first touch may bounce: the foot is then not yet down).
TOUCHDOWN_TIME = 0.02
#: A lowered foot is asked this far below where it stood [m], so that it meets the floor.
TOUCHDOWN_DEPTH = 0.005
#: A lifted foot is judged (off the floor, carrying nothing) from this long after it lifts [s].
LIFT_TIME = 0.5
#: A foot that should be down is slipping beyond this [m] (total, from where it was set down).
SLIP_TOL = 1e-3
#: A base goal is reached within this [m] ...
REACH_TOL = 5e-3
#: ... and, for a phase that waits for it, with the base slower than this [m/s].
SETTLED_SPEED = 0.01


#: The conditions that end a phase.
UNTIL = ("time", "reached", "unloaded", "touchdown")


class Phase(NamedTuple):
    """One phase of a biped episode.

    Attributes:
      support: the feet down: ``"both"`` or a foot's suffix (the other is lifted).
      goal: the base goal, world ``(x, z)`` [m].
      duration: how long the phase lasts [s]; for ``until`` other than ``"time"``, how long
        it may take before the episode fails.
      until: ``"time"``, ``"reached"`` (the base within :data:`REACH_TOL` of the goal and
        slower than :data:`SETTLED_SPEED`), ``"unloaded"`` (both feet down: the foot
        ``unload`` names carries less than :data:`UNLOADED` of the weight for
        :data:`UNLOADED_TIME`) or
        ``"touchdown"`` (one foot down: the lifted foot carries more than :data:`TOUCHDOWN`
        for :data:`TOUCHDOWN_TIME`).
      unload: both feet down, the foot whose load is asked off (or None).
      swing: one foot down, the lifted foot's target relative to where it left the floor,
        ``(dx, dz)`` [m].
      name: a label for logs.
    """

    support: str
    goal: tuple[float, float]
    duration: float
    until: str = "time"
    unload: str | None = None
    swing: tuple[float, float] = (0.0, LIFT_HEIGHT)
    name: str = ""


class BipedLog(NamedTuple):
    """One biped episode, per tick (host NumPy).

    Attributes:
      t: time [s]; phase: the phase's index; support: per phase its contact set.
      q, qd, tau: the measured state and the torque sent at the tick's first substep.
      position: the base's world ``(x, z)``.
      fz, fx: per foot (the biped's ``feet`` order) its floor contact's normal and
        tangential force on the robot [N] ``(n, 2)``; n_contacts: its contact points.
      site: per foot its contact site's world ``(x, z)`` ``(n, 2, 2)``.
      sole_height: per foot the height of its sole's lowest end above the floor [m].
      compute_time: the controller's tick [s]; ok: the tick's ``ok``.
      phase_end: per phase the tick it ended at (-1: not reached); failed: why the episode
        stopped early ('' if it did not).
    """

    t: np.ndarray
    phase: np.ndarray
    support: tuple[str, ...]
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    position: np.ndarray
    fz: np.ndarray
    fx: np.ndarray
    n_contacts: np.ndarray
    site: np.ndarray
    sole_height: np.ndarray
    compute_time: np.ndarray
    ok: np.ndarray
    phase_end: np.ndarray
    failed: str


@functools.lru_cache(maxsize=8)
def _controllers(biped: Biped, num_samples: int, horizon: int | None, share_load: bool = True):
    out = {}
    for support in (BOTH,) + biped.feet:
        task = biped_task(biped, support, share_load=share_load)
        out[support] = make_controller(
            biped, support, task, num_samples=num_samples, horizon=horizon
        )
    return out


def controllers(
    biped: Biped, *, num_samples: int = 100, horizon: int | None = None, share_load: bool = True
) -> dict:
    """One controller per contact set (``"both"`` and each foot), the family's defaults.

    ``share_load``: both feet down, the model sets how the feet share the load (see
    :func:`~mppi_jax.robots.planar_biped.tasks.biped_task`). Cached: building them again
    compiles nothing new.
    """
    return _controllers(biped, int(num_samples), horizon, bool(share_load))


def _stance_x(biped: Biped, foot: str) -> float:
    """The base x that puts the centre of mass over the middle of ``foot``'s sole.

    At the keyframe's pose: the base-to-CoM offset of the stance.
    """
    r = biped.on(foot)
    m = r.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = r.q0
    mujoco.mj_forward(m, d)
    com = leg_defaults.pendulum(r)[1]
    sid = r.contact_sites[0]
    R = d.site_xmat[sid].reshape(3, 3)
    mid = d.site_xpos[sid] + R[:, 0] * 0.5 * (r.sole[0] + r.sole[1])
    base = base_xz(planar_base(r), r.q0)
    return float(base[0] + mid[0] - com[0])


def goal_phases(biped: Biped, goal, duration: float = 10.0) -> list[Phase]:
    """Both feet down, one base goal: the stance held or a goal reached."""
    return [Phase(BOTH, tuple(float(v) for v in goal), duration, name="goal")]


def lift_phases(
    biped: Biped, foot: str | None = None, *, stand: float = 5.0, settle: float = 1.0
) -> list[Phase]:
    """Stand on ``foot`` (default the first) for ``stand`` seconds with the other lifted.

    The weight shifts onto ``foot``, the other foot is lifted, held up, set down, and the
    base comes back to the middle on both feet.

    The base first moves on both feet until the centre of mass is over ``foot``'s sole (its
    x at the keyframe's base-to-CoM offset from the sole's middle; its height the
    stance's), then the other foot's load is asked off, and only then is it lifted: asked
    off at once, the centre of pressure would go to the standing foot while the centre of
    mass is not yet over it, and push it the wrong way. Back on both feet the base returns
    to the stance's position and holds it for ``settle`` seconds.
    """
    foot = biped.feet[0] if foot is None else foot
    other = biped.other(foot)
    home = tuple(float(v) for v in base_xz(planar_base(biped.double), biped.double.q0))
    over = (_stance_x(biped, foot), home[1])
    return [
        Phase(BOTH, over, 8.0, until="reached", name="shift"),
        Phase(BOTH, over, 2.0, until="unloaded", unload=other, name="unload"),
        Phase(foot, over, stand, swing=(0.0, LIFT_HEIGHT), name="stand"),
        Phase(foot, over, 2.0, until="touchdown", swing=(0.0, -TOUCHDOWN_DEPTH), name="lower"),
        Phase(BOTH, home, 8.0, until="reached", name="back"),
        Phase(BOTH, home, settle, name="hold"),
    ]


def _foot_geoms(m: mujoco.MjModel, biped: Biped):
    out = []
    for s in biped.feet:
        body = int(m.site_bodyid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "foot_" + s)])
        out.append(set(np.flatnonzero(m.geom_bodyid == body).tolist()))
    return out, set(np.flatnonzero(m.geom_bodyid == 0).tolist())


def _measure(m, d, feet, ground, buf):
    fz, fx, n = np.zeros(2), np.zeros(2), np.zeros(2, np.int32)
    for i in range(d.ncon):
        c = d.contact[i]
        g1, g2 = int(c.geom[0]), int(c.geom[1])
        for k, foot in enumerate(feet):
            if g2 in foot and g1 in ground:
                sign = 1.0
            elif g1 in foot and g2 in ground:
                sign = -1.0
            else:
                continue
            mujoco.mj_contactForce(m, d, i, buf)
            f = sign * (c.frame.reshape(3, 3).T @ buf[:3])
            fz[k] += f[2]
            fx[k] += f[0]
            n[k] += 1
    return fz, fx, n


def run_biped(
    biped: Biped,
    phases: list[Phase],
    *,
    seed: int = 0,
    num_samples: int = 100,
    horizon: int | None = None,
    weights=None,
    settings=None,
    pushes=(),
    error=None,
    sensing=None,
    share_load: bool = True,
) -> BipedLog:
    """Runs the phases in closed loop on the MuJoCo C plant, from the stance keyframe.

    Each phase runs the controller of its contact set (:func:`controllers`, with
    ``share_load`` as given) with the
    biped task's parameters for it (``weights`` and ``settings`` override the defaults in
    every phase). The episode stops early, with ``failed`` saying why, where a phase waiting
    for its condition runs out of time or the base falls below half its height.

    What the controller's model does not know (:mod:`mppi_jax.sim.disturb`, as
    :func:`mppi_jax.sim.run_mujoco` takes it): ``pushes`` (:class:`~mppi_jax.sim.disturb.Push`
    es, times from the episode's start), ``error`` (a
    :class:`~mppi_jax.sim.disturb.ModelError` of the plant) and ``sensing`` (a
    :class:`~mppi_jax.sim.disturb.Sensing` of the measurement; its noise seeded by ``seed``).
    The log's ``q`` and ``qd`` are the plant's, not the measurement's.

    Raises:
      ValueError: on an empty list of phases or a phase that names an unknown contact set,
        condition or foot; on a bad push, model error or sensing (as ``disturb`` says).
    """
    if not phases:
        raise ValueError("phases is empty: give at least one Phase (see lift_phases).")
    for p in phases:
        biped.on(p.support)
        if p.until not in UNTIL:
            raise ValueError(f"phase {p.name!r}: until={p.until!r}: choose one of {UNTIL}.")
        if p.until == "unloaded" and (p.support != BOTH or p.unload not in biped.feet):
            raise ValueError(
                f"phase {p.name!r}: 'unloaded' needs both feet down and unload=a foot."
            )
        if p.until == "touchdown" and p.support == BOTH:
            raise ValueError(f"phase {p.name!r}: 'touchdown' needs one foot down.")
        if not (p.duration > 0 and math.isfinite(p.duration)):
            raise ValueError(f"phase {p.name!r}: duration={p.duration!r} must be > 0.")
    ctrls = controllers(biped, num_samples=num_samples, horizon=horizon, share_load=share_load)
    robot0 = biped.double
    dt = float(ctrls[BOTH].config.dt)
    sub = num_substeps(robot0, dt)
    plant = make_plant_params(robot0)
    m = robot0.mj_model
    weight = float(np.sum(m.body_mass) * np.linalg.norm(m.opt.gravity))  # as modelled
    plan = disturb.push_plan(robot0, pushes, dt)
    sense = None if sensing is None else disturb.sensor(robot0, sensing._replace(seed=seed))
    if error is not None:
        m = disturb.plant_model(robot0, error)
    feet_g, ground_g = _foot_geoms(m, biped)
    sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "foot_" + s) for s in biped.feet]
    ends = [
        [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, e + s) for e in ("heel_", "toe_")]
        for s in biped.feet
    ]
    base = planar_base(robot0)
    cdt = np.dtype(robot0.dtype)

    d = mujoco.MjData(m)
    d.qpos[:] = robot0.q0
    mujoco.mj_forward(m, d)
    floor_z = float(np.mean([d.site_xpos[s][2] for s in sites]))
    z0 = float(base_xz(base, robot0.q0)[1])

    n = sum(num_ticks(dt, p.duration) for p in phases)
    rows = {
        "q": np.zeros((n, m.nq)),
        "qd": np.zeros((n, m.nv)),
        "tau": np.zeros((n, m.nu)),
        "position": np.zeros((n, 2)),
        "fz": np.zeros((n, 2)),
        "fx": np.zeros((n, 2)),
        "n_contacts": np.zeros((n, 2), np.int32),
        "site": np.zeros((n, 2, 2)),
        "sole_height": np.zeros((n, 2)),
        "compute_time": np.zeros(n),
        "ok": np.zeros(n, bool),
        "phase": np.zeros(n, np.int32),
    }
    phase_end = np.full(len(phases), -1)
    key = jax.random.key(seed)
    buf = np.zeros(6)
    state, failed, k, lift_at = None, "", 0, (0.0, 0.0)
    for i, ph in enumerate(phases):
        ctrl = ctrls[ph.support]
        swing = None
        if ph.support != BOTH:
            if not (i > 0 and phases[i - 1].support == ph.support):
                # The foot leaves the floor now: its targets are relative to where it stood.
                here = d.site_xpos[sites[biped.feet.index(biped.other(ph.support))]]
                lift_at = (float(here[0]), float(here[2]))
            swing = (lift_at[0] + ph.swing[0], lift_at[1] + ph.swing[1])
        unload = np.zeros(2)
        if ph.unload is not None:
            unload[biped.feet.index(ph.unload)] = 1.0
        params = ctrl.make_params(
            goal=ph.goal, swing=swing, unload=unload, weights=weights, settings=settings
        )
        q = d.qpos.copy()
        if state is None:
            state = ctrl.init(params, q.astype(cdt), key)
            jax.block_until_ready(ctrl.step(params, state, q.astype(cdt), np.zeros(m.nv, cdt)))
        else:  # a new phase: the mean starts again, the (maybe stale) prediction is skipped
            state = state._replace(
                mppi=state.mppi._replace(mean=0.0 * state.mppi.mean),
                predicted=0.0 * state.predicted,
            )
            if ph.support != phases[i - 1].support:
                # Compile before the loop goes on (a first switch would stall a tick).
                jax.block_until_ready(ctrl.step(params, state, q.astype(cdt), d.qvel.astype(cdt)))
        held = 0
        for _ in range(num_ticks(dt, ph.duration)):
            t0 = time.perf_counter()
            q, qd = d.qpos.copy(), d.qvel.copy()
            qm, qdm = (q, qd) if sense is None else sense(k, q, qd)
            out, state = ctrl.step(params, state, qm.astype(cdt), qdm.astype(cdt))
            jax.block_until_ready((out, state))
            rows["compute_time"][k] = time.perf_counter() - t0
            out = jax.device_get(out)
            tau_star = np.asarray(out.tau_star, float)
            q_des = np.asarray(out.q_des, float)
            if plan:
                disturb.apply_pushes(d, plan, k)
            for s in range(sub):
                tau = eq4(robot0, tau_star, q_des, d.qpos, d.qvel, plant)
                d.ctrl[:] = to_ctrl(robot0, tau)
                mujoco.mj_step(m, d)
                if s == 0:
                    fz, fx, nc = _measure(m, d, feet_g, ground_g, buf)
                    rows["tau"][k] = tau
                    rows["fz"][k], rows["fx"][k], rows["n_contacts"][k] = fz, fx, nc
                    for j in range(2):
                        rows["site"][k, j] = d.site_xpos[sites[j]][[0, 2]]
                        rows["sole_height"][k, j] = (
                            min(d.site_xpos[e][2] for e in ends[j]) - floor_z
                        )
            rows["q"][k], rows["qd"][k] = q, qd
            rows["position"][k] = base_xz(base, q)
            rows["ok"][k] = bool(out.ok)
            rows["phase"][k] = i
            k += 1
            if not np.all(np.isfinite(d.qpos)) or d.qpos[base.z] + base.origin[1] < 0.5 * z0:
                failed = f"fell in phase {i} ({ph.name or ph.support})"
                break
            if ph.until == "reached":
                err = np.linalg.norm(rows["position"][k - 1] - np.asarray(ph.goal))
                speed = np.hypot(qd[base.x], qd[base.z])
                if err < REACH_TOL and speed < SETTLED_SPEED:
                    break
            elif ph.until == "unloaded":
                j = biped.feet.index(ph.unload)
                held = held + 1 if rows["fz"][k - 1, j] < UNLOADED * weight else 0
                if held * dt >= UNLOADED_TIME - 1e-9:
                    break
            elif ph.until == "touchdown":
                j = biped.feet.index(biped.other(ph.support))
                held = held + 1 if rows["fz"][k - 1, j] > TOUCHDOWN * weight else 0
                if held * dt >= TOUCHDOWN_TIME - 1e-9:
                    break
        else:
            if ph.until != "time":
                failed = f"phase {i} ({ph.name or ph.until}) timed out after {ph.duration:g} s"
        if failed:
            break
        phase_end[i] = k
    head = {name: v[:k] for name, v in rows.items()}
    return BipedLog(
        t=np.arange(k) * dt,
        support=tuple(p.support for p in phases),
        phase_end=phase_end,
        failed=failed,
        **head,
    )


def biped_metrics(log: BipedLog, biped: Biped, phases: list[Phase]) -> dict:
    """One episode's metrics (JSON-ready) and its ``success``.

    Per tick the feet that the phase has down must carry load with a contact point
    (``contact_kept``) and, from where each was last set down, not move more than
    :data:`SLIP_TOL` (``max_slip``); in a phase with a foot lifted for its whole time (its
    ``until`` is ``"time"``), that foot's sole must be off the floor from :data:`LIFT_TIME`
    after the phase starts (``lift_min``, its least height) and carry nothing. Each timed
    phase on both feet is judged on reaching it within :data:`REACH_TOL` (``reach``: its final
    error and the time to within it). ``success``: every phase done, nothing non-finite,
    every tick ``ok``, contact kept, slip under the tolerance, lifted feet up, goals reached.
    """
    feet = biped.feet
    n = len(log.t)
    down = np.zeros((n, 2), bool)
    for i, p in enumerate(phases):
        sel = log.phase == i
        for j, s in enumerate(feet):
            down[sel, j] = p.support in (BOTH, s)
    # A foot's slip counts from where it was last set down (its first tick down in a run).
    slip = np.zeros((n, 2))
    for j in range(2):
        anchor = None
        for k in range(n):
            if not down[k, j]:
                anchor = None
                continue
            if anchor is None:
                anchor = log.site[k, j, 0]
            slip[k, j] = abs(log.site[k, j, 0] - anchor)
    kept = (log.fz > 0) & (log.n_contacts > 0)
    contact_bad = int(np.sum(down & ~kept))
    lift_min, lifted_load = None, 0.0
    for i, p in enumerate(phases):
        if p.support != BOTH and p.until == "time":
            start = log.t[log.phase == i][0] if np.any(log.phase == i) else 0.0
            sel = (log.phase == i) & (log.t >= start + LIFT_TIME)
            j = feet.index(biped.other(p.support))
            if sel.any():
                h = float(np.min(log.sole_height[sel, j]))
                lift_min = h if lift_min is None else min(lift_min, h)
                lifted_load = max(lifted_load, float(np.max(log.fz[sel, j])))
    reach = []
    prev_goal = tuple(float(v) for v in base_xz(planar_base(biped.double), biped.double.q0))
    for i, p in enumerate(phases):
        sel = log.phase == i
        if p.support == BOTH and p.until == "time" and sel.any():
            err = np.linalg.norm(log.position[sel] - np.asarray(p.goal), axis=-1)
            t = log.t[sel]
            inside = err < REACH_TOL
            t_in = None
            if inside[-1]:
                last_out = np.flatnonzero(~inside)
                t_in = float(t[last_out[-1] + 1] - t[0]) if last_out.size else 0.0
            reach.append(
                {
                    "phase": i,
                    "goal_moved": bool(np.linalg.norm(np.subtract(p.goal, prev_goal)) > 1e-9),
                    "final_error": float(err[-1]),
                    "time_to_5mm": t_in,
                }
            )
        prev_goal = p.goal
    finite = bool(np.all(np.isfinite(log.q)) and np.all(np.isfinite(log.tau)))
    done = bool(not log.failed and np.all(log.phase_end >= 0))
    max_slip = float(np.max(slip)) if n else float("nan")
    lifted_ok = lift_min is None or (lift_min > 0.0 and lifted_load <= 0.0)
    reached = all(r["time_to_5mm"] is not None for r in reach)
    return {
        "phases_done": int(np.sum(log.phase_end >= 0)),
        "failed": log.failed,
        "contact_kept": contact_bad == 0,
        "ticks_contact_lost": contact_bad,
        "contact_lost_in_phases": sorted({int(x) for x in log.phase[np.any(down & ~kept, axis=1)]}),
        "max_slip": max_slip,
        "max_slip_per_foot": [float(np.max(slip[:, j])) if n else None for j in range(2)],
        "lift_min": lift_min,
        "lifted_load": lifted_load,
        "reach": reach,
        "all_ok": bool(np.all(log.ok)),
        "any_nan": not finite,
        "tick_median_ms": float(np.median(log.compute_time) * 1e3) if n else None,
        "success": bool(
            done
            and finite
            and bool(np.all(log.ok))
            and contact_bad == 0
            and max_slip < SLIP_TOL
            and lifted_ok
            and reached
        ),
    }
