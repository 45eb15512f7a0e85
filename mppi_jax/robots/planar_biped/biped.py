"""A planar biped: one floating base, two legs, a robot per set of feet in contact.

A biped's MJCF names each foot by a suffix ``s``: a contact site ``foot_s`` on the sole under
the ankle and ``heel_s`` / ``toe_s`` at the sole's ends (the shipped ``planar_biped``: ``_l``
and ``_r``). The whole-body dynamics holds still the feet in contact and no other
(Eq 3's contact rows are those of the contact set), so the biped is one
:class:`mppi_jax.Robot` per contact set, all of one MuJoCo model: both feet down
(:attr:`Biped.double`, whose support region spans both soles where they stand) and each
foot alone (:attr:`Biped.single`). A controller is built per contact set, and the closed
loop switches between them on the host between ticks (:mod:`.episode`): lifting a foot
takes its rows out of the model and its sole out of the support region.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import mujoco
import numpy as np

from mppi_jax.robot import Robot, load_robot, model_path

__all__ = [
    "Biped",
    "BOTH",
    "feet_of",
    "load_biped",
    "contact_terms",
    "contact_inverse_mass",
    "joint_inertia",
]

#: The name of the contact set with every foot down.
BOTH = "both"


class Biped(NamedTuple):
    """A planar biped's robots, one per contact set (static description, traced MJX models).

    Attributes:
      name: the model's name.
      feet: the feet's suffixes, e.g. ``("l", "r")``.
      double: the robot with both feet in contact.
      single: per foot (in :attr:`feet`' order) the robot standing on that foot alone.
    """

    name: str
    feet: tuple[str, str]
    double: Robot
    single: tuple[Robot, Robot]

    def on(self, support: str) -> Robot:
        """The robot of a contact set: :data:`BOTH` or a foot's suffix.

        Raises:
          ValueError: for another name (the message names the choices).
        """
        if support == BOTH:
            return self.double
        if support in self.feet:
            return self.single[self.feet.index(support)]
        raise ValueError(f"support={support!r}: choose {BOTH!r} or a foot, one of {self.feet}.")

    def other(self, foot: str) -> str:
        """The other foot's suffix."""
        return self.feet[1 - self.feet.index(foot)]


def feet_of(m: mujoco.MjModel) -> tuple[str, ...]:
    """The suffixes ``s`` of the model's feet: sites ``foot_s``, ``heel_s`` and ``toe_s``."""
    names = [m.site(i).name for i in range(m.nsite)]
    have = set(names)
    return tuple(
        n[len("foot_") :]
        for n in names
        if n.startswith("foot_") and {"heel_" + n[5:], "toe_" + n[5:]} <= have
    )


def load_biped(
    model: str | os.PathLike | mujoco.MjModel = "planar_biped", *, keyframe="stance", **options
) -> Biped:
    """Loads a planar biped: its robots for both feet down and for each foot alone.

    Args:
      model: a shipped model's name, an MJCF file or a compiled ``mujoco.MjModel`` with two
        feet named as this module says.
      keyframe: the stance keyframe, with both feet flat on the ground.
      options: :func:`mppi_jax.load_robot`'s backend options (``terms``, ``linalg``,
        ``jcdot``).

    Raises:
      ValueError: if the model has not exactly two feet (naming the sites it needs), or as
        :func:`mppi_jax.load_robot`.
    """
    if isinstance(model, mujoco.MjModel):
        m = src = model
    else:  # the file, so that each robot keeps its name and the file it came from
        src = str(model_path(str(model)))
        m = mujoco.MjModel.from_xml_path(src)
    feet = feet_of(m)
    if len(feet) != 2:
        raise ValueError(
            f"a planar biped needs two feet, each with sites foot_<s>, heel_<s> and toe_<s> "
            f"(e.g. foot_l, heel_l, toe_l); this model has {len(feet)}: {list(feet)}."
        )

    def robot(which):
        return load_robot(
            src,
            contact_sites=tuple("foot_" + s for s in which),
            support_sites=tuple(("heel_" + s, "toe_" + s) for s in which)
            if len(which) > 1
            else ("heel_" + which[0], "toe_" + which[0]),
            keyframe=keyframe,
            **options,
        )

    double = robot(feet)
    return Biped(
        name=double.name,
        feet=(feet[0], feet[1]),
        double=double,
        single=(robot(feet[:1]), robot(feet[1:])),
    )


def contact_terms(robot: Robot, q=None, contact_mask=None):
    """MuJoCo C's mass matrix and the contact rows' Jacobian at ``q`` (default the keyframe).

    ``J`` stacks, for each contact site at 1 in ``contact_mask`` (default all), the rows of
    ``[Jp; Jr]`` its ``contact_rows`` name (world axes). Returns ``(M (nv, nv), J, data)``,
    ``data`` the ``MjData`` at ``q`` after ``mj_forward``.
    """
    m = robot.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = robot.q0 if q is None else np.asarray(q, float)
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    rows = []
    mask = np.ones(len(robot.contact_sites)) if contact_mask is None else contact_mask
    for site, sel, on in zip(robot.contact_sites, robot.contact_rows, mask):
        if not on:
            continue
        jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jp, jr, site)
        rows.append(np.vstack([jp, jr])[list(sel)])
    return M, np.vstack(rows), d


def contact_inverse_mass(robot: Robot, q=None, contact_mask=None):
    """``Mc^-1 = M^-1 - M^-1 Jc^T (Jc M^-1 Jc^T)^-1 Jc M^-1`` at ``q`` (default the keyframe).

    The contact-consistent response of the generalised velocities to a generalised force
    (what Eq 3 gives), from MuJoCo C (:func:`contact_terms`), with only the contact sites at
    1 in ``contact_mask`` holding (default all). Returns ``(Mc_inv (nv, nv), data)``, ``data``
    the ``MjData`` at ``q`` after ``mj_forward``.
    """
    M, J, d = contact_terms(robot, q, contact_mask)
    Mi = np.linalg.inv(M)
    return Mi - Mi @ J.T @ np.linalg.pinv(J @ Mi @ J.T) @ J @ Mi, d


def joint_inertia(robot: Robot, q=None, contact_mask=None) -> np.ndarray:
    """Each actuated joint's effective inertia under the robot's contact set ``(nu,)``.

    ``1 / (e_j^T Mc^-1 e_j)`` (:func:`contact_inverse_mass`): the contact-consistent
    response of joint ``j`` to a torque on it alone (what Eq 3 gives), at ``q`` (default the
    keyframe); from MuJoCo C. A joint of a leg whose foot is down moves the body (large); of
    a lifted leg, the leg below it (small). With ``contact_mask`` (0/1 per contact site)
    only the sites at 1 hold.
    """
    Mc, _ = contact_inverse_mass(robot, q, contact_mask)
    B = robot.B
    return np.array([1.0 / float(B[:, i] @ Mc @ B[:, i]) for i in range(robot.nu)])
