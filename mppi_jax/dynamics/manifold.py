r"""Positions on their manifold: unit quaternions of free and ball joints, and their integration.

A free joint's position is its world position and a unit quaternion ``(w, x, y, z)``
(7 coordinates) while its velocity is the world linear velocity and the angular velocity in
the joint's child frame (6); a ball joint has the quaternion alone (4 and 3). So ``nq != nv``
and ``q + dt qd`` is not a step: :func:`integrate` moves every quaternion on the unit sphere
by the exponential map, as MuJoCo's ``mj_integratePos`` does::

    quat' = quat (x) exp(omega dt / 2),   exp(r / 2) = (cos(|r| / 2), r / |r| sin(|r| / 2))

and every other coordinate by ``q_i + dt v_i`` (hinges, slides and a free joint's position).
For a robot of hinges and slides only it is exactly ``q + dt qd``.

The quaternion helpers are written out per component (no ``dot`` or gather: the rollout's
steps stay elementwise under ``vmap``), with a series where ``|r|`` is small, so they are
finite and differentiable at zero rotation.

This module reads the robot by its attributes only (``mj_model``, ``rotations``), like
:mod:`mppi_jax.dynamics.mjx_terms`, and imports nothing of the package.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

__all__ = [
    "quat_mul",
    "quat_conj",
    "quat_exp",
    "quat_log",
    "quat_rotate",
    "quat_to_mat",
    "integrate",
    "position_map",
    "normalize_quaternions",
]

#: Below this squared angle [rad^2] the exponential and log maps use their series.
_SMALL = 1e-8


def quat_mul(a: jax.Array, b: jax.Array) -> jax.Array:
    """Hamilton product ``a (x) b`` of quaternions ``(..., 4)`` as ``(w, x, y, z)``."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return jnp.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_conj(a: jax.Array) -> jax.Array:
    """The conjugate (for a unit quaternion: the inverse rotation)."""
    return jnp.concatenate([a[..., :1], -a[..., 1:]], axis=-1)


def quat_exp(r: jax.Array) -> jax.Array:
    """The unit quaternion of the rotation vector ``r`` ``(..., 3)`` (angle ``|r|`` about ``r``)."""
    th2 = r[..., 0] ** 2 + r[..., 1] ** 2 + r[..., 2] ** 2
    small = th2 < _SMALL
    th = jnp.sqrt(jnp.where(small, 1.0, th2))
    w = jnp.where(small, 1.0 - th2 / 8.0, jnp.cos(0.5 * th))
    k = jnp.where(small, 0.5 - th2 / 48.0, jnp.sin(0.5 * th) / th)
    return jnp.concatenate([w[..., None], k[..., None] * r], axis=-1)


def quat_log(a: jax.Array) -> jax.Array:
    """The rotation vector ``(..., 3)`` of the unit quaternion ``a``, angle in ``[0, pi]``.

    ``a`` and ``-a`` are the same rotation: the shorter way round is taken.
    """
    a = jnp.where(a[..., :1] < 0, -a, a)
    v = a[..., 1:]
    s2 = v[..., 0] ** 2 + v[..., 1] ** 2 + v[..., 2] ** 2
    small = s2 < _SMALL
    s = jnp.sqrt(jnp.where(small, 1.0, s2))
    w = a[..., 0]
    # angle = 2 atan2(s, w); r = angle / s * v, with the series 2 / w (1 - s^2 / (3 w^2)).
    k = jnp.where(small, 2.0 / w * (1.0 - s2 / (3.0 * w * w)), 2.0 * jnp.arctan2(s, w) / s)
    return k[..., None] * v


def quat_rotate(a: jax.Array, v: jax.Array) -> jax.Array:
    """``v`` ``(..., 3)`` rotated by the unit quaternion ``a``."""
    u, w = a[..., 1:], a[..., :1]
    t = 2.0 * jnp.cross(u, v)
    return v + w * t + jnp.cross(u, t)


def quat_to_mat(a: jax.Array) -> jax.Array:
    """The rotation matrix ``(3, 3)`` of a unit quaternion ``(4,)``."""
    w, x, y, z = a[0], a[1], a[2], a[3]
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
        ]
    )


def position_map(m: mujoco.MjModel) -> list[tuple[str, int, int, int]]:
    """Segments of ``qpos`` in order: ``("lin", qpos adr, dof adr, n)`` or ``("quat", ...)``.

    ``lin`` segments move by ``dt v``; ``quat`` segments (4 coordinates, 3 dofs) on the
    sphere. Adjacent linear segments whose dofs follow each other are merged.
    """
    out: list[tuple[str, int, int, int]] = []
    for j in range(m.njnt):
        kind, qa, da = int(m.jnt_type[j]), int(m.jnt_qposadr[j]), int(m.jnt_dofadr[j])
        if kind == int(mujoco.mjtJoint.mjJNT_FREE):
            segs = [("lin", qa, da, 3), ("quat", qa + 3, da + 3, 4)]
        elif kind == int(mujoco.mjtJoint.mjJNT_BALL):
            segs = [("quat", qa, da, 4)]
        else:
            segs = [("lin", qa, da, 1)]
        for seg in segs:
            last = out[-1] if out else None
            if (
                seg[0] == "lin"
                and last is not None
                and last[0] == "lin"
                and last[1] + last[3] == seg[1]
                and last[2] + last[3] == seg[2]
            ):
                out[-1] = ("lin", last[1], last[2], last[3] + seg[3])
            else:
                out.append(seg)
    return out


def integrate(robot, q: jax.Array, v: jax.Array, dt) -> jax.Array:
    """The position after moving at velocity ``v`` ``(nv,)`` for ``dt`` from ``q`` ``(nq,)``.

    Quaternions move by the exponential map of their angular velocity (in the child frame)
    and are renormalised; every other coordinate by ``q_i + dt v_i``. For a robot of hinges
    and slides only (``robot.rotations`` empty) this is ``q + dt v`` exactly.
    """
    if not robot.rotations:
        return q + dt * v
    parts = []
    for kind, qa, da, n in position_map(robot.mj_model):
        if kind == "lin":
            parts.append(q[qa : qa + n] + dt * v[da : da + n])
        else:
            quat = quat_mul(q[qa : qa + 4], quat_exp(dt * v[da : da + 3]))
            norm = jnp.sqrt(quat[0] ** 2 + quat[1] ** 2 + quat[2] ** 2 + quat[3] ** 2)
            parts.append(quat / norm)
    return jnp.concatenate(parts)


def normalize_quaternions(robot, q: np.ndarray) -> np.ndarray:
    """``q`` (host) with every quaternion of ``robot.rotations`` scaled to unit length."""
    q = np.array(q, dtype=float)
    for adr, _ in robot.rotations:
        q[adr : adr + 4] /= np.linalg.norm(q[adr : adr + 4])
    return q
