"""What an episode measured, once: the run's and the contact's metrics, and the task's.

:func:`summarize` is the one summary of an episode: :func:`run_metrics` (compute time,
torques, costs), :func:`contact_metrics` (contact kept, slip, lift, ZMP) and the task's own
``evaluate`` (its errors and its ``success``). The CLI prints it, the sweeps write it as a
row, the tests assert on it.
"""

from __future__ import annotations

import numpy as np

from mppi_jax.controller import ControllerParams
from mppi_jax.robot import Robot
from mppi_jax.sim.log import EpisodeLog

__all__ = [
    "ZMP_TOL",
    "SLIP_TICK",
    "LIFT_TICK",
    "time_to_within",
    "contact_metrics",
    "run_metrics",
    "summarize",
]

#: Tolerance [m] of the "CoP inside the support" test: the plant's CoP cannot leave its
#: contact points, which sit on the sole's edges; when the load is all on one edge it reads
#: a few micrometres outside the start's support band.
ZMP_TOL = 1e-4
#: A tick whose ``|foot_slip|`` is at least this [m] counts as slipping ...
SLIP_TICK = 1e-3
#: ... and one whose ``foot_lift`` is at least this [m] as lifting.
LIFT_TICK = 1e-3


def time_to_within(t: np.ndarray, err: np.ndarray, tol: float) -> float | None:
    """The first time after which ``err < tol`` to the end.

    ``t[0]`` if always; ``None`` if it does not end below ``tol`` (NaN counts as not below).
    """
    bad = np.flatnonzero(~(np.asarray(err) < tol))
    if bad.size == 0:
        return float(t[0])
    if bad[-1] == len(err) - 1:
        return None
    return float(t[bad[-1] + 1])


def _f(x) -> float | None:
    """A JSON-ready float (None for NaN or inf)."""
    x = float(x)
    return x if np.isfinite(x) else None


def contact_metrics(log: EpisodeLog) -> dict:
    """The contact's metrics of one episode (JSON-ready).

    Returns:
      ``contact_kept`` (every tick ``normal_force > 0`` with a contact point),
      ``ticks_no_contact``, ``ticks_slip`` (``|foot_slip| >= SLIP_TICK``), ``ticks_lift``,
      ``contact_violations`` (ticks with any of the three), ``total_slip`` [m] (max
      ``|foot_slip|``), ``max_lift`` [m], ``zmp_inside`` (every tick's plant CoP defined and
      inside the support to :data:`ZMP_TOL`), ``zmp_violations`` (ticks not so),
      ``zmp_margin`` [m] (least distance of the CoP to a support edge, negative outside;
      None without a defined CoP), ``any_nan`` (a non-finite q, qd, tau* or sent torque),
      ``all_ok`` (every tick's ``ok``).
    """
    fz, nc = np.asarray(log.normal_force), np.asarray(log.n_contacts)
    slip, lift = np.abs(np.asarray(log.foot_slip)), np.asarray(log.foot_lift)
    no_contact = ~(fz > 0) | (nc <= 0)
    slipping, lifting = ~(slip < SLIP_TICK), ~(lift < LIFT_TICK)
    zmp, sup = np.asarray(log.zmp, float), np.asarray(log.support)
    margin = np.minimum(zmp - sup[..., 0], sup[..., 1] - zmp)
    fin = np.isfinite(margin)
    zmp_bad = ~(margin >= -ZMP_TOL)  # NaN (no load) counts as outside
    finite = all(np.all(np.isfinite(x)) for x in (log.q, log.qd, log.tau_star, log.tau))
    return {
        "contact_kept": bool(not no_contact.any()),
        "ticks_no_contact": int(np.sum(no_contact)),
        "ticks_slip": int(np.sum(slipping)),
        "ticks_lift": int(np.sum(lifting)),
        "contact_violations": int(np.sum(no_contact | slipping | lifting)),
        "total_slip": float(np.nanmax(slip)) if np.any(np.isfinite(slip)) else float("nan"),
        "max_lift": float(np.nanmax(lift)) if np.any(np.isfinite(lift)) else float("nan"),
        "zmp_inside": bool(not zmp_bad.any()),
        "zmp_violations": int(np.sum(zmp_bad)),
        "zmp_margin": _f(np.min(margin[fin])) if fin.any() else None,
        "any_nan": not finite,
        "all_ok": bool(np.all(log.ok)),
    }


def run_metrics(log: EpisodeLog, robot: Robot) -> dict:
    """The run's metrics of one episode (JSON-ready).

    Returns:
      ``median_compute_ms``, ``p99_compute_ms``, ``max_compute_ms`` (the controller step;
      None if no time was finite), ``realtime_factor`` (simulated over wall time of the
      loop, > 1 is faster than real time), ``peak_torque`` [N m] and ``peak_torque_frac``
      (largest ``|tau|`` sent, as a fraction of its limit), ``cost_per_tick`` and
      ``mean_cost_per_tick`` (mean over ticks of the best and of the mean sample cost),
      ``duration`` [s] and ``ticks``.
    """
    t = np.asarray(log.t)
    if t.ndim != 1:
        raise ValueError(f"one episode at a time; got t of shape {t.shape}.")
    n = t.size
    dt = float(t[1] - t[0]) if n > 1 else float("nan")
    ct = np.asarray(log.compute_time, float)
    ct = ct[np.isfinite(ct)]
    wall = np.asarray(log.tick_time, float)
    wall_total = float(np.sum(wall)) if np.all(np.isfinite(wall)) else float("nan")
    sim_time = n * dt if n > 1 else float("nan")
    tau = np.abs(np.asarray(log.tau, float))
    lim = np.max(np.abs(robot.tau_limits), axis=1)
    best = np.asarray(log.best_cost, float)
    mean = np.asarray(log.mean_cost, float)

    def mean_finite(x):
        x = x[np.isfinite(x)]
        return float(np.mean(x)) if x.size else None

    return {
        "median_compute_ms": float(np.median(ct) * 1e3) if ct.size else None,
        "p99_compute_ms": float(np.percentile(ct, 99) * 1e3) if ct.size else None,
        "max_compute_ms": float(np.max(ct) * 1e3) if ct.size else None,
        "realtime_factor": (
            float(sim_time / wall_total)
            if np.isfinite(sim_time) and np.isfinite(wall_total) and wall_total > 0
            else None
        ),
        "peak_torque": _f(np.max(tau)) if tau.size else 0.0,
        "peak_torque_frac": _f(np.max(tau / lim)) if tau.size else 0.0,
        "cost_per_tick": mean_finite(best),
        "mean_cost_per_tick": mean_finite(mean),
        "duration": float(n * dt) if n > 1 else 0.0,
        "ticks": int(n),
    }


def summarize(log: EpisodeLog, robot: Robot, task, params) -> dict:
    """The one summary of an episode: run, contact and task metrics (JSON-ready).

    Args:
      log: one episode (no batch axis).
      robot: the robot.
      task: the controller's :class:`mppi_jax.types.Task`.
      params: the parameters the episode ran with: the controller's
        (:class:`mppi_jax.ControllerParams`) or their ``task`` part.

    Returns:
      The union of :func:`run_metrics`, :func:`contact_metrics` and ``task.evaluate``
      (which holds ``success``).
    """
    if isinstance(params, ControllerParams):
        params = params.task
    return {**run_metrics(log, robot), **contact_metrics(log), **task.evaluate(log, params)}
