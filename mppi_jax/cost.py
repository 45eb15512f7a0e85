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

__all__ = [
    "CostWeights",
    "ZMP_PENALTIES",
    "goal_error",
    "velocity_error",
    "zmp_indicator",
    "zmp_smooth",
    "capture_point",
    "unilateral",
    "friction_cone",
    "effort",
    "joint_limits",
]

#: Choices of the ZMP term: the seed's literal indicator, or the smooth distance variant.
ZMP_PENALTIES = ("indicator", "smooth")


class CostWeights(NamedTuple):
    """Weights of the cost terms (traced scalars; units make each term dimensionless).

    Attributes:
      goal: on the squared base position error [1/m^2].
      pitch: on the squared base pitch (free-pitch models) [1/rad^2].
      velocity: on the squared error from the goal-seeking base velocity [s^2/m^2].
      terminal: multiplies the goal, pitch and velocity terms at the last step.
      zmp: on the ZMP term (the seed: 1000).
      capture: on the capture-point term (same shape as the ZMP term; see
        :func:`capture_point`).
      unilateral: on the squared normal-force shortfall below ``fz_min`` [1/N^2].
      friction: on the squared excess of |ft|/fz over ``mu``.
      effort: on the squared torque correction [1/(N m)^2].
      limits: on the squared joint-limit violation (inside a margin) [1/rad^2].
      fz_min: normal force the foot must keep [N].
      mu: friction coefficient the foot may use (below the plant's, for margin).
      zmp_margin: distance the ZMP keeps from the sole's edges [m].
      capture_margin: distance the capture point keeps from the sole's edges [m].
      limit_margin: distance the joints keep from their limits [rad].
      approach_gain: gain of the goal-seeking base velocity ``-k (p - goal)`` [1/s].
      max_speed: cap of each component of the goal-seeking base velocity [m/s].
    """

    goal: jax.Array = 1.0e4
    pitch: jax.Array = 1.0e3
    velocity: jax.Array = 2.0e3
    terminal: jax.Array = 5.0
    zmp: jax.Array = 1000.0
    capture: jax.Array = 1000.0
    unilateral: jax.Array = 1.0
    friction: jax.Array = 1.0e4
    effort: jax.Array = 0.0
    limits: jax.Array = 1.0e5
    fz_min: jax.Array = 15.0
    mu: jax.Array = 0.6
    zmp_margin: jax.Array = 0.01
    capture_margin: jax.Array = 0.05
    limit_margin: jax.Array = 0.05
    approach_gain: jax.Array = 4.0
    max_speed: jax.Array = 0.15


def goal_error(p: jax.Array, goal: jax.Array) -> jax.Array:
    """Squared distance of the base position from its goal [m^2]."""
    return jnp.sum(jnp.square(p - goal))


def velocity_error(p, v, goal, gain, max_speed) -> jax.Array:
    """Squared error of the base velocity from a goal-seeking velocity field [m^2/s^2].

    The field ``v* = -gain (p - goal)``, each component capped at ``max_speed``, makes a short
    horizon see where the base should head: over 25 ms a torque changes the base velocity far
    more than its position, so a position-only cost barely ranks the samples. The cap is per
    component so that a direction that cannot be followed (an unreachable goal's radial part)
    does not shrink the one that can (sliding along the edge of the reachable set).
    """
    v_star = jnp.clip(-gain * (p - goal), -max_speed, max_speed)
    return jnp.sum(jnp.square(v - v_star))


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


def unilateral(fz: jax.Array, fz_min) -> jax.Array:
    """Squared shortfall of the normal force below ``fz_min`` [N^2] (contact must push)."""
    return jnp.square(jnp.maximum(fz_min - fz, 0.0))


def friction_cone(ratio: jax.Array, mu) -> jax.Array:
    """Squared excess of the friction ratio ``|ft| / fz`` over ``mu``."""
    return jnp.square(jnp.maximum(ratio - mu, 0.0))


def effort(tau: jax.Array) -> jax.Array:
    """Squared torque [(N m)^2]."""
    return jnp.sum(jnp.square(tau))


def joint_limits(q: jax.Array, lo: jax.Array, hi: jax.Array, margin) -> jax.Array:
    """Squared violation of joint limits shrunk by ``margin`` [rad^2]; 0 for no limit."""
    below = jnp.maximum(lo + margin - q, 0.0)
    above = jnp.maximum(q - (hi - margin), 0.0)
    return jnp.sum(
        jnp.square(jnp.where(jnp.isfinite(lo), below, 0.0))
        + jnp.square(jnp.where(jnp.isfinite(hi), above, 0.0))
    )
