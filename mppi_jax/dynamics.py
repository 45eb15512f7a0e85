r"""Contact-consistent whole-body dynamics (the seed poster's Eq 3), from MJX quantities.

Equations of motion with the contact wrench ``lam`` that the ground applies to the robot
(MuJoCo's convention: ``h`` is ``qfrc_bias`` minus ``qfrc_passive``)::

    M(q) qdd + h(q, qd) = B tau + Jc(q)^T lam

The stance contact holds the contact frames still (no slip, no lift, no rotation of a flat
foot), ``Jc qdd + Jcdot qd = 0``. Eliminating ``lam``::

    Lambda_c = (Jc M^-1 Jc^T)^-1
    lam      = -Lambda_c (Jc M^-1 (B tau - h) + Jcdot qd)
    qdd      = M^-1 (B tau - h + Jc^T lam)

(The poster writes the wrench on the other side of the equation, and its printed Eq 3 mixes
the two sign conventions; this form is the one that satisfies the contact condition and
agrees with MuJoCo's constrained dynamics, see ``tests/test_dynamics.py``.)

The rigid-body terms ``M``, ``h``, ``Jc``, ``Jcdot qd`` come from the closed forms of
:mod:`mppi_jax.planar` when the model is a planar tree (both shipped legs; a few hundred
scalar operations that XLA fuses over a batch), else from MJX (``TERMS_METHOD``); the two
agree to rounding (``tests/test_planar.py``), and both are checked against MuJoCo C.

``M`` is factorised once by Cholesky and never inverted. ``Jcdot qd`` is exact: in closed
form, or on the MJX path MJX's analytic Jacobian derivative from its velocity pass, or
(fallback) the forward-mode derivative of ``q -> Jc(q) qd`` along ``qd``. ``Lambda_c`` is
applied through a Cholesky solve when the contact Jacobian has full row rank, and through
an eigenvalue-cut pseudo-inverse when it does not (e.g. heel and toe points stacked on one
flat foot: 4 rows of rank 3), which gives the minimum-norm wrench and no NaN.

Accuracy: in float64 the contact condition holds to ~1e-12 and M, h, Jc match MuJoCo C to
~1e-12 relative; in float32 to ~1e-5 relative (the rounding of a few hundred flops on
quantities of order 10). See the tolerances in ``tests/test_dynamics.py``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np
from mujoco import mjx

from mppi_jax import linalg as la
from mppi_jax import planar
from mppi_jax.robot import Robot
from mppi_jax.types import ContactDynamics, RigidBodyTerms, State

__all__ = [
    "State",
    "RigidBodyTerms",
    "ContactDynamics",
    "rigid_body_terms",
    "contact_dynamics",
    "step",
    "static_torques",
    "contact_frame",
    "validate_state",
]

#: Relative eigenvalue cut-off of the pseudo-inverse used for rank-deficient contact sets.
PINV_RCOND = 1e-7

#: How the small solves of Eq 3 run: ``"unrolled"`` (default: Cholesky written out entry by
#: entry, :mod:`mppi_jax.linalg`, which XLA fuses over the batch) or ``"lapack"``
#: (``jax.scipy.linalg``: one LAPACK call per matrix on a CPU). Same algorithm, same results
#: to rounding; the benchmarks compare the two.
LINALG = "unrolled"

#: Where ``M``, ``h``, ``Jc``, ``Jcdot qd`` and the contact frames come from: ``"planar"``
#: (default: the closed forms of :mod:`mppi_jax.planar` for models that are planar trees,
#: MJX for the others) or ``"mjx"`` (always MJX). Same quantities to rounding
#: (``tests/test_planar.py``); the benchmarks compare the two.
TERMS_METHOD = "planar"

#: Relative pivot below which a held-dof row counts as dependent (see
#: :func:`mppi_jax.linalg.solve_psd`).
HELD_DROP_RTOL = 1e-6


def _site_rows(robot: Robot, m: mjx.Model, d: mjx.Data) -> jax.Array:
    """Stacked contact Jacobian from MJX kinematics (needs kinematics and com_pos)."""
    rows = []
    for sid, sel in zip(robot.contact_sites, robot.contact_rows):
        jacp, jacr = mjx.jac(m, d, d.site_xpos[sid], int(robot.mj_model.site_bodyid[sid]))
        J6 = jnp.concatenate([jacp.T, jacr.T], axis=0)
        rows.append(J6[np.asarray(sel)])
    return jnp.concatenate(rows, axis=0)


def _position_data(robot: Robot, q: jax.Array) -> mjx.Data:
    m = robot.model
    d = robot.data0.replace(qpos=q)
    d = mjx.kinematics(m, d)
    return mjx.com_pos(m, d)


try:  # MJX's analytic Jacobian derivative (from cdof_dot); not in its public namespace.
    from mujoco.mjx._src.support import jac_dot as _mjx_jac_dot
except ImportError:  # pragma: no cover - depends on the MJX version
    _mjx_jac_dot = None

#: How ``Jcdot qd`` is computed: ``"analytic"`` (MJX's ``jac_dot`` from the velocity pass;
#: 3x faster on the free-pitch leg) or ``"jvp"`` (forward-mode derivative of
#: ``q -> Jc(q) qd`` along ``qd``). Both are exact; the tests check that they agree.
JCDOT_METHOD = "analytic" if _mjx_jac_dot is not None else "jvp"


def _jcdot_rows(robot: Robot, m: mjx.Model, d: mjx.Data) -> jax.Array:
    """Stacked ``d/dt Jc`` from MJX (needs com_vel: cvel and cdof_dot)."""
    rows = []
    for sid, sel in zip(robot.contact_sites, robot.contact_rows):
        jacp, jacr = _mjx_jac_dot(m, d, d.site_xpos[sid], int(robot.mj_model.site_bodyid[sid]))
        rows.append(jnp.concatenate([jacp.T, jacr.T], axis=0)[np.asarray(sel)])
    return jnp.concatenate(rows, axis=0)


def _com_velocity(robot: Robot, d: mjx.Data) -> jax.Array:
    """Whole-body CoM velocity from the bodies' spatial velocities (needs com_vel)."""
    m = robot.mj_model
    root = d.subtree_com[np.asarray(m.body_rootid)]
    lin = d.cvel[:, 3:] - jnp.cross(d.xipos - root, d.cvel[:, :3])
    mass = jnp.asarray(m.body_mass, lin.dtype)
    return mass @ lin / float(np.sum(m.body_mass))


def _terms_and_data(robot: Robot, q: jax.Array, qd: jax.Array, method: str | None = None):
    m = robot.model
    method = method or JCDOT_METHOD
    if method == "jvp":

        def kin(q_):
            d = _position_data(robot, q_)
            Jc = _site_rows(robot, m, d)
            return Jc @ qd, (d, Jc)

        # The tangent of q -> Jc(q) qd along qd is Jcdot qd, exactly.
        _, Jcdot_qd, (d, Jc) = jax.jvp(kin, (q,), (qd,), has_aux=True)
    else:
        d = _position_data(robot, q)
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


def _planar_path(robot: Robot) -> bool:
    return TERMS_METHOD == "planar" and not planar.why_not_planar(
        robot.mj_model, robot.contact_sites
    )


def _terms_and_frames(robot: Robot, q: jax.Array, qd: jax.Array):
    """The rigid-body terms and the contact frames, by the path ``TERMS_METHOD`` picks."""
    if _planar_path(robot):
        return planar.terms_and_frames(robot, q, qd)
    terms, d = _terms_and_data(robot, q, qd)
    return terms, tuple((d.site_xpos[s], d.site_xmat[s]) for s in robot.contact_sites)


def _check(robot: Robot, q=None, qd=None, tau=None) -> None:
    """Static shape checks, and value checks when the inputs are concrete (not traced)."""
    for name, x, n in (("q", q, robot.nq), ("qd", qd, robot.nv), ("tau", tau, robot.nu)):
        if x is None:
            continue
        shape = jnp.shape(x)
        if shape != (n,):
            hint = " (for a batch, wrap the call in jax.vmap)" if len(shape) > 1 else ""
            raise ValueError(f"{name} has shape {shape}; {robot.name} needs ({n},){hint}.")
        if not isinstance(x, jax.core.Tracer):
            bad = np.flatnonzero(~np.isfinite(np.asarray(x)))
            if bad.size:
                raise ValueError(
                    f"{name} has non-finite entries at indices {bad.tolist()} "
                    f"({np.asarray(x)[bad].tolist()}): pass a finite state and torque."
                )


def validate_state(robot: Robot, q, qd) -> None:
    """Raises ``ValueError`` naming the problem if ``(q, qd)`` has a wrong shape or NaN/inf."""
    _check(robot, q=q, qd=qd)


@jax.jit
def _rigid_body_terms(robot: Robot, q, qd) -> RigidBodyTerms:
    return _terms_and_frames(robot, q, qd)[0]


def rigid_body_terms(robot: Robot, q: jax.Array, qd: jax.Array) -> RigidBodyTerms:
    """Computes ``M``, ``h``, ``Jc`` and ``Jcdot qd`` (closed forms for a planar tree, else MJX).

    Args:
      robot: the robot.
      q: positions ``(nq,)``.
      qd: velocities ``(nv,)``.

    Returns:
      The :class:`RigidBodyTerms`.

    Raises:
      ValueError: on a wrong shape or (for concrete inputs) a non-finite entry.
    """
    _check(robot, q=q, qd=qd)
    return _rigid_body_terms(robot, q, qd)


def _solve_contact(
    robot: Robot, terms: RigidBodyTerms, frames, qd, tau, contact_damping, held=None, held_rate=0.0
):
    M, h, Jc, Jcdot_qd = terms.M, terms.h, terms.Jc, terms.Jcdot_qd
    unrolled = LINALG == "unrolled"
    # Unrolled, the products are written out too (la.matmul), so that no batched dot is left
    # in the solve (on a GPU each is a kernel launch of its own); the other path uses
    # jnp/LAPACK throughout.
    mm = la.matmul if unrolled else jnp.matmul
    b_extra = None
    if contact_damping is not None:
        b_extra = contact_damping * mm(Jc, qd)
    Jt = Jc.T
    if held is not None:
        # Held dofs are extra constraint rows E = diag(held) (zero rows where not held) with
        # qdd_i = -held_rate * qd_i; the stacked set [Jc; E] may be rank-deficient.
        Jt = jnp.concatenate([Jt, jnp.eye(robot.nv, dtype=M.dtype) * held[None, :]], axis=1)
        Jcdot_qd = jnp.concatenate([Jcdot_qd, held_rate * held * qd])
        if b_extra is not None:
            b_extra = jnp.concatenate([b_extra, jnp.zeros(robot.nv, M.dtype)])
    f = mm(np.asarray(robot.B, M.dtype), tau) - h
    rhs = jnp.concatenate([Jt, f[:, None]], axis=1)
    # One factorisation of M, one solve for both right-hand sides: M^-1 [Jc^T, f].
    if unrolled:
        sol = la.solve_spd(M, rhs)
    else:
        sol = jsl.cho_solve(jsl.cho_factor(M, lower=True), rhs)
    MinvJt, qdd_free = sol[:, :-1], sol[:, -1]
    A = mm(Jc, MinvJt)  # Jc M^-1 Jc^T = Lambda_c^-1
    b = mm(Jc, qdd_free)
    if held is not None:
        # The rows of E only pick (and mask) rows of what they multiply.
        A = jnp.concatenate([A, held[:, None] * MinvJt])
        b = jnp.concatenate([b, held * qdd_free])
    b = b + Jcdot_qd
    if b_extra is not None:
        b = b + b_extra
    if robot.contact_full_rank and held is None:
        lam = -(la.solve_spd(A, b) if unrolled else jsl.cho_solve(jsl.cho_factor(A, lower=True), b))
    elif robot.contact_full_rank and unrolled:
        # Held dofs add unit rows (zero rows where not held) after the full-rank contact rows:
        # Cholesky with dependent rows dropped gives the held rows' forces, 0 for the others.
        lam = -la.solve_psd(A, b, HELD_DROP_RTOL)
    else:
        w, V = jnp.linalg.eigh(A)
        cut = PINV_RCOND * jnp.max(jnp.abs(w))
        winv = jnp.where(w > cut, 1.0 / jnp.where(w > cut, w, 1.0), 0.0)
        lam = -(V * winv) @ (V.T @ b)
    qdd = qdd_free + mm(MinvJt, lam)
    if unrolled:
        ok = la.all_finite(qdd, lam)
    else:
        ok = jnp.all(jnp.isfinite(qdd)) & jnp.all(jnp.isfinite(lam))
    return ContactDynamics(
        qdd=qdd, wrench=lam[: robot.nc], ok=ok, com=terms.com, com_vel=terms.com_vel, frames=frames
    )


@jax.jit
def _contact_dynamics(robot, q, qd, tau, contact_damping, held, held_rate):
    terms, frames = _terms_and_frames(robot, q, qd)
    return _solve_contact(robot, terms, frames, qd, tau, contact_damping, held, held_rate)


def contact_dynamics(
    robot: Robot,
    q: jax.Array,
    qd: jax.Array,
    tau: jax.Array,
    contact_damping: float | jax.Array | None = None,
    held: jax.Array | None = None,
    held_rate: float | jax.Array = 0.0,
) -> ContactDynamics:
    """Contact-consistent forward dynamics (Eq 3): acceleration and contact wrench.

    Pure and jittable; vmap it over states and torques for a batch.

    Args:
      robot: the robot.
      q: positions ``(nq,)``.
      qd: velocities ``(nv,)``.
      tau: actuator torques ``(nu,)`` [N m], in actuator order.
      contact_damping: optional Baumgarte gain ``kd`` [1/s]: enforce
        ``Jc qdd + Jcdot qd = -kd Jc qd`` instead, which bleeds off contact-frame velocity
        that integration error leaves behind. ``None`` (default) is the exact Eq 3.
      held: optional ``(nv,)`` 0/1 mask of dofs held still as extra constraint rows (a joint
        resting on its stop, say), with ``qdd_i = -held_rate * qd_i``. Their constraint
        forces are not part of the returned wrench. The stacked set is solved by
        pseudo-inverse (rows where the mask is 0 are zero).
      held_rate: see ``held`` [1/s]; :func:`step` uses ``1 / dt``, which stops a held dof
        within one step.

    Returns:
      :class:`ContactDynamics` with ``qdd``, ``wrench`` and the finiteness flag ``ok``.

    Raises:
      ValueError: on a wrong shape or (for concrete inputs) a non-finite entry.
    """
    _check(robot, q=q, qd=qd, tau=tau)
    if held is not None and jnp.shape(held) != (robot.nv,):
        raise ValueError(f"held has shape {jnp.shape(held)}; {robot.name} needs ({robot.nv},).")
    return _contact_dynamics(robot, q, qd, tau, contact_damping, held, held_rate)


def step(
    robot: Robot,
    state: State,
    tau: jax.Array,
    dt: float | jax.Array,
    contact_damping: float | jax.Array | None = None,
    held: jax.Array | None = None,
) -> tuple[State, ContactDynamics]:
    """Integrates the contact-consistent dynamics over one step ``dt`` (semi-implicit Euler).

    ``qd' = qd + dt qdd``, ``q' = q + dt qd'``. Semi-implicit (symplectic) Euler is MuJoCo's
    own default scheme, costs one dynamics evaluation per step (the MPPI rollout is bound by
    that evaluation), and keeps energy bounded where explicit Euler gains it.

    Args:
      robot: the robot.
      state: the current :class:`State`.
      tau: actuator torques ``(nu,)``.
      dt: time step [s].
      contact_damping: see :func:`contact_dynamics`.
      held: optional ``(nv,)`` mask of dofs held still (see :func:`contact_dynamics`; here
        with ``held_rate = 1 / dt``).

    Returns:
      ``(next_state, dynamics)``: the state after ``dt`` and the :class:`ContactDynamics` at
      the current state (its wrench is the one that acted over the step).
    """
    rate = 0.0 if held is None else 1.0 / dt
    out = contact_dynamics(robot, state.q, state.qd, tau, contact_damping, held, rate)
    qd = state.qd + dt * out.qdd
    q = state.q + dt * qd
    return State(q=q, qd=qd), out


@jax.jit
def _static_torques(robot: Robot, q):
    terms = _rigid_body_terms(robot, q, jnp.zeros(robot.nv, q.dtype))
    A = jnp.concatenate([jnp.asarray(robot.B, q.dtype), terms.Jc.T], axis=1)
    # Minimum-norm [tau; lam] with B tau + Jc^T lam = h (qdd = 0, qd = 0). A A^T is positive
    # definite where A has full row rank (every dof actuated or constrained, as in both
    # shipped legs); where it has not, neither solve below gives a finite answer.
    if LINALG == "unrolled":
        x = la.matmul(A.T, la.solve_spd(la.matmul(A, A.T), terms.h))
    else:
        x = A.T @ jnp.linalg.solve(A @ A.T, terms.h)
    return x[: robot.nu], x[robot.nu :]


def static_torques(robot: Robot, q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Torques that hold the robot still in pose ``q`` with the stance contact.

    Solves ``B tau + Jc^T lam = h(q, 0)`` for the minimum-norm ``(tau, lam)``. With as many
    unknowns as dofs (the free-pitch leg) the answer is unique; with more (the rail leg, whose
    rail also carries a pitch moment) it is the smallest one.

    Args:
      robot: the robot.
      q: positions ``(nq,)``.

    Returns:
      ``(tau, wrench)``.
    """
    _check(robot, q=q)
    return _static_torques(robot, q)


def _com_and_frames(robot: Robot, q: jax.Array):
    """Whole-body CoM ``(3,)`` and the contact frames at ``q``, by the path of ``TERMS_METHOD``."""
    if _planar_path(robot):
        return planar.com_and_frames(robot, q)
    d = _position_data(robot, q)
    return d.subtree_com[0], tuple((d.site_xpos[s], d.site_xmat[s]) for s in robot.contact_sites)


@jax.jit
def _contact_frame(robot: Robot, q):
    return _com_and_frames(robot, q)[1]


def contact_frame(robot: Robot, q: jax.Array) -> tuple[tuple[jax.Array, jax.Array], ...]:
    """World position ``(3,)`` and rotation ``(3, 3)`` of each contact frame at ``q``."""
    _check(robot, q=q)
    return _contact_frame(robot, q)
