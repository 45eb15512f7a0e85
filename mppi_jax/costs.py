"""Composable, pure cost terms for whole-body MPPI.

Each term maps the quantities of one rollout step to a non-negative scalar, unweighted: a
task returns its terms by name and its parameters carry one weight per name (traced, so
changing a weight never recompiles; :mod:`mppi_jax.task`). The seed
poster's cost (its Eq 2) is ``goal error + 1000 * 1[ZMP outside the support region]``:
:func:`zmp_indicator` is that literal term and :func:`zmp_smooth` a distance-based variant
that also ranks samples inside the penalty region (an indicator gives MPPI no preference
among samples that all violate it, nor a margin among those that do not).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mppi_jax import linalg as la

__all__ = [
    "ZMP_PENALTIES",
    "goal_error",
    "velocity_error",
    "goal_velocity",
    "clip_horizontal",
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
    return clip_horizontal(v, x_lo, x_hi)


def clip_horizontal(v: jax.Array, lo, hi) -> jax.Array:
    """``v`` with its x component clipped to ``[lo, hi]`` and the others scaled by as much.

    The direction is kept where the clip bites, so a velocity clipped at the edge of balance
    asks for less motion overall rather than for a sideways pull.
    """
    vx = jnp.clip(v[0], lo, hi)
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


def capture_point(
    com: jax.Array, com_vel: jax.Array, ground_z, gravity=9.81, omega=None
) -> jax.Array:
    """Instantaneous capture point ``x + v / omega``, ``omega = sqrt(g / h)`` [m] (world x).

    ``omega`` given (a nominal pendulum's, as the divergent component of motion is usually
    defined) replaces ``sqrt(g / h)`` of the CoM's height ``h`` above ``ground_z``: with the
    height's own, a sample that lets the centre of mass drop moves its capture point
    towards it without braking anything.

    The divergent component of the linear inverted pendulum: while it lies over the support
    region the robot can still come to rest over its foot with the ZMP inside the sole. A
    short horizon (T = 5 steps, 25 ms) cannot see a fall that takes a second to develop, but
    it sees the capture point leave the sole at once; penalising that is what keeps a free
    base from running past the toe or heel.
    """
    if omega is None:
        omega = jnp.sqrt(gravity / jnp.maximum(com[2] - ground_z, 1e-3))
    return com[0] + com_vel[0] / omega


def capture_velocity_bounds(com, x_lo, x_hi, ground_z, gravity=9.81, omega=None):
    """Bounds ``(lo, hi)`` on the horizontal velocity that keep the capture point inside.

    ``com_x + v / omega`` inside ``[x_lo, x_hi]`` (world x) for ``v`` in
    ``[omega (x_lo - com_x), omega (x_hi - com_x)]``: a goal-seeking velocity clipped to these
    asks for no motion once the centre of mass is at the edge of the (shrunk) support region,
    and for motion back when it is past it, instead of pulling the base on towards a goal
    beyond it. ``omega`` as in :func:`capture_point`.
    """
    if omega is None:
        omega = jnp.sqrt(gravity / jnp.maximum(com[2] - ground_z, 1e-3))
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
