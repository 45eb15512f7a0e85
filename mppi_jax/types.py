"""The shared data types of the library, in one module (no module imports another back for a type).

NamedTuples of arrays: pytrees that jit, vmap and scan carry as they are.
"""

from __future__ import annotations

from typing import NamedTuple

import jax

__all__ = ["State", "RigidBodyTerms", "ContactDynamics"]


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
