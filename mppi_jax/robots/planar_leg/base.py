"""Where a planar leg's floating base is, in its coordinates: the one place that knows.

A planar leg's base moves on slide joints along world x and z, with an optional pitch
hinge about y (the free-pitch leg; on the rail leg the pitch is held). Everything else of
this family (tasks, defaults, governor, reference) reads the base through this module.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mppi_jax.robot import Robot, joint_chain

__all__ = [
    "PlanarBase",
    "planar_base",
    "base_xz",
    "base_state",
    "flat_ankle",
    "leg_joints",
    "stance_pose",
    "why_not_planar_leg",
]


class PlanarBase(NamedTuple):
    """The floating base of a planar leg (static).

    Attributes:
      x, z: dof indices (and position addresses) of the base slides along world x and z.
      pitch: dof index of the base pitch hinge, or -1 if the pitch is held.
      pitch_sign: +1 if that hinge turns about +y, -1 about -y (the world pitch about +y is
        ``pitch_sign x q[pitch]``).
      origin: world ``(x, z)`` of the base body when its slides' positions are zero (a slide's
        ``ref`` is where the body sits at the model's own position: ``origin + ref``).
      pitch0: the base's world pitch at the stance keyframe [rad] (0 on the shipped legs; a
        hopper whose knee bends the way its hip does stands with its torso leaning). The
        family's pitch is measured from it (:func:`base_state`).
    """

    x: int
    z: int
    pitch: int
    origin: tuple[float, float]
    pitch_sign: float = 1.0
    pitch0: float = 0.0

    @property
    def free_pitch(self) -> bool:
        """Whether the base pitch is free.

        Then the ground is the only support, the ZMP is tied to the centre of mass's motion,
        and the balance terms apply.
        """
        return self.pitch >= 0


def _find(robot: Robot) -> dict:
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
        elif kind == int(mujoco.mjtJoint.mjJNT_HINGE) and np.allclose(np.abs(axis), [0, 1, 0]):
            found["pitch"] = dof
            found["pitch_sign"] = float(np.sign(axis[1]))
    return found


def why_not_planar_leg(robot: Robot) -> list[str]:
    """Why ``robot`` is not a planar leg of this family (empty if it is one)."""
    found = _find(robot)
    why = []
    if "x" not in found or "z" not in found:
        why.append(
            f"the base needs slide joints along world x and z among the unactuated dofs "
            f"{robot.base_dofs}; found {sorted(found)}"
        )
    if robot.nq != robot.nv:
        why.append("the joints must be hinges and slides (nq == nv)")
    return why


def planar_base(robot: Robot) -> PlanarBase:
    """Finds the base slides (x, z) and the optional pitch hinge among the unactuated dofs.

    Raises:
      ValueError: if the model's base is not a planar x-z slide pair (with optional pitch).
    """
    why = why_not_planar_leg(robot)
    if why:
        raise ValueError(f"{robot.name}: not a planar leg: {'; '.join(why)}.")
    found = _find(robot)
    m = robot.mj_model
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)  # at qpos0: each slide at its ref (0 unless the model sets one)
    body = int(m.jnt_bodyid[m.dof_jntid[found["x"]]])
    ref = [float(m.qpos0[m.jnt_qposadr[m.dof_jntid[found[k]]]]) for k in ("x", "z")]
    pitch = found.get("pitch", -1)
    sign = found.get("pitch_sign", 1.0)
    return PlanarBase(
        x=found["x"],
        z=found["z"],
        pitch=pitch,
        origin=(float(d.xpos[body][0]) - ref[0], float(d.xpos[body][2]) - ref[1]),
        pitch_sign=sign,
        pitch0=sign * float(robot.q0[pitch]) if pitch >= 0 else 0.0,
    )


def base_xz(base: PlanarBase, q):
    """World ``(x, z)`` of the base for positions ``q`` ``(..., nq)`` -> ``(..., 2)`` [m].

    NumPy in, NumPy out (host logs); a jax array in, a jax array out (traced code).
    """
    xp = jnp if isinstance(q, jax.Array) else np
    q = q if isinstance(q, jax.Array) else np.asarray(q)
    return xp.stack([q[..., base.x] + base.origin[0], q[..., base.z] + base.origin[1]], axis=-1)


def base_state(base: PlanarBase, q: jax.Array, qd: jax.Array):
    """Base position ``(2,)``, velocity ``(2,)``, pitch and pitch rate of one state (traced).

    The pitch is the world pitch from the stance's (``PlanarBase.pitch0``); it and its rate
    are 0 where the pitch is held.
    """
    p = base_xz(base, q)
    v = jnp.stack([qd[base.x], qd[base.z]])
    zero = jnp.zeros((), q.dtype)
    sign = jnp.asarray(base.pitch_sign, q.dtype)
    pitch = sign * q[base.pitch] - base.pitch0 if base.free_pitch else zero
    pitch_rate = sign * qd[base.pitch] if base.free_pitch else zero
    return p, v, pitch, pitch_rate


def leg_joints(robot: Robot) -> tuple[int, int, int]:
    """The dofs of the leg's (hip, knee, ankle): the last three actuated hinges to the foot.

    Actuated hinges before them on the chain from the base (a waist, say) are held at their
    stance angles by the family's statics (:func:`stance_pose`).

    Raises:
      ValueError: if fewer than three actuated hinges about +-y lead to the foot.
    """
    m = robot.mj_model
    actuated = set(int(i) for i in robot.actuated_dofs)
    chain = joint_chain(m, int(m.site_bodyid[robot.contact_sites[0]]))
    leg = [int(m.jnt_dofadr[j]) for j in chain if int(m.jnt_dofadr[j]) in actuated]
    axes = np.round(m.jnt_axis[m.dof_jntid[leg[-3:]]], 9) if leg else np.zeros((0, 3))
    if len(leg) < 3 or not np.allclose(np.abs(axes), [[0, 1, 0]] * 3):
        raise ValueError(
            f"{robot.name}: a planar leg needs three actuated hinges (hip, knee, ankle) about "
            f"+y or -y on the way to its foot; their axes are {axes.tolist()}."
        )
    return tuple(leg[-3:])


def stance_pose(robot: Robot, base: PlanarBase) -> np.ndarray:
    """The stance keyframe with the base slides at zero: what the statics vary the leg of."""
    q = np.array(robot.q0, dtype=float)
    q[base.x] = 0.0
    q[base.z] = 0.0
    return q


def flat_ankle(robot: Robot, base: PlanarBase):
    """The ankle angle that keeps the foot as flat as at the stance keyframe.

    The foot's world pitch is the signed sum of the hinge angles along the chain (base
    pitch, hip, knee, ankle, and any other hinge, held at its stance angle; each about +y
    or -y), plus fixed offsets; it is flat when that sum equals its value at the stance.
    Returns ``ankle(hip, knee, pitch=None)`` for NumPy or jax numbers, ``pitch`` the world
    pitch of the base (None: the stance's, ``base.pitch0``).

    Raises:
      ValueError: as :func:`leg_joints`.
    """
    m = robot.mj_model
    act = leg_joints(robot)
    s = [float(np.sign(m.jnt_axis[m.dof_jntid[i]][1])) for i in act]
    q0 = robot.q0
    c = sum(si * float(q0[i]) for si, i in zip(s, act))
    if base.free_pitch:  # the base's own pitch at the stance, as a world angle
        c += base.pitch0

    def ankle(hip, knee, pitch=None):
        pitch = base.pitch0 if pitch is None else pitch
        return (c - pitch - s[0] * hip - s[1] * knee) / s[2]

    return ankle
