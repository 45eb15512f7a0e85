"""The whole-body MPPI controller: Eq 3 rollouts scored by a task, one jitted tick.

One control tick (200 Hz by default)::

    (q, qd) --> task.plan: the reference over the horizon (and the task's own state)
             --> tau_ff = the static holding torque at q                (Eq 3 statics)
             --> MPPI over torque corrections u (T, nu):
                   samples u + eps, eps ~ N(0, (sigma * tau_max)^2)
                   rollout: T steps of the contact-consistent dynamics (Eq 3) under
                            tau_k = tau_ff + u_k, one lax.scan per sample, vmapped over N
                            (moved within the internal forces by task.allocate, if any)
                   cost: the task's terms, weighted by name, at every step (+ its terminal
                         terms at the last)
             --> tau* = tau_ff + u_0,  (q_des, qd_des) = the Eq 3 step of (q, qd) under tau*

The plant closes the loop with Eq 4 (:mod:`mppi_jax.plant`). Nothing here is specific to a
robot or a task: what differs between robots comes from their family's defaults
(:mod:`mppi_jax.robots`), what is scored from the :class:`mppi_jax.types.Task`.

Two choices the poster leaves open are made here, for every robot: MPPI samples a
correction about the holding torque at the measured state (the mean does not re-learn
gravity compensation as the pose changes), and ``sigma`` is a fraction of each actuator's
torque limit (one value fits joints of different strength). Joints resting on a stop are
held still in the rollouts (``ControllerConfig.joint_stops``): the rigid model has no joint
limits, and without it a rollout lets a joint pass the stop that the plant enforces.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import warnings
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mppi_jax import dynamics, fused, mppi
from mppi_jax import linalg as la
from mppi_jax.contact import contact_quantities
from mppi_jax.memory import check_memory
from mppi_jax.robot import Robot
from mppi_jax.task import check_scalar, weighted_sum
from mppi_jax.types import ControlOutput, Horizon, Rollout, State, Step, Task

__all__ = [
    "JOINT_STOPS",
    "STOP_BAND",
    "SIGMA",
    "TEMPERATURE",
    "ControllerConfig",
    "ControllerParams",
    "ControllerState",
    "ControlOutput",
    "Controller",
    "Rollout",
    "make_controller",
]

#: The choices of :attr:`ControllerConfig.joint_stops`.
JOINT_STOPS = ("off", "branch", "always")

#: The choices of :attr:`ControllerConfig.rollout`.
ROLLOUTS = ("auto", "scan", "fused")

#: A joint within this distance of a limit at the start of a tick counts as resting on its
#: stop [rad or m] (MuJoCo's soft limit lets it sit a few mrad past the limit).
STOP_BAND = 0.01

#: The default noise std, as a fraction of each actuator's torque limit (the seed's 0.05).
SIGMA = 0.05
#: The default MPPI temperature ``lambda``, relative to the spread of the sample costs.
TEMPERATURE = 0.5


def _int_at_least(name: str, value, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name}={value!r} must be an int >= {low}.")


@dataclasses.dataclass(frozen=True)
class ControllerConfig:
    """Static configuration (each distinct value compiles once); plain Python values only.

    Attributes:
      num_samples: MPPI samples ``N`` (the seed: 100).
      horizon: MPPI horizon ``T`` in control steps (the seed: 5; a robot family's defaults
        may differ, see :mod:`mppi_jax.robots`).
      dt: control period [s] (the seed: 0.005), and the model step of the prediction
        behind ``q_des``.
      rollout_dt: the model step of the rollouts [s], at least ``dt`` (``None``: ``dt``, the
        seed's). A longer step looks further ahead at the same cost per tick (``T`` steps
        cover ``T x rollout_dt``); each step's correction is held over it, the warm start
        advances the sequence by ``dt / rollout_dt`` of a step per tick, and the sampling
        noise of a step is ``sigma x sqrt(dt / rollout_dt)``: the same white torque noise
        per control period, averaged over the longer step (``sigma`` keeps its meaning).
      weighting: ``"trajectory"`` (one weight per sample from its whole cost) or
        ``"per_step"`` (the poster's Eq 1 literally).
      joint_stops: how joints resting on a stop at the start of a tick (within
        :data:`STOP_BAND` of a limit) are modelled in the rollouts: ``"off"`` (not at all),
        ``"branch"`` (default: held still as extra constraint rows, through a ``lax.cond``
        that takes that path only while a joint is on a stop) or ``"always"`` (the held-joint
        path every tick; with no joint on a stop the mask is zero and the result the same).
        Use ``"always"`` when the controller is vmapped over episodes (the sweeps): there a
        ``cond`` on a batched state runs, and compiles, both paths.
      scan_unroll: rollout steps per iteration of the horizon's ``lax.scan`` (1: a loop of
        ``T`` iterations; ``T``: no loop). On a GPU a loop iteration costs launches and a
        synchronisation; on a CPU it matters little.
      sample_devices: split the ``N`` rollouts over the first ``k`` of ``jax.devices()``
        (``None``: all of them; 1: no split). ``N`` must be a multiple of ``k``; checked
        when the controller is made (building a config starts no JAX backend).
      rollout: how the ``N`` rollouts run. ``"scan"``: a ``lax.scan`` per sample, vmapped
        (XLA fuses it into a few kernels per step). ``"fused"``: the whole horizon of every
        sample in one Pallas kernel (:mod:`mppi_jax.fused`), compiled by Triton on a GPU;
        elsewhere it runs through Pallas's interpreter, which is exact but slow (for tests).
        ``"auto"`` (default): ``"fused"`` on a GPU where the step can be fused, else
        ``"scan"``. ``scan_unroll`` applies to ``"scan"`` only.
      observer_time: the time constant [s] of a disturbance observer (``None``: off, the
        seed's controller). Each tick compares the measured velocity with the one the model
        predicted a tick before; ``M (qd - qd_predicted)`` is the momentum that forces the
        model does not have (a wrong mass, a payload, friction, weak motors) gave over the
        tick, and the estimate ``d`` of that generalised force moves by it over
        ``observer_time``: ``d += M (qd - qd_predicted) / observer_time``. The rollouts,
        the holding torque and the prediction behind ``q_des`` then use ``M qdd + h =
        B tau + d + Jc^T lam``, so that a steady model error is taken out as an integral
        action would, and the sampled torques keep ranking what they can change. Only the
        part of ``d`` that moves the robot is seen (the ground takes the rest). Keep it
        longer than the horizon (``d`` is held constant over a rollout) and shorter than
        the settling time asked for.
      zero_samples: how many of the ``N`` samples are no correction at all (the holding
        torque alone) instead of the warm-started mean plus noise (0: none, the seed's
        sampler; :attr:`mppi_jax.mppi.MPPIConfig.zero_samples`). Where the mean has drifted
        to corrections that every sample around it makes worse, that sample's weight
        pulls it back.
    """

    num_samples: int = 100
    horizon: int = 5
    dt: float = 0.005
    rollout_dt: float | None = None
    weighting: str = "trajectory"
    joint_stops: str = "branch"
    scan_unroll: int = 1
    sample_devices: int | None = 1
    rollout: str = "auto"
    observer_time: float | None = None
    zero_samples: int = 0

    def __post_init__(self):
        _int_at_least("num_samples", self.num_samples, 1)
        _int_at_least("horizon", self.horizon, 1)
        _int_at_least("scan_unroll", self.scan_unroll, 1)
        if self.sample_devices is not None:
            _int_at_least("sample_devices", self.sample_devices, 1)
        if not (
            isinstance(self.dt, (int, float))
            and not isinstance(self.dt, bool)
            and np.isfinite(self.dt)
            and self.dt > 0
        ):
            raise ValueError(f"dt={self.dt!r} must be a finite number > 0 [s], e.g. 0.005.")
        r = self.rollout_dt
        if r is not None and not (
            isinstance(r, (int, float))
            and not isinstance(r, bool)
            and np.isfinite(r)
            and r >= self.dt * (1 - 1e-9)
        ):
            raise ValueError(
                f"rollout_dt={r!r} must be a finite number >= dt={self.dt} [s] (or None: dt)."
            )
        if self.weighting not in mppi.WEIGHTINGS:
            raise ValueError(
                f"weighting={self.weighting!r}: choose one of {list(mppi.WEIGHTINGS)}."
            )
        if self.joint_stops not in JOINT_STOPS:
            raise ValueError(
                f"joint_stops={self.joint_stops!r}: choose one of {list(JOINT_STOPS)}."
            )
        if self.rollout not in ROLLOUTS:
            raise ValueError(f"rollout={self.rollout!r}: choose one of {list(ROLLOUTS)}.")
        o = self.observer_time
        if o is not None and not (
            isinstance(o, (int, float))
            and not isinstance(o, bool)
            and np.isfinite(o)
            and o >= self.dt * (1 - 1e-9)
        ):
            raise ValueError(
                f"observer_time={o!r} must be a finite number >= dt={self.dt} [s] (e.g. 0.25), "
                "or None (no disturbance observer)."
            )
        _int_at_least("zero_samples", self.zero_samples, 0)
        if self.zero_samples >= self.num_samples:
            raise ValueError(
                f"zero_samples={self.zero_samples} must be less than num_samples="
                f"{self.num_samples}: the others carry the noise."
            )


class ControllerParams(NamedTuple):
    """Traced parameters: new values do not recompile.

    Attributes:
      sigma: noise std as a fraction of each actuator's torque limit, ``(nu,)``.
      temperature: MPPI ``lambda``, relative to the spread of the sample costs (the
        effective temperature is ``lambda * (median S - min S)``).
      task: the task's parameters (its ``make_params``).
    """

    sigma: jax.Array
    temperature: jax.Array
    task: Any


class ControllerState(NamedTuple):
    """Controller state carried between ticks.

    Attributes:
      mppi: the MPPI state (mean torque corrections ``(T, nu)``, key).
      last_q, last_qd: the last finite measured state (the fallback for a NaN measurement).
      task: the task's own state (its ``init`` / ``plan``).
      disturbance: the disturbance observer's estimate ``d`` ``(nv,)`` (zero while
        ``observer_time`` is ``None``).
      qd_predicted: the velocity the model predicted for this tick a tick before ``(nv,)``.
      predicted: 1 where ``qd_predicted`` holds a prediction (0 before the first tick).
    """

    mppi: mppi.MPPIState
    last_q: jax.Array
    last_qd: jax.Array
    task: Any
    disturbance: jax.Array
    qd_predicted: jax.Array
    predicted: jax.Array


class Controller(NamedTuple):
    """A controller bound to a robot and a task.

    Attributes:
      robot, task, config: what it was made from.
      init: ``init(params, q, key) -> ControllerState``.
      step: jitted ``step(params, state, q, qd) -> (ControlOutput, ControllerState)``.
      make_params: ``make_params(*, sigma=None, temperature=None, **task_kw)``: validated
        :class:`ControllerParams` (the task's part from ``task.make_params(**task_kw)``).
      cost_terms: ``cost_terms(params, state, q, qd, u) -> {name: (T,)}``: the weighted cost
        terms of one rollout of the corrections ``u`` ``(T, nu)`` from ``(q, qd)`` (e.g.
        ``state.mppi.mean``), for logs; it changes no state. The terminal terms are 0 but at
        the last step (a name they share with a stage term gets `` (terminal)`` appended).
      inspect: jitted ``inspect(params, state, q, qd, u) -> Rollout``: that rollout whole
        (its states, the task's observed position, the reference, the terms, the ZMP and
        normal force of every step), e.g. to draw the planned motion.
      defaults: the default ``sigma`` ``(nu,)`` and ``temperature`` of ``make_params``.
    """

    robot: Robot
    task: Task
    config: ControllerConfig
    init: Any
    step: Any
    make_params: Any
    cost_terms: Any
    inspect: Any
    defaults: dict


@functools.cache
def _mesh(devices: tuple) -> jax.sharding.Mesh:
    return jax.sharding.Mesh(np.asarray(devices), ("samples",))


def _sample_mesh(config: ControllerConfig) -> jax.sharding.Mesh | None:
    k = config.sample_devices
    devices = jax.devices()
    if k == 1 or (k is None and len(devices) == 1):
        return None
    if k is not None and k > len(devices):
        raise ValueError(
            f"sample_devices={k}, but jax.devices() has {len(devices)}: pass at most "
            f"{len(devices)}, or None for all."
        )
    return _mesh(tuple(devices[: k or len(devices)]))


def _vector(name: str, value, n: int, dtype) -> jax.Array:
    """A scalar or ``(n,)`` parameter > 0, checked in ``dtype``, as an ``(n,)`` array."""
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}={value!r} must be a number or {n} numbers, not a bool.")
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"{name} has shape {a.shape}; it must be a scalar or ({n},).")
    out = [check_scalar(f"{name}[{i}]", float(v), dtype, strict=True) for i, v in enumerate(a)]
    return jnp.asarray(np.stack(out))


def make_controller(
    robot: Robot,
    task: Task,
    config: ControllerConfig | None = None,
    *,
    sigma=SIGMA,
    temperature: float = TEMPERATURE,
) -> Controller:
    """Builds the whole-body MPPI controller of ``robot`` for ``task``.

    Args:
      robot: the robot.
      task: what the rollouts are scored by (e.g.
        :func:`mppi_jax.robots.planar_leg.goal_task`).
      config: static configuration (default: the seed's N=100, T=5, dt=0.005).
      sigma: the default noise of :meth:`Controller.make_params`, a fraction of each torque
        limit, scalar or ``(nu,)``.
      temperature: the default relative temperature of :meth:`Controller.make_params`.

    Returns:
      A :class:`Controller`.

    Raises:
      ValueError: if ``sample_devices`` asks for more devices than there are, ``N`` does not
        divide over them, or the tick would not fit the device's memory
        (:func:`mppi_jax.memory.check_memory`).
    """
    config = config or ControllerConfig()
    if not isinstance(task, Task):
        raise ValueError(f"task={task!r} is not a mppi_jax.Task (see mppi_jax.types.Task).")
    check_memory(robot, config)
    # Where the fused kernels compile (Triton) rather than run through Pallas's interpreter.
    on_gpu = jax.default_backend() == "gpu"
    T, dt = config.horizon, float(config.dt)
    step_dt = dt if config.rollout_dt is None else float(config.rollout_dt)
    knot_scale = math.sqrt(dt / step_dt)
    horizon = Horizon(steps=T, dt=dt, step=step_dt)
    mcfg = mppi.MPPIConfig(
        num_samples=config.num_samples,
        horizon=T,
        nu=robot.nu,
        weighting=config.weighting,
        temperature_scale="relative",
        sample_mesh=_sample_mesh(config),
        shift_fraction=min(1.0, dt / step_dt),
        zero_samples=config.zero_samples,
    )
    dtype = robot.dtype
    tau_max = np.max(np.abs(robot.tau_limits), axis=1)
    lim = robot.tau_limits
    act = [int(i) for i in robot.actuated_dofs]
    qadr = [int(i) for i in robot.actuated_qpos]
    a_lo, a_hi = robot.dof_range[act, 0], robot.dof_range[act, 1]
    defaults = {
        "sigma": _vector("sigma", sigma, robot.nu, dtype),
        "temperature": jnp.asarray(check_scalar("temperature", temperature, dtype, strict=True)),
    }

    def stops_at(q):
        """Joints on a stop at ``q``: the ``(nv,)`` held mask and the ``(nu,)`` side of each.

        The side is +1 on the lower stop, -1 on the upper stop, 0 off the stops. Built entry
        by entry (no gather or scatter: each is a kernel of its own on a GPU).
        """
        one, zero = jnp.ones((), q.dtype), jnp.zeros((), q.dtype)
        held, side = [zero] * robot.nv, []
        for i, (dof, adr) in enumerate(zip(act, qadr)):
            lo_on, hi_on = q[adr] <= a_lo[i] + STOP_BAND, q[adr] >= a_hi[i] - STOP_BAND
            held[dof] = jnp.where(lo_on | hi_on, one, zero)
            side.append(jnp.where(lo_on, one, zero) - jnp.where(hi_on, one, zero))
        return jnp.stack(held), jnp.stack(side)

    def allocated_step(tparams, x, tau, frames, held, force, mask, dt_):
        """One Eq 3 step of ``tau`` moved onto the task's split of the wrench: ``(tau, x1, out)``.

        One contact solve: the moved torque differs from ``tau`` by an internal torque, so
        the acceleration is ``tau``'s and the wrench moves by the internal part exactly
        (Eq 3 is linear in the torque). The move is shortened, not clipped, where it would
        pass a torque limit, so that this stays exact.
        """
        rate = 0.0 if held is None else 1.0 / dt_
        out = dynamics.contact_dynamics(robot, x.q, x.qd, tau, None, held, rate, force, mask)
        target = task.allocate(tparams, x, out.wrench, frames)
        d_tau, d_lam = dynamics.internal_torque(robot, x.q, x.qd, target - out.wrench, mask)
        # A non-finite move (a singular pose) is no move: the torque as sampled goes on.
        fine = la.all_finite(d_tau, d_lam)
        d_tau, d_lam = jnp.where(fine, d_tau, 0.0), jnp.where(fine, d_lam, 0.0)
        lim_d = jnp.asarray(lim, tau.dtype)
        room = jnp.where(d_tau > 0.0, lim_d[:, 1] - tau, lim_d[:, 0] - tau)
        frac = jnp.where(jnp.abs(d_tau) > 0.0, room / jnp.where(d_tau == 0.0, 1.0, d_tau), 1.0)
        alpha = jnp.clip(jnp.min(frac), 0.0, 1.0)
        out = out._replace(wrench=out.wrench + alpha * d_lam)
        qd1 = x.qd + dt_ * out.qdd
        x1 = State(q=dynamics.manifold.integrate(robot, x.q, qd1, dt_), qd=qd1)
        return tau + alpha * d_tau, x1, out

    def body_fn(ctx, with_stops: bool, terms_out: bool):
        tparams, tau_ff, frames, held, side, force, mask = ctx
        lo, hi = jnp.asarray(lim[:, 0], dtype), jnp.asarray(lim[:, 1], dtype)
        w = tparams.weights

        def body(x, inp):
            u_k, k, ref_k = inp
            tau = jnp.clip(tau_ff + u_k, lo, hi)
            stops = held if with_stops else None
            if task.allocate is None:
                x1, out = dynamics.step(
                    robot, x, tau, step_dt, held=stops, force=force, contact_mask=mask
                )
            else:
                tau, x1, out = allocated_step(tparams, x, tau, frames, stops, force, mask, step_dt)
            cq = contact_quantities(robot, out.wrench, frames, mask)
            s = Step(k, x1, out, cq, u_k, tau, side if with_stops else None, frames)
            stage = task.stage_cost(tparams, ref_k, s)
            last = task.terminal_cost(tparams, ref_k, s, stage)
            if terms_out:
                at_end = (k == T - 1).astype(dtype)
                named = {n: w[n] * v for n, v in stage.items()}
                for n, v in last.items():
                    named[n if n not in named else f"{n} (terminal)"] = at_end * w[n] * v
                return x1, (x1, named, cq.zmp, cq.normal_force)
            c = weighted_sum(stage, w) + jnp.where(k == T - 1, weighted_sum(last, w), 0.0)
            return x1, (c, cq.support_distance > 0)

        return body

    def scan(ctx, x0, ref, u, with_stops, terms_out=False):
        body = body_fn(ctx, with_stops, terms_out)
        _, out = jax.lax.scan(body, x0, (u, jnp.arange(T), ref), unroll=min(config.scan_unroll, T))
        return out

    def by_stops(rollouts, held, u):
        """``rollouts(with_stops)(u)`` with the joint-stop model that ``joint_stops`` asks for."""
        if config.joint_stops == "off":
            return rollouts(False)(u)
        if config.joint_stops == "always":
            return rollouts(True)(u)
        # The mask depends on the tick's start state only (not on the sample), so under the
        # vmap over samples this stays a real branch: the plain path unless a joint is on
        # its stop.
        return jax.lax.cond(jnp.any(held > 0), rollouts(True), rollouts(False), u)

    def rollout(ctx, u):
        """One sample's step costs and whether its ZMP left the support (vmapped by MPPI)."""
        x0, ref, rest = ctx

        def run(with_stops):
            def f(u):
                c, bad = scan(rest, x0, ref, u, with_stops)
                return c, jnp.any(bad)

            return f

        return by_stops(run, rest[3], u)

    @functools.cache
    def fused_path(with_stops: bool):
        """The horizon of all samples in one Pallas kernel (built once per stop mode)."""

        def step_fn(consts, x, u_k, k, ref_k):
            return body_fn(consts, with_stops, False)(x, (u_k, k, ref_k))

        return fused.batched_scan(step_fn, length=T, interpret=not on_gpu)

    def fused_rollouts(ctx, u):
        """:func:`rollout` for all ``N`` samples at once, through :func:`fused_path`."""
        x0, ref, rest = ctx

        def run(with_stops):
            def f(u):
                c, bad = fused_path(with_stops)(rest, x0, u, ref)
                return c, jnp.any(bad, axis=1)

            return f

        return by_stops(run, rest[3], u)

    use_fused = config.rollout == "fused" or (
        config.rollout == "auto" and robot.terms == "planar" and on_gpu
    )

    def rollout_step(mp, ms, ctx):
        """``mppi.step`` through the fused kernel where chosen, else the vmapped scan."""
        if use_fused:
            try:
                return mppi.step(mcfg, mp, ms, fused_rollouts, ctx, batched=True)
            except NotImplementedError as err:
                if config.rollout == "fused":
                    raise ValueError(
                        f"rollout='fused': this task's step cannot be fused ({err}); use "
                        f"rollout='scan'."
                    ) from err
                _fallback_warning("rollouts", err)
        return mppi.step(mcfg, mp, ms, rollout, ctx)

    def observe(observer, ok, x0):
        """The disturbance estimate after this tick's measurement (``None`` when off)."""
        if config.observer_time is None:
            return None
        d, qd_pred, predicted = observer
        # M does not depend on qd: the terms at (q, 0) are the ones the holding torque's
        # statics evaluate, so XLA computes them once for both.
        M = dynamics.rigid_body_terms(robot, x0.q, jnp.zeros_like(x0.qd)).M
        gain = jnp.where(ok, predicted, 0.0) / config.observer_time
        mm = la.matmul if robot.linalg == "unrolled" else jnp.matmul
        d = d + gain * mm(M, x0.qd - qd_pred)
        # A non-finite estimate (a singular pose) restarts from zero rather than spreading.
        return jnp.where(la.all_finite(d), d, 0.0)

    def prepare(task_params, task_state, last_q, last_qd, observer, q, qd):
        """The tick's common part: the state, the disturbance estimate, the plan, the stance."""
        ok = jnp.all(jnp.isfinite(q)) & jnp.all(jnp.isfinite(qd))
        q = jnp.where(ok, q, last_q)
        qd = jnp.where(ok, qd, last_qd)
        x0 = State(q, qd)
        force = observe(observer, ok, x0)
        ref, task_state = task.plan(task_params, task_state, x0, horizon)
        mask = None if task.contact_mask is None else task.contact_mask(task_params, task_state)
        tau_ff, _ = dynamics.static_torques(robot, q, force, mask)
        frames = dynamics.contact_frame(robot, q)
        if config.joint_stops == "off":
            held, side = None, None
        else:
            held, side = stops_at(q)
        if task.noise_scale is None:
            scale = jnp.ones((), q.dtype)
        else:
            scale = jnp.asarray(task.noise_scale(task_params, ref, x0), q.dtype)
        return ok, x0, ref, task_state, tau_ff, frames, held, side, force, scale, mask

    def before(task_params, task_state, last_q, last_qd, observer, mean, q, qd):
        """:func:`prepare`, the bounds of the corrections, the warm start within them."""
        parts = prepare(task_params, task_state, last_q, last_qd, observer, q, qd)
        tau_ff = parts[4]
        lim_d = jnp.asarray(lim, tau_ff.dtype)
        u_min, u_max = lim_d[:, 0] - tau_ff, lim_d[:, 1] - tau_ff
        # Re-express the warm-started corrections within the current limits.
        return parts, u_min, u_max, jnp.clip(mean, u_min, u_max)

    def after(u0, mean, tau_ff, x0, held, frames, force, mask, tparams=None):
        """The command, its prediction and its checks, from MPPI's first correction."""
        # A non-finite command (a NaN parameter, a singular pose) is never returned silently:
        # the holding torque (or zero) goes out instead, the flag says so, and the mean
        # restarts from zero so that one bad tick cannot poison the next ones.
        lim_d = jnp.asarray(lim, tau_ff.dtype)
        good = la.all_finite(u0, mean)
        mean = jnp.where(good, mean, 0.0)
        u0 = jnp.where(good, u0, 0.0)
        ff_ok = la.all_finite(tau_ff)
        tau_star = jnp.clip(jnp.where(ff_ok, tau_ff, 0.0) + u0, lim_d[:, 0], lim_d[:, 1])
        # The prediction behind q_des uses the same model as the rollouts.
        if task.allocate is None:
            x1, out = dynamics.step(
                robot, x0, tau_star, dt, held=held, force=force, contact_mask=mask
            )
        else:
            tau_star, x1, out = allocated_step(tparams, x0, tau_star, frames, held, force, mask, dt)
        pred_ok = la.all_finite(x1.q, x1.qd)
        q_des = jnp.where(pred_ok, x1.q, x0.q)
        qd_des = jnp.where(pred_ok, x1.qd, jnp.zeros_like(x0.qd))
        cq = contact_quantities(robot, out.wrench, frames, mask)
        checks = good & ff_ok & pred_ok
        return mean, tau_star, q_des, qd_des, checks, cq.zmp_local[0], cq.normal_force, pred_ok

    def one_kernel(fn):
        """``fn`` as one Pallas program where the rollouts are fused (else as it is)."""
        if not use_fused:
            return fn

        def run(*args):
            try:
                return fused.call(fn, interpret=not on_gpu)(*args)
            except NotImplementedError as err:  # this task's plan, say, cannot be fused
                _fallback_warning(f"tick's {fn.__name__!r} part", err)
                return fn(*args)

        return run

    before_k, after_k = one_kernel(before), one_kernel(after)

    def _step(params: ControllerParams, state: ControllerState, q, qd):
        _check_state(robot, q, qd)
        observer = (state.disturbance, state.qd_predicted, state.predicted)
        parts, u_min, u_max, mean = before_k(
            params.task, state.task, state.last_q, state.last_qd, observer, state.mppi.mean, q, qd
        )
        ok, x0, ref, task_state, tau_ff, frames, held, side, force, scale, mask = parts
        mp = mppi.MPPIParams(
            # The noise of a step held over rollout_dt: the same white torque noise averaged
            # over k = rollout_dt / dt control periods has 1 / sqrt(k) of its std; times the
            # task's scale of this tick.
            sigma=params.sigma * scale * jnp.asarray(tau_max * knot_scale, x0.q.dtype),
            temperature=params.temperature,
            control_cost=jnp.zeros((), x0.q.dtype),
            u_min=u_min,
            u_max=u_max,
        )
        ctx = (x0, ref, (params.task, tau_ff, frames, held, side, force, mask))
        u0, ms, info = rollout_step(mp, state.mppi._replace(mean=mean), ctx)
        mean, tau_star, q_des, qd_des, checks, pred_zmp, pred_fz, pred_ok = after_k(
            u0, ms.mean, tau_ff, x0, held, frames, force, mask, params.task
        )
        result = ControlOutput(
            tau_star=tau_star,
            q_des=q_des,
            qd_des=qd_des,
            ok=ok & checks,
            best_cost=info.best_cost,
            mean_cost=info.mean_cost,
            ess=info.ess,
            cost_spread=jnp.std(jnp.where(jnp.isfinite(info.costs), info.costs, 0.0)),
            support_violation=jnp.mean(info.aux.astype(x0.q.dtype)),
            pred_zmp=pred_zmp,
            pred_fz=pred_fz,
            reference=ref[0],
            noise_scale=scale,
        )
        new = ControllerState(
            mppi=ms._replace(mean=mean),
            last_q=x0.q,
            last_qd=x0.qd,
            task=task_state,
            disturbance=state.disturbance if force is None else force,
            qd_predicted=qd_des,
            predicted=pred_ok.astype(x0.q.dtype),
        )
        return result, new

    def _inspect(params: ControllerParams, state: ControllerState, q, qd, u) -> Rollout:
        _check_state(robot, q, qd)
        if jnp.shape(u) != (T, robot.nu):
            raise ValueError(
                f"u has shape {jnp.shape(u)}; this controller needs ({T}, {robot.nu})."
            )
        # The state's estimate as it stands: no prediction to compare with, so inspecting
        # moves no observer.
        still = (state.disturbance, state.qd_predicted, jnp.zeros_like(state.predicted))
        _, x0, ref, _, tau_ff, frames, held, side, force, _, mask = prepare(
            params.task, state.task, state.last_q, state.last_qd, still, q, qd
        )
        with_stops = config.joint_stops != "off"
        ctx = (params.task, tau_ff, frames, held, side, force, mask)
        x, terms, zmp, fz = scan(ctx, x0, ref, u, with_stops, True)
        position = jax.vmap(task.observe)(x.q)
        return Rollout(
            q=x.q, qd=x.qd, position=position, reference=ref, terms=terms, zmp=zmp, fz=fz
        )

    inspect = jax.jit(_inspect)

    def init(params: ControllerParams, q, key) -> ControllerState:
        """Initial state: zero corrections about the holding torque, at position ``q``.

        Jittable (the sweeps call it inside their program); a concrete ``q`` is also checked
        for finiteness.
        """
        q = jnp.asarray(q, dtype)
        traced = isinstance(q, jax.core.Tracer)
        if q.shape != (robot.nq,) or not (traced or np.all(np.isfinite(np.asarray(q)))):
            raise ValueError(
                f"initial q must be finite with shape ({robot.nq},); got shape {q.shape}"
                + ("." if traced else f": {np.asarray(q).tolist()}.")
            )
        ms = mppi.init(mcfg, jnp.zeros((T, robot.nu), dtype), key)
        zeros = jnp.zeros(robot.nv, dtype)
        state = ControllerState(
            mppi=ms,
            last_q=q,
            last_qd=zeros,
            task=task.init(params.task, q),
            disturbance=zeros,
            qd_predicted=zeros,
            predicted=jnp.zeros((), dtype),
        )
        if mcfg.sample_mesh is not None and not traced:
            # Placed as the step returns it (replicated over the mesh), so that the second
            # call finds the program the first one compiled.
            rep = jax.sharding.NamedSharding(mcfg.sample_mesh, jax.sharding.PartitionSpec())
            state = jax.device_put(state, rep)
        return state

    def make_params(*, sigma=None, temperature=None, **task_kw) -> ControllerParams:
        """Validated :class:`ControllerParams` (``None``: the controller's defaults).

        Raises:
          ValueError: naming a bad value (sigma or temperature not finite and > 0 in the
            robot's float type, or the task's own errors).
        """
        return ControllerParams(
            sigma=defaults["sigma"] if sigma is None else _vector("sigma", sigma, robot.nu, dtype),
            temperature=(
                defaults["temperature"]
                if temperature is None
                else jnp.asarray(check_scalar("temperature", temperature, dtype, strict=True))
            ),
            task=task.make_params(**task_kw),
        )

    return Controller(
        robot=robot,
        task=task,
        config=config,
        init=init,
        step=jax.jit(_step),
        make_params=make_params,
        cost_terms=lambda *a: inspect(*a).terms,
        inspect=inspect,
        defaults=defaults,
    )


def _fallback_warning(what: str, err: Exception) -> None:
    """Said once per compile, when ``rollout="auto"`` runs a part on the plain path."""
    warnings.warn(
        f"the {what} cannot be fused into a GPU kernel ({err}); that part runs as XLA "
        f"compiles it (slower on a GPU, same results). rollout='scan' silences this.",
        stacklevel=2,
    )


def _check_state(robot: Robot, q, qd) -> None:
    """Static shape checks of a measured state (the values are guarded in the step)."""
    for name, x, n in (("q", q, robot.nq), ("qd", qd, robot.nv)):
        shape = jnp.shape(x)
        if shape != (n,):
            hint = " (for a batch of episodes, vmap the step)" if len(shape) > 1 else ""
            raise ValueError(f"{name} has shape {shape}; {robot.name} needs ({n},){hint}.")
