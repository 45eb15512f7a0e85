"""Contact quantities from the contact wrench: ZMP (centre of pressure), support region, friction.

The wrench of each contact frame is the one :func:`mppi_jax.dynamics.contact_dynamics`
returns: world-aligned force and moment on the robot at the frame's origin, rows as
``Robot.contact_rows``. All frames are summed into one wrench about the first contact frame's
origin (the sole point under the ankle for the planar leg) and expressed in that frame.

With foot-frame force ``(fx, fy, fz)`` and moment ``(mx, my, mz)`` about an origin on the
ground plane, the centre of pressure (the ZMP on flat ground) lies at::

    x_zmp = -my / fz,   y_zmp = mx / fz

in the foot frame (a normal load ``fz_i`` at ``x_i`` makes ``my = -sum x_i fz_i``).

The support region is ``Robot.support``, a :class:`SupportRegion` of half-planes in that frame
(:mod:`mppi_jax.support`, re-exported here): the sole interval ``[heel, toe]`` along the foot's
x axis for the planar leg, or a polygon in the foot's x-y plane.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mppi_jax import linalg as la
from mppi_jax.robot import Robot
from mppi_jax.support import (
    SupportRegion,
    support_region_from_interval,
    support_region_from_points,
)
from mppi_jax.types import ContactQuantities

__all__ = [
    "ContactQuantities",
    "SupportRegion",
    "contact_quantities",
    "feet_polygon_distance",
    "ground_hull_distance",
    "ground_points",
    "support_distance",
    "support_interval",
    "support_interval_distance",
    "support_region_from_interval",
    "support_region_from_points",
    "wrench6",
]

#: Normal forces below this [N] count as no contact; the ZMP is then evaluated with this
#: value in the denominator, which places it far outside the sole instead of at NaN/inf.
FZ_MIN = 1e-6


def wrench6(robot: Robot, wrench: jax.Array) -> jax.Array:
    """Scatters the ``(nc,)`` contact wrench into ``(n_sites, 6)`` rows ``(f, m)``."""
    if jnp.shape(wrench) != (robot.nc,):
        raise ValueError(f"wrench has shape {jnp.shape(wrench)}; {robot.name} needs ({robot.nc},).")
    out, i = [], 0
    zero = jnp.zeros((), wrench.dtype)
    for rows in robot.contact_rows:
        # Placed in Python (the rows are static), not scattered: a scatter is a kernel of its
        # own on a GPU.
        at = {int(r): i + n for n, r in enumerate(rows)}
        out.append(jnp.stack([wrench[at[r]] if r in at else zero for r in range(6)]))
        i += len(rows)
    return jnp.stack(out)


def support_distance(robot: Robot, x: jax.Array) -> jax.Array:
    """Signed distance of a foot-frame point from the support region ``robot.support`` [m].

    ``max_i(n_i . p - b_i)`` over the region's half-planes: negative inside (minus the
    distance to the nearest edge), positive outside (there a lower bound of the Euclidean
    distance, exact where the nearest point of the region is not a corner: enough to rank
    samples). For the planar sole it is
    ``max(heel - x, x - toe)``.

    Args:
      robot: the robot.
      x: for a 1-D region (the sole along the foot's x axis) the x coordinate, any shape;
        for a 2-D region the point ``(..., 2)`` in the foot's x-y plane.

    Returns:
      The signed distance, of ``x``'s shape (1-D region) or its leading shape (2-D).
    """
    region = robot.support
    # Written out per half-plane in Python (the region is static), elementwise: a dot, gather
    # or reduction would be a kernel of its own on a GPU in the rollout.
    terms = []
    for n, b in zip(region.normals.tolist(), region.offsets.tolist()):
        if region.dim == 1:
            # n = -1, 1 give heel - x and x - toe exactly (b = -heel, toe).
            if n[0] == 1.0:
                terms.append(x - b)
            elif n[0] == -1.0:
                terms.append(-b - x)
            else:
                terms.append(n[0] * x - b)
        else:
            terms.append(n[0] * x[..., 0] + n[1] * x[..., 1] - b)
    out = terms[0]
    for t in terms[1:]:
        out = jnp.maximum(out, t)
    return out


def support_interval(robot: Robot, frames: tuple[tuple[jax.Array, jax.Array], ...]):
    """The support region's ``(lo, hi)`` along the first contact frame's x axis [m] (traced).

    With one contact site (or several sharing one pair of support sites) it is the fixed
    ``robot.sole``. With a sole per site (``Robot.soles``: a biped's two feet) it is the
    span of all the soles where the frames put them, so that it follows a foot set down
    elsewhere than at the keyframe: on flat ground, the convex hull of the soles.

    Args:
      robot: the robot.
      frames: per contact site ``(position (3,), rotation (3, 3))`` in the world.
    """
    if len(robot.soles) < 2:
        return robot.sole
    p0, R0 = frames[0]
    ends = []
    for (p, R), (heel, toe) in zip(frames, robot.soles):
        # A point at s along site i's x axis, along the first frame's x axis:
        # x0 . (p_i - p0) + s x0 . x_i  (x0, x_i the frames' x axes, columns 0).
        off = R0[0, 0] * (p[0] - p0[0]) + R0[1, 0] * (p[1] - p0[1]) + R0[2, 0] * (p[2] - p0[2])
        dot = R0[0, 0] * R[0, 0] + R0[1, 0] * R[1, 0] + R0[2, 0] * R[2, 0]
        ends += [off + dot * heel, off + dot * toe]
    lo, hi = ends[0], ends[0]
    for e in ends[1:]:
        lo, hi = jnp.minimum(lo, e), jnp.maximum(hi, e)
    return lo, hi


def support_interval_distance(robot: Robot, frames, x: jax.Array) -> jax.Array:
    """:func:`support_distance` of ``x`` along the first contact frame's x axis [m].

    From :func:`support_interval`: the span of the soles where the frames put them.
    """
    if len(robot.soles) < 2:
        return support_distance(robot, x)
    lo, hi = support_interval(robot, frames)
    return jnp.maximum(lo - x, x - hi)


def feet_polygon_distance(robot: Robot, feet: jax.Array, p: jax.Array, contact_mask=None):
    """Signed distance of ``p`` from the polygon of the point feet in contact [m] (traced).

    The feet in contact, taken in ``robot.feet_order`` (counter-clockwise about their centre
    at the keyframe), bound a convex polygon; as for :func:`support_distance` the result is
    ``max_e(n_e . (p - a_e))`` over its edges: negative inside, positive outside. A foot
    lifted (``contact_mask`` 0) drops out: its two edges give way to the one that joins its
    neighbours in contact, so three feet bound a triangle, with no change of shape. With
    two feet in contact the polygon is their segment (the distance is then the distance
    from its line, >= 0); with one, the distance to that foot; with none, ``+inf``.

    Args:
      robot: a robot with point feet (``robot.point_feet``).
      feet: ``(n_sites, 2)`` the feet's ground points ``(x, y)``, in the frame of ``p``.
      p: the point ``(2,)``.
      contact_mask: optional ``(n_sites,)`` 0/1 per foot, 1 in contact (default all).
    """
    order = robot.feet_order
    n = len(order)
    dtype = p.dtype
    on = [jnp.ones((), bool) if contact_mask is None else contact_mask[i] > 0.5 for i in order]
    pts = [feet[i] for i in order]
    inf = jnp.asarray(jnp.inf, dtype)
    best = -inf
    for a in range(n):
        for step in range(1, n):
            b = (a + step) % n
            # Edge a -> b when both touch and every foot between them (counter-clockwise) is up.
            active = on[a] & on[b]
            for c in range(1, step):
                active = active & ~on[(a + c) % n]
            e = pts[b] - pts[a]
            length = jnp.sqrt(e[0] ** 2 + e[1] ** 2)
            safe = jnp.where(length > 0, length, 1.0)
            value = (e[1] * (p[0] - pts[a][0]) - e[0] * (p[1] - pts[a][1])) / safe
            best = jnp.maximum(best, jnp.where(active & (length > 0), value, -inf))
    count = sum(x.astype(dtype) for x in on)
    nearest = inf
    for a in range(n):
        r = jnp.sqrt((p[0] - pts[a][0]) ** 2 + (p[1] - pts[a][1]) ** 2)
        nearest = jnp.minimum(nearest, jnp.where(on[a], r, inf))
    return jnp.where(count >= 2, best, nearest)


def ground_points(robot: Robot, frames, contact_mask=None):
    """The feet's ground points where the frames put them: ``(points (K, 2), on (K,))``.

    Each point foot's site and each flat foot's sole corners (``robot.sole_corners``, in
    its site's frame), world-aligned about the first contact site, with 1 for the points of
    the feet in contact (``contact_mask``, default all).
    """
    p0 = frames[0][0]
    pts, on = [], []
    for i, (p, R) in enumerate(frames):
        corners = robot.sole_corners[i] if robot.sole_corners else ()
        m = jnp.ones((), p.dtype) if contact_mask is None else contact_mask[i]
        for c in corners or ((0.0, 0.0, 0.0),):
            w = p + la.matmul(R, jnp.asarray(c, p.dtype))
            pts.append(w[:2] - p0[:2])
            on.append(m)
    return jnp.stack(pts), jnp.stack(on)


def ground_hull_distance(points: jax.Array, p: jax.Array, on=None) -> jax.Array:
    """Signed distance of ``p`` from the convex hull of the points ``on`` [m] (traced).

    ``max_e(n_e . (p - a_e))`` over the hull's edges, as :func:`support_distance`: negative
    inside, positive outside. An ordered pair ``a -> b`` of points on is an edge where
    no point on lies to its right (counter-clockwise hull); its outward normal points right.
    Every pair is tried (``K (K - 1)``, written out: the shape never changes with ``on``).
    With the points on all on one line (or one point) the distance is to the nearest of
    them; with none, ``+inf``.

    Args:
      points: ``(K, 2)`` the ground points.
      p: the point ``(2,)``.
      on: optional ``(K,)`` 0/1 per point, 1 where its foot is in contact (default all).
    """
    k = points.shape[0]
    dtype = p.dtype
    act = [jnp.ones((), bool) if on is None else on[i] > 0.5 for i in range(k)]
    inf = jnp.asarray(jnp.inf, dtype)
    best = -inf
    tol = 1e-6  # [m]: float32 rounding of points a few decimetres apart
    area = jnp.zeros((), bool)
    for a in range(k):
        for b in range(k):
            if a == b:
                continue
            e = points[b] - points[a]
            length = jnp.sqrt(e[0] ** 2 + e[1] ** 2)
            safe = jnp.where(length > tol, length, 1.0)
            edge = act[a] & act[b] & (length > tol)
            left = jnp.zeros((), bool)
            for c in range(k):
                if c in (a, b):
                    continue
                d = points[c] - points[a]
                right = (e[1] * d[0] - e[0] * d[1]) / safe
                edge = edge & (~act[c] | (right <= tol))
                left = left | (act[c] & (right < -tol))
            value = (e[1] * (p[0] - points[a][0]) - e[0] * (p[1] - points[a][1])) / safe
            best = jnp.maximum(best, jnp.where(edge, value, -inf))
            area = area | (edge & left)  # a point off the edge's line: the hull has area
    # Points on in a line (or fewer than three) bound no area: the nearest one's distance.
    nearest = inf
    for a in range(k):
        r = jnp.sqrt((p[0] - points[a][0]) ** 2 + (p[1] - points[a][1]) ** 2)
        nearest = jnp.minimum(nearest, jnp.where(act[a], r, inf))
    return jnp.where(area, best, nearest)


def contact_quantities(
    robot: Robot,
    wrench: jax.Array,
    frames: tuple[tuple[jax.Array, jax.Array], ...],
    contact_mask: jax.Array | None = None,
) -> ContactQuantities:
    """ZMP, support-region test, normal force and friction ratio of the contact wrench.

    For feet on the ground (``robot.point_feet``) everything is in world-aligned axes about
    the first contact site (a point foot's site turns with its shank), and the support
    region is the polygon of the feet in contact where they stand
    (:func:`feet_polygon_distance`; with flat feet, the hull of their sole corners and the
    point feet, :func:`ground_hull_distance`).

    Args:
      robot: the robot.
      wrench: ``(nc,)`` contact wrench from :func:`mppi_jax.dynamics.contact_dynamics`.
      frames: per contact site ``(position (3,), rotation (3, 3))`` in the world, as from
        :func:`mppi_jax.dynamics.contact_frame`.
      contact_mask: optional ``(n_sites,)`` sites in contact (point feet: the lifted ones
        leave the support polygon; their wrench is 0 already).

    Returns:
      :class:`ContactQuantities`.
    """
    if not any(2 in rows for rows in robot.contact_rows):
        raise ValueError("the contact rows carry no normal force (fz): the ZMP is undefined.")
    if len(frames) != len(robot.contact_sites):
        raise ValueError(f"got {len(frames)} frames for {len(robot.contact_sites)} contact sites.")
    w = wrench6(robot, wrench)
    p0, R0 = frames[0]
    f = jnp.zeros(3, wrench.dtype)
    mom = jnp.zeros(3, wrench.dtype)
    for (p, _), ws in zip(frames, w):
        f = f + ws[:3]
        mom = mom + ws[3:] + jnp.cross(p - p0, ws[:3])
    if robot.point_feet:
        f_l, m_l = f, mom  # world-aligned axes at the first foot
    else:
        # 3x3 products written out (la.matmul): a batched dot this small is a kernel of its
        # own on a GPU.
        f_l, m_l = la.matmul(R0.T, f), la.matmul(R0.T, mom)
    fz = f_l[2]
    fz_safe = jnp.maximum(fz, FZ_MIN)
    zmp_local = jnp.stack([-m_l[1] / fz_safe, m_l[0] / fz_safe])
    if robot.point_feet:
        zmp = p0 + jnp.concatenate([zmp_local, jnp.zeros(1, zmp_local.dtype)])
        if robot.sole_corners:  # flat feet: the hull of every ground point in contact
            pts, on = ground_points(robot, frames, contact_mask)
            dist = ground_hull_distance(pts, zmp_local, on)
        else:
            feet = jnp.stack([p[:2] - p0[:2] for p, _ in frames])
            dist = feet_polygon_distance(robot, feet, zmp_local, contact_mask)
    else:
        zmp = p0 + la.matmul(R0, jnp.concatenate([zmp_local, jnp.zeros(1, zmp_local.dtype)]))
        if len(robot.soles) > 1:  # the span of the soles where they stand
            dist = support_interval_distance(robot, frames, zmp_local[0])
        else:
            dist = support_distance(robot, zmp_local[0] if robot.support.dim == 1 else zmp_local)
    return ContactQuantities(
        zmp_local=zmp_local,
        zmp=zmp,
        support_distance=dist,
        inside=(fz > 0) & (dist <= 0),
        normal_force=fz,
        friction_ratio=jnp.sqrt(jnp.square(f_l[0]) + jnp.square(f_l[1])) / fz_safe,
        force=f_l,
        moment=m_l,
    )
