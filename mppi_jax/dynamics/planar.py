r"""Closed-form rigid-body terms of planar kinematic trees: a fast path beside MJX.

A *planar tree* is a MuJoCo model whose bodies all move in the world x-z plane: every joint
is a slide along an axis in that plane or a hinge about the y axis, and every body and
contact site is turned, relative to its parent, about y only. Both shipped legs are planar
trees, as is any planar walker built the same way (more links, more legs, more contact sites).
For such a model the quantities of Eq 3 have short closed forms in a handful of scalars per
body, (x, z, angle), instead of MJX's general spatial algebra over 6-vectors and 3x3
rotations, whose gathers and scatters over the body tree XLA fuses poorly:

- a point ``r`` carried by body ``b`` has the Jacobian column ``(a_x, a_z)`` for a slide of
  world axis ``a``, and ``s (r_z - p_z, -(r_x - p_x))`` for a hinge of sign ``s`` (axis
  ``s * y``) through the point ``p``; the angular row holds ``s`` for each hinge;
- ``M = sum_b m_b Jv_b^T Jv_b + I_b Jw_b^T Jw_b + diag(armature)``, ``I_b`` the body's
  inertia about the world y axis (unchanged by turns about y);
- ``h = sum_b m_b Jv_b^T (Jvdot_b qd - g) + damping qd + stiffness (q - springref)``:
  Kane's equations; the angular rows ``Jw`` are constant in a planar tree, so rotation adds
  no velocity-product term (and ``w x I w`` is normal to the plane, outside every joint's
  motion);
- ``Jdot qd`` of a point: for a hinge ``s (v_r,z - v_p,z, -(v_r,x - v_p,x)) qd_j``, for a slide
  ``w (a_z, -a_x) qd_j`` with ``w`` the angular velocity of the frame the slide is mounted on.

Every quantity is then a few hundred scalar multiply-adds, elementwise over a vmapped batch,
which XLA fuses into a few loops (on a CPU and on a GPU). :func:`describe` decides whether a
model qualifies and :func:`why_not_planar` says why not; :func:`mppi_jax.load_robot` stores the
description as ``Robot.planar_tree`` and picks this path (``Robot.terms == "planar"``) for the
models that qualify, :mod:`mppi_jax.dynamics.mjx_terms` for the others. ``tests/test_planar.py``
checks it against MJX and MuJoCo's C engine to rounding.

:func:`terms_and_frames` and :func:`com_and_frames` have the signatures of their MJX
counterparts in :mod:`mppi_jax.dynamics.mjx_terms`. Their ``robot`` is a
:class:`mppi_jax.robot.Robot`, read by its attributes only: this module imports nothing from
the rest of the package but :mod:`mppi_jax.types`, since :mod:`mppi_jax.robot` imports it.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import mujoco
import numpy as np

from mppi_jax.types import RigidBodyTerms

__all__ = [
    "PlanarTree",
    "describe",
    "why_not_planar",
    "terms_and_frames",
    "com_and_frames",
]

_TOL = 1e-9


@dataclasses.dataclass(frozen=True)
class _Joint:
    kind: str  # "slide" or "hinge"
    dof: int
    qadr: int
    pos: tuple[float, float, float]  # anchor in the body frame
    axis: tuple[float, float]  # slide: (x, z) in the body frame; hinge: (sign, 0)
    qpos0: float


@dataclasses.dataclass(frozen=True)
class _Body:
    parent: int
    pos: tuple[float, float, float]  # in the parent frame
    angle: float  # turn about y relative to the parent
    joints: tuple[int, ...]
    mass: float
    ipos: tuple[float, float, float]  # CoM in the body frame
    iyy: float  # inertia about y through the CoM


@dataclasses.dataclass(frozen=True)
class PlanarTree:
    """The static description of a planar tree (Python numbers only; built by :func:`describe`).

    Attributes:
      joints: per joint (MuJoCo order) its kind, dof, position address, anchor, axis, qpos0.
      bodies: per body (index 0 is the world) its parent, placement, joints and inertia.
      sites: per contact site ``(body, position in the body frame, angle about y)``.
      gravity: world gravity ``(gx, gy, gz)``.
      armature, damping, stiffness, springref: per dof (springref per position).
    """

    joints: tuple[_Joint, ...]
    bodies: tuple[_Body, ...]
    sites: tuple[tuple[int, tuple[float, float, float], float], ...]
    gravity: tuple[float, float, float]
    armature: tuple[float, ...]
    damping: tuple[float, ...]
    stiffness: tuple[float, ...]
    springref: tuple[float, ...]


def _y_angle(quat) -> float | None:
    """The angle of a unit quaternion that turns about y only, else None."""
    w, x, y, z = (float(v) for v in quat)
    if abs(x) > _TOL or abs(z) > _TOL:
        return None
    return 2.0 * float(np.arctan2(y, w))


def why_not_planar(m: mujoco.MjModel, sites=()) -> list[str]:
    """Why ``m`` is not a planar tree (empty if it is one), for the contact ``sites`` given."""
    why = []
    if m.ntendon or m.nflex or m.nmocap:
        why.append("tendons, flexes or mocap bodies")
    if np.any(m.body_gravcomp != 0):
        why.append("gravity compensation (body_gravcomp)")
    if m.opt.density != 0 or m.opt.viscosity != 0 or np.any(m.opt.wind != 0):
        why.append("fluid forces (density, viscosity or wind)")
    off = int(m.opt.disableflags)
    for flag in ("mjDSBL_GRAVITY", "mjDSBL_SPRING", "mjDSBL_DAMPER"):
        if off & int(getattr(mujoco.mjtDisableBit, flag)):
            why.append(f"{flag} is set (the closed forms always apply gravity, springs, dampers)")
    for j in range(m.njnt):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"#{j}"
        t = int(m.jnt_type[j])
        ax = np.asarray(m.jnt_axis[j], float)
        if t == mujoco.mjtJoint.mjJNT_HINGE:
            if abs(ax[0]) > _TOL or abs(ax[2]) > _TOL:
                why.append(f"hinge {name} turns about {ax.tolist()}, not the y axis")
        elif t == mujoco.mjtJoint.mjJNT_SLIDE:
            if abs(ax[1]) > _TOL:
                why.append(f"slide {name} moves along {ax.tolist()}, out of the x-z plane")
        else:
            why.append(f"joint {name} is a free or ball joint")
    for b in range(1, m.nbody):
        if _y_angle(m.body_quat[b]) is None:
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or f"#{b}"
            why.append(f"body {name} is turned about an axis other than y")
    for s in sites:
        if _y_angle(m.site_quat[s]) is None:
            why.append(f"site #{s} is turned about an axis other than y")
    return why


def describe(m: mujoco.MjModel, sites=()) -> PlanarTree | None:
    """The :class:`PlanarTree` of ``m`` with the given contact ``sites``, or None if not planar."""
    if why_not_planar(m, sites):
        return None
    joints = []
    for j in range(m.njnt):
        ax = np.asarray(m.jnt_axis[j], float)
        ax = ax / np.linalg.norm(ax)
        hinge = int(m.jnt_type[j]) == mujoco.mjtJoint.mjJNT_HINGE
        joints.append(
            _Joint(
                kind="hinge" if hinge else "slide",
                dof=int(m.jnt_dofadr[j]),
                qadr=int(m.jnt_qposadr[j]),
                pos=tuple(float(v) for v in m.jnt_pos[j]),
                axis=(float(np.sign(ax[1])), 0.0) if hinge else (float(ax[0]), float(ax[2])),
                qpos0=float(m.qpos0[m.jnt_qposadr[j]]),
            )
        )
    bodies = [_Body(-1, (0.0, 0.0, 0.0), 0.0, (), 0.0, (0.0, 0.0, 0.0), 0.0)]
    for b in range(1, m.nbody):
        # Inertia about the body's y axis: the y-y entry of the inertia tensor in the body frame.
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, m.body_iquat[b])
        R = R.reshape(3, 3)
        iyy = float((R @ np.diag(m.body_inertia[b]) @ R.T)[1, 1])
        first, n = int(m.body_jntadr[b]), int(m.body_jntnum[b])
        bodies.append(
            _Body(
                parent=int(m.body_parentid[b]),
                pos=tuple(float(v) for v in m.body_pos[b]),
                angle=_y_angle(m.body_quat[b]),
                joints=tuple(range(first, first + n)) if n > 0 else (),
                mass=float(m.body_mass[b]),
                ipos=tuple(float(v) for v in m.body_ipos[b]),
                iyy=iyy,
            )
        )
    site_info = tuple(
        (int(m.site_bodyid[s]), tuple(float(v) for v in m.site_pos[s]), _y_angle(m.site_quat[s]))
        for s in sites
    )
    return PlanarTree(
        joints=tuple(joints),
        bodies=tuple(bodies),
        sites=site_info,
        gravity=tuple(float(v) for v in m.opt.gravity),
        armature=tuple(float(v) for v in m.dof_armature),
        damping=tuple(float(v) for v in m.dof_damping),
        stiffness=tuple(float(m.jnt_stiffness[m.dof_jntid[i]]) for i in range(m.nv)),
        springref=tuple(float(v) for v in m.qpos_spring),
    )


# ----------------------------------------------------------------------------- kinematics
# A frame is (x, y, z, c, s, angle): origin, cos and sin of its turn about y, and the
# index list of the joints (in order) whose motion moves it. Rotation about y by angle a maps
# a local (u, v, w) to (c u + s w, v, -s u + c w).


def _rot(c, s, p):
    u, v, w = p
    return (c * u + s * w, v, -s * u + c * w)


class _Kin:
    """Positions and Jacobians of the tree at ``q`` (traced scalars; structure in Python)."""

    def __init__(self, tree: PlanarTree, q, nv: int):
        self.tree, self.nv = tree, nv
        zero = jnp.zeros((), q.dtype)
        self.zero = zero
        # Per joint: the world anchor (hinge) or axis (slide) at q, and the joints before it.
        self.anchor, self.axis, self.before = {}, {}, {}
        frames = {0: ((zero, zero, zero), 0.0, ())}  # body -> (origin, angle, chain)
        for b, body in enumerate(tree.bodies):
            if b == 0:
                continue
            (px, py, pz), pa, chain = frames[body.parent]
            c, s = jnp.cos(pa), jnp.sin(pa)
            d = _rot(c, s, body.pos)
            o = (px + d[0], py + d[1], pz + d[2])
            a = pa + body.angle
            for j in body.joints:
                jt = tree.joints[j]
                c, s = jnp.cos(a), jnp.sin(a)
                d = _rot(c, s, jt.pos)
                anchor = (o[0] + d[0], o[1] + d[1], o[2] + d[2])
                self.before[j] = chain
                qj = q[jt.qadr] - jt.qpos0
                if jt.kind == "hinge":
                    self.anchor[j] = anchor
                    a = a + jt.axis[0] * qj
                    c, s = jnp.cos(a), jnp.sin(a)
                    d = _rot(c, s, jt.pos)
                    o = (anchor[0] - d[0], anchor[1] - d[1], anchor[2] - d[2])
                else:
                    ax = _rot(c, s, (jt.axis[0], 0.0, jt.axis[1]))
                    self.axis[j] = (ax[0], ax[2])
                    o = (o[0] + ax[0] * qj, o[1], o[2] + ax[2] * qj)
                chain = chain + (j,)
            frames[b] = (o, a, chain)
        self.frames = frames

    def point(self, b: int, local):
        """World position of a point fixed in body ``b`` at ``local``, and the body's angle."""
        (px, py, pz), a, _ = self.frames[b]
        d = _rot(jnp.cos(a), jnp.sin(a), local)
        return (px + d[0], py + d[1], pz + d[2]), a

    def columns(self, r, chain):
        """Jacobian columns ``{dof: (vx, vz, w)}`` of the world point ``r`` moved by ``chain``."""
        cols = {}
        for j in chain:
            jt = self.tree.joints[j]
            if jt.kind == "hinge":
                p, sg = self.anchor[j], jt.axis[0]
                cols[jt.dof] = (sg * (r[2] - p[2]), -sg * (r[0] - p[0]), sg)
            else:
                ax = self.axis[j]
                cols[jt.dof] = (ax[0], ax[1], 0.0)
        return cols

    def velocity(self, cols, qd):
        vx = sum((c[0] * qd[i] for i, c in cols.items()), self.zero)
        vz = sum((c[1] * qd[i] for i, c in cols.items()), self.zero)
        w = sum((c[2] * qd[i] for i, c in cols.items() if c[2] != 0.0), self.zero)
        return vx, vz, w

    def joint_rates(self, qd):
        """Per joint at ``qd``: a hinge's anchor velocity, a slide's frame angular velocity.

        A hinge gets ``(vx, vz, w)`` of its anchor; a slide the angular velocity of the frame
        it is mounted on (its axis turns with it).
        """
        rates = {}
        for j, jt in enumerate(self.tree.joints):
            if jt.kind == "hinge":
                rates[j] = self.velocity(self.columns(self.anchor[j], self.before[j]), qd)
            else:
                rates[j] = self.velocity(self.columns((0.0, 0.0, 0.0), self.before[j]), qd)[2]
        return rates

    def motion(self, r, chain, qd, rates):
        """Jacobian columns, velocity and ``Jdot qd`` of the world point ``r`` moved by ``chain``.

        Returns ``(cols, (vx, vz, w), (ax, az))``, the last the acceleration at ``qdd = 0``;
        ``rates`` from :meth:`joint_rates` at the same ``qd``.
        """
        cols = self.columns(r, chain)
        vr = self.velocity(cols, qd)
        ax = az = self.zero
        for j in chain:
            jt = self.tree.joints[j]
            qdj = qd[jt.dof]
            if jt.kind == "hinge":
                sg, vp = jt.axis[0], rates[j]
                ax = ax + sg * (vr[1] - vp[1]) * qdj
                az = az - sg * (vr[0] - vp[0]) * qdj
            else:
                w, a = rates[j], self.axis[j]
                ax = ax + w * a[1] * qdj
                az = az - w * a[0] * qdj
        return cols, vr, (ax, az)


def _dense(cols, nv, zero):
    """``(3, nv)`` Jacobian (rows vx, vz, w) from sparse columns."""
    rows = [[zero] * nv for _ in range(3)]
    for i, c in cols.items():
        for k in range(3):
            rows[k][i] = c[k] if not isinstance(c[k], float) else jnp.asarray(c[k], zero.dtype)
    return jnp.stack([jnp.stack(r) for r in rows])


def _site_frame(pos, angle, dtype):
    c, s = jnp.cos(angle), jnp.sin(angle)
    one, zero = jnp.ones((), dtype), jnp.zeros((), dtype)
    R = jnp.stack([jnp.stack([c, zero, s]), jnp.stack([zero, one, zero]), jnp.stack([-s, zero, c])])
    return jnp.stack([pos[0], pos[1], pos[2]]).astype(dtype), R.astype(dtype)


def _tree(robot) -> PlanarTree:
    """The robot's tree: stored at load (``terms == "planar"``), else described now."""
    tree = robot.planar_tree
    if tree is None:
        tree = describe(robot.mj_model, robot.contact_sites)
    if tree is None:
        why = "; ".join(why_not_planar(robot.mj_model, robot.contact_sites))
        raise ValueError(f"{robot.name} is not a planar tree ({why}): use the MJX path.")
    return tree


def com_and_frames(robot, q):
    """The whole-body centre of mass ``(3,)`` and the contact frames at ``q`` (positions only)."""
    tree = _tree(robot)
    kin = _Kin(tree, q, robot.nv)
    com, mass = [kin.zero] * 3, 0.0
    for b, body in enumerate(tree.bodies):
        if b == 0 or body.mass == 0.0:
            continue
        r, _ = kin.point(b, body.ipos)
        com = [c + body.mass * x for c, x in zip(com, r)]
        mass += body.mass
    out = []
    for b, local, angle in tree.sites:
        r, a = kin.point(b, local)
        out.append(_site_frame(r, a + angle, q.dtype))
    return jnp.stack(com).astype(q.dtype) / (mass if mass > 0 else 1.0), tuple(out)


def terms_and_frames(robot, q, qd):
    """The :class:`mppi_jax.types.RigidBodyTerms` and the contact frames at ``(q, qd)``."""
    tree = _tree(robot)
    nv, dtype = robot.nv, q.dtype
    kin = _Kin(tree, q, nv)
    rates = kin.joint_rates(qd)
    zero = kin.zero
    gx, _, gz = tree.gravity
    M = [[zero] * nv for _ in range(nv)]
    h = [zero] * nv
    mass_total = 0.0
    com = [zero, zero, zero]
    com_vel = [zero, zero]
    for b, body in enumerate(tree.bodies):
        if b == 0 or body.mass == 0.0 and body.iyy == 0.0:
            continue
        r, _ = kin.point(b, body.ipos)
        cols, v, (ax, az) = kin.motion(r, kin.frames[b][2], qd, rates)
        dofs = sorted(cols)
        fx, fz = body.mass * (ax - gx), body.mass * (az - gz)
        for i in dofs:
            ci = cols[i]
            h[i] = h[i] + ci[0] * fx + ci[1] * fz
            for k in dofs:
                if k < i:
                    continue
                ck = cols[k]
                term = body.mass * (ci[0] * ck[0] + ci[1] * ck[1])
                if ci[2] != 0.0 and ck[2] != 0.0:
                    term = term + body.iyy * ci[2] * ck[2]
                M[i][k] = M[i][k] + term
        mass_total += body.mass
        for k in range(3):
            com[k] = com[k] + body.mass * r[k]
        com_vel[0] = com_vel[0] + body.mass * v[0]
        com_vel[1] = com_vel[1] + body.mass * v[1]
    for i in range(nv):
        M[i][i] = M[i][i] + tree.armature[i]
        for k in range(i):
            M[i][k] = M[k][i]
    for j in tree.joints:
        i = j.dof
        if tree.damping[i]:
            h[i] = h[i] + tree.damping[i] * qd[i]
        if tree.stiffness[i]:
            h[i] = h[i] + tree.stiffness[i] * (q[j.qadr] - tree.springref[j.qadr])
    M = jnp.stack([jnp.stack([jnp.asarray(x, dtype) for x in row]) for row in M])
    h = jnp.stack([jnp.asarray(x, dtype) for x in h])
    # Contact sites: 6-row Jacobians (vx, vy, vz, wx, wy, wz), rows as robot.contact_rows.
    J_rows, Jd_rows, site_frames = [], [], []
    for (b, local, angle), sel in zip(tree.sites, robot.contact_rows):
        r, a = kin.point(b, local)
        cols, _, (bx, bz) = kin.motion(r, kin.frames[b][2], qd, rates)
        J3 = _dense(cols, nv, zero)  # vx, vz, w
        zrow = jnp.zeros((nv,), dtype)
        # Rows picked in Python (a static selection), not by indexing with an array: a
        # gather is a kernel of its own on a GPU.
        J6 = [J3[0], zrow, J3[1], zrow, J3[2], zrow]
        Jd6 = [bx, zero, bz, zero, zero, zero]
        J_rows.append(jnp.stack([J6[i] for i in sel]))
        Jd_rows.append(jnp.stack([jnp.asarray(Jd6[i], dtype) for i in sel]))
        site_frames.append(_site_frame(r, a + angle, dtype))
    mt = mass_total if mass_total > 0 else 1.0
    terms = RigidBodyTerms(
        M=M,
        h=h,
        Jc=jnp.concatenate(J_rows, axis=0),
        Jcdot_qd=jnp.concatenate(Jd_rows, axis=0),
        com=jnp.stack([c / mt for c in com]).astype(dtype),
        com_vel=jnp.stack([com_vel[0] / mt, zero, com_vel[1] / mt]).astype(dtype),
    )
    return terms, tuple(site_frames)
