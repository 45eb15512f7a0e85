"""Robot description: an MJCF model plus the static facts the whole-body dynamics needs.

A :class:`Robot` is immutable. Its only traced content is the ``mjx.Model`` and a template
``mjx.Data``; every index, the actuation matrix, the support region and the dynamics' backend
options (``terms``, ``linalg``, ``jcdot``: :mod:`mppi_jax.dynamics.options`) are static Python /
NumPy values fixed at load time. It is a JAX pytree, so it can be passed to jitted functions
as an ordinary argument; passing the same ``Robot`` again does not recompile, and a robot
with other options (:meth:`Robot.with_options`) compiles anew.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from mppi_jax.dynamics.manifold import position_map
from mppi_jax.dynamics.options import resolve_options
from mppi_jax.dynamics.planar import PlanarTree
from mppi_jax.ground import corner_offsets, feet_polygon, site_id, sole_corner_sites
from mppi_jax.support import (
    SupportRegion,
    support_region_from_interval,
)

__all__ = ["Robot", "load_robot", "model_path", "MODELS", "actuation", "joint_chain"]

# Installed wheels carry the models inside the package (pyproject maps models/ to
# mppi_jax/models); a source checkout has them at the repository's top level.
_HERE = Path(__file__).resolve().parent
_MODELS_DIR = next(
    (p for p in (_HERE / "models", _HERE.parent / "models") if (p / "planar_leg.xml").is_file()),
    _HERE / "models",
)

#: Models shipped with the package, by short name.
MODELS = {
    "planar_leg": "planar_leg.xml",
    "planar_leg_free": "planar_leg_free.xml",
    "planar_biped": "planar_biped.xml",
    "quadruped": "quadruped.xml",
}

#: Names of the six rows of a site Jacobian / wrench: force x, y, z then moment x, y, z
#: (world-aligned axes, at the site's origin).
WRENCH_ROWS = ("fx", "fy", "fz", "mx", "my", "mz")


def model_path(name: str) -> Path:
    """Returns the path of a shipped model, by short name or file name.

    Args:
      name: ``"planar_leg"``, ``"planar_leg_free"`` (with or without ``.xml``), or a path to an
        existing MJCF file.

    Raises:
      FileNotFoundError: if nothing by that name exists.
    """
    if os.path.isfile(name):
        return Path(name)
    stem = name[:-4] if name.endswith(".xml") else name
    if stem in MODELS:
        return _MODELS_DIR / MODELS[stem]
    raise FileNotFoundError(
        f"no model {name!r}: pass a path to an MJCF file or one of {sorted(MODELS)}"
    )


@dataclasses.dataclass(frozen=True, eq=False)
class Robot:
    """A legged robot for whole-body MPPI.

    Attributes:
      mj_model: the MuJoCo C model (for plants and reference checks).
      model: the MJX model (traced).
      data0: a template MJX data at the keyframe (traced; only its buffers are reused).
      name: the model's name.
      nq, nv, nu: sizes of the position, velocity and actuation vectors.
      base_dofs: dof indices that no actuator drives (the floating base).
      actuated_dofs: dof index (into ``qd``) driven by each actuator, in actuator order.
      actuated_qpos: position address (into ``q``) of each actuator's joint, in actuator
        order. Equal to ``actuated_dofs`` for hinges and slides (``nq == nv``), named apart so
        that position and velocity indices are not confused.
      B: actuation selection matrix, shape ``(nv, nu)``: generalized force = ``B @ tau``
        (0 and 1: ``tau`` is the torque at each actuated joint).
      tau_limits: ``(nu, 2)`` lower/upper joint torque of each actuator [N m]: the ctrl range
        through the gain and the gear, clipped by the force range.
      ctrl_per_torque: ``(nu,)`` the actuator input per unit of joint torque,
        ``1 / (gear x gain)``; :func:`mppi_jax.plant.to_ctrl` maps torques to ``ctrl``.
      dof_range: ``(nv, 2)`` lower/upper joint limit of each dof [m, rad]: ``-inf, inf``
        where its joint is not limited (MuJoCo's ``jnt_limited`` and ``jnt_range``).
      contact_sites: site ids of the contact frames, in order.
      contact_rows: for each contact site, the rows of its 6-row wrench (see ``WRENCH_ROWS``)
        that are constrained. The stacked contact Jacobian ``Jc`` has ``nc = sum(len(rows))`` rows.
      contact_full_rank: whether ``Jc`` has full row rank at the keyframe; if not, the dynamics
        uses a pseudo-inverse instead of a Cholesky factorisation of ``Jc M^-1 Jc^T``.
      sole: ``(heel, toe)``: the support region along the first contact frame's x axis [m],
        relative to its origin, at the keyframe (with several contact sites: the span of
        all their soles).
      soles: per contact site its own sole ``(heel, toe)`` along its frame's x axis [m];
        with several sites the support region is the span of them all where the feet stand
        (:func:`mppi_jax.contact.support_interval`). Empty where several sites share one
        pair of support sites: the region is then fixed, ``support``.
      support: the support region as half-planes in the first contact frame
        (:class:`mppi_jax.support.SupportRegion`; from the sole, ``d = 1``).
      q0: keyframe position, shape ``(nq,)``.
      has_passive: whether the model has joint springs or dampers (static switch).
      terms: where the dynamics gets its rigid-body terms: ``"planar"`` (closed forms) or
        ``"mjx"``.
      linalg: how the small solves of Eq 3 run: ``"unrolled"`` or ``"lapack"``.
      jcdot: how the MJX path gets ``Jcdot qd``: ``"analytic"`` or ``"jvp"``.
      planar_tree: the planar tree's static description where ``terms == "planar"``, else
        None (built once at load, not at every trace).
      source_xml: the MJCF of a model made ready by :func:`mppi_jax.prepare_model` (what the
        viewer builds its scene from), else None: the model is its file.
      rotations: per free or ball joint ``(qpos address, dof address)`` of its unit
        quaternion ``(w, x, y, z)`` and of its angular velocity (in the joint's child frame,
        as MuJoCo has it); empty where every joint is a hinge or a slide (``nq == nv``).
        :func:`mppi_jax.dynamics.integrate` moves these on the sphere.
      feet_order: for point feet (``support_sites=None`` at load: each contact site a point
        whose force has three rows), the contact sites' indices in counter-clockwise order
        around their centre at the keyframe, seen from above: the order in which the feet
        in contact bound the support polygon (:func:`mppi_jax.contact.feet_polygon_distance`).
        Empty for feet with soles.
      sole_corners: with ``support_sites=None``, per contact site the ground points of its
        sole in the site's own frame ``((x, y, z), ...)`` [m]: empty for a point foot (its
        ground point is the site), three or more for a flat foot (``load_robot``'s
        ``sole_corners``). Empty altogether where no foot has corners. With any, the support
        polygon is the convex hull of the ground points of the feet in contact
        (:func:`mppi_jax.contact.ground_hull_distance`).
    """

    mj_model: mujoco.MjModel
    model: mjx.Model
    data0: mjx.Data
    name: str
    nq: int
    nv: int
    nu: int
    base_dofs: tuple[int, ...]
    actuated_dofs: tuple[int, ...]
    actuated_qpos: tuple[int, ...]
    B: np.ndarray
    tau_limits: np.ndarray
    ctrl_per_torque: np.ndarray
    dof_range: np.ndarray
    contact_sites: tuple[int, ...]
    contact_rows: tuple[tuple[int, ...], ...]
    contact_full_rank: bool
    sole: tuple[float, float]
    support: SupportRegion
    q0: np.ndarray
    has_passive: bool
    terms: str
    linalg: str
    jcdot: str
    planar_tree: PlanarTree | None
    source_xml: str | None = None
    soles: tuple[tuple[float, float], ...] = ()
    rotations: tuple[tuple[int, int], ...] = ()
    feet_order: tuple[int, ...] = ()
    sole_corners: tuple[tuple[tuple[float, float, float], ...], ...] = ()

    @property
    def nc(self) -> int:
        """Number of constrained contact directions (rows of ``Jc``)."""
        return sum(len(r) for r in self.contact_rows)

    @property
    def point_feet(self) -> bool:
        """Whether the feet stand on the ground plane (``support_sites=None`` at load).

        Their support polygon is the one the feet in contact span (point feet, and flat
        feet by their ``sole_corners``), in world-aligned axes.
        """
        return bool(self.feet_order)

    @property
    def dtype(self):
        """Floating dtype of the MJX model's arrays (float32, or float64 under x64)."""
        return self.data0.qpos.dtype

    def with_options(
        self,
        *,
        terms: str | None = None,
        linalg: str | None = None,
        jcdot: str | None = None,
    ) -> Robot:
        """The same robot with other dynamics backend options (no reload).

        The new robot shares this one's MuJoCo and MJX models but has its own static half,
        so jitted functions compile anew for it.

        Args:
          terms: ``"auto"``, ``"planar"`` or ``"mjx"``; None keeps this robot's.
          linalg: ``"unrolled"`` or ``"lapack"``; None keeps this robot's.
          jcdot: ``"analytic"`` or ``"jvp"``; None keeps this robot's.

        Returns:
          The new :class:`Robot`.

        Raises:
          ValueError: as :func:`load_robot` for the same options.
        """
        terms, linalg, jcdot, tree = resolve_options(
            self.mj_model,
            self.contact_sites,
            self.terms if terms is None else terms,
            self.linalg if linalg is None else linalg,
            self.jcdot if jcdot is None else jcdot,
            name=self.name,
        )
        return dataclasses.replace(self, terms=terms, linalg=linalg, jcdot=jcdot, planar_tree=tree)

    def __repr__(self) -> str:
        rows = [tuple(WRENCH_ROWS[i] for i in r) for r in self.contact_rows]
        return (
            f"Robot({self.name!r}, nq={self.nq}, nv={self.nv}, nu={self.nu}, "
            f"base_dofs={self.base_dofs}, contact_rows={rows}, sole={self.sole}, "
            f"dtype={self.dtype}, terms={self.terms!r}, linalg={self.linalg!r}, "
            f"jcdot={self.jcdot!r})"
        )


_STATIC = [f.name for f in dataclasses.fields(Robot) if f.name not in ("model", "data0")]


class _Static:
    """The static half of a Robot, compared by identity.

    Each Robot keeps one, so flattening the same Robot twice gives equal aux data and jit
    caches hit.
    """

    __slots__ = ("values",)

    def __init__(self, values):
        self.values = values


def _flatten(r: Robot):
    aux = r.__dict__.get("_aux")
    if aux is None:
        aux = _Static({k: getattr(r, k) for k in _STATIC})
        object.__setattr__(r, "_aux", aux)
    return (r.model, r.data0), aux


def _unflatten(aux: _Static, children) -> Robot:
    model, data0 = children
    r = Robot(model=model, data0=data0, **aux.values)
    object.__setattr__(r, "_aux", aux)
    return r


jax.tree_util.register_pytree_node(Robot, _flatten, _unflatten)


def _support_pairs(support_sites, n: int) -> list[tuple[str, str]]:
    """``support_sites`` as one ``(heel, toe)`` pair of names per contact site."""
    given = list(support_sites)
    if len(given) == 2 and all(isinstance(x, str) for x in given):
        return [(given[0], given[1])]  # one sole (with several sites: the region, fixed)
    if len(given) == n and all(
        not isinstance(p, str) and len(p) == 2 and all(isinstance(x, str) for x in p) for p in given
    ):
        return [(p[0], p[1]) for p in given]
    raise ValueError(
        f"support_sites={support_sites!r}: give (heel, toe) site names for one contact site, "
        f"or one (heel, toe) pair per contact site ({n} here)."
    )


def _site_jacobian(m: mujoco.MjModel, d: mujoco.MjData, sid: int) -> np.ndarray:
    jacp = np.zeros((3, m.nv))
    jacr = np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jacp, jacr, sid)
    return np.vstack([jacp, jacr])


def actuation(
    m: mujoco.MjModel,
) -> tuple[np.ndarray, tuple[int, ...], tuple[int, ...], np.ndarray, np.ndarray]:
    """The selection map, the driven dofs and positions, torque limits, ctrl per torque.

    A joint motor's torque at its joint is ``gear x force`` with ``force = gain x ctrl``
    clamped to the force range (MuJoCo's transmission); the library speaks joint torques.
    Returns ``(B, dofs, qpos, tau_limits, ctrl_per_torque)`` as :class:`Robot` holds them.

    Raises:
      ValueError: for a model without actuators, or an actuator that is not a plain joint
        motor on a hinge or slide (naming it).
    """
    if m.nu == 0:
        raise ValueError("model has no actuators: add <motor joint=.../> for each leg joint.")
    B = np.zeros((m.nv, m.nu))
    scale = np.ones(m.nu)
    lim = np.full((m.nu, 2), [-np.inf, np.inf])
    dofs, qpos = [], []
    for i in range(m.nu):
        a = m.actuator(i)
        name = a.name or f"actuator {i}"
        if int(a.trntype[0]) != int(mujoco.mjtTrn.mjTRN_JOINT):
            raise ValueError(f"{name}: only joint-transmission actuators are supported.")
        j = int(a.trnid[0])
        if int(m.jnt_type[j]) not in (
            int(mujoco.mjtJoint.mjJNT_HINGE),
            int(mujoco.mjtJoint.mjJNT_SLIDE),
        ):
            raise ValueError(f"{name}: drives a joint that is not a hinge or slide.")
        if (
            int(a.dyntype[0]) != int(mujoco.mjtDyn.mjDYN_NONE)
            or int(a.gaintype[0]) != int(mujoco.mjtGain.mjGAIN_FIXED)
            or int(a.biastype[0]) != int(mujoco.mjtBias.mjBIAS_NONE)
        ):
            raise ValueError(
                f"{name}: must be a plain torque motor (<motor>), so that ctrl is the torque."
            )
        dof = int(m.jnt_dofadr[j])
        if dof in dofs:
            raise ValueError(f"{name}: joint {m.joint(j).name!r} is driven by two actuators.")
        dofs.append(dof)
        qpos.append(int(m.jnt_qposadr[j]))
        gear, gain = float(a.gear[0]), float(a.gainprm[0])
        if not (np.isfinite(gear * gain) and gear * gain != 0.0):
            raise ValueError(
                f"{name}: gear {gear:g} x gain {gain:g} is {gear * gain:g}; a motor needs a "
                "finite nonzero torque per unit ctrl (set gear and gainprm)."
            )
        B[dof, i] = 1.0
        scale[i] = gear * gain
        force = np.array([-np.inf, np.inf])  # the actuator force, gain x ctrl
        if m.actuator_ctrllimited[i]:
            force = np.sort(m.actuator_ctrlrange[i] * gain)
        if m.actuator_forcelimited[i]:
            force = np.clip(force, *m.actuator_forcerange[i])
        lim[i] = np.sort(force * gear)
    lim.setflags(write=False)
    per = 1.0 / scale
    per.setflags(write=False)
    return B, tuple(dofs), tuple(qpos), lim, per


def joint_chain(m: mujoco.MjModel, body: int) -> list[int]:
    """The joint ids on the kinematic chain from the root to ``body``, root first."""
    out = []
    while body > 0:
        out = [j for j in range(m.njnt) if int(m.jnt_bodyid[j]) == body] + out
        body = int(m.body_parentid[body])
    return out


def _dof_range(m: mujoco.MjModel) -> np.ndarray:
    """``(nv, 2)`` joint limits per dof, ``-inf, inf`` where the joint is not limited."""
    jnt = m.dof_jntid
    lim = m.jnt_limited[jnt].astype(bool)
    out = np.stack(
        [np.where(lim, m.jnt_range[jnt, 0], -np.inf), np.where(lim, m.jnt_range[jnt, 1], np.inf)],
        axis=1,
    )
    out.setflags(write=False)
    return out


def load_robot(
    path: str | os.PathLike | mujoco.MjModel = "planar_leg",
    *,
    contact_sites: Sequence[str] = ("foot",),
    support_sites: Sequence | None = ("heel", "toe"),
    contact_rows: Sequence[Sequence[str]] | None = None,
    keyframe: str | int = "stance",
    terms: str = "auto",
    linalg: str = "unrolled",
    jcdot: str = "analytic",
    sole_corners: Mapping[str, Sequence[str]] | None = None,
) -> Robot:
    """Loads an MJCF model into a validated, immutable :class:`Robot`.

    The MJX arrays take the current default float type: load under ``jax.enable_x64(True)``
    for a float64 robot.

    Args:
      path: MJCF file, or the short name of a shipped model (see :data:`MODELS`); or a
        model made ready by :func:`mppi_jax.prepare.prepare_model` (its sites and keyframe
        by the default names), or a compiled ``mujoco.MjModel``.
      contact_sites: names of the sites whose frames the stance contact holds still.
      support_sites: ``(heel, toe)`` site names bounding the sole along the first contact
        frame's x axis (the support region of the ZMP); with several contact sites, one
        such pair per contact site (e.g. ``(("heel_l", "toe_l"), ("heel_r", "toe_r"))``),
        and the support region spans all the soles. ``None``: the contact sites are point
        feet (three or more; each site a foot's centre, its rows forces only, by default
        ``("fx", "fy", "fz")``), and the support region is the polygon of the feet in
        contact on the ground.
      contact_rows: per contact site, which of ``("fx", "fy", "fz", "mx", "my", "mz")`` are
        constrained. By default the rows whose Jacobian is not identically zero (for a planar
        leg: fx, fz, my), found at several random configurations; with ``support_sites=None``
        ``("fx", "fy", "fz")`` for a point foot and all six for a flat one.
      keyframe: the stance keyframe (name or index) that gives ``q0``.
      terms: where the dynamics gets ``M``, ``h``, ``Jc``, ``Jcdot qd`` and the contact frames:
        ``"planar"`` (closed forms; planar trees only), ``"mjx"``, or ``"auto"``: ``"planar"``
        where the model is a planar tree, else ``"mjx"``. See :mod:`mppi_jax.dynamics.options`.
      linalg: ``"unrolled"`` (written-out Cholesky) or ``"lapack"`` (``jax.scipy.linalg``).
      jcdot: ``"analytic"`` (MJX's ``jac_dot``; falls back to ``"jvp"`` with a warning where
        this MJX lacks it) or ``"jvp"``. Used on the MJX path only.
      sole_corners: with ``support_sites=None``, flat feet: a contact site's name to the
        names of three or more sites on the same body at its sole's corners (on the ground
        at the keyframe). Such a foot may carry moments (its rows default to all six) and
        its corners, not its site, bound the support polygon with the other feet's ground
        points.

    Returns:
      The robot.

    Raises:
      ValueError: if the model lacks actuators, the contact or support sites, the keyframe,
        or has joints the dynamics does not support; the message names what is missing. Also
        on an unknown option (the message names the choices) and on ``terms="planar"`` for a
        model that is not a planar tree (it says why not).
    """
    source_xml = None
    if isinstance(path, mujoco.MjModel):
        m = path
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_MODEL, 0) or "model"
    elif hasattr(path, "model") and hasattr(path, "notes"):  # a mppi_jax.prepare.Prepared
        m, name, source_xml = path.model, path.name, path.xml
    else:
        path = model_path(str(path))
        m = mujoco.MjModel.from_xml_path(str(path))
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_MODEL, 0) or path.stem

    # (qpos, dof) addresses of each free or ball joint's quaternion and rotation.
    rotations = tuple((qa, da) for kind, qa, da, _ in position_map(m) if kind == "quat")
    B, actuated, actuated_qpos, lim, ctrl_per_torque = actuation(m)
    base = tuple(i for i in range(m.nv) if i not in actuated)
    if not base:
        raise ValueError("model has no unactuated (floating-base) dofs: it is not a legged robot.")

    if not contact_sites:
        raise ValueError("contact_sites is empty: name at least one contact frame site.")
    sites = tuple(site_id(m, s, "contact frame") for s in contact_sites)
    point_feet = support_sites is None
    corners = sole_corner_sites(m, sites, contact_sites, sole_corners, point_feet)
    if point_feet:
        flat = [bool(c) for c in corners]
        if contact_rows is None:
            contact_rows = [WRENCH_ROWS if f else ("fx", "fy", "fz") for f in flat]
        if len(contact_rows) != len(sites):
            raise ValueError(
                f"contact_rows has {len(contact_rows)} entries for {len(sites)} contact sites."
            )
        for name, r, f in zip(contact_sites, contact_rows, flat):
            if "fz" not in r or (not f and set(r) - {"fx", "fy", "fz"}):
                raise ValueError(
                    f"support_sites=None: the contact rows {tuple(r)!r} of {name!r} must "
                    "have fz, and a point foot forces only (it carries no moment): e.g. "
                    "('fx', 'fy', 'fz'); give a flat foot its sole_corners."
                )
        pairs, ends = [], []
    else:
        pairs = _support_pairs(support_sites, len(sites))
        ends = [tuple(site_id(m, s, "support region") for s in pair) for pair in pairs]

    if isinstance(keyframe, str):
        k = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, keyframe)
        if k < 0:
            raise ValueError(
                f"model has no keyframe {keyframe!r}: add <key name={keyframe!r} qpos=.../> "
                "with the stance pose, or let mppi_jax.prepare_model search for one."
            )
    else:
        k = int(keyframe)
        if not 0 <= k < m.nkey:
            raise ValueError(f"keyframe index {k} out of range: the model has {m.nkey} keyframes.")
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, k)
    mujoco.mj_forward(m, d)
    q0 = d.qpos.copy()

    feet_order: tuple[int, ...] = ()
    offsets: tuple = ()
    if point_feet:
        offsets = corner_offsets(d, sites, corners)
        feet_order, region, xs = feet_polygon(d, sites, contact_sites, offsets)
    # Each sole along its own contact frame's x axis, and their span along the first's.
    soles, span = [], []
    R0 = d.site_xmat[sites[0]].reshape(3, 3)
    own = sites if len(ends) == len(sites) else sites[:1]  # one pair: the first frame's
    for site, pair, names in zip(own, ends, pairs):
        R = d.site_xmat[site].reshape(3, 3)
        xs = sorted(float((R.T @ (d.site_xpos[e] - d.site_xpos[site]))[0]) for e in pair)
        if not xs[1] > xs[0]:
            raise ValueError(f"support sites {tuple(names)} coincide along the foot axis.")
        soles.append((xs[0], xs[1]))
        span += [float((R0.T @ (d.site_xpos[e] - d.site_xpos[sites[0]]))[0]) for e in pair]
    if not point_feet:
        xs = [min(span), max(span)]
        region = support_region_from_interval(xs[0], xs[1])

    if contact_rows is None:
        rng = np.random.default_rng(0)
        dr = mujoco.MjData(m)
        norms = np.zeros((len(sites), 6))
        for _ in range(5):
            dr.qpos[:] = q0 + rng.uniform(-0.5, 0.5, m.nq)
            for adr, _ in rotations:  # a quaternion stays a unit quaternion
                dr.qpos[adr : adr + 4] /= np.linalg.norm(dr.qpos[adr : adr + 4])
            mujoco.mj_kinematics(m, dr)
            mujoco.mj_comPos(m, dr)
            for i, s in enumerate(sites):
                norms[i] += np.abs(_site_jacobian(m, dr, s)).sum(axis=1)
        rows = tuple(tuple(int(r) for r in np.flatnonzero(n > 1e-9)) for n in norms)
    else:
        if len(contact_rows) != len(sites):
            raise ValueError(
                f"contact_rows has {len(contact_rows)} entries for {len(sites)} contact sites."
            )
        rows = []
        for r in contact_rows:
            bad = [x for x in r if x not in WRENCH_ROWS]
            if bad or not r:
                raise ValueError(f"contact_rows entry {r!r}: choose from {WRENCH_ROWS}.")
            rows.append(tuple(WRENCH_ROWS.index(x) for x in r))
        rows = tuple(rows)
    Jc = np.vstack([_site_jacobian(m, d, s)[list(r)] for s, r in zip(sites, rows)])
    full_rank = bool(np.linalg.matrix_rank(Jc, tol=1e-8) == Jc.shape[0])

    has_passive = bool(
        np.any(m.dof_damping) or np.any(m.jnt_stiffness) or np.any(m.dof_frictionloss)
    )
    if np.any(m.dof_frictionloss):
        raise ValueError("dof frictionloss is not supported by the rigid contact dynamics.")
    terms, linalg, jcdot, tree = resolve_options(m, sites, terms, linalg, jcdot, name=name)

    # MJX's default device is jax.devices()[0], which under jax.distributed belongs to process
    # 0; every process puts its robot on its own first device.
    dev = jax.local_devices()[0]
    mx = mjx.put_model(m, device=dev, impl="jax")
    dx = mjx.make_data(mx, device=dev, impl="jax")
    dx = dx.replace(qpos=jnp.asarray(q0, dtype=mx.qpos0.dtype))
    return Robot(
        mj_model=m,
        model=mx,
        data0=dx,
        name=name,
        nq=m.nq,
        nv=m.nv,
        nu=m.nu,
        base_dofs=base,
        actuated_dofs=actuated,
        actuated_qpos=actuated_qpos,
        B=B,
        tau_limits=lim,
        ctrl_per_torque=ctrl_per_torque,
        dof_range=_dof_range(m),
        contact_sites=sites,
        contact_rows=rows,
        contact_full_rank=full_rank,
        sole=(xs[0], xs[1]),
        support=region,
        q0=q0,
        has_passive=has_passive,
        terms=terms,
        linalg=linalg,
        jcdot=jcdot,
        planar_tree=tree,
        source_xml=source_xml,
        soles=tuple(soles) if len(soles) == len(sites) else (),
        rotations=rotations,
        feet_order=feet_order,
        sole_corners=offsets if any(offsets) else (),
    )
