"""The support region of the stance foot: a convex set of half-planes in the foot's frame.

Static (NumPy), built once at load time. It lives apart from :mod:`mppi_jax.contact`, which
evaluates it, because :mod:`mppi_jax.robot` builds one for every robot and
:mod:`mppi_jax.contact` depends on the robot: here it depends on nothing in the package.
:mod:`mppi_jax.contact` re-exports everything in this module.

A region is ``{p : normals @ p <= offsets}`` with unit normals, in the coordinates of the
first contact frame: ``d = 1`` for a sole along the foot's x axis (the planar case, two
half-lines), ``d = 2`` for a polygon in the foot's x-y plane. ``max_i(n_i . p - b_i)`` is
then negative inside (minus the distance to the nearest edge) and positive outside (a lower
bound of the Euclidean distance, exact where the nearest point of the region is not a corner).
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["SupportRegion", "support_region_from_interval", "support_region_from_points"]

#: Relative tolerance below which hull points count as collinear or coincident.
_HULL_RTOL = 1e-12


@dataclasses.dataclass(frozen=True, eq=False)
class SupportRegion:
    """A convex support region ``{p : normals @ p <= offsets}`` (static, NumPy).

    Attributes:
      normals: ``(m, d)`` outward unit normals of the ``m`` half-planes, in the first contact
        frame's coordinates (``d = 1``: along its x axis; ``d = 2``: in its x-y plane).
      offsets: ``(m,)`` offsets ``b_i`` [m]: the half-plane is ``n_i . p <= b_i``.
    """

    normals: np.ndarray
    offsets: np.ndarray

    def __post_init__(self):
        n = np.array(self.normals, dtype=float)
        b = np.array(self.offsets, dtype=float)
        if n.ndim != 2 or n.shape[1] not in (1, 2) or n.shape[0] < 2:
            raise ValueError(
                f"normals has shape {n.shape}; a support region needs (m, 1) or (m, 2) with "
                "m >= 2 half-planes."
            )
        if b.shape != (n.shape[0],):
            raise ValueError(
                f"offsets has shape {b.shape}; normals {n.shape} need ({n.shape[0]},)."
            )
        if not (np.all(np.isfinite(n)) and np.all(np.isfinite(b))):
            raise ValueError("normals and offsets must be finite.")
        if not np.allclose(np.linalg.norm(n, axis=1), 1.0, rtol=0, atol=1e-9):
            raise ValueError("normals must be unit vectors (the distance is n . p - b).")
        n.setflags(write=False)
        b.setflags(write=False)
        object.__setattr__(self, "normals", n)
        object.__setattr__(self, "offsets", b)

    @property
    def dim(self) -> int:
        """Dimension ``d`` of the points the region holds: 1 (a sole interval) or 2 (a polygon)."""
        return int(self.normals.shape[1])

    def __repr__(self) -> str:
        rows = ", ".join(
            f"{tuple(float(v) for v in n)}.p <= {float(b):.6g}"
            for n, b in zip(self.normals, self.offsets)
        )
        return f"SupportRegion(d={self.dim}: {rows})"


def support_region_from_interval(heel: float, toe: float) -> SupportRegion:
    """The sole ``[heel, toe]`` along the foot's x axis as a 1-D region.

    The half-planes are ``-x <= -heel`` then ``x <= toe``, so the distance is
    ``max(heel - x, x - toe)``.

    Args:
      heel: rear end of the sole along the first contact frame's x axis [m].
      toe: front end [m]; must exceed ``heel``.

    Returns:
      The :class:`SupportRegion`, ``d = 1``.

    Raises:
      ValueError: if ``toe <= heel`` or either is not finite.
    """
    heel, toe = float(heel), float(toe)
    if not (np.isfinite(heel) and np.isfinite(toe) and toe > heel):
        raise ValueError(f"sole [heel, toe] = [{heel}, {toe}]: need finite heel < toe.")
    return SupportRegion(normals=np.array([[-1.0], [1.0]]), offsets=np.array([-heel, toe]))


def _convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise hull vertices of 2-D points (Andrew's monotone chain).

    Collinear and repeated points are dropped; the tolerance scales with the points' extent.
    """
    pts = np.unique(points, axis=0)  # sorted by x, then y
    if len(pts) < 3:
        return pts
    scale = float(np.max(np.abs(pts - pts[0]))) or 1.0
    tol = _HULL_RTOL * scale * scale

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    def chain(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and cross(out[-2], out[-1], p) <= tol:
                out.pop()
            out.append(p)
        return out

    lower, upper = chain(pts), chain(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def support_region_from_points(points) -> SupportRegion:
    """The convex hull of foot-frame points (sole corners, say) as a 2-D region.

    Args:
      points: ``(k, 2)`` points ``(x, y)`` in the first contact frame [m], ``k >= 3`` and not
        all on one line. Points inside the hull are ignored.

    Returns:
      The :class:`SupportRegion`, ``d = 2``: one half-plane per hull edge, counter-clockwise.

    Raises:
      ValueError: on a wrong shape, a non-finite point, or points that span no area.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 3:
        raise ValueError(f"points has shape {pts.shape}; a polygon needs (k, 2) with k >= 3.")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite.")
    hull = _convex_hull(pts)
    if len(hull) < 3:
        raise ValueError("the points lie on one line: they bound no support area.")
    edges = np.roll(hull, -1, axis=0) - hull
    # Outward normal of a counter-clockwise edge (ex, ey) is (ey, -ex).
    normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    offsets = np.sum(normals * hull, axis=1)
    return SupportRegion(normals=normals, offsets=offsets)
