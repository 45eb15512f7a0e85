"""How far inside the feet's polygon the quadruped keeps its centre of mass, from its noise.

MPPI's samples differ by torque noise, and the noise moves each sample's centre of
pressure (ZMP) about the mean's. Where the mean's ZMP sits closer to the polygon's edge
(shrunk by the task's ``zmp_margin``) than the samples' scatter, only the samples thrown
towards the edge pay the ZMP term, and the samples thrown the other way, which accelerate
the CoM *towards* the edge (the ZMP moves against the acceleration), win: the weighted
mean walks the CoM off the polygon. So the CoM must stand at least the scatter's reach
inside the shrunk polygon:

- :func:`zmp_scatter`: the ZMP's standard deviation ``(x, y)`` from one rollout step's
  torque noise, through the contact-consistent dynamics (Eq 3's ``Mc^-1``, MuJoCo C);
- :func:`noise_margin`: its reach in a tick, ``sqrt(2 ln(N T))`` standard deviations (the
  expected largest of the tick's ``N T`` draws), in its worse direction;
- the reference governor's ``com_margin`` (:mod:`.governor`), as the family's
  :func:`mppi_jax.robots.quadruped.make_controller` sets it by default: the task's
  ``zmp_margin``, plus the ZMP shift of the approach's largest acceleration (``z a / g``,
  ``a = gain x max_speed``, a table-cart bound), plus :func:`noise_margin` on the four
  feet at the stance for the parameters' own ``sigma``;
- the lift's margin over three feet (:func:`mppi_jax.robots.quadruped.lift.lift_margin`)
  is the task's ``zmp_margin`` plus :func:`noise_margin` on those three feet.

And what balance can take from a push at all: :func:`ankle_bound`, the linear inverted
pendulum's largest recoverable impulse in a direction (the CoP held at the polygon's edge);
how far one step's noise moves each foot's load: :func:`load_scatter`.
"""

from __future__ import annotations

import mujoco
import numpy as np

from mppi_jax.robot import Robot
from mppi_jax.robots.planar_biped.biped import contact_inverse_mass, contact_terms
from mppi_jax.robots.quadruped.episode import foot_radii
from mppi_jax.support import support_region_from_points

__all__ = ["zmp_scatter", "load_scatter", "step_sigma", "noise_margin", "ankle_bound"]


def zmp_scatter(robot: Robot, q, step_sigma, contact_mask=None) -> np.ndarray:
    """How far one rollout step's torque noise moves the ZMP, its std ``(x, y)`` [m].

    The noise ``step_sigma`` ``(nu,)`` [N m] (each joint's, independent) accelerates the
    CoM through the contact-consistent dynamics of the feet in ``contact_mask`` (Eq 3's
    ``Mc^-1``, :func:`mppi_jax.robots.planar_biped.biped.contact_inverse_mass`, at ``q``); a CoM
    acceleration ``a`` puts the ZMP ``z a / g`` behind it (``z`` the CoM's height over the
    feet). The CoM's part only: the trunk's angular momentum moves it too.
    """
    m = robot.mj_model
    mask = np.ones(len(robot.contact_sites)) if contact_mask is None else contact_mask
    Mc, d = contact_inverse_mass(robot, q, mask)
    Jcom = np.zeros((3, m.nv))
    mujoco.mj_jacSubtreeCom(m, d, Jcom, 1)
    A = Jcom @ Mc @ robot.B * np.asarray(step_sigma, float)[None, :]
    feet_z = np.mean([d.site_xpos[s][2] for s, on in zip(robot.contact_sites, mask) if on])
    z = d.subtree_com[1][2] - feet_z
    gravity = float(-m.opt.gravity[2])
    return z / gravity * np.sqrt(np.sum(A[:2] ** 2, axis=1))


def load_scatter(robot: Robot, q, step_sigma, contact_mask=None) -> np.ndarray:
    """How far one rollout step's torque noise moves each foot's normal force, its std [N].

    Eq 3's contact force is linear in the torque: ``d lam / d tau = -(Jc M^-1 Jc^T)^-1 Jc
    M^-1 B`` (M and the contact rows' Jacobian from MuJoCo C at ``q``,
    :func:`mppi_jax.robots.planar_biped.biped.contact_terms`). Each
    joint's noise ``step_sigma`` ``(nu,)`` [N m] independent, foot ``i``'s normal force
    scatters by ``sqrt(sum_j (d fz_i / d tau_j sigma_j)^2)``; ``(nf,)``, zero for the feet
    not in ``contact_mask`` (default all down).
    """
    mask = np.ones(len(robot.contact_sites)) if contact_mask is None else contact_mask
    M, J, _ = contact_terms(robot, q, mask)
    dlam = -np.linalg.solve(J @ np.linalg.solve(M, J.T), J @ np.linalg.solve(M, robot.B))
    out, row = np.zeros(len(robot.contact_sites)), 0
    for i, (sel, on) in enumerate(zip(robot.contact_rows, mask)):
        if not on:
            continue
        if 2 in sel:  # the foot's normal-force row (world z)
            fz = dlam[row + list(sel).index(2)] * np.asarray(step_sigma, float)
            out[i] = np.sqrt(np.sum(fz**2))
        row += len(sel)
    return out


def step_sigma(robot: Robot, sigma, config) -> np.ndarray:
    """The torque noise of one rollout step ``(nu,)`` [N m] of a controller.

    ``sigma`` is the controller's relative noise per control period (a fraction of each
    torque limit); a rollout step of ``rollout_dt`` holds a correction over
    ``rollout_dt / dt`` periods and its noise is scaled by ``sqrt(dt / rollout_dt)``.
    """
    step_dt = config.dt if config.rollout_dt is None else config.rollout_dt
    tau_max = np.max(np.abs(robot.tau_limits), axis=1)
    return np.asarray(sigma, float) * tau_max * np.sqrt(config.dt / step_dt)


def noise_margin(robot: Robot, sigma, config, q=None, contact_mask=None) -> float:
    """The farthest a tick's samples throw the ZMP beyond the mean's [m].

    ``sqrt(2 ln(N T))`` times the larger of :func:`zmp_scatter`'s two components at ``q``
    (default the stance keyframe) with the feet of ``contact_mask`` down (default all), for
    the relative noise ``sigma`` ``(nu,)`` and the controller's ``config`` (``N``, ``T``,
    ``dt``, ``rollout_dt``).
    """
    q = robot.q0 if q is None else q
    spread = float(np.max(zmp_scatter(robot, q, step_sigma(robot, sigma, config), contact_mask)))
    return float(np.sqrt(2.0 * np.log(config.num_samples * config.horizon)) * spread)


def ankle_bound(robot: Robot, q, direction, contact_mask=None) -> float:
    """The ankle strategy's largest recoverable horizontal impulse along ``direction`` [N s].

    The linear inverted pendulum, as :func:`mppi_jax.stress.ankle_bound` for the planar
    robots: an impulse ``J`` moves the capture point ``c + v / omega`` by ``J / (M omega)``,
    ``omega = sqrt(g / z)`` (``z`` the CoM's height over the ground points); the CoP can pull
    it back only while it lies in the support polygon, so ``J <= M omega d``, ``d`` the
    distance from the CoM's ground point to the polygon's edge along ``direction``. The
    polygon is the hull of the ground points (each point foot's site less its sphere's
    radius) of the feet in ``contact_mask`` (default all) at ``q``, from MuJoCo C.

    Args:
      robot: a quadruped (point feet on the ground).
      q: the position ``(nq,)``.
      direction: the push's horizontal direction ``(x, y)`` (any length but zero).
      contact_mask: the feet down ``(nf,)`` (at least three).

    Raises:
      ValueError: on a zero or non-finite direction, fewer than three feet down, or a CoM
        outside their polygon.
    """
    u = np.asarray(direction, float).ravel()
    if u.shape != (2,) or not np.all(np.isfinite(u)) or np.linalg.norm(u) == 0:
        raise ValueError(f"direction={direction!r} must be a finite nonzero (x, y).")
    u = u / np.linalg.norm(u)
    m = robot.mj_model
    mask = np.ones(len(robot.contact_sites), bool) if contact_mask is None else contact_mask
    mask = np.asarray(mask, float) > 0.5
    if mask.sum() < 3:
        raise ValueError(f"contact_mask={contact_mask!r}: a polygon needs three feet down.")
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(q, float)
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    sites = [int(s) for s, on in zip(robot.contact_sites, mask) if on]
    radius = foot_radii(robot)[mask]
    ground = np.array([d.site_xpos[s] for s in sites]) - radius[:, None] * np.array([0, 0, 1.0])
    com = d.subtree_com[1]
    mass = float(np.sum(m.body_mass[1:]))
    omega = float(np.sqrt(-m.opt.gravity[2] / (com[2] - ground[:, 2].mean())))
    region = support_region_from_points(ground[:, :2] - com[:2])
    reach = region.normals @ u
    inside = region.offsets
    if np.any(inside <= 0):
        raise ValueError("the CoM's ground point is outside the feet's polygon at q.")
    return float(mass * omega * np.min(inside[reach > 0] / reach[reach > 0]))
