"""The rigid-body terms of Eq 3 from MJX: the path of any model that is not a planar tree.

``M`` from MJX's composite rigid body pass, ``h`` from its recursive Newton-Euler pass (minus
the passive forces), ``Jc`` from its site Jacobians, and ``Jcdot qd`` exactly, by the method
``Robot.jcdot`` names: ``"analytic"``, MJX's Jacobian derivative from its velocity pass
(``cdof_dot``; 3x faster on the free-pitch leg), or ``"jvp"``, the forward-mode derivative of
``q -> Jc(q) qd`` along ``qd``. ``tests/test_dynamics.py`` checks that the two agree.

:func:`terms_and_frames` and :func:`com_and_frames` have the signatures of their closed-form
counterparts in :mod:`mppi_jax.dynamics.planar`. Their ``robot`` is a
:class:`mppi_jax.robot.Robot`, read by its attributes only: this module imports nothing from
the rest of the package but :mod:`mppi_jax.types` and :mod:`mppi_jax.dynamics.manifold`, since
:mod:`mppi_jax.robot` imports it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from mujoco import mjx

from mppi_jax.dynamics.manifold import integrate
from mppi_jax.types import RigidBodyTerms

__all__ = [
    "ANALYTIC_JCDOT_MISSING",
    "position_data",
    "terms_and_data",
    "terms_and_frames",
    "com_and_frames",
]

try:  # MJX's analytic Jacobian derivative (from cdof_dot); not in its public namespace.
    from mujoco.mjx._src.support import jac_dot as _mjx_jac_dot

    #: Why ``jcdot="analytic"`` is unavailable with this MJX ("" where it is available).
    ANALYTIC_JCDOT_MISSING = ""
except ImportError as err:  # pragma: no cover - depends on the MJX version
    _mjx_jac_dot = None
    ANALYTIC_JCDOT_MISSING = f"mujoco.mjx._src.support.jac_dot does not import ({err})"


def _site_rows(robot, m: mjx.Model, d: mjx.Data) -> jax.Array:
    """Stacked contact Jacobian from MJX kinematics (needs kinematics and com_pos)."""
    rows = []
    for sid, sel in zip(robot.contact_sites, robot.contact_rows):
        jacp, jacr = mjx.jac(m, d, d.site_xpos[sid], int(robot.mj_model.site_bodyid[sid]))
        J6 = jnp.concatenate([jacp.T, jacr.T], axis=0)
        rows.append(J6[np.asarray(sel)])
    return jnp.concatenate(rows, axis=0)


def position_data(robot, q: jax.Array) -> mjx.Data:
    """MJX data at ``q`` after the position passes (kinematics and ``com_pos``).

    Args:
      robot: the robot.
      q: positions ``(nq,)``.

    Returns:
      The ``mjx.Data``: body and site poses, ``subtree_com``, ``cdof``.
    """
    m = robot.model
    d = robot.data0.replace(qpos=q)
    d = mjx.kinematics(m, d)
    return mjx.com_pos(m, d)


def _jcdot_rows(robot, m: mjx.Model, d: mjx.Data) -> jax.Array:
    """Stacked ``d/dt Jc`` from MJX (needs com_vel: cvel and cdof_dot)."""
    rows = []
    for sid, sel in zip(robot.contact_sites, robot.contact_rows):
        jacp, jacr = _mjx_jac_dot(m, d, d.site_xpos[sid], int(robot.mj_model.site_bodyid[sid]))
        rows.append(jnp.concatenate([jacp.T, jacr.T], axis=0)[np.asarray(sel)])
    return jnp.concatenate(rows, axis=0)


def _com_velocity(robot, d: mjx.Data) -> jax.Array:
    """Whole-body CoM velocity from the bodies' spatial velocities (needs com_vel)."""
    m = robot.mj_model
    root = d.subtree_com[np.asarray(m.body_rootid)]
    lin = d.cvel[:, 3:] - jnp.cross(d.xipos - root, d.cvel[:, :3])
    mass = jnp.asarray(m.body_mass, lin.dtype)
    return mass @ lin / float(np.sum(m.body_mass))


def terms_and_data(robot, q: jax.Array, qd: jax.Array) -> tuple[RigidBodyTerms, mjx.Data]:
    """The rigid-body terms at ``(q, qd)`` from MJX, ``Jcdot qd`` by ``robot.jcdot``.

    Args:
      robot: the robot.
      q: positions ``(nq,)``.
      qd: velocities ``(nv,)``.

    Returns:
      ``(terms, data)``: the :class:`mppi_jax.types.RigidBodyTerms` and the ``mjx.Data`` after
      the passes that gave them (its site poses are the contact frames).
    """
    m = robot.model
    method = robot.jcdot
    if method == "jvp":

        def kin(q_):
            d = position_data(robot, q_)
            Jc = _site_rows(robot, m, d)
            return Jc @ qd, (d, Jc)

        if robot.rotations:
            # With quaternions q moves on its manifold: the tangent of
            # t -> Jc(q(t)) qd at t = 0, q(t) = integrate(q, qd, t).
            def along(t):
                return kin(integrate(robot, q, qd, t))

            zero = jnp.zeros((), q.dtype)
            _, Jcdot_qd, (d, Jc) = jax.jvp(along, (zero,), (jnp.ones_like(zero),), has_aux=True)
        else:
            # The tangent of q -> Jc(q) qd along qd is Jcdot qd, exactly.
            _, Jcdot_qd, (d, Jc) = jax.jvp(kin, (q,), (qd,), has_aux=True)
    else:
        d = position_data(robot, q)
        Jc = _site_rows(robot, m, d)
    d = mjx.crb(m, d.replace(qvel=qd))
    M = mjx.full_m(m, d)
    d = mjx.com_vel(m, d)
    if method != "jvp":
        Jcdot_qd = _jcdot_rows(robot, m, d) @ qd
    d = mjx.rne(m, d)
    h = d.qfrc_bias
    if robot.has_passive:
        h = h - mjx.passive(m, d).qfrc_passive
    terms = RigidBodyTerms(
        M=M, h=h, Jc=Jc, Jcdot_qd=Jcdot_qd, com=d.subtree_com[0], com_vel=_com_velocity(robot, d)
    )
    return terms, d


def terms_and_frames(robot, q: jax.Array, qd: jax.Array):
    """The :class:`mppi_jax.types.RigidBodyTerms` and the contact frames at ``(q, qd)``."""
    terms, d = terms_and_data(robot, q, qd)
    return terms, tuple((d.site_xpos[s], d.site_xmat[s]) for s in robot.contact_sites)


def com_and_frames(robot, q: jax.Array):
    """The whole-body centre of mass ``(3,)`` and the contact frames at ``q`` (positions only)."""
    d = position_data(robot, q)
    return d.subtree_com[0], tuple((d.site_xpos[s], d.site_xmat[s]) for s in robot.contact_sites)
