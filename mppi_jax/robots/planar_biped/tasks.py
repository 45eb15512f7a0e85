"""The planar biped's task: a base goal on the feet in contact, a lifted foot's target.

One task per contact set (:mod:`.biped`), all with the same parameters, so that the closed
loop changes only the controller between ticks. The cost of a rollout step is the
planar-leg family's (:func:`mppi_jax.robots.planar_leg.tasks.leg_cost`: the base goal and
its goal-seeking velocity, the pitch, the CoM's acceleration, the ZMP and the capture point
inside the support region, which on both feet is the span of both soles), with the contact
terms taken per foot (each foot's normal force above ``fz_min``, and its friction in force
form, ``|fx| - mu fz``, finite as its load goes to zero) and terms of the biped's own:

- both feet down, ``foot_cop``: each foot's own centre of pressure inside its own sole (the
  ZMP inside the span of both soles is not enough: a foot whose share of the load has its
  centre of pressure past its toe tips over, whatever the sum does);
- both feet down, ``unload``: a foot's normal and tangential force, as a fraction of the
  weight, scaled by that foot's ``unload`` parameter (0 off, 1 on); linear, so that its
  pull stays as the load comes near zero. Its normal-force floor ``fz_min`` is scaled by
  ``1 - unload`` as well: a foot being unloaded may carry nothing. This is the weight
  shift before a foot is lifted;
- both feet down, the load shared by the lever rule (``allocate``, unless a foot is being
  unloaded): two flat feet on a floating base are a closed chain, and of the six torques
  only three set the motion; the other three only move load between the feet. Sampled
  joint by joint, the split wanders: after a push forward both feet's centres of pressure
  went to their toes with the load still half on the rear foot, the feet rolled, and the
  model's best plans let the rear foot pull. So every rollout step's torque is moved by the
  internal torque (:func:`mppi_jax.dynamics.internal_torque`) that gives this split with
  the same motion: each foot's centre of pressure at its sole's middle where the total's
  place allows (the load in proportion to the total's distance from the other foot's
  middle), else the lighter foot keeping ``fz_min`` and the two feet's margins to tipping
  (``half sole x load - |moment about the middle|``) equal; the horizontal force in
  proportion to the load (the same friction ratio on both);
- one foot down, the lifted foot (its contact site) asked to a world target ``swing``
  ``(x, z)``: its position error, its velocity from a goal-seeking velocity (the base's
  gain and speed cap), and its pitch from the standing foot's (flat over flat ground).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mppi_jax import costs, dynamics
from mppi_jax import linalg as la
from mppi_jax.contact import wrench6
from mppi_jax.robot import Robot
from mppi_jax.robots.planar_biped.biped import BOTH, Biped
from mppi_jax.robots.planar_leg import defaults as leg_defaults
from mppi_jax.robots.planar_leg.base import base_state, base_xz, planar_base
from mppi_jax.robots.planar_leg.tasks import (
    TRACK_TERMS,
    CostSettings,
    leg_cost,
    make_settings,
    noise_from_left,
)
from mppi_jax.sim.metrics import time_to_within
from mppi_jax.task import check_array, check_weights, weighted_sum
from mppi_jax.types import Task

__all__ = [
    "WEIGHTS",
    "WEIGHT_DOCS",
    "SWING_TERMS",
    "BipedParams",
    "biped_task",
    "default_weights",
    "swing_frame",
]

#: The biped's own cost terms and their weights (the rest are the planar-leg family's).
WEIGHTS = {
    "foot_cop": 1000.0,
    "unload": 1.0e3,
    "swing": 1.0e4,
    "swing_velocity": 2.0e3,
    "swing_pitch": 1.0e3,
}
#: What each of :data:`WEIGHTS` weighs.
WEIGHT_DOCS = {
    "foot_cop": "each foot's own centre of pressure outside its sole shrunk by zmp_margin "
    "(as zmp: 1 per cm)",
    "unload": "normal plus tangential force of a foot being unloaded, over the weight",
    "swing": "squared error of the lifted foot from its target [1/m^2]",
    "swing_velocity": "its velocity from the goal-seeking one [s^2/m^2]",
    "swing_pitch": "squared sine of its pitch from the standing foot's",
}
#: The terms that track a target (and count again at the horizon's end).
SWING_TERMS = ("swing", "swing_velocity", "swing_pitch")


class BipedParams(NamedTuple):
    """The biped task's traced parameters (the same for every contact set).

    Attributes:
      goal: the base goal, world ``(x, z)`` [m].
      swing: the lifted foot's target, world ``(x, z)`` of its contact site [m] (used where
        one foot is down).
      unload: per foot (the biped's ``feet`` order) 0 to 1: how much its load is asked off
        (used where both feet are down).
      weights: one weight per cost term.
      cost: the shapes of the terms (the planar-leg family's
        :class:`mppi_jax.robots.planar_leg.tasks.CostSettings`).
    """

    goal: jax.Array
    swing: jax.Array
    unload: jax.Array
    weights: dict
    cost: CostSettings


def default_weights(robot: Robot) -> dict:
    """The planar-leg family's weights for ``robot`` and the biped's :data:`WEIGHTS`."""
    return {**leg_defaults.default_weights(robot), **WEIGHTS}


def swing_frame(biped: Biped, stance: str, q: jax.Array, qd: jax.Array):
    """The lifted foot's contact site where ``stance`` is down (traced).

    Returns its world ``(x, z)``, its velocity ``(vx, vz)`` and its rotation ``(3, 3)``.
    """
    swing = biped.on(biped.other(stance))
    p, R = dynamics.com_and_frames(swing, q)[1][0]
    v = la.matmul(dynamics.rigid_body_terms(swing, q, qd).Jc, qd)  # rows fx, fz, my
    return jnp.stack([p[0], p[2]]), jnp.stack([v[0], v[1]]), R


def biped_task(
    biped: Biped, support: str = BOTH, *, zmp: str = "smooth", share_load: bool = True
) -> Task:
    """The biped's task on the contact set ``support`` (:data:`BOTH` or a foot's suffix).

    With both feet down and ``share_load`` (the default), the task's ``allocate`` sets how
    the feet share the contact wrench that the sampled torques give (the lever rule, see
    the module's docstring): MPPI's samples choose the motion, the model the split.

    Returns:
      The :class:`mppi_jax.types.Task`. Its ``make_params(goal, swing=None, unload=None,
      weights=None, settings=None)``: the base goal ``(x, z)`` [m]; the lifted foot's target
      ``(x, z)`` (default: where it stands at the keyframe); per foot 0 to 1 how much of its
      load is asked off (default none); overrides of the weights and settings by name. Its
      reference rows are ``(goal x, goal z, swing x, swing z)``.
    """
    robot = biped.on(support)
    base = planar_base(robot)
    leg_stage, _ = leg_cost(robot, base, zmp=zmp)
    dtype = robot.dtype
    weights0 = default_weights(robot)
    m = robot.mj_model
    weight = float(np.sum(m.body_mass) * np.linalg.norm(m.opt.gravity))
    double = support == BOTH
    sites = biped.feet if double else (support,)
    omega = float(leg_defaults.pendulum(robot)[2])
    # Where each foot's site stands at the keyframe: the default swing target.
    q0 = jnp.asarray(robot.q0, dtype)
    home = {
        s: np.asarray(dynamics.com_and_frames(biped.on(s), q0)[1][0][0], float) for s in biped.feet
    }

    def stage_cost(params, ref, s):
        c = params.cost
        out = leg_stage(params, ref, s)
        # The contact terms per foot: a foot's share of the load is what must stay positive
        # and inside its friction cone, not the sum's.
        w = wrench6(robot, s.dyn.wrench)
        uni, fric, unload, cop = [], [], [], []
        for i, foot in enumerate(sites):
            fx, fz = w[i, 0], w[i, 2]
            if double:
                # Its centre of pressure along its own x axis: a load fz at x makes
                # my = -x fz about the site (flat or tilted, in the foot's frame).
                _, R = s.dyn.frames[i]
                f_l, m_l = la.matmul(R.T, w[i, :3]), la.matmul(R.T, w[i, 3:])
                x = -m_l[1] / jnp.maximum(f_l[2], c.fz_min)
                heel, toe = robot.soles[i]
                cop.append(costs.zmp_smooth(jnp.maximum(heel - x, x - toe), c.zmp_margin))
            share = params.unload[biped.feet.index(foot)] if double else 0.0
            uni.append(costs.unilateral(fz, c.fz_min * (1.0 - share)))
            fric.append(jnp.square(jnp.maximum(jnp.abs(fx) - c.mu * fz, 0.0) / weight))
            if double:
                # Linear, not squared: its pull stays as strong as the load comes near zero.
                unload.append(share * (jnp.abs(fz) + jnp.abs(fx)) / weight)
        out["unilateral"] = sum(uni[1:], uni[0])
        out["friction"] = sum(fric[1:], fric[0])
        if double:
            out["unload"] = sum(unload[1:], unload[0])
            out["foot_cop"] = sum(cop[1:], cop[0])
        else:
            p, v, R = swing_frame(biped, support, s.x.q, s.x.qd)
            target = ref[2:4]
            v_star = costs.goal_velocity(p, target, c.approach_gain, c.max_speed)
            out["swing"] = la.small_sum(jnp.square(p - target))
            out["swing_velocity"] = la.small_sum(jnp.square(v - v_star))
            _, R0 = s.frames[0]
            out["swing_pitch"] = jnp.square(R[0, 2] * R0[0, 0] - R[0, 0] * R0[0, 2])
        return out

    def terminal_cost(params, ref, s, stage):
        track = {n: stage[n] for n in TRACK_TERMS + SWING_TERMS if n in stage}
        return {"terminal": weighted_sum(track, params.weights)}

    def plan(params, state, x0, horizon):
        row = jnp.concatenate([params.goal, params.swing])
        return jnp.broadcast_to(row, (horizon.steps, 4)), state

    def noise_scale(params, ref, x0):
        # What is left to do (the goal task's measure: a capture point's distance from its
        # target, over noise_length): the base's, and where a foot is lifted, that foot's.
        c, row = params.cost, ref[0]
        p, v, _, _ = base_state(base, x0.q, x0.qd)
        left = jnp.sqrt(la.small_sum(jnp.square(p + v / omega - row[0:2])))
        if not double:
            ps, vs, _ = swing_frame(biped, support, x0.q, x0.qd)
            left = jnp.maximum(left, jnp.sqrt(la.small_sum(jnp.square(ps + vs / omega - row[2:4]))))
        return noise_from_left(c, left)

    sole_mid = [0.5 * (h + t) for h, t in robot.soles] if double else []
    sole_half = [0.5 * (t - h) for h, t in robot.soles] if double else []

    def allocate(params, x, wrench, frames):
        # Both feet down: the load shared by the lever rule. Each foot's centre of pressure
        # at the middle of its sole where the total's allows (the load split in proportion
        # to the total's distance from the other sole's middle), else the lighter foot at
        # fz_min and the two feet's margins to tipping equal (below); the horizontal force
        # in proportion to the load (the same friction ratio on both). The totals (forces,
        # moment), hence the motion, are the sampled torque's. Off while a foot is being
        # unloaded (the unload term asks for that).
        c = params.cost
        w = wrench6(robot, wrench)
        fx, fz, my = w[:, 0], w[:, 2], w[:, 4]
        px = [frames[i][0][0] for i in range(2)]
        pz = [frames[i][0][2] for i in range(2)]
        ax = [frames[i][1][0, 0] for i in range(2)]
        mid = [px[i] + ax[i] * sole_mid[i] for i in range(2)]
        half = [jnp.abs(ax[i]) * sole_half[i] for i in range(2)]
        Fx, Fz = fx[0] + fx[1], fz[0] + fz[1]
        M = sum(my[i] + pz[i] * fx[i] - px[i] * fz[i] for i in range(2))
        lo = c.fz_min
        use = (Fz > 2.0 * lo) & (jnp.max(params.unload) <= 0.0)
        Fz_s = jnp.where(use, Fz, 1.0)
        kappa = Fx / Fz_s
        a = [mid[i] - kappa * pz[i] for i in range(2)]
        D = a[0] - a[1]  # the middles' distance: nonzero unless the feet stand side by side
        D_s = jnp.where(jnp.abs(D) > 1e-6, D, 1e-6)
        f0 = jnp.clip((-M - Fz_s * a[1]) / D_s, lo, Fz_s - lo)
        f = [f0, Fz_s - f0]
        # What is left of the moment once the loads are split: offsets of the centres of
        # pressure from the sole middles, nu_i = f_i * offset_i, summing to V. Each foot
        # tips when |nu_i| > half_i * f_i; the split keeps the smaller of the two margins
        # as large as it can be (equal margins, or the lighter foot's centre of pressure
        # at its middle where equal margins would put it on the other side).
        V = -M - f[0] * a[0] - f[1] * a[1]
        cap = [half[i] * f[i] for i in range(2)]
        sgn = jnp.where(V >= 0.0, 1.0, -1.0)
        m = 0.5 * (cap[0] + cap[1] - jnp.abs(V))
        nu0 = sgn * (cap[0] - m)
        nu1 = sgn * (cap[1] - m)
        nu0, nu1 = (
            jnp.where(cap[0] < m, 0.0, jnp.where(cap[1] < m, V, nu0)),
            jnp.where(cap[0] < m, V, jnp.where(cap[1] < m, 0.0, nu1)),
        )
        nu = [nu0, nu1]
        rows = []
        for i, site_rows in enumerate(robot.contact_rows):
            # The centre of pressure at mid_i + nu_i / f_i: a moment -(cop - x_i) f_i about
            # the site (written without the division, finite at any load).
            new = {0: kappa * f[i], 2: f[i], 4: -(mid[i] - px[i]) * f[i] - nu[i]}
            rows += [new.get(int(r), w[i, int(r)]) for r in site_rows]
        target = jnp.stack(rows)
        return jnp.where(use, target, wrench)

    def make_params(goal, swing=None, unload=None, weights=None, settings=None) -> BipedParams:
        g = check_array("goal", goal, (2,), dtype, "a finite base position (x, z) in metres")
        if swing is None:
            other = biped.feet[0] if double else biped.other(support)
            swing = home[other][[0, 2]]
        sw = check_array("swing", swing, (2,), dtype, "a finite foot position (x, z) in metres")
        un = check_array(
            "unload",
            np.zeros(2) if unload is None else unload,
            (2,),
            dtype,
            "one number from 0 to 1 per foot",
        )
        if np.any(un < 0) or np.any(un > 1):
            raise ValueError(f"unload={un.tolist()}: each entry must be from 0 to 1.")
        return BipedParams(
            goal=jnp.asarray(g, dtype),
            swing=jnp.asarray(sw, dtype),
            unload=jnp.asarray(un, dtype),
            weights=check_weights(weights, weights0, dtype),
            cost=make_settings(robot, settings),
        )

    def evaluate(log, params: BipedParams) -> dict:
        goal = np.asarray(params.goal, float)
        t = np.asarray(log.t, float)
        err = np.linalg.norm(np.asarray(log.position, float) - goal, axis=-1)
        return {
            "final_error": float(err[-1]),
            "time_to_5mm": time_to_within(t, err, 5e-3),
            "success": bool(err[-1] < 5e-3),
        }

    return Task(
        name="biped-" + support,
        init=lambda params, q: (),
        plan=plan,
        stage_cost=stage_cost,
        terminal_cost=terminal_cost,
        make_params=make_params,
        evaluate=evaluate,
        observe=lambda q: base_xz(base, q),
        noise_scale=noise_scale,
        allocate=allocate if double and share_load else None,
    )
