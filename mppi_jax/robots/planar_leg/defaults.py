"""The defaults of the planar-leg family, per model, in one place.

Where the base pitch is held (the rail leg, the poster's system) they are the seed's:
N = 100, T = 5, sigma = 0.05 of each torque limit, one model step per tick. On a free-pitch
base the leg balances on its foot:

- **the lookahead is derived from the model**: the rollouts step :func:`default_rollout_dt`
  so that the horizon covers half the time constant ``1 / omega = sqrt(z_com / g)`` of the
  linear inverted pendulum at the stance (a fall develops on that scale; 6 steps of 5 ms
  did not see it): 6 steps of 20 ms on the shipped leg, at the cost of 6 steps per tick as
  before; the controller scales the noise of a longer step by ``sqrt(dt / rollout_dt)``;
- the reference governor is on (the target is a holdable point);
- **a disturbance observer** (``ControllerConfig.observer_time``) on both legs, with the
  time constant ``sqrt(z_com / g)`` of the same pendulum (:func:`default_observer_time`):
  it takes out a plant that differs from the model (masses, payload, friction, weak
  motors) as integral action would, and its time constant is the balance's own: longer
  than the horizon, short enough to settle within a second;
- **the goal task's noise shrinks with what is left to do** (both legs): scaled by the
  base's capture point's distance from the target over :func:`noise_length` (the CoP shift
  the ankle's noise spans), down to ``noise_floor`` = 0.1 at rest (measured: the held base's
  wander scales with it, 0.5 mm over 60 s at 0.1);
- MPPI's relative temperature is 0.1 (:data:`TEMPERATURE_FREE_BASE`), measured, not derived;
- the balance terms are bounded by what the physics allows: the ZMP beyond the sole
  itself is a constraint (``zmp_edge``), the capture point is the stance pendulum's, the
  goal-seeking speed is bounded by the capture point (no speed cap), the noise by the
  room the CoP has, and the torso's rate is weighed as its angle (so the hip strategy is
  open to it);
- the hip's noise and the capture-point weight are the earlier search's
  (``docs/tuning.md``), kept.

``docs/robustness.md`` has what the stress catalogue measured before and after.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from mppi_jax.controller import SIGMA, TEMPERATURE, ControllerConfig
from mppi_jax.robot import Robot
from mppi_jax.robots.planar_leg.base import planar_base

__all__ = [
    "HORIZON",
    "HORIZON_FREE_BASE",
    "LOOKAHEAD",
    "SIGMA_FREE_BASE_JOINT",
    "TEMPERATURE_FREE_BASE",
    "WEIGHTS",
    "WEIGHT_DOCS",
    "SETTINGS",
    "SETTING_DOCS",
    "FREE_PITCH_ONLY",
    "default_horizon",
    "default_sigma",
    "default_weights",
    "default_settings",
    "default_governor",
    "default_rollout_dt",
    "default_observer_time",
    "default_temperature",
    "default_config",
    "noise_length",
]

#: The horizon [steps] where the base pitch is held (the seed's).
HORIZON = 5
#: The horizon [steps] on a free-pitch base (30 ms): braking the centre of mass before the
#: sole's edge takes longer than 25 ms to pay off in the cost (``docs/tuning.md``).
HORIZON_FREE_BASE = 6
#: On a free-pitch base, the horizon covers this fraction of the time constant
#: ``sqrt(z_com / g)`` of the linear inverted pendulum at the stance (``docs/robustness.md``:
#: a whole one, 40 ms steps on the shipped leg, also kept every run on its feet but came
#: to the goals more slowly).
LOOKAHEAD = 0.5
#: MPPI's relative temperature on a free-pitch base (``docs/robustness.md``: at the
#: default 0.5 the goal above settled 9 to 12 mm from its point, at 0.1 6 to 9 mm; the
#: effective sample size is about 10 % of N instead of 45 %). The rail leg keeps
#: :data:`mppi_jax.controller.TEMPERATURE`: at 0.1 its foot slipped 4.6 mm on the goal far
#: ahead in one of three seeds.
TEMPERATURE_FREE_BASE = 0.1
#: On a free-pitch base, the noise of the joint that carries the base (the hip), as a
#: fraction of its torque limit: its torque swings the light torso, hinged at its centre of
#: mass, directly, and at 0.05 its noise would rank the samples instead of what the knee and
#: ankle do for the base and its balance.
SIGMA_FREE_BASE_JOINT = 0.015

#: The weight of each cost term of the family's tasks (names as their ``stage_cost`` returns
#: them; the units make each weighted term dimensionless). One line on each:
#: :data:`WEIGHT_DOCS`.
WEIGHTS = {
    "goal": 1.0e4,
    "velocity": 2.0e3,
    "accel": 500.0,
    "pitch": 1.0e3,
    "pitch_rate": 62.5,  # pitch / pitch_gain**2 (default_weights)
    "zmp": 1000.0,
    "zmp_edge": 1.0e4,
    "capture": 1000.0,
    "unilateral": 1.0,
    "friction": 1.0e4,
    "limits": 1.0e5,
    "effort": 0.0,
    "stop_press": 10.0,
    "terminal": 4.0,
}

#: What each of :data:`WEIGHTS` weighs, with its unit (``mppi-leg weights`` prints them).
WEIGHT_DOCS = {
    "goal": "squared base position error [1/m^2] (pseudo-Huber beyond goal_delta)",
    "velocity": "squared error from the goal-seeking base velocity [s^2/m^2]",
    "accel": "horizontal CoM acceleration from -accel_gain (v_com - v*) [s^4/m^2]",
    "pitch": "squared base pitch [1/rad^2]",
    "pitch_rate": "pitch rate from -pitch_gain * pitch [s^2/rad^2]",
    "zmp": "ZMP outside the sole shrunk by zmp_margin (the seed: 1000)",
    "zmp_edge": "ZMP outside the sole itself, per cm: a contact force the ground cannot give "
    "(10 x the capture term's weight; the smooth ZMP only)",
    "capture": "capture point outside the sole shrunk by capture_margin",
    "unilateral": "squared normal-force shortfall below fz_min [1/N^2]",
    "friction": "squared excess of |ft|/fz over mu",
    "limits": "squared joint-limit violation inside limit_margin [1/rad^2]",
    "effort": "squared torque correction [1/(N m)^2]",
    "stop_press": "shortfall of a stopped joint's press into its stop [1/(N m)^2]",
    "terminal": "the tracking terms count (1 + this) times at the horizon's end",
}

#: The shapes of the cost terms (traced, like the weights; see ``costs``). One line on each:
#: :data:`SETTING_DOCS`.
SETTINGS = {
    "goal_delta": 0.02,
    "approach_gain": 4.0,
    "max_speed": 0.15,
    "max_speed_x": float("inf"),
    "pitch_gain": 4.0,
    "accel_gain": 10.0,
    "accel_deadband": 0.3,
    "fz_min": 15.0,
    "mu": 0.6,
    "zmp_margin": 0.01,
    "capture_margin": 0.02,
    "limit_margin": 0.05,
    "stop_margin": 3.0,
    "noise_floor": 0.1,
    "noise_length": 0.02,
}

#: What each of :data:`SETTINGS` sets, with its unit (``mppi-leg weights`` prints them).
SETTING_DOCS = {
    "goal_delta": "beyond this the goal term grows linearly [m] (inf: quadratic)",
    "approach_gain": "gain of the goal-seeking velocity -k (p - goal) [1/s]",
    "max_speed": "cap of its norm [m/s]",
    "max_speed_x": "cap of its horizontal part [m/s]",
    "pitch_gain": "gain of the pitch-seeking rate [1/s]",
    "accel_gain": "rate at which the CoM velocity is asked to follow v* [1/s]",
    "accel_deadband": "CoM acceleration errors below this cost nothing [m/s^2]",
    "fz_min": "normal force the foot must keep [N]",
    "mu": "friction the foot may use (below the plant's, for margin)",
    "zmp_margin": "distance the ZMP keeps from the sole's edges [m]",
    "capture_margin": "distance the capture point keeps from them [m]",
    "limit_margin": "distance the joints keep from their limits [rad]",
    "stop_margin": "torque a stopped joint presses into its stop beyond holding [N m]",
    "noise_floor": "the least factor on the sampling noise, near the goal at rest (1: off)",
    "noise_length": "the distance of the base's capture point from the goal at which the "
    "noise is whole [m] (the model's: the ZMP shift the ankle's noise spans)",
}

#: The weights, settings and governor parameters only a free-pitch base uses (the rail leg's
#: cost has no such term, and its governor no balance constraint: they are ignored there).
FREE_PITCH_ONLY = frozenset(
    {
        "com_margin",
        "accel",
        "pitch",
        "pitch_rate",
        "capture",
        "max_speed_x",
        "pitch_gain",
        "accel_gain",
        "accel_deadband",
        "capture_margin",
    }
)

assert WEIGHT_DOCS.keys() == WEIGHTS.keys() and SETTING_DOCS.keys() == SETTINGS.keys()


def default_horizon(robot: Robot) -> int:
    """:data:`HORIZON`, or :data:`HORIZON_FREE_BASE` on a free-pitch base."""
    return HORIZON_FREE_BASE if planar_base(robot).free_pitch else HORIZON


def default_sigma(robot: Robot) -> np.ndarray:
    """The default noise ``(nu,)``.

    ``SIGMA``, and :data:`SIGMA_FREE_BASE_JOINT` for the actuated joints attached to the
    base body when its pitch is free.
    """
    sigma = np.full(robot.nu, SIGMA)
    base = planar_base(robot)
    if base.free_pitch:
        m = robot.mj_model
        base_body = int(m.jnt_bodyid[m.dof_jntid[base.pitch]])
        for i, dof in enumerate(robot.actuated_dofs):
            if int(m.body_parentid[m.jnt_bodyid[m.dof_jntid[dof]]]) == base_body:
                sigma[i] = SIGMA_FREE_BASE_JOINT
    return sigma


def default_weights(robot: Robot) -> dict:
    """The default cost weights: :data:`WEIGHTS`, changed on a free-pitch base.

    There the capture-point weight is 5000: near the sole's edge braking needs the CoP
    within the ZMP term's margin of the toe; and the pitch-rate term weighs its error, the
    rate ``pitch_gain`` asks for, as the pitch term weighs the angle that rate corrects in
    ``1 / pitch_gain``: ``pitch / pitch_gain**2`` (62.5 1/rad^2 s^2 with the defaults).
    Heavier, it kept the torso from the hip strategy (its angular momentum, which brakes
    the CoM beyond what the CoP can; ``docs/robustness.md``). The ZMP's edge term is 10
    times the capture term's weight: a sample whose contact force the ground cannot give
    ranks below one that only lets the capture point out.
    """
    w = dict(WEIGHTS)
    if planar_base(robot).free_pitch:
        w["capture"] = 5000.0
        w["pitch_rate"] = w["pitch"] / SETTINGS["pitch_gain"] ** 2
    w["zmp_edge"] = 10.0 * w["capture"]
    return w


def default_settings(robot: Robot) -> dict:
    """The default cost settings: :data:`SETTINGS`, with the model's ``noise_length``.

    (A free-pitch base's horizontal goal-seeking speed is bounded by the capture point, kept
    ``capture_margin`` inside the sole, not by ``max_speed_x``: the cap of 0.025 m/s that an
    earlier search had found made the return from a push take longer than 3 s,
    ``docs/robustness.md``.)
    """
    s = dict(SETTINGS)
    s["noise_length"] = noise_length(robot)
    return s


def noise_length(robot: Robot) -> float:
    """The distance [m] at which the goal task's sampling noise is whole.

    The centre-of-pressure shift that the ankle's default noise spans, ``sigma_ankle x
    tau_max_ankle / (m g)`` (2.3 cm on the shipped legs): with the base's capture point that
    far from the goal, the noise is about what it takes to bring it back; nearer, the task
    scales the noise down in proportion, to :data:`SETTINGS`'s ``noise_floor`` at rest
    (the noise of the mean is what makes a held base wander: 4 to 6 mm at the whole noise,
    1 mm at a quarter, on the free-pitch leg; ``docs/robustness.md``).
    """
    from mppi_jax.robots.planar_leg.base import leg_joints

    ankle = robot.actuated_dofs.index(leg_joints(robot)[2])
    tau = float(np.min(np.abs(robot.tau_limits[ankle])))
    mass = float(np.sum(robot.mj_model.body_mass))
    g = float(np.linalg.norm(robot.mj_model.opt.gravity))
    return float(default_sigma(robot)[ankle]) * tau / (mass * g)


def default_governor(robot: Robot) -> bool:
    """Whether the reference governor is on by default: on every planar leg.

    (With the free-pitch leg's earlier 30 ms lookahead it broke the goal above there:
    ``docs/tuning.md``; with the derived lookahead it holds, ``docs/robustness.md``.)
    """
    return True


def default_temperature(robot: Robot) -> float:
    """MPPI's default relative temperature for ``robot``.

    :data:`TEMPERATURE_FREE_BASE` on a free-pitch base, else
    :data:`mppi_jax.controller.TEMPERATURE`.
    """
    return TEMPERATURE_FREE_BASE if planar_base(robot).free_pitch else TEMPERATURE


def pendulum(robot: Robot, q=None) -> tuple[float, np.ndarray, float]:
    """The linear inverted pendulum of ``robot`` at ``q`` (default its stance keyframe).

    Returns ``(mass [kg], com (3,) world [m], omega [1/s])``, ``omega = sqrt(g / h)`` with
    ``h`` the height of the whole robot's centre of mass above its contact site and ``g``
    the model's gravity; from MuJoCo C.
    """
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = robot.q0 if q is None else np.asarray(q, float)
    mujoco.mj_forward(m, d)
    mass = float(np.sum(m.body_mass))
    com = np.sum(m.body_mass[:, None] * d.xipos, axis=0) / mass
    h = float(com[2] - d.site_xpos[robot.contact_sites[0]][2])
    return mass, com, math.sqrt(float(np.linalg.norm(m.opt.gravity)) / max(h, 1e-6))


def pendulum_time(robot: Robot) -> float:
    """The time constant ``1 / omega = sqrt(h / g)`` [s] of :func:`pendulum` at the stance."""
    return 1.0 / pendulum(robot)[2]


def default_rollout_dt(robot: Robot, horizon: int | None = None, dt: float = 0.005):
    """The rollouts' model step [s]: ``None`` (the tick, ``dt``) where the base pitch is held.

    On a free-pitch base the smallest whole number of ticks per step for which ``horizon``
    steps cover :data:`LOOKAHEAD` of :func:`pendulum_time` (20 ms for 6 steps on the shipped
    leg: 0.5 x 0.237 s / 6 = 19.8 ms).
    """
    if not planar_base(robot).free_pitch:
        return None
    T = default_horizon(robot) if horizon is None else int(horizon)
    ticks = max(1, math.ceil(LOOKAHEAD * pendulum_time(robot) / (T * dt) - 1e-9))
    return ticks * dt if ticks > 1 else None


def default_observer_time(robot: Robot) -> float:
    """The disturbance observer's time constant [s]: :func:`pendulum_time` at the stance.

    The observer's estimate is held constant over a rollout, so it should change more slowly
    than the horizon spans (30 to 120 ms here); a fall, and the balance that stops it,
    develop over the pendulum's time constant (0.24 s on the shipped legs), which also lets
    a steady model error be taken out within about a second (four time constants). On the
    stress catalogue, 0.1 to 1 s gave the same results within 0.5 mm
    (``docs/robustness.md``).
    """
    return pendulum_time(robot)


def default_config(robot: Robot, **overrides) -> ControllerConfig:
    """The family's :class:`mppi_jax.ControllerConfig` for ``robot``.

    Its horizon (:func:`default_horizon`), rollout step (:func:`default_rollout_dt`, for
    that horizon and ``dt``) and disturbance observer (:func:`default_observer_time`);
    ``overrides`` set any field (``horizon=None`` and ``rollout_dt=None`` keep the defaults;
    pass ``rollout_dt=dt`` for one model step a tick, ``observer_time=None`` for no
    observer).
    """
    if "observer_time" not in overrides:
        overrides["observer_time"] = default_observer_time(robot)
    if overrides.get("horizon") is None:
        overrides["horizon"] = default_horizon(robot)
    if overrides.get("rollout_dt") is None:
        dt = overrides.get("dt", ControllerConfig.dt)
        overrides["rollout_dt"] = default_rollout_dt(robot, overrides["horizon"], dt)
    return ControllerConfig(**overrides)
