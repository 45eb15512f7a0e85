"""Whole-body MPPI controller of a planar legged robot: the seed's framework, end to end.

One control tick (200 Hz by default)::

    (q, qd) --> tau_ff = static holding torque at q              (one solve, Eq 3 statics)
             --> MPPI over torque corrections u (T, nu):
                   samples u + eps, eps ~ N(0, (sigma * tau_max)^2)
                   rollout: T steps of the contact-consistent dynamics (Eq 3) with
                            tau_k = tau_ff + u_k, one lax.scan per sample, vmapped over N
                   cost: goal + goal-seeking velocity + pitch + ZMP (Eq 2) + contact validity
                 --> tau* = tau_ff + u_0,   (q_des, qd_des) = Eq 3 step of (q, qd) under tau*
    plant: tau = tau* + Kp (q_des - q) - Kd qd                     (Eq 4, control.py)

Choices the poster leaves open, and why (see README):
  - A reference governor (``governor``; :mod:`mppi_jax.governor`; by default on where the
    base pitch is held, the rail): the cost tracks the goal projected, every tick, onto the
    base positions the leg can hold with its foot where it stands, so an unreachable goal is
    not chased onto the edge of the workspace (which a 25 ms horizon cannot see coming).
  - ``sigma`` is a fraction of each actuator's torque limit (0.05 -> 4 N m at an 80 N m
    joint), so one value fits joints of different strength.
  - MPPI samples a correction about the static holding torque at the measured state, so the
    mean does not have to re-learn gravity compensation every time the pose changes.
  - The cost has a goal-seeking velocity term and a heavier terminal step: with T = 5 steps
    (25 ms) a torque changes the base velocity far more than its position, so without it
    the samples are barely ranked and the closed loop drifts (the issue's warning).
  - ``q_des`` is the model's predicted state one control step ahead.
  - Joints resting on a stop are held still in the rollouts (``joint_stops``): the rigid
    model has no joint limits, and at the edge of the workspace (an unreachable goal) the
    knee sits on its stop. Their torque must press into the stop (``stop_press``): the plant's
    stop is one-sided.
  - On a free-pitch base, balance terms: the capture point kept inside the sole shrunk by
    ``contact.SUPPORT_MARGIN``, the goal-seeking velocity bounded so as not to carry it out,
    the CoM acceleration asked to follow that velocity, a pitch-seeking rate for the torso;
    and a smaller default noise on the hip (``default_sigma``).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mppi_jax import cost as C
from mppi_jax import linalg as la
from mppi_jax import mppi
from mppi_jax.contact import contact_quantities, support_distance
from mppi_jax.dynamics import State, _contact_frame, _static_torques, step
from mppi_jax.governor import make_projector
from mppi_jax.robot import Robot

#: A joint within this distance of a limit at the start of a tick counts as resting on its
#: stop [rad or m] (MuJoCo's soft limit lets it sit a few mrad past the limit).
STOP_BAND = 0.01

__all__ = [
    "PlanarBase",
    "ControllerConfig",
    "ControllerParams",
    "ControllerState",
    "ControlOutput",
    "Controller",
    "make_controller",
    "planar_base",
    "default_sigma",
    "default_horizon",
    "default_weights",
]


class PlanarBase(NamedTuple):
    """Where the floating base of a planar robot sits in its coordinates (static).

    Attributes:
      x, z: dof indices of the base slide joints along world x and z.
      pitch: dof index of the base pitch hinge, or -1 if the pitch is held.
      origin: world (x, z) of the base body when its slides are at zero.
    """

    x: int
    z: int
    pitch: int
    origin: tuple[float, float]


def planar_base(robot: Robot) -> PlanarBase:
    """Finds the base slide (x, z) and optional pitch hinge among the unactuated dofs.

    Raises:
      ValueError: if the model's base is not a planar x-z slide pair (with optional pitch).
    """
    m = robot.mj_model
    found = {}
    for dof in robot.base_dofs:
        j = int(m.dof_jntid[dof])
        axis = np.round(m.jnt_axis[j], 9)
        kind = int(m.jnt_type[j])
        if kind == int(mujoco.mjtJoint.mjJNT_SLIDE) and np.allclose(axis, [1, 0, 0]):
            found["x"] = dof
        elif kind == int(mujoco.mjtJoint.mjJNT_SLIDE) and np.allclose(axis, [0, 0, 1]):
            found["z"] = dof
        elif kind == int(mujoco.mjtJoint.mjJNT_HINGE) and np.allclose(axis, [0, 1, 0]):
            found["pitch"] = dof
    if "x" not in found or "z" not in found:
        raise ValueError(
            f"{robot.name}: the planar tasks need base slide joints along world x and z "
            f"among the unactuated dofs {robot.base_dofs}; found {sorted(found)}."
        )
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)  # qpos0: slides at zero
    body = int(m.jnt_bodyid[m.dof_jntid[found["x"]]])
    return PlanarBase(
        x=found["x"],
        z=found["z"],
        pitch=found.get("pitch", -1),
        origin=(float(d.xpos[body][0]), float(d.xpos[body][2])),
    )


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    """Static configuration (each distinct value compiles once).

    Attributes:
      num_samples: MPPI samples ``N`` (seed: 100).
      horizon: MPPI horizon ``T`` in control steps (``None``, the default:
        :func:`default_horizon`, the seed's 5 where the base pitch is held, 6 on a free-pitch
        base).
      dt: control period and model step [s] (seed: 0.005).
      weighting: ``"trajectory"`` (default: one weight per sample from its whole cost, which
        ranks samples by where they end up; the terminal term needs it) or ``"per_step"``
        (the poster's Eq 1 literally).
      zmp_penalty: ``"smooth"`` (default) or ``"indicator"`` (the poster's Eq 2 literally).
      joint_stops: hold the joints that rest on a stop at the start of a tick (within
        ``STOP_BAND`` of a limit) still in the rollouts, as extra rows of the contact
        constraint (active set frozen over the horizon). Without it the rigid model lets a
        joint pass its stop, predicts motion the plant's stop prevents, and the base wanders
        along the edge of the workspace.
      scan_unroll: how many rollout steps one iteration of the horizon's ``lax.scan`` does
        (1: a loop of ``T`` iterations; ``T``: no loop). On a GPU each loop iteration costs
        launches and a synchronisation, so unrolling cuts latency at the price of compile
        time; on a CPU it matters little (see ``benchmarks/RESULTS.md``).
      stop_path: how the rollouts choose between the plain Eq 3 and the held-joint model:
        ``"branch"`` (default) takes the held-joint path through a ``lax.cond`` only while a
        joint rests on a stop; ``"always"`` takes it every tick (with no joint on a stop the
        mask is all zeros and the result is the same). Use ``"always"`` when the controller
        is vmapped over episodes (the sweeps): there a ``cond`` on a batched state becomes a
        ``select`` that runs both paths, and compiles both.
      sample_devices: split the ``N`` rollouts over the first ``k`` of ``jax.devices()``
        (``None``: all of them; 1: no split). ``N`` must be a multiple of ``k``. The
        result is the same to rounding; see :attr:`mppi_jax.mppi.MPPIConfig.sample_mesh`.
      governor: the reference governor (:mod:`mppi_jax.governor`): at every tick
        the goal is projected onto the base positions the leg can hold still with its foot
        where it stands (joints ``CostWeights.limit_margin`` inside their ranges; on a
        free-pitch base the CoM ``CostWeights.governor_margin`` inside the sole), and the
        cost tracks that point. A reachable goal is its own projection; an unreachable one
        is no longer chased onto the edge of the workspace or of balance, which a 25 ms
        horizon cannot see coming. ``None`` (default): on where the base pitch is held (the
        rail leg), off on a free-pitch base. There its target keeps the knee
        ``limit_margin`` off its stop, where the free-pitch leg standing straight under a
        goal above it lost its balance (seeds 1 and 2 fell; without the governor its
        capture-point terms hold it, pressing the knee on its stop). Even with its target on
        the stop (``limit_margin`` 0) the goal above sagged off the stop and fell in some
        seeds (nothing presses the knee into it once the target is reached); the free leg's
        defaults (:func:`default_horizon`, :func:`default_weights`) reach the goal far ahead
        without it.
      governor_iters: Gauss-Newton iterations of the projection per tick (warm-started from
        the last tick's, so a few suffice; a new goal is followed within a few ticks).
    """

    num_samples: int = 100
    horizon: int | None = None
    dt: float = 0.005
    weighting: str = "trajectory"
    zmp_penalty: str = "smooth"
    joint_stops: bool = True
    scan_unroll: int = 1
    sample_devices: int | None = 1
    stop_path: str = "branch"
    governor: bool | None = None
    governor_iters: int = 2

    def __post_init__(self):
        if self.governor not in (None, True, False):
            raise ValueError(f"governor={self.governor!r}: pass True, False or None (auto).")
        gi = self.governor_iters
        if isinstance(gi, bool) or not isinstance(gi, (int, np.integer)) or gi < 1:
            raise ValueError(f"governor_iters={gi!r} must be an int >= 1.")
        if self.stop_path not in ("branch", "always"):
            raise ValueError(f"stop_path={self.stop_path!r}: choose 'branch' or 'always'.")
        k = self.sample_devices
        if k is not None and (isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1):
            raise ValueError(f"sample_devices={k!r} must be an int >= 1, or None for all devices.")
        u = self.scan_unroll
        if isinstance(u, bool) or not isinstance(u, (int, np.integer)) or u < 1:
            raise ValueError(
                f"scan_unroll={u!r} must be an int >= 1 (1: no unrolling; horizon: a full unroll)."
            )
        if not (isinstance(self.dt, (int, float)) and np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt={self.dt!r} must be a finite number > 0 [s], e.g. 0.005.")
        if self.zmp_penalty not in C.ZMP_PENALTIES:
            raise ValueError(
                f"zmp_penalty={self.zmp_penalty!r}: choose one of {list(C.ZMP_PENALTIES)}."
            )
        self.mppi(3)  # validates N, T and weighting

    def mppi(self, nu: int) -> mppi.MPPIConfig:
        """The MPPI configuration for ``nu`` controls (an unset horizon as :data:`HORIZON`)."""
        return mppi.MPPIConfig(
            num_samples=self.num_samples,
            horizon=self.horizon if self.horizon is not None else HORIZON,
            nu=nu,
            weighting=self.weighting,
            temperature_scale="relative",
            sample_mesh=self.sample_mesh(),
        )

    def sample_mesh(self) -> jax.sharding.Mesh | None:
        """The mesh the rollouts are split over, or ``None`` for one device."""
        k = self.sample_devices
        devices = jax.devices()
        if k == 1 or (k is None and len(devices) == 1):
            return None
        if k is not None and k > len(devices):
            raise ValueError(
                f"sample_devices={k}, but jax.devices() has {len(devices)}: pass at most "
                f"{len(devices)}, or None for all."
            )
        return _mesh(tuple(devices[: k or len(devices)]))


@functools.cache
def _mesh(devices: tuple) -> jax.sharding.Mesh:
    return jax.sharding.Mesh(np.asarray(devices), ("samples",))


class ControllerParams(NamedTuple):
    """Traced parameters: new values do not recompile.

    Attributes:
      goal: base goal, world ``(x, z)`` [m].
      sigma: noise std as a fraction of each actuator's torque limit, ``(nu,)``.
      temperature: MPPI ``lambda``, relative to the spread of the sample costs (the
        effective temperature is ``lambda * (median S - min S)``).
      kp: Eq 4 proportional gains ``(nu,)`` [N m/rad].
      kd: Eq 4 damping gains ``(nu,)`` [N m s/rad].
      weights: :class:`mppi_jax.cost.CostWeights`.
    """

    goal: jax.Array
    sigma: jax.Array
    temperature: jax.Array
    kp: jax.Array
    kd: jax.Array
    weights: C.CostWeights


class ControllerState(NamedTuple):
    """Controller state carried between ticks.

    Attributes:
      mppi: the MPPI state (mean torque corrections ``(T, nu)`` and key).
      last_q, last_qd: the last finite measured state (the fallback for a NaN measurement).
      ref_angles: the reference governor's (hip, knee) solution of the last tick ``(2,)``,
        its warm start (``None``: start from the measured pose; :meth:`Controller.init`
        fills it in, and a state carried through ``lax.scan`` needs it set).
      ref_point: the governor's moving reference, world ``(x, z)`` [m]: it moves towards the
        projected goal at ``CostWeights.ref_speed`` at most (``None``: start at the measured
        base position; set by :meth:`Controller.init`).
    """

    mppi: mppi.MPPIState
    last_q: jax.Array
    last_qd: jax.Array
    ref_angles: jax.Array | None = None
    ref_point: jax.Array | None = None


class ControlOutput(NamedTuple):
    """One tick's command and diagnostics.

    Attributes:
      tau_star: MPPI feedforward torque ``(nu,)`` [N m].
      q_des, qd_des: the model's predicted state one step ahead (targets of Eq 4).
      ok: the measured state was finite (if not, the last finite one was used: the command
        is still finite, and this flag says it is a fallback).
      best_cost, mean_cost, ess: MPPI diagnostics.
      cost_spread: standard deviation of the sample costs (compare with the temperature).
      zmp_violation: fraction of samples whose ZMP left the support region at some step.
      pred_zmp: ZMP of the commanded step in the foot frame [m].
      pred_fz: normal force of the commanded step [N].
      goal_ref: the goal the cost tracked this tick (the governor's projection of
        ``params.goal``; ``params.goal`` itself without the governor), world ``(x, z)`` [m].
    """

    tau_star: jax.Array
    q_des: jax.Array
    qd_des: jax.Array
    ok: jax.Array
    best_cost: jax.Array
    mean_cost: jax.Array
    ess: jax.Array
    cost_spread: jax.Array
    zmp_violation: jax.Array
    pred_zmp: jax.Array
    pred_fz: jax.Array
    goal_ref: jax.Array


class Controller(NamedTuple):
    """A controller bound to a robot: ``init`` and a jitted ``step``.

    Attributes:
      robot, config, base: what it was made from.
      init: ``init(params, q, key) -> ControllerState``.
      step: jitted ``step(params, state, q, qd) -> (ControlOutput, ControllerState)``.
      make_params: builds validated :class:`ControllerParams` (see :func:`make_params`).
      projector: the reference governor's :class:`mppi_jax.governor.Projector` (``None``
        without the governor).
    """

    robot: Robot
    config: ControllerConfig
    base: PlanarBase
    init: object
    step: object
    make_params: object
    projector: object = None


def _base_coords(base: PlanarBase, q, qd):
    p = jnp.stack([q[base.x] + base.origin[0], q[base.z] + base.origin[1]])
    v = jnp.stack([qd[base.x], qd[base.z]])
    pitch = q[base.pitch] if base.pitch >= 0 else jnp.zeros((), q.dtype)
    pitch_rate = qd[base.pitch] if base.pitch >= 0 else jnp.zeros((), q.dtype)
    return p, v, pitch, pitch_rate


def make_controller(robot: Robot, config: ControllerConfig | None = None) -> Controller:
    """Builds the whole-body MPPI controller of a planar legged robot.

    Args:
      robot: the robot (a planar base; see :func:`planar_base`).
      config: static configuration; defaults to the seed's N=100, dt=0.005 and the model's
        :func:`default_horizon`.

    Returns:
      A :class:`Controller`.
    """
    config = config or ControllerConfig()
    if config.horizon is None:
        config = dataclasses.replace(config, horizon=default_horizon(robot))
    base = planar_base(robot)
    mcfg = config.mppi(robot.nu)
    dt = config.dt
    tau_max = np.max(np.abs(robot.tau_limits), axis=1)
    m = robot.mj_model
    jnt = m.dof_jntid
    q_lo = np.where(m.jnt_limited[jnt], m.jnt_range[jnt, 0], -np.inf)
    q_hi = np.where(m.jnt_limited[jnt], m.jnt_range[jnt, 1], np.inf)
    zmp_term = C.zmp_smooth if config.zmp_penalty == "smooth" else C.zmp_indicator
    # The capture-point criterion holds when the ground is the only support; a rail that holds
    # the base pitch also carries moments, so there the ZMP is not tied to the CoM motion.
    use_capture = base.pitch >= 0
    total_mass = float(np.sum(m.body_mass))
    T = config.horizon
    use_governor = config.governor if config.governor is not None else base.pitch < 0
    proj = make_projector(robot, base) if use_governor else None

    def stage_cost(params, x, out, frames, k):
        w = params.weights
        p, v, pitch, pitch_rate = _base_coords(base, x.q, x.qd)
        cq = contact_quantities(robot, out.wrench, frames)
        if use_capture:
            # Keep the goal-seeking velocity from carrying the capture point past the sole
            # shrunk by the capture margin (world x; the planar foot's x axis is +-world x).
            p0, R0 = frames[0]
            heel, toe = robot.sole
            e0 = p0[0] + R0[0, 0] * (heel + w.capture_margin)
            e1 = p0[0] + R0[0, 0] * (toe - w.capture_margin)
            v_lo, v_hi = C.capture_velocity_bounds(
                out.com, jnp.minimum(e0, e1), jnp.maximum(e0, e1), p0[2]
            )
            v_lo = jnp.maximum(v_lo, -w.max_speed_x)
            v_hi = jnp.minimum(v_hi, w.max_speed_x)
            v_star = C.goal_velocity(p, params.goal, w.approach_gain, w.max_speed, v_lo, v_hi)
            a_com = la.matmul(R0[:1], cq.force)[0] / total_mass  # world x row only
            accel = w.accel * C.accel_error(
                a_com, out.com_vel[0], v_star[0], w.accel_gain, w.accel_deadband
            )
        else:
            v_lo, v_hi = -jnp.inf, jnp.inf
            accel = 0.0
        track = (
            w.goal * C.goal_error(p, params.goal, w.goal_delta)
            + w.velocity
            * C.velocity_error(p, v, params.goal, w.approach_gain, w.max_speed, v_lo, v_hi)
            + accel
            + w.pitch * jnp.square(pitch)
            + w.pitch_rate * jnp.square(pitch_rate + w.pitch_gain * pitch)
        )
        track = track * jnp.where(k == T - 1, w.terminal, 1.0)
        if use_capture:
            p0, R0 = frames[0]
            xi = C.capture_point(out.com, out.com_vel, p0[2])
            xi_local = R0[0, 0] * (xi - p0[0])  # along the foot's x axis
            balance = w.capture * C.zmp_smooth(support_distance(robot, xi_local), w.capture_margin)
        else:
            balance = 0.0
        validity = (
            balance
            + w.zmp * zmp_term(cq.support_distance, w.zmp_margin)
            + w.unilateral * C.unilateral(cq.normal_force, w.fz_min)
            + w.friction * C.friction_cone(cq.friction_ratio, w.mu)
            + w.limits * C.joint_limits(x.q, q_lo, q_hi, w.limit_margin)
        )
        return track + validity, cq.support_distance > 0

    act = np.asarray(robot.actuated_dofs)
    a_lo = jnp.asarray(q_lo[act], robot.dtype)
    a_hi = jnp.asarray(q_hi[act], robot.dtype)

    def stops_at(q):
        """Joints on a stop at ``q``: the (nv,) mask, and the (nu,) side of each.

        The side is +1 on the lower stop, -1 on the upper stop, 0 off the stops.
        """
        qa = q[act]
        lo_on, hi_on = qa <= a_lo + STOP_BAND, qa >= a_hi - STOP_BAND
        on = lo_on | hi_on
        side = lo_on.astype(q.dtype) - hi_on.astype(q.dtype)
        return jnp.zeros(robot.nv, q.dtype).at[act].set(on.astype(q.dtype)), side

    def rollout(ctx, u):
        params, x0, tau_ff, frames, on_stop, side = ctx
        lo = jnp.asarray(robot.tau_limits[:, 0], u.dtype)
        hi = jnp.asarray(robot.tau_limits[:, 1], u.dtype)

        def scan(with_stops):
            def body(x, inp):
                u_k, k = inp
                tau = jnp.clip(tau_ff + u_k, lo, hi)
                x1, out = step(robot, x, tau, dt, held=on_stop if with_stops else None)
                c, bad = stage_cost(params, x1, out, frames, k)
                c = c + params.weights.effort * C.effort(u_k)
                if with_stops:
                    w = params.weights
                    c = c + w.stop_press * C.stop_press(u_k, side, w.stop_margin)
                return x1, (c, bad)

            def run(u):
                _, (c, bad) = jax.lax.scan(
                    body, x0, (u, jnp.arange(T)), unroll=min(config.scan_unroll, T)
                )
                return c, jnp.any(bad)

            return run

        if not config.joint_stops:
            return scan(False)(u)
        if config.stop_path == "always":
            return scan(True)(u)
        # on_stop depends on the tick's start state only (not on the sample), so under the
        # vmap over samples this stays a real branch: the plain path unless a joint is on
        # its stop.
        return jax.lax.cond(jnp.any(on_stop > 0), scan(True), scan(False), u)

    def _step(params: ControllerParams, state: ControllerState, q, qd):
        ok = jnp.all(jnp.isfinite(q)) & jnp.all(jnp.isfinite(qd))
        q = jnp.where(ok, q, state.last_q)
        qd = jnp.where(ok, qd, state.last_qd)
        x0 = State(q, qd)
        if proj is not None:
            w = params.weights
            angles = state.ref_angles if state.ref_angles is not None else proj.angles0(q)
            goal_ref, angles = proj.project(
                params.goal, q, angles, w.governor_margin, w.limit_margin, config.governor_iters
            )
            # The reference moves towards the projection at a bounded speed.
            p_now, _, _, _ = _base_coords(base, q, qd)
            ref = state.ref_point if state.ref_point is not None else p_now
            delta = goal_ref.astype(q.dtype) - ref
            n = jnp.sqrt(jnp.sum(jnp.square(delta)))
            ref = ref + delta * jnp.minimum(1.0, w.ref_speed * dt / jnp.maximum(n, 1e-12))
            params = params._replace(goal=ref)
        else:
            angles, ref = state.ref_angles, state.ref_point
        tau_ff, _ = _static_torques(robot, q)
        frames = _contact_frame(robot, q)
        lim = jnp.asarray(robot.tau_limits, q.dtype)
        mp = mppi.MPPIParams(
            sigma=params.sigma * jnp.asarray(tau_max, q.dtype),
            temperature=params.temperature,
            control_cost=jnp.zeros((), q.dtype),
            u_min=lim[:, 0] - tau_ff,
            u_max=lim[:, 1] - tau_ff,
        )
        on_stop, side = stops_at(q) if config.joint_stops else (None, None)
        ctx = (params, x0, tau_ff, frames, on_stop, side)
        # Re-express the warm-started corrections within the current limits.
        ms = state.mppi._replace(mean=jnp.clip(state.mppi.mean, mp.u_min, mp.u_max))
        u0, ms, info = mppi.step(mcfg, mp, ms, rollout, ctx)
        tau_star = jnp.clip(tau_ff + u0, lim[:, 0], lim[:, 1])
        # The prediction behind q_des uses the same model as the rollouts.
        x1, out = step(robot, x0, tau_star, dt, held=on_stop)
        cq = contact_quantities(robot, out.wrench, frames)
        result = ControlOutput(
            tau_star=tau_star,
            q_des=x1.q,
            qd_des=x1.qd,
            ok=ok,
            best_cost=info.best_cost,
            mean_cost=info.mean_cost,
            ess=info.ess,
            cost_spread=jnp.std(jnp.where(jnp.isfinite(info.costs), info.costs, 0.0)),
            zmp_violation=jnp.mean(info.aux.astype(q.dtype)),
            pred_zmp=cq.zmp_local[0],
            pred_fz=cq.normal_force,
            goal_ref=params.goal,
        )
        return result, ControllerState(
            mppi=ms, last_q=q, last_qd=qd, ref_angles=angles, ref_point=ref
        )

    step_jit = jax.jit(_step)

    def init(params: ControllerParams, q, key) -> ControllerState:
        """Initial state: zero corrections about the holding torque, at position ``q``."""
        q = jnp.asarray(q, robot.dtype)
        if q.shape != (robot.nq,) or not np.all(np.isfinite(np.asarray(q))):
            raise ValueError(f"initial q must be finite with shape ({robot.nq},); got {q}.")
        ms = mppi.init(mcfg, jnp.zeros((T, robot.nu), robot.dtype), key)
        state = ControllerState(
            mppi=ms,
            last_q=q,
            last_qd=jnp.zeros(robot.nv, robot.dtype),
            ref_angles=proj.angles0(q) if proj is not None else jnp.zeros(2, robot.dtype),
            ref_point=_base_coords(base, q, jnp.zeros(robot.nv, q.dtype))[0],
        )
        if mcfg.sample_mesh is not None:
            # Placed as the step returns it (replicated over the mesh), so that the second
            # call finds the program the first one compiled.
            rep = jax.sharding.NamedSharding(mcfg.sample_mesh, jax.sharding.PartitionSpec())
            state = jax.device_put(state, rep)
        return state

    return Controller(
        robot=robot,
        config=config,
        base=base,
        init=init,
        step=step_jit,
        make_params=lambda **kw: make_params(robot, **kw),
        projector=proj,
    )


#: Default noise std, as a fraction of each torque limit.
SIGMA = 0.05
#: On a free-pitch base, the default for the joint that carries the base (the hip): its torque
#: swings the light torso (hinged at its centre of mass) directly, and at 0.05 (4 N m) its
#: noise changes the torso's pitch rate by about 1 rad/s within the 25 ms horizon, which then
#: ranks the samples instead of what the knee and ankle do for the base and its balance.
SIGMA_FREE_BASE_JOINT = 0.015


#: The default horizon [steps] where the base pitch is held (the seed's).
HORIZON = 5
#: The default horizon [steps] on a free-pitch base: 30 ms. The free leg balances on its
#: foot, and braking its CoM before the sole's edge (goal far ahead) takes longer than 25 ms
#: to pay off in the cost: at T = 5 (with :func:`default_weights`' capture, the 0.05 rad
#: limit margin and a horizontal goal speed of 0.03, 0.02 or 0.015 m/s) it ran past the
#: point and lost contact (at 4.2, 5.1 and 6.2 s, seed 0). Longer is not better on the goal
#: above, where the leg stands on its knee stop and its x is held only weakly: it drifted
#: away (back along x in seed 0) at T = 7 (from the closest point 0.2 mm at 2 s, 8.8 mm at
#: 6 s and 15 mm at 8 s in seed 0; 46 and 27 mm at 8 s in seeds 1 and 2), T = 8 (9.5 mm at
#: 4 s, seed 0) and T = 10 (17 mm at 4 s, seed 0). At T = 6 it levels off at 4 to 7 mm
#: (seeds 0 to 2 from 4 to 12 s with a 0.03 m/s speed cap; seeds 0 to 9 over 8 s with the
#: default 0.025), and the goal far ahead settles within 1.5 mm
#: (tests/test_tasks.py's docstring).
HORIZON_FREE_BASE = 6


def default_horizon(robot: Robot) -> int:
    """The default MPPI horizon: :data:`HORIZON`, or :data:`HORIZON_FREE_BASE` on a free base."""
    return HORIZON_FREE_BASE if planar_base(robot).pitch >= 0 else HORIZON


def default_weights(robot: Robot) -> C.CostWeights:
    """The default cost weights: :class:`mppi_jax.cost.CostWeights`, changed on a free base.

    On a free-pitch base:

      - ``capture`` 5000 (5x): near the sole's edge braking needs the CoP within the ZMP
        term's 1 cm margin of the toe; with 1000 that cost outweighed what braking buys on
        the capture point over the horizon, and the CoM rolled past its line (goal far ahead;
        inferred, see the README);
      - ``max_speed_x`` 0.025 m/s: the goal-seeking velocity's horizontal part capped (with the
        capture bounds), so the CoM comes to its line slowly enough to be braked there; the
        goal above (vertical) keeps the full ``max_speed``. Over seeds 0 to 9 (T = 6, 8 s of
        the goal above, 8 s of the goal far ahead): with 0.03 the goal far ahead ran past
        its point and fell in seed 3 (19 of 20 runs passed, the CoP on the toe in most);
        with 0.02 the goal above fell in seed 7 (out of seeds 0 to 7; the far-ahead goal
        passed in all 8, the CoP about 10 mm inside the toe); with 0.025 all 20 passed.

    ``limit_margin`` stays at its 0.05 rad: at T = 6 the margin made no difference that
    showed (goal above and far ahead within 0.01 mm of the runs with none, seed 0); at T = 10
    with it the knee hovered at the margin's line on the goal above, near-straight and not
    pressed on its stop, and the leg folded, and at T = 7 the goal above drifted back with it
    as without it (13.5 mm at 8 s, seed 0).

    The governor's joint margin is ``limit_margin`` too, but the governor is off on a free
    base by default.
    """
    w = C.CostWeights()
    if planar_base(robot).pitch >= 0:
        w = w._replace(capture=5000.0, max_speed_x=0.025)
    return w


#: The cost weights that may be ``inf`` (a cap or a length that is then off).
_INF_WEIGHTS = ("goal_delta", "ref_speed", "max_speed", "max_speed_x")


def check_weight(name: str, value) -> float:
    """A cost weight's value, checked: a scalar, not NaN, >= 0, finite unless a cap.

    Raises:
      ValueError: naming the weight and what it must be.
    """
    a = np.asarray(value, dtype=float)
    if a.shape != () or np.isnan(a) or a < 0 or (np.isinf(a) and name not in _INF_WEIGHTS):
        may = "finite and >= 0" if name not in _INF_WEIGHTS else ">= 0 (inf: no cap)"
        raise ValueError(f"cost weight {name}={value!r} must be a scalar, {may}.")
    return float(a)


def default_sigma(robot: Robot) -> np.ndarray:
    """The default ``sigma`` ``(nu,)``.

    :data:`SIGMA`, and :data:`SIGMA_FREE_BASE_JOINT` for the actuated joints attached to the
    base body when the base pitch is free.
    """
    sigma = np.full(robot.nu, SIGMA)
    base = planar_base(robot)
    if base.pitch >= 0:
        m = robot.mj_model
        base_body = int(m.jnt_bodyid[m.dof_jntid[base.pitch]])
        for i, dof in enumerate(robot.actuated_dofs):
            if int(m.body_parentid[m.jnt_bodyid[m.dof_jntid[dof]]]) == base_body:
                sigma[i] = SIGMA_FREE_BASE_JOINT
    return sigma


def make_params(
    robot: Robot,
    goal,
    sigma=None,
    temperature=0.5,
    kp=(30.0, 30.0, 15.0),
    kd=(1.0, 1.0, 0.5),
    weights: C.CostWeights | None = None,
) -> ControllerParams:
    """Builds validated :class:`ControllerParams`.

    Args:
      robot: the robot.
      goal: base goal world ``(x, z)`` [m].
      sigma: noise std as a fraction of each torque limit, scalar or ``(nu,)``, > 0;
        default :func:`default_sigma`.
      temperature: MPPI lambda, > 0.
      kp: Eq 4 proportional gains, scalar or ``(nu,)``, >= 0 [N m/rad].
      kd: Eq 4 damping gains, scalar or ``(nu,)``, >= 0 [N m s/rad].
      weights: cost weights (default: :func:`default_weights`, the model's).

    Raises:
      ValueError: naming the bad value (wrong goal shape, non-finite or out-of-range values,
        a negative or NaN cost weight, or an infinite one other than a cap).
    """
    dt = robot.dtype
    goal_a = np.asarray(goal, dtype=float)
    if goal_a.shape != (2,) or not np.all(np.isfinite(goal_a)):
        raise ValueError(
            f"goal={goal!r} must be a finite base position (x, z) in metres, shape (2,); "
            f"got shape {goal_a.shape}."
        )
    if sigma is None:
        sigma = default_sigma(robot)
    vals = {}
    for name, v, low, strict in (
        ("sigma", sigma, 0.0, True),
        ("temperature", temperature, 0.0, True),
        ("kp", kp, 0.0, False),
        ("kd", kd, 0.0, False),
    ):
        a = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(a)) or (np.any(a <= low) if strict else np.any(a < low)):
            rel = ">" if strict else ">="
            raise ValueError(f"{name}={v!r} must be finite and {rel} {low}.")
        vals[name] = a
    w = weights or default_weights(robot)
    for name, v in zip(C.CostWeights._fields, w):
        check_weight(name, v)
    return ControllerParams(
        goal=jnp.asarray(goal_a, dt),
        sigma=jnp.broadcast_to(jnp.asarray(vals["sigma"], dt), (robot.nu,)),
        temperature=jnp.asarray(vals["temperature"], dt),
        kp=jnp.broadcast_to(jnp.asarray(vals["kp"], dt), (robot.nu,)),
        kd=jnp.broadcast_to(jnp.asarray(vals["kd"], dt), (robot.nu,)),
        weights=jax.tree.map(lambda x: jnp.asarray(x, dt), w),
    )
