"""The planar-biped family's defaults: the planar-leg family's, and the noise per contact set."""

from __future__ import annotations

import numpy as np

from mppi_jax.controller import Controller
from mppi_jax.controller import make_controller as _make_controller
from mppi_jax.robots import planar_leg
from mppi_jax.robots.planar_biped.biped import BOTH, Biped, joint_inertia
from mppi_jax.types import Task

__all__ = ["default_sigma", "make_controller"]


def default_sigma(biped: Biped, support: str = BOTH) -> np.ndarray:
    """The noise ``(nu,)`` on the contact set ``support``, a fraction of each torque limit.

    The planar-leg family's (:func:`mppi_jax.robots.planar_leg.default_sigma`), scaled per
    joint by the square root of its effective inertia on this contact set over that with
    both feet down (:func:`joint_inertia`; at most 1). A lifted leg's joints move only the
    leg below them (a lifted ankle on the shipped biped: 1.3 % of the inertia it moves
    standing), and the noise fit to balance the body flings them about: the foot's pitch
    wandered and its toe touched down. Scaled by the whole ratio (the same acceleration as
    standing) the lifted ankle's noise was too small to correct its own drift within the
    horizon (its pitch wandered to 0.27 rad and the toe touched down within 5 s); by the
    square root, between the same torque and the same acceleration, the foot held its
    height to 0.1 mm and its pitch to 0.03 rad (``docs/biped.md``). A measured choice
    between two derived ends, not a derivation.
    """
    robot = biped.on(support)
    ratio = joint_inertia(robot) / joint_inertia(biped.double)
    return planar_leg.default_sigma(robot) * np.sqrt(np.minimum(ratio, 1.0))


def make_controller(biped: Biped, support: str, task: Task, **config) -> Controller:
    """The controller of the contact set ``support``.

    The planar-leg family's defaults (all from the model: horizon, rollout step, observer,
    temperature) and :func:`default_sigma`.
    """
    robot = biped.on(support)
    return _make_controller(
        robot,
        task,
        planar_leg.default_config(robot, **config),
        sigma=default_sigma(biped, support),
        temperature=planar_leg.default_temperature(robot),
    )
