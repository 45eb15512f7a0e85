"""The shared data types of the library, in one module (no module imports another back for a type).

NamedTuples of arrays: pytrees that jit, vmap and scan carry as they are.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax

__all__ = [
    "State",
    "RigidBodyTerms",
    "ContactDynamics",
    "ContactQuantities",
    "Horizon",
    "Step",
    "Task",
    "ControlOutput",
    "Rollout",
]


class State(NamedTuple):
    """Robot state in generalized coordinates.

    Attributes:
      q: positions, shape ``(nq,)`` [m, rad].
      qd: velocities, shape ``(nv,)`` [m/s, rad/s].
    """

    q: jax.Array
    qd: jax.Array


class RigidBodyTerms(NamedTuple):
    """The rigid-body quantities of Eq 3 at one state.

    Attributes:
      M: joint-space inertia (armature included), ``(nv, nv)``.
      h: ``qfrc_bias - qfrc_passive`` (Coriolis, centrifugal, gravity, springs, damping), ``(nv,)``.
      Jc: stacked contact Jacobian, ``(nc, nv)``; rows as ``Robot.contact_rows``.
      Jcdot_qd: ``d/dt(Jc) qd``, ``(nc,)``: the contact-frame acceleration when ``qdd = 0``.
      com: whole-body centre of mass, world ``(3,)`` [m].
      com_vel: its velocity ``(3,)`` [m/s].
    """

    M: jax.Array
    h: jax.Array
    Jc: jax.Array
    Jcdot_qd: jax.Array
    com: jax.Array
    com_vel: jax.Array


class ContactDynamics(NamedTuple):
    """Result of the contact-consistent dynamics.

    Attributes:
      qdd: generalized acceleration, ``(nv,)``.
      wrench: contact wrench on the robot, ``(nc,)``, in world-aligned axes at each contact
        frame's origin, rows as ``Robot.contact_rows`` (planar leg: fx [N], fz [N], my [N m]).
      ok: scalar bool, true iff every output is finite. A jitted caller that cannot raise
        checks this instead.
      com, com_vel: whole-body centre of mass and its velocity at the input state, ``(3,)``.
      frames: per contact site ``(position (3,), rotation (3, 3))`` at the input state.
    """

    qdd: jax.Array
    wrench: jax.Array
    ok: jax.Array
    com: jax.Array
    com_vel: jax.Array
    frames: tuple


class ContactQuantities(NamedTuple):
    """Contact quantities at one instant.

    Attributes:
      zmp_local: ZMP ``(x, y)`` in the first contact frame [m].
      zmp: ZMP in world coordinates ``(3,)`` [m].
      support_distance: signed distance of the ZMP from the support region (see
        :func:`support_distance`; for the planar sole ``[heel, toe]`` along the foot's x axis)
        [m]: negative inside (its magnitude is the margin), positive outside.
      inside: ``fz > 0`` and the ZMP inside the sole.
      normal_force: ``fz`` in the foot frame [N]; positive pushes the foot up (contact holds).
      friction_ratio: ``|f_tangential| / fz``; the foot does not slip while it is at most mu.
      force, moment: the summed wrench in the foot frame, ``(3,)`` each.
    """

    zmp_local: jax.Array
    zmp: jax.Array
    support_distance: jax.Array
    inside: jax.Array
    normal_force: jax.Array
    friction_ratio: jax.Array
    force: jax.Array
    moment: jax.Array


class Horizon(NamedTuple):
    """The controller's horizon, as a task's ``plan`` sees it (static Python values).

    Attributes:
      steps: number of rollout steps ``T``.
      dt: the control period [s] (a tick).
      step: the model step of the rollouts [s] (``dt`` unless the controller's
        ``rollout_dt`` sets a longer one): step ``k`` of the horizon ends at
        ``(k + 1) x step`` from now.
    """

    steps: int
    dt: float
    step: float | None = None


class Step(NamedTuple):
    """One step of one rollout, as a task's cost sees it.

    Attributes:
      k: index of the step in the horizon, ``0 .. T-1`` (traced int).
      x: the state after the step.
      dyn: the contact-consistent dynamics over the step (evaluated at the state before it):
        its ``wrench`` acted over the step, ``com`` and ``com_vel`` are at its start.
      contact: ZMP, normal force and friction ratio of ``dyn.wrench`` in the stance frames.
      u: the sample's torque correction about the holding torque ``(nu,)`` [N m].
      tau: the torque applied over the step ``(nu,)`` [N m].
      stop_side: per actuator +1 on its lower stop, -1 on its upper stop, 0 off them, for
        the joints the rollout holds still (``None`` on the path with no joint held).
      frames: the stance contact frames at the start of the tick, per contact site
        ``(position (3,), rotation (3, 3))``.
    """

    k: jax.Array
    x: State
    dyn: ContactDynamics
    contact: ContactQuantities
    u: jax.Array
    tau: jax.Array
    stop_side: jax.Array | None
    frames: tuple


class Task(NamedTuple):
    """A control task: what MPPI's rollouts are scored by, and how an episode is judged.

    A task is pure functions (in the spirit of ``optax.GradientTransformation``), bound to a
    robot when it is built; the controller (:func:`mppi_jax.make_controller`) knows nothing
    else of it. Its traced parameters are a pytree (new values never recompile) with a
    ``weights`` field: a dict of one scale per cost-term name. The controller's cost of a
    step is ``sum(weights[name] * term)`` over the terms that ``stage_cost`` returns, plus,
    at the last step of the horizon, the same sum over ``terminal_cost``'s terms.

    Attributes:
      name: a short name (for logs and messages).
      init: ``init(params, q) -> state``: the task's own state at the measured position
        ``q`` (a pytree; ``()`` for none).
      plan: ``plan(params, state, x0, horizon) -> (ref, state)``, once per control tick at
        the measured :class:`State` ``x0``: the reference at every step of the horizon,
        an array ``(T, d)`` (row ``k`` is what step ``k`` is scored against; row 0 is
        logged), and the task's new state.
      stage_cost: ``stage_cost(params, ref_k, step) -> {name: scalar}``: the unweighted cost
        terms of one rollout :class:`Step` against its row of the reference.
      terminal_cost: ``terminal_cost(params, ref_k, step, stage) -> {name: scalar}``: the
        terms added at the last step of the horizon; ``stage`` is that step's dict from
        ``stage_cost``, to reuse rather than recompute (a recomputed term is the same math,
        but XLA may then round one copy differently from the other, and a program's results
        would depend on how it is sharded).
      make_params: ``make_params(**kw) -> params``: validated parameters, every leaf an
        array of the robot's float type.
      evaluate: ``evaluate(log, params) -> dict``: the task's metrics of one finished
        episode (:class:`mppi_jax.sim.EpisodeLog`, host NumPy) with its ``success``; the one
        implementation the CLI summary, the sweeps and the tests use.
      observe: ``observe(q) -> (d_obs,)``: the quantity the task controls (the planar legs:
        the base's world ``(x, z)``), for logs and plots; jittable, vmappable.
      noise_scale: optional ``noise_scale(params, ref, x0) -> scalar`` in ``(0, 1]``, once per
        tick after ``plan`` (``ref`` its reference): a factor on the sampling noise of this
        tick, so that a task can explore less when little is left to do (None: always 1).
      contact_mask: optional ``contact_mask(params, state) -> (n_sites,)``, once per tick
        after ``plan`` (``state`` the task's new state): 1 for each contact site in contact
        over this tick's horizon, 0 for one lifted (a traced value: a foot lifted or set
        down compiles nothing). None: every site in contact.
      allocate: optional ``allocate(params, x, wrench, frames) -> wrench``: where the
        contact set is redundant (two flat feet down), the split of the contact wrench the
        task wants for the one that Eq 3 gives at state ``x`` (same shape ``(nc,)``;
        ``frames`` are the contact frames at the tick's measured state). Every
        rollout step's torque and the command then move by the internal torque that gives
        that split with the same motion (:func:`mppi_jax.dynamics.internal_torque`), so that
        MPPI's samples choose the motion and the model sets how the feet share the load.
        None: the torques as sampled.
    """

    name: str
    init: Callable
    plan: Callable
    stage_cost: Callable
    terminal_cost: Callable
    make_params: Callable
    evaluate: Callable
    observe: Callable
    noise_scale: Callable | None = None
    contact_mask: Callable | None = None
    allocate: Callable | None = None


class ControlOutput(NamedTuple):
    """One tick's command and diagnostics.

    Attributes:
      tau_star: MPPI feedforward torque ``(nu,)`` [N m].
      q_des, qd_des: the model's predicted state one step ahead (Eq 4's targets).
      ok: the tick was clean: the measured state, MPPI's command, the holding torque and the
        prediction were all finite. Where one was not, a finite fallback took its place (the
        last finite measurement; zero correction, with the mean reset; zero holding torque;
        the measured pose as ``q_des``): the command is always finite, and this flag says it
        is a fallback.
      best_cost, mean_cost, ess: MPPI diagnostics.
      cost_spread: standard deviation of the finite sample costs.
      support_violation: fraction of the samples whose ZMP left the support region at some
        step of the horizon.
      pred_zmp: ZMP of the commanded step in the first contact frame ``(x,)`` [m].
      pred_fz: normal force of the commanded step [N].
      reference: the task's reference of this tick (row 0 of its plan) ``(d,)``.
      noise_scale: the task's factor on this tick's sampling noise (``Task.noise_scale``; 1
        where it has none).
    """

    tau_star: jax.Array
    q_des: jax.Array
    qd_des: jax.Array
    ok: jax.Array
    best_cost: jax.Array
    mean_cost: jax.Array
    ess: jax.Array
    cost_spread: jax.Array
    support_violation: jax.Array
    pred_zmp: jax.Array
    pred_fz: jax.Array
    reference: jax.Array
    noise_scale: jax.Array


class Rollout(NamedTuple):
    """One rollout of given corrections, whole (:attr:`Controller.inspect`).

    Attributes:
      q, qd: the state after each step, ``(T, nq)``, ``(T, nv)``.
      position: the task's observed position after each step (``task.observe``) ``(T, d)``.
      reference: the task's reference of each step ``(T, d_ref)``.
      terms: the weighted cost terms of each step, ``{name: (T,)}``.
      zmp: the ZMP of each step in the world ``(T, 3)`` [m].
      fz: the normal force of each step [N] ``(T,)``.
    """

    q: jax.Array
    qd: jax.Array
    position: jax.Array
    reference: jax.Array
    terms: dict
    zmp: jax.Array
    fz: jax.Array
