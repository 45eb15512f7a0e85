"""Composable, pure cost terms for whole-body MPPI.

Each term maps the quantities of one rollout step to a non-negative scalar; the weights live
in :class:`CostWeights`, a pytree of arrays, so changing a weight never recompiles. The seed
poster's cost (its Eq 2) is ``goal error + 1000 * 1[ZMP outside the support region]``:
:func:`zmp_indicator` is that literal term and :func:`zmp_smooth` a distance-based variant
that also ranks samples inside the penalty region (an indicator gives MPPI no preference
among samples that all violate it, nor a margin among those that do not).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from mppi_jax import linalg as la
from mppi_jax.contact import SUPPORT_MARGIN

__all__ = [
    "CostWeights",
    "ZMP_PENALTIES",
    "goal_error",
    "velocity_error",
    "goal_velocity",
    "zmp_indicator",
    "zmp_smooth",
    "capture_point",
    "capture_velocity_bounds",
    "accel_error",
    "unilateral",
    "friction_cone",
    "effort",
    "stop_press",
    "joint_limits",
]

#: Choices of the ZMP term: the seed's literal indicator, or the smooth distance variant.
ZMP_PENALTIES = ("indicator", "smooth")


class CostWeights(NamedTuple):
    """Weights of the cost terms (traced scalars; units make each term dimensionless).

    Attributes:
      goal: on the squared base position error [1/m^2].
      goal_delta: beyond this distance the goal term grows linearly instead of
        quadratically (pseudo-Huber; ``inf``: plain quadratic) [m]. Bounds the pull of an
        unreachable goal, so that it cannot outweigh the balance terms.
      pitch: on the squared base pitch (free-pitch models) [1/rad^2].
      pitch_rate: on the squared error of the base pitch rate from the pitch-seeking rate
        ``-pitch_gain * pitch`` (free-pitch models) [s^2/rad^2].
      pitch_gain: gain of the pitch-seeking rate [1/s].
      velocity: on the squared error from the goal-seeking base velocity [s^2/m^2].
      accel: on the squared error of the horizontal centre-of-mass acceleration from
        ``-accel_gain (v_com - v*)`` (free-base models; see :func:`accel_error`) [s^4/m^2].
      accel_gain: rate at which that asks the CoM velocity to follow ``v*`` [1/s].
      accel_deadband: acceleration errors below this cost nothing [m/s^2].
      terminal: multiplies the goal, pitch and velocity terms at the last step.
      zmp: on the ZMP term (the seed: 1000).
      capture: on the capture-point term (same shape as the ZMP term; see
        :func:`capture_point`).
      unilateral: on the squared normal-force shortfall below ``fz_min`` [1/N^2].
      friction: on the squared excess of |ft|/fz over ``mu``.
      effort: on the squared torque correction [1/(N m)^2].
      limits: on the squared joint-limit violation (inside a margin) [1/rad^2].
      stop_press: on the squared shortfall of the torque with which a joint resting on its
        stop presses into it (see :func:`stop_press`) [1/(N m)^2].
      stop_margin: the torque beyond the static holding torque with which a joint on its stop
        must press into it [N m].
      fz_min: normal force the foot must keep [N].
      mu: friction coefficient the foot may use (below the plant's, for margin).
      zmp_margin: distance the ZMP keeps from the sole's edges [m].
      capture_margin: distance the capture point keeps from the sole's edges [m] (Task 2's
        :data:`mppi_jax.contact.SUPPORT_MARGIN`, which its reference uses too).
      governor_margin: distance from the sole's edges inside which the reference governor
        keeps the static CoM of the goal it projects (free-pitch base) [m]
        (:mod:`mppi_jax.governor`).
      ref_speed: the speed at which the governor's reference moves towards the projected
        goal [m/s] (``inf``: it jumps there; see :func:`mppi_jax.controller.make_params` for
        the per-model default).
      limit_margin: distance the joints keep from their limits [rad] (also the reference
        governor's joint margin).
      approach_gain: gain of the goal-seeking base velocity ``-k (p - goal)`` [1/s].
      max_speed: cap of the norm of the goal-seeking base velocity [m/s].
      max_speed_x: cap of its horizontal component on a free-pitch base [m/s], applied with
        the capture-point bounds (the component along the ground is what carries the CoM
        towards the sole's edge, where it must be braked; vertical motion barely moves it).
        ``inf`` here; :func:`mppi_jax.controller.default_weights` sets it on a free base.
    """

    goal: jax.Array = 1.0e4
    goal_delta: jax.Array = 0.02
    pitch: jax.Array = 1.0e3
    pitch_rate: jax.Array = 1000.0
    pitch_gain: jax.Array = 4.0
    velocity: jax.Array = 2.0e3
    accel: jax.Array = 500.0
    accel_gain: jax.Array = 10.0
    accel_deadband: jax.Array = 0.3
    terminal: jax.Array = 5.0
    zmp: jax.Array = 1000.0
    capture: jax.Array = 1000.0
    unilateral: jax.Array = 1.0
    friction: jax.Array = 1.0e4
    effort: jax.Array = 0.0
    limits: jax.Array = 1.0e5
    stop_press: jax.Array = 10.0
    stop_margin: jax.Array = 3.0
    fz_min: jax.Array = 15.0
    mu: jax.Array = 0.6
    zmp_margin: jax.Array = 0.01
    capture_margin: jax.Array = SUPPORT_MARGIN
    governor_margin: jax.Array = SUPPORT_MARGIN
    ref_speed: jax.Array = jnp.inf
    limit_margin: jax.Array = 0.05
    approach_gain: jax.Array = 4.0
    max_speed: jax.Array = 0.15
    max_speed_x: jax.Array = jnp.inf


def goal_error(p: jax.Array, goal: jax.Array, delta=jnp.inf) -> jax.Array:
    """Squared distance of the base position from its goal [m^2], pseudo-Huber beyond ``delta``.

    ``2 delta^2 (sqrt(1 + |e|^2 / delta^2) - 1)``: ``|e|^2`` near the goal, ``2 delta |e|``
    far from it (the slope is capped at ``2 delta``, so an unreachable goal cannot outweigh
    the balance terms); ``delta = inf`` gives ``|e|^2`` exactly. On the Euclidean norm, so
    that far away it still ranks by the distance Task 2's reference minimises.
    """
    e2 = la.small_sum(jnp.square(p - goal))
    d2 = jnp.square(jnp.where(jnp.isfinite(delta), delta, 1.0))
    huber = 2.0 * d2 * (jnp.sqrt(1.0 + e2 / d2) - 1.0)
    return jnp.where(jnp.isfinite(delta), huber, e2)


def velocity_error(p, v, goal, gain, max_speed, x_lo=-jnp.inf, x_hi=jnp.inf) -> jax.Array:
    """Squared error of the base velocity from a goal-seeking velocity field [m^2/s^2].

    The field ``v*`` (:func:`goal_velocity`) makes a short horizon see where the base should
    head: over 25 ms a torque changes the base velocity far more than its position, so a
    position-only cost barely ranks the samples.
    """
    return la.small_sum(jnp.square(v - goal_velocity(p, goal, gain, max_speed, x_lo, x_hi)))


def goal_velocity(p, goal, gain, max_speed, x_lo=-jnp.inf, x_hi=jnp.inf) -> jax.Array:
    """The goal-seeking velocity ``v* = -gain (p - goal)``, its norm capped at ``max_speed``.

    The cap keeps the direction of ``-(p - goal)``, so that where the base cannot go on
    towards an unreachable goal, what is left of ``v*`` along the edge of the reachable set
    vanishes where the Euclidean distance to the goal is least (Task 2's closest point); a
    per-component cap would point elsewhere and bias where the base settles.
    ``x_lo <= v*_x <= x_hi`` (the balance bounds of :func:`capture_velocity_bounds`, on a free
    base) clips the x component and scales the other one by as much, so that at the edge of
    balance the field asks for no motion at all (rather than a sideways pull).
    """
    v = -gain * (p - goal)
    n = jnp.sqrt(la.small_sum(jnp.square(v)))
    v = v * jnp.minimum(1.0, max_speed / jnp.maximum(n, 1e-12))
    vx = jnp.clip(v[0], x_lo, x_hi)
    safe = jnp.where(jnp.abs(v[0]) > 1e-12, v[0], 1.0)
    ratio = jnp.where(vx != v[0], jnp.clip(vx / safe, 0.0, 1.0), 1.0)
    return jnp.concatenate([vx[None], v[1:] * ratio])


def zmp_indicator(distance: jax.Array, margin=0.0) -> jax.Array:
    """The seed's term: 1 if the ZMP is outside the support region (shrunk by ``margin``)."""
    return (distance + margin > 0).astype(distance.dtype)


def zmp_smooth(distance: jax.Array, margin=0.0) -> jax.Array:
    """Distance-based ZMP term: 0 well inside, then 1 per centimetre beyond ``-margin``.

    Unlike the indicator it ranks samples that all violate (less is better), and with a
    margin it starts to push back before the edge is reached.
    """
    return jnp.maximum(distance + margin, 0.0) / 0.01


def capture_point(com: jax.Array, com_vel: jax.Array, ground_z, gravity=9.81) -> jax.Array:
    """Instantaneous capture point ``x + v / omega``, ``omega = sqrt(g / h)`` [m] (world x).

    The divergent component of the linear inverted pendulum: while it lies over the support
    region the robot can still come to rest over its foot with the ZMP inside the sole. A
    short horizon (T = 5 steps, 25 ms) cannot see a fall that takes a second to develop, but
    it sees the capture point leave the sole at once; penalising that is what keeps a free
    base from running past the toe or heel.
    """
    h = jnp.maximum(com[2] - ground_z, 1e-3)
    return com[0] + com_vel[0] / jnp.sqrt(gravity / h)


def capture_velocity_bounds(com, x_lo, x_hi, ground_z, gravity=9.81):
    """Bounds ``(lo, hi)`` on the horizontal velocity that keep the capture point inside.

    ``com_x + v / omega`` inside ``[x_lo, x_hi]`` (world x) for ``v`` in
    ``[omega (x_lo - com_x), omega (x_hi - com_x)]``: a goal-seeking velocity clipped to these
    asks for no motion once the centre of mass is at the edge of the (shrunk) support region,
    and for motion back when it is past it, instead of pulling the base on towards a goal
    beyond it.
    """
    h = jnp.maximum(com[2] - ground_z, 1e-3)
    omega = jnp.sqrt(gravity / h)
    return omega * (x_lo - com[0]), omega * (x_hi - com[0])


def accel_error(a, v, v_star, gain, deadband=0.0) -> jax.Array:
    """Squared error of an acceleration from ``-gain (v - v_star)`` [m^2/s^4].

    One derivative further than :func:`velocity_error`, for the same reason: the horizontal
    acceleration of the centre of mass is the contact force over the mass, which a torque
    changes at once, while over a 25 ms horizon the ankle torque that balances a free base
    barely moves its velocity (noise on the hip, which swings the light torso, then ranks
    the samples instead). Asking the CoM to brake towards ``v*`` (the balance-bounded
    goal-seeking velocity) is what a capture-point controller does through the ZMP. Errors
    within ``deadband`` cost nothing, so that the term brakes a drift without locking the
    coupled motions the other joints need (the knee's, say, when the base goes down).
    """
    return jnp.square(jnp.maximum(jnp.abs(a + gain * (v - v_star)) - deadband, 0.0))


def unilateral(fz: jax.Array, fz_min) -> jax.Array:
    """Squared shortfall of the normal force below ``fz_min`` [N^2] (contact must push)."""
    return jnp.square(jnp.maximum(fz_min - fz, 0.0))


def friction_cone(ratio: jax.Array, mu) -> jax.Array:
    """Squared excess of the friction ratio ``|ft| / fz`` over ``mu``."""
    return jnp.square(jnp.maximum(ratio - mu, 0.0))


def stop_press(u, side, margin) -> jax.Array:
    """Squared shortfall of the press of joints on a stop [(N m)^2].

    ``side`` is +1 for a joint on its lower stop, -1 on its upper stop, 0 otherwise; ``u`` the
    torque correction about the static holding torque. A model that holds such a joint still
    (a bilateral constraint) cannot tell the joint's torque from the stop's reaction, since
    both act on the same dof; the plant's stop is unilateral and lets go as soon as the
    torque stops pushing into it. This asks for ``-4 margin <= side * u <= -margin``:
    pressing at least ``margin`` harder than the holding torque, and not so much harder that
    the mean correction wanders off towards the torque limit (inside the band the cost is 0,
    the stop carries the difference).
    """
    s = side * u
    short = jnp.maximum(s + margin, 0.0)
    excess = jnp.maximum(-s - 4.0 * margin, 0.0)
    return la.small_sum((jnp.square(short) + jnp.square(excess)) * jnp.abs(side))


def effort(tau: jax.Array) -> jax.Array:
    """Squared torque [(N m)^2]."""
    return la.small_sum(jnp.square(tau))


def joint_limits(q: jax.Array, lo: jax.Array, hi: jax.Array, margin) -> jax.Array:
    """Squared violation of joint limits shrunk by ``margin`` [rad^2]; 0 for no limit."""
    below = jnp.maximum(lo + margin - q, 0.0)
    above = jnp.maximum(q - (hi - margin), 0.0)
    return la.small_sum(
        jnp.square(jnp.where(jnp.isfinite(lo), below, 0.0))
        + jnp.square(jnp.where(jnp.isfinite(hi), above, 0.0))
    )
