r"""Contact-consistent whole-body dynamics (the seed poster's Eq 3): elimination, integration.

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

The rigid-body terms ``M``, ``h``, ``Jc``, ``Jcdot qd`` come from the backend that the robot's
static field ``Robot.terms`` names (:mod:`mppi_jax.dynamics.options`): the closed forms of
:mod:`mppi_jax.dynamics.planar` when the model is a planar tree (both shipped legs; a few
hundred scalar operations that XLA fuses over a batch), else MJX
(:mod:`mppi_jax.dynamics.mjx_terms`); the two agree to rounding (``tests/test_planar.py``),
and both are checked against MuJoCo C. ``Robot.linalg`` picks how the small solves below run.

``M`` is factorised once by Cholesky and never inverted. ``Jcdot qd`` is exact: in closed
form, or on the MJX path MJX's analytic Jacobian derivative from its velocity pass, or the
forward-mode derivative of ``q -> Jc(q) qd`` along ``qd`` (``Robot.jcdot``). ``Lambda_c`` is
applied through a Cholesky solve when the contact Jacobian has full row rank, and through
an eigenvalue-cut pseudo-inverse when it does not (e.g. heel and toe points stacked on one
flat foot: 4 rows of rank 3), which gives the minimum-norm wrench and no NaN.

Accuracy: in float64 the contact condition holds to ~1e-12 and M, h, Jc match MuJoCo C to
~1e-12 relative; in float32 to ~1e-5 relative (the rounding of a few hundred flops on
quantities of order 10). See the tolerances in ``tests/test_dynamics.py``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np

from mppi_jax import linalg as la
from mppi_jax.dynamics import mjx_terms, planar
from mppi_jax.dynamics.manifold import integrate
from mppi_jax.types import ContactDynamics, RigidBodyTerms, State

if TYPE_CHECKING:  # For annotations only: mppi_jax.robot imports this package's planar and
    # options modules, so nothing here imports mppi_jax.robot at run time.
    from mppi_jax.robot import Robot

__all__ = [
    "PINV_RCOND",
    "HELD_DROP_RTOL",
    "rigid_body_terms",
    "contact_dynamics",
    "step",
    "static_torques",
    "internal_torque",
    "contact_frame",
    "com_and_frames",
    "validate_state",
]

#: Relative eigenvalue cut-off of the pseudo-inverse used for rank-deficient contact sets.
PINV_RCOND = 1e-7

#: Relative pivot below which a held-dof row counts as dependent (see
#: :func:`mppi_jax.linalg.solve_psd`).
HELD_DROP_RTOL = 1e-6


def _backend(robot: Robot):
    """The module that gives the robot's rigid-body terms and frames (``Robot.terms``)."""
    return planar if robot.terms == "planar" else mjx_terms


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
    return _backend(robot).terms_and_frames(robot, q, qd)[0]


def rigid_body_terms(robot: Robot, q: jax.Array, qd: jax.Array) -> RigidBodyTerms:
    """Computes ``M``, ``h``, ``Jc`` and ``Jcdot qd`` by the robot's backend (``Robot.terms``).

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
    robot: Robot,
    terms: RigidBodyTerms,
    frames,
    qd,
    tau,
    contact_damping,
    held=None,
    held_rate=0.0,
    force=None,
    contact_mask=None,
):
    M, h, Jc, Jcdot_qd = terms.M, terms.h, terms.Jc, terms.Jcdot_qd
    rows = None if contact_mask is None else _row_mask(robot, contact_mask, M.dtype)
    unrolled = robot.linalg == "unrolled"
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
    if force is not None:
        f = f + force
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
    if rows is not None:
        # A site out of contact: its rows and columns of A become those of the identity and
        # its rows of b zero, so its wrench is exactly 0 and the others solve the system
        # without it (A stays positive definite: one factorisation, no shape changes).
        nc = robot.nc
        keep = jnp.concatenate([rows, jnp.ones(A.shape[0] - nc, M.dtype)])
        A = A * keep[:, None] * keep[None, :] + jnp.diag(1.0 - keep)
        b = b * keep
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


def _row_mask(robot: Robot, contact_mask, dtype) -> jax.Array:
    """The ``(nc,)`` 0/1 mask of contact rows from the ``(n_sites,)`` mask of contact sites."""
    mask = jnp.asarray(contact_mask, dtype)
    return jnp.concatenate(
        [jnp.broadcast_to(mask[i], (len(r),)) for i, r in enumerate(robot.contact_rows)]
    )


def _check_mask(robot: Robot, contact_mask) -> None:
    if contact_mask is None:
        return
    n = len(robot.contact_sites)
    if jnp.shape(contact_mask) != (n,):
        raise ValueError(
            f"contact_mask has shape {jnp.shape(contact_mask)}; {robot.name} needs ({n},): one "
            "0/1 entry per contact site (1 in contact)."
        )
    if not isinstance(contact_mask, jax.core.Tracer):
        v = np.asarray(contact_mask, dtype=float)
        if not np.all((v == 0.0) | (v == 1.0)):
            raise ValueError(f"contact_mask={v.tolist()} must hold 0 (lifted) or 1 (in contact).")


@jax.jit
def _contact_dynamics(robot, q, qd, tau, contact_damping, held, held_rate, force, contact_mask):
    terms, frames = _backend(robot).terms_and_frames(robot, q, qd)
    return _solve_contact(
        robot, terms, frames, qd, tau, contact_damping, held, held_rate, force, contact_mask
    )


def _check_force(robot: Robot, force) -> None:
    if force is not None and jnp.shape(force) != (robot.nv,):
        raise ValueError(
            f"force has shape {jnp.shape(force)}; {robot.name} needs ({robot.nv},) (one "
            "generalised force per dof)."
        )


def contact_dynamics(
    robot: Robot,
    q: jax.Array,
    qd: jax.Array,
    tau: jax.Array,
    contact_damping: float | jax.Array | None = None,
    held: jax.Array | None = None,
    held_rate: float | jax.Array = 0.0,
    force: jax.Array | None = None,
    contact_mask: jax.Array | None = None,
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
      force: optional generalised force ``(nv,)`` added to ``B tau - h`` (a disturbance the
        rigid model does not have, e.g. the estimate of the controller's disturbance
        observer); the contact condition still holds, so the ground takes its share.
      contact_mask: optional ``(n_sites,)`` 0/1 per contact site, 1 where it is in contact
        (traced: lifting a foot changes no shape and compiles nothing). A site at 0 is
        free: its wrench is 0 and it moves as the dynamics takes it. ``None``: all in
        contact.

    Returns:
      :class:`ContactDynamics` with ``qdd``, ``wrench`` and the finiteness flag ``ok``.

    Raises:
      ValueError: on a wrong shape or (for concrete inputs) a non-finite entry.
    """
    _check(robot, q=q, qd=qd, tau=tau)
    if held is not None and jnp.shape(held) != (robot.nv,):
        raise ValueError(f"held has shape {jnp.shape(held)}; {robot.name} needs ({robot.nv},).")
    _check_force(robot, force)
    _check_mask(robot, contact_mask)
    return _contact_dynamics(
        robot, q, qd, tau, contact_damping, held, held_rate, force, contact_mask
    )


def step(
    robot: Robot,
    state: State,
    tau: jax.Array,
    dt: float | jax.Array,
    contact_damping: float | jax.Array | None = None,
    held: jax.Array | None = None,
    force: jax.Array | None = None,
    contact_mask: jax.Array | None = None,
) -> tuple[State, ContactDynamics]:
    """Integrates the contact-consistent dynamics over one step ``dt`` (semi-implicit Euler).

    ``qd' = qd + dt qdd``, ``q' = q + dt qd'`` (a quaternion moved on the unit sphere by its
    angular velocity instead: :func:`mppi_jax.dynamics.manifold.integrate`). Semi-implicit
    (symplectic) Euler is MuJoCo's own default scheme, costs one dynamics evaluation per
    step (the MPPI rollout is bound by that evaluation), and keeps energy bounded where
    explicit Euler gains it.

    Args:
      robot: the robot.
      state: the current :class:`State`.
      tau: actuator torques ``(nu,)``.
      dt: time step [s].
      contact_damping: see :func:`contact_dynamics`.
      held: optional ``(nv,)`` mask of dofs held still (see :func:`contact_dynamics`; here
        with ``held_rate = 1 / dt``).
      force: optional generalised force ``(nv,)`` (see :func:`contact_dynamics`).
      contact_mask: optional ``(n_sites,)`` sites in contact (see :func:`contact_dynamics`).

    Returns:
      ``(next_state, dynamics)``: the state after ``dt`` and the :class:`ContactDynamics` at
      the current state (its wrench is the one that acted over the step).
    """
    rate = 0.0 if held is None else 1.0 / dt
    out = contact_dynamics(
        robot, state.q, state.qd, tau, contact_damping, held, rate, force, contact_mask
    )
    qd = state.qd + dt * out.qdd
    q = integrate(robot, state.q, qd, dt)
    return State(q=q, qd=qd), out


@jax.jit
def _static_torques(robot: Robot, q, force, contact_mask):
    terms = _rigid_body_terms(robot, q, jnp.zeros(robot.nv, q.dtype))
    h = terms.h if force is None else terms.h - force
    Jt = terms.Jc.T
    if contact_mask is not None:  # a lifted site's columns are zero: its wrench is 0
        Jt = Jt * _row_mask(robot, contact_mask, q.dtype)[None, :]
    A = jnp.concatenate([jnp.asarray(robot.B, q.dtype), Jt], axis=1)
    # Minimum-norm [tau; lam] with B tau + Jc^T lam = h (qdd = 0, qd = 0). A A^T is positive
    # definite where A has full row rank (every dof actuated or constrained, as in both
    # shipped legs); where it has not, neither solve below gives a finite answer.
    if robot.linalg == "unrolled":
        x = la.matmul(A.T, la.solve_spd(la.matmul(A, A.T), h))
    else:
        x = A.T @ jnp.linalg.solve(A @ A.T, h)
    return x[: robot.nu], x[robot.nu :]


def static_torques(
    robot: Robot,
    q: jax.Array,
    force: jax.Array | None = None,
    contact_mask: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array]:
    """Torques that hold the robot still in pose ``q`` with the stance contact.

    Solves ``B tau + Jc^T lam = h(q, 0) - force`` for the minimum-norm ``(tau, lam)``. With as many
    unknowns as dofs (the free-pitch leg) the answer is unique; with more (the rail leg, whose
    rail also carries a pitch moment) it is the smallest one.

    Args:
      robot: the robot.
      q: positions ``(nq,)``.
      force: optional generalised force ``(nv,)`` acting besides gravity (see
        :func:`contact_dynamics`).
      contact_mask: optional ``(n_sites,)`` sites in contact (see :func:`contact_dynamics`):
        the lifted ones carry nothing.

    Returns:
      ``(tau, wrench)``.

    Raises:
      ValueError: on a wrong shape or (for concrete inputs) a non-finite entry.
    """
    _check(robot, q=q)
    _check_force(robot, force)
    _check_mask(robot, contact_mask)
    return _static_torques(robot, q, force, contact_mask)


def internal_torque(
    robot: Robot, q: jax.Array, qd: jax.Array, dwrench: jax.Array, contact_mask=None
) -> tuple[jax.Array, jax.Array]:
    """The torque change that moves the contact wrench by ``dwrench`` without moving the robot.

    Where more contact rows than the unactuated dofs need hold the robot (two flat feet on
    a floating base, four point feet), part of the contact wrench is internal: the feet
    push against each other or share the load differently while the body moves exactly as
    before. Of ``dwrench`` only that part is reachable by the torques alone: the part that
    the unactuated dofs feel (a change of the whole-body wrench, which only a change of the
    motion gives) is projected out, and the rest, ``d_lam``, needs ``B d_tau = -Jc^T d_lam``
    (the equations of motion ``M qdd + h = B tau + Jc^T lam`` and the contact condition
    hold with the same ``qdd``). With no redundant rows (one flat foot on the planar legs)
    the internal part is empty and both are zero.

    Args:
      robot: the robot.
      q: positions ``(nq,)``.
      qd: velocities ``(nv,)`` (``Jc`` is taken from the terms at ``(q, qd)``, which a
        rollout step computes anyway).
      dwrench: the asked change of the contact wrench ``(nc,)``.
      contact_mask: optional ``(n_sites,)`` sites in contact: a lifted site's rows get none.

    Returns:
      ``(d_tau, d_lam)``: the torque change ``(nu,)`` and the wrench change ``(nc,)`` it gives.
    """
    _check(robot, q=q, qd=qd)
    if jnp.shape(dwrench) != (robot.nc,):
        raise ValueError(
            f"dwrench has shape {jnp.shape(dwrench)}; {robot.name} needs ({robot.nc},)."
        )
    _check_mask(robot, contact_mask)
    Jc = _rigid_body_terms(robot, q, qd).Jc
    B = np.asarray(robot.B)
    unact = np.flatnonzero(~np.any(B != 0.0, axis=1))
    dw = dwrench
    if contact_mask is not None:
        rows = _row_mask(robot, contact_mask, Jc.dtype)
        Jc, dw = Jc * rows[:, None], dw * rows
    unrolled = robot.linalg == "unrolled"
    mm = la.matmul if unrolled else jnp.matmul
    if unact.size:
        A = Jc[:, unact].T  # (n_unact, nc): what the unactuated dofs feel of a wrench
        G = mm(A, A.T)
        G = G + (1e-12 * jnp.trace(G) + 1e-30) * jnp.eye(unact.size, dtype=G.dtype)
        y = la.solve_spd(G, mm(A, dw)) if unrolled else jsl.solve(G, mm(A, dw), assume_a="pos")
        dw = dw - mm(A.T, y)
    d_tau = -mm(jnp.asarray(np.linalg.pinv(B), Jc.dtype), mm(Jc.T, dw))
    return d_tau, dw


def com_and_frames(robot: Robot, q: jax.Array) -> tuple[jax.Array, tuple]:
    """Whole-body centre of mass and the contact frames at ``q``, by the robot's backend.

    Not jitted itself: it traces inline into the caller's program (e.g. the governor's).

    Args:
      robot: the robot.
      q: positions ``(nq,)``.

    Returns:
      ``(com, frames)``: the CoM ``(3,)`` in the world [m], and per contact site its world
      ``(position (3,), rotation (3, 3))``.

    Raises:
      ValueError: on a wrong shape or (for concrete inputs) a non-finite entry.
    """
    _check(robot, q=q)
    return _backend(robot).com_and_frames(robot, q)


@jax.jit
def _contact_frame(robot: Robot, q):
    return _backend(robot).com_and_frames(robot, q)[1]


def contact_frame(robot: Robot, q: jax.Array) -> tuple[tuple[jax.Array, jax.Array], ...]:
    """World position ``(3,)`` and rotation ``(3, 3)`` of each contact frame at ``q``.

    Args:
      robot: the robot.
      q: positions ``(nq,)``.

    Returns:
      Per contact site ``(position, rotation)``.

    Raises:
      ValueError: on a wrong shape or (for concrete inputs) a non-finite entry.
    """
    _check(robot, q=q)
    return _contact_frame(robot, q)
