"""Where a robot touches the ground: its sites, a flat foot's sole corners, the feet's polygon.

What :func:`mppi_jax.robot.load_robot` reads from the model at the keyframe (host NumPy on
MuJoCo C's data): the contact and support sites by name (:func:`site_id`), a flat foot's
sole corners (:func:`sole_corner_sites`) and their place in its contact site's frame
(:func:`corner_offsets`), and for feet on the ground plane their counter-clockwise order and
support polygon (:func:`feet_polygon`). The traced counterparts, where the frames put the
feet at each step, are in :mod:`mppi_jax.contact`.
"""

from __future__ import annotations

import mujoco
import numpy as np

from mppi_jax.support import support_region_from_points

__all__ = ["site_id", "sole_corner_sites", "corner_offsets", "feet_polygon"]


def site_id(m: mujoco.MjModel, name: str, role: str) -> int:
    """The id of the site ``name`` (the ``role`` it plays, for the error), on the robot."""
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)
    if sid < 0:
        have = [m.site(i).name for i in range(m.nsite)]
        raise ValueError(
            f"the model has no site {name!r} for the {role}; "
            f"its sites are {have}. Add <site name={name!r}/> to the foot body, pass "
            "another name, or let mppi_jax.prepare_model infer the sites from the foot's "
            "geometry (mppi-leg check-model FILE shows what it infers)."
        )
    if m.site_bodyid[sid] == 0:
        raise ValueError(f"site {name!r} ({role}) is on the world body; it must be on the robot.")
    return sid


def sole_corner_sites(m: mujoco.MjModel, sites, names, sole_corners, point_feet) -> list:
    """Per contact site the site ids of its sole's corners (empty for a point foot)."""
    if sole_corners is None:
        return [() for _ in sites]
    if not point_feet:
        raise ValueError(
            "sole_corners goes with support_sites=None (feet on the ground plane); with "
            "(heel, toe) support sites the sole is that pair."
        )
    unknown = sorted(set(sole_corners) - set(names))
    if unknown:
        raise ValueError(f"sole_corners names {unknown}, not among contact_sites {list(names)}.")
    out = []
    for sid, name in zip(sites, names):
        ids = tuple(site_id(m, c, "sole corner") for c in sole_corners.get(name, ()))
        if ids and len(ids) < 3:
            raise ValueError(
                f"sole_corners[{name!r}] has {len(ids)} sites: a flat foot needs three or more "
                "corners to bound its sole."
            )
        for c in ids:
            if int(m.site_bodyid[c]) != int(m.site_bodyid[sid]):
                raise ValueError(
                    f"sole corner {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, c)!r} is not "
                    f"on the body of {name!r}: put the corner sites on the foot's own body."
                )
        out.append(ids)
    return out


def corner_offsets(d: mujoco.MjData, sites, corners) -> tuple:
    """Each corner in its contact site's frame at the keyframe (constant: the same body)."""
    out = []
    for sid, ids in zip(sites, corners):
        R = d.site_xmat[sid].reshape(3, 3)
        out.append(
            tuple(tuple(float(v) for v in R.T @ (d.site_xpos[c] - d.site_xpos[sid])) for c in ids)
        )
    return tuple(out)


def feet_polygon(d: mujoco.MjData, sites, names, offsets=()):
    """Feet on the ground at the keyframe: their counter-clockwise order, polygon, x span.

    The polygon is in world-aligned axes about the first contact site (what
    :func:`mppi_jax.contact.contact_quantities` uses for feet on the ground), spanned by
    each point foot's site and each flat foot's sole corners.

    Raises:
      ValueError: for fewer than three ground points, or ground points that span no area.
    """
    ground = []
    for i, s in enumerate(sites):
        R = d.site_xmat[s].reshape(3, 3)
        own = offsets[i] if offsets and offsets[i] else ((0.0, 0.0, 0.0),)
        ground += [d.site_xpos[s] + R @ np.asarray(o) for o in own]
    if len(ground) < 3:
        raise ValueError(
            f"support_sites=None (feet on the ground) needs at least three ground points to "
            f"bound a support polygon; got {list(names)}. Give a foot with a sole its (heel, "
            "toe) sites, or a flat foot its sole_corners."
        )
    g = np.array(ground)[:, :2] - d.site_xpos[sites[0]][:2]
    p = np.array([d.site_xpos[s][:2] for s in sites]) - d.site_xpos[sites[0]][:2]
    centre = p.mean(axis=0)
    angle = np.arctan2(p[:, 1] - centre[1], p[:, 0] - centre[0])
    order = tuple(int(i) for i in np.argsort(angle, kind="stable"))
    try:
        region = support_region_from_points(g)
    except ValueError as err:
        raise ValueError(f"the feet {list(names)} at the keyframe: {err}") from err
    return order, region, [float(g[:, 0].min()), float(g[:, 0].max())]
