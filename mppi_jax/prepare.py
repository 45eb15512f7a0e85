"""Models as they come: what a planar legged MJCF written by others lacks, added through MjSpec.

:func:`load_robot` needs a contact site on the foot, two sites bounding the sole (heel and
toe), a stance keyframe, and a plant step that divides the control period. Models written
by others rarely have them. :func:`prepare_model` reads such a model with
``mujoco.MjSpec``, infers what is missing from the model's own geometry and adds it:

- **the foot**: the lowest leaf body with a colliding geom at the reference pose (the
  keyframe if there is one, else the model's own ``qpos0``), or the one named;
- **the sole**: the lowest points of the foot's colliding geoms (box, capsule, cylinder,
  sphere, ellipsoid, or a mesh's bounding box) at the reference pose. The heel and toe are
  its ends along world x, the contact site its middle, turned so that its frame is the
  world's at the reference pose (x forward, z up);
- **the stance**: if there is no keyframe, a pose with the foot flat on the ground as at
  the reference pose, the base lowered to :data:`STANCE_HEIGHT` of its height with the leg
  straight (a bent knee: away from the singular straight leg), and the centre of mass over
  the middle of the sole; the leg's joints solve these two conditions by a damped
  Gauss-Newton search that starts inside each joint's range and stays in it. It is then
  checked to be statically holdable: normal force positive, ZMP inside the sole, holding
  torques within the motors' limits;
- **the plant step**: where the model's timestep does not divide the control period, the
  largest step below it that does.

Every inference is reported (:attr:`Prepared.notes`), and what cannot be inferred is an
error that names what to add. ``mppi-leg check-model FILE`` prints the same report.
"""

from __future__ import annotations

import math
import os
from typing import NamedTuple

import mujoco
import numpy as np

from mppi_jax.robot import actuation, joint_chain, model_path

__all__ = ["Prepared", "prepare_model", "packaged_model", "STANCE_HEIGHT", "CONTROL_DT"]

#: The searched stance's base height, as a fraction of the base's height above the ground
#: with the leg's joints at the reference pose (straight, on most models): a knee bent
#: enough that the base's vertical motion is controllable (the shipped legs stand at 0.89).
STANCE_HEIGHT = 0.9
#: The control period the plant step must divide [s] (the seed's 200 Hz).
CONTROL_DT = 0.005
# Points of a geom within this height of its lowest one belong to the sole [m].
_SOLE_TOL = 1e-3


class Prepared(NamedTuple):
    """A model made ready for :func:`mppi_jax.load_robot`.

    Attributes:
      model: the compiled MuJoCo model, with the sites and keyframe added.
      xml: its MJCF, to save and load again (``mppi_jax.load_robot`` takes a path or this).
      name: the model's name.
      path: the file it came from.
      notes: what was found, inferred and added, one sentence each.
      contact_site, support_sites, keyframe: the names :func:`mppi_jax.load_robot` takes.
    """

    model: mujoco.MjModel
    xml: str
    name: str
    path: str
    notes: tuple[str, ...]
    contact_site: str
    support_sites: tuple[str, str]
    keyframe: str

    def save(self, path: str | os.PathLike) -> None:
        """Writes :attr:`xml` to ``path`` through a temporary file (never half-written)."""
        from mppi_jax.files import write_atomic

        write_atomic(path, self.xml)


def packaged_model(package: str, file: str) -> str:
    """The path of an MJCF file that an installed Python distribution ships.

    The package is not imported: its files are found through its installed metadata.
    Example: ``packaged_model("gymnasium", "gymnasium/envs/mujoco/assets/hopper.xml")``,
    ``packaged_model("dm_control", "dm_control/suite/hopper.xml")``.

    Raises:
      FileNotFoundError: if the distribution is not installed or lacks the file (the message
        says which, and how to install it).
    """
    import importlib.metadata

    try:
        dist = importlib.metadata.distribution(package)
    except importlib.metadata.PackageNotFoundError:
        raise FileNotFoundError(
            f"{package} is not installed: pip install {package} (or mppi_jax's models extra)"
        ) from None
    path = dist.locate_file(file)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{package} {dist.version} has no file {file!r}")
    return str(path)


def _has(m: mujoco.MjModel, kind, name: str) -> bool:
    return mujoco.mj_name2id(m, kind, name) >= 0


def _leaves(m: mujoco.MjModel) -> list[int]:
    parents = set(int(p) for p in m.body_parentid[1:])
    return [b for b in range(1, m.nbody) if b not in parents]


def _colliding_geoms(m: mujoco.MjModel, body: int) -> list[int]:
    return [
        g
        for g in range(m.ngeom)
        if int(m.geom_bodyid[g]) == body and (m.geom_contype[g] or m.geom_conaffinity[g])
    ]


def _geom_points(m: mujoco.MjModel, d: mujoco.MjData, g: int) -> np.ndarray:
    """World points of geom ``g`` among which its lowest ones lie (its support downwards)."""
    t = int(m.geom_type[g])
    size = m.geom_size[g]
    R = d.geom_xmat[g].reshape(3, 3)
    c = d.geom_xpos[g]
    down = np.array([0.0, 0.0, -1.0])
    G = mujoco.mjtGeom
    if t == G.mjGEOM_BOX or t == G.mjGEOM_MESH:
        if t == G.mjGEOM_MESH:  # the mesh's bounding box, in the geom frame
            c = c + R @ m.geom_aabb[g][:3]
            size = m.geom_aabb[g][3:]
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        return c + (corners * size[:3]) @ R.T
    if t == G.mjGEOM_SPHERE:
        return (c + size[0] * down)[None]
    if t == G.mjGEOM_ELLIPSOID:
        # The support point of an ellipsoid in direction u: A^2 u / |A u| (A = R diag(s) R^T).
        u = R.T @ down
        p = size[:3] ** 2 * u / np.linalg.norm(size[:3] * u)
        return (c + R @ p)[None]
    if t in (G.mjGEOM_CAPSULE, G.mjGEOM_CYLINDER):
        axis = R[:, 2]
        ends = np.stack([c - size[1] * axis, c + size[1] * axis])
        if t == G.mjGEOM_CAPSULE:
            return ends + size[0] * down
        side = down - axis * (down @ axis)
        n = np.linalg.norm(side)
        return ends + (size[0] * side / n if n > 1e-9 else 0.0)
    raise ValueError(
        f"geom {m.geom(g).name or g} of the foot is of a type ({t}) whose sole cannot be "
        "inferred: add heel and toe sites."
    )


def _foot_body(m, d, foot_body: str | None, notes: list) -> int:
    if foot_body is not None:
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, foot_body)
        if b < 0:
            have = [m.body(i).name for i in range(1, m.nbody)]
            raise ValueError(f"no body {foot_body!r} for the foot; the bodies are {have}.")
        if not _colliding_geoms(m, b):
            raise ValueError(f"foot body {foot_body!r} has no colliding geom to stand on.")
        return b
    lowest = {}
    for b in _leaves(m):
        geoms = _colliding_geoms(m, b)
        if geoms:
            lowest[b] = min(float(_geom_points(m, d, g)[:, 2].min()) for g in geoms)
    if not lowest:
        raise ValueError("no leaf body has a colliding geom to stand on: pass foot_body=.")
    order = sorted(lowest, key=lowest.get)
    if len(order) > 1 and lowest[order[1]] - lowest[order[0]] < _SOLE_TOL:
        names = [m.body(b).name for b in order[:2]]
        raise ValueError(f"bodies {names} are equally low: name the foot with foot_body=.")
    notes.append(f"foot: body {m.body(order[0]).name!r} (the lowest leaf with a colliding geom)")
    return order[0]


def _sole(m, d, foot: int) -> tuple[np.ndarray, float, float]:
    """The sole's middle (world) and its heel and toe along world x from it, at ``d``."""
    pts = np.vstack([_geom_points(m, d, g) for g in _colliding_geoms(m, foot)])
    low = pts[pts[:, 2] < pts[:, 2].min() + _SOLE_TOL]
    heel, toe = float(low[:, 0].min()), float(low[:, 0].max())
    if toe - heel < 2 * _SOLE_TOL:
        raise ValueError(
            f"the foot {m.body(foot).name!r} touches the ground at a point, not along a sole "
            "(at the reference pose): a flat-footed stance needs a sole; add heel and toe sites "
            "and a stance keyframe with the foot flat."
        )
    mid = np.array([(heel + toe) / 2, float(low[:, 1].mean()), float(low[:, 2].min())])
    return mid, heel - mid[0], toe - mid[0]


def _ground_height(m: mujoco.MjModel) -> float:
    planes = [
        g
        for g in range(m.ngeom)
        if int(m.geom_type[g]) == mujoco.mjtGeom.mjGEOM_PLANE and int(m.geom_bodyid[g]) == 0
    ]
    if not planes:
        raise ValueError("the model has no ground plane (a plane geom on the world body).")
    return float(m.geom_pos[planes[0]][2])


def _base_slides(m: mujoco.MjModel) -> tuple[int, int]:
    actuated = set(actuation(m)[1])
    found = {}
    for j in range(m.njnt):
        dof = int(m.jnt_dofadr[j])
        if dof in actuated or int(m.jnt_type[j]) != mujoco.mjtJoint.mjJNT_SLIDE:
            continue
        ax = np.round(m.jnt_axis[j], 9)
        if np.allclose(ax, [1, 0, 0]):
            found["x"] = int(m.jnt_qposadr[j])
        elif np.allclose(ax, [0, 0, 1]):
            found["z"] = int(m.jnt_qposadr[j])
    if len(found) != 2:
        raise ValueError(
            "the base needs unactuated slide joints along world +x and +z (found "
            f"{sorted(found)}): the stance search places the robot on the ground with them."
        )
    return found["x"], found["z"]


class _Stance:
    """The pose of a stance, from the free leg angles: foot flat on the ground, base placed."""

    def __init__(self, m, foot, q_ref, ground, sole_mid_ref):
        self.m, self.foot, self.q_ref, self.ground = m, foot, q_ref, ground
        self.d = mujoco.MjData(m)
        self.x, self.z = _base_slides(m)
        self.base = int(m.jnt_bodyid[list(m.jnt_qposadr).index(self.z)])
        hinge = mujoco.mjtJoint.mjJNT_HINGE
        chain = [j for j in joint_chain(m, foot) if int(m.jnt_type[j]) == hinge]
        driven = set(actuation(m)[1])  # dofs; a hinge's dof is its joint's only one
        leg = [j for j in chain if int(m.jnt_dofadr[j]) in driven]
        if len(leg) < 2:
            raise ValueError(
                f"fewer than two actuated hinges lead to the foot {m.body(foot).name!r}: no "
                "stance search for such a leg; add a stance keyframe."
            )
        self.sign = {j: float(np.sign(m.jnt_axis[j][1])) for j in chain}
        self.chain = chain
        self.ankle = leg[-1]  # the last hinge keeps the foot flat
        # The leg's other hinges, and the base's pitch where it is free (a crouch may need
        # the torso to lean, as a hopper's does when its knee bends the way its hip does).
        self.free_joints = [j for j in chain if j != self.ankle]
        self.free = [int(m.jnt_qposadr[j]) for j in self.free_joints]
        self.flat = sum(self.sign[j] * q_ref[m.jnt_qposadr[j]] for j in chain)
        self.mid_ref = sole_mid_ref  # the sole's middle in the foot frame
        self.x0 = float(self._sole_mid(q_ref)[0])  # the sole stays where it is along x

    def pose(self, u: np.ndarray) -> np.ndarray:
        m, q = self.m, self.q_ref.copy()
        q[self.free] = u
        a = int(m.jnt_qposadr[self.ankle])
        rest = sum(self.sign[j] * q[m.jnt_qposadr[j]] for j in self.chain if j != self.ankle)
        q[a] = (self.flat - rest) / self.sign[self.ankle]
        mid = self._sole_mid(q)
        q[self.x] += self.x0 - mid[0]
        q[self.z] += self.ground - mid[2]
        return q

    def _sole_mid(self, q) -> np.ndarray:
        self.d.qpos[:] = q
        mujoco.mj_kinematics(self.m, self.d)
        R = self.d.xmat[self.foot].reshape(3, 3)
        return self.d.xpos[self.foot] + R @ self.mid_ref

    def com_and_base(self, q) -> tuple[float, float, float]:
        mid = self._sole_mid(q)  # runs the kinematics at q
        mujoco.mj_comPos(self.m, self.d)
        com_x = float(self.d.subtree_com[0][0])
        return com_x, float(self.d.xpos[self.base][2]), float(mid[0])


def _search_stance(st: _Stance, notes: list) -> np.ndarray:
    m = st.m
    lo = np.array([m.jnt_range[j][0] if m.jnt_limited[j] else -np.pi for j in st.free_joints])
    hi = np.array([m.jnt_range[j][1] if m.jnt_limited[j] else np.pi for j in st.free_joints])
    margin = 0.02 * (hi - lo)
    lo_in, hi_in = lo + margin, hi - margin
    u_ref = np.clip(st.q_ref[st.free], lo_in, hi_in)
    h_straight = st.com_and_base(st.pose(u_ref))[1]
    target = st.ground + STANCE_HEIGHT * (h_straight - st.ground)

    def residual(u):
        com_x, zb, mid_x = st.com_and_base(st.pose(u))
        return np.array([com_x - mid_x, zb - target])

    u = np.clip(u_ref + 0.1 * ((lo + hi) / 2 - u_ref), lo_in, hi_in)
    r = residual(u)
    for _ in range(100):
        if np.max(np.abs(r)) < 1e-7:
            break
        J = np.empty((2, len(u)))
        for i in range(len(u)):
            e = np.zeros_like(u)
            e[i] = 1e-6
            J[:, i] = (residual(u + e) - residual(u - e)) / 2e-6
        step = J.T @ np.linalg.solve(J @ J.T + 1e-9 * np.eye(2), -r)
        scale = 1.0
        while scale > 1e-4:  # a step that lowers the residual, inside the ranges
            u_new = np.clip(u + scale * step, lo_in, hi_in)
            r_new = residual(u_new)
            if np.linalg.norm(r_new) < np.linalg.norm(r):
                break
            scale /= 2
        else:
            break
        u, r = u_new, r_new
    if np.max(np.abs(r)) > 1e-5:
        ranges = ", ".join(
            f"{m.joint(j).name} [{a:.3g}, {b:.3g}]" for j, a, b in zip(st.free_joints, lo, hi)
        )
        raise ValueError(
            f"no stance found with the foot flat, the base at {STANCE_HEIGHT:g} of its "
            f"straight height and the centre of mass over the sole (residual "
            f"{np.round(r, 4).tolist()} m) inside the joint ranges ({ranges} rad; an MJCF "
            'without <compiler angle="radian"/> reads its ranges in degrees): add a '
            "stance keyframe."
        )
    names = [m.joint(j).name for j in st.free_joints]
    q = st.pose(u)
    a = int(m.jnt_qposadr[st.ankle])
    if m.jnt_limited[st.ankle] and not m.jnt_range[st.ankle][0] <= q[a] <= m.jnt_range[st.ankle][1]:
        raise ValueError(
            f"the stance found needs {m.joint(st.ankle).name} at {q[a]:.3f} rad to keep the "
            f"foot flat, outside its range {m.jnt_range[st.ankle].tolist()}: add a stance "
            "keyframe."
        )
    notes.append(
        "stance: searched (foot flat, base at "
        f"{STANCE_HEIGHT:g} of its straight height {h_straight - st.ground:.3f} m, centre of "
        f"mass over the middle of the sole): "
        + ", ".join(f"{n} {q[m.jnt_qposadr[j]]:.3f}" for n, j in zip(names, st.free_joints))
        + f", {m.joint(st.ankle).name} {q[m.jnt_qposadr[st.ankle]]:.3f} rad"
    )
    return q


def _holding(m: mujoco.MjModel, q: np.ndarray, site: int, heel: float, toe: float) -> list[str]:
    """Why the pose ``q`` is not statically holdable on the contact ``site`` (empty if it is)."""
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    h = d.qfrc_bias.copy()  # at qd = 0: gravity (and springs through qfrc_passive below)
    h -= d.qfrc_passive
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jp, jr, site)
    Jc = np.vstack([jp[[0, 2]], jr[[1]]])  # fx, fz, my at the contact frame
    B, _, _, limits, _ = actuation(m)
    A = np.hstack([B, Jc.T])
    x = np.linalg.lstsq(A, h, rcond=None)[0]
    tau, (_, fz, my) = x[: m.nu], x[m.nu :]
    why = []
    if not fz > 0:
        why.append(f"normal force {fz:.3g} N is not positive")
    else:
        zmp = -my / fz  # the centre of pressure along the sole from the contact frame
        if not heel < zmp < toe:
            why.append(f"the ZMP {zmp:.3f} m is outside the sole [{heel:.3f}, {toe:.3f}]")
    for i, (lo, hi) in enumerate(limits):
        if not lo <= tau[i] <= hi:
            why.append(
                f"{m.actuator(i).name or i} needs {tau[i]:.3g} N m, outside [{lo:.3g}, {hi:.3g}]"
            )
    return why


def _control_step(spec: mujoco.MjSpec, m: mujoco.MjModel, control_dt: float, notes: list):
    dt = float(m.opt.timestep)
    n = control_dt / dt
    if abs(n - round(n)) < 1e-5 * max(n, 1.0):  # as mppi_jax.sim.log.num_substeps
        return
    k = math.ceil(n)
    spec.option.timestep = control_dt / k
    notes.append(
        f"timestep: {dt:g} s does not divide the {control_dt * 1e3:g} ms control period; set "
        f"to {control_dt / k:.6g} s ({k} plant steps a tick)"
    )


def prepare_model(
    path: str | os.PathLike,
    *,
    foot_body: str | None = None,
    contact_site: str = "foot",
    support_sites: tuple[str, str] = ("heel", "toe"),
    keyframe: str = "stance",
    control_dt: float = CONTROL_DT,
) -> Prepared:
    """Reads a planar legged MJCF and adds what :func:`mppi_jax.load_robot` needs.

    Sites and keyframes already there are kept (and reported); only the missing ones are
    inferred. The file itself is never written.

    Args:
      path: an MJCF file (or a shipped model's name).
      foot_body: the body that stands on the ground (default: inferred, see the module).
      contact_site: the contact frame's site name (added at the sole's middle if missing).
      support_sites: the heel and toe site names (added at the sole's ends if missing).
      keyframe: the stance keyframe's name (searched for if missing).
      control_dt: the control period the plant step must divide [s].

    Returns:
      The :class:`Prepared` model.

    Raises:
      ValueError: naming what could not be inferred and what to add instead.
    """
    path = model_path(str(path))
    spec = mujoco.MjSpec.from_file(str(path))
    m = spec.compile()
    notes: list[str] = []
    name = spec.modelname or path.stem
    obj = mujoco.mjtObj
    k = mujoco.mj_name2id(m, obj.mjOBJ_KEY, keyframe)
    d = mujoco.MjData(m)
    if k >= 0:
        mujoco.mj_resetDataKeyframe(m, d, k)
        notes.append(f"keyframe {keyframe!r}: the model's")
    mujoco.mj_kinematics(m, d)
    q_ref = d.qpos.copy()

    if foot_body is not None:
        _foot_body(m, d, foot_body, notes)  # a name that is not a body is an error, always
    have_sites = [_has(m, obj.mjOBJ_SITE, s) for s in (contact_site, *support_sites)]
    if all(have_sites):
        names = ", ".join(repr(s) for s in (contact_site, *support_sites))
        notes.append(f"sites {names}: the model's")
        sid = mujoco.mj_name2id(m, obj.mjOBJ_SITE, contact_site)
        foot = int(m.site_bodyid[sid])
        R = d.site_xmat[sid].reshape(3, 3)
        ends = [d.site_xpos[mujoco.mj_name2id(m, obj.mjOBJ_SITE, s)] for s in support_sites]
        xs = [float((R.T @ (e - d.site_xpos[sid]))[0]) for e in ends]
        heel, toe = min(xs), max(xs)
        mid_foot = None
    elif any(have_sites):
        missing = [s for s, h in zip((contact_site, *support_sites), have_sites) if not h]
        raise ValueError(
            f"the model has some of the contact and support sites but not {missing}: add them, "
            "or remove the others to have all three inferred from the foot's geometry."
        )
    else:
        foot = _foot_body(m, d, foot_body, notes)
        mid, heel, toe = _sole(m, d, foot)
        R = d.xmat[foot].reshape(3, 3)
        p = d.xpos[foot]
        mid_foot = R.T @ (mid - p)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, R.T.flatten())  # the site frame: the world's, at the ref pose
        body = spec.body(m.body(foot).name)
        geoms = ", ".join(
            f"{mujoco.mjtGeom(int(m.geom_type[g])).name[7:].lower()} {m.geom(g).name or g}"
            for g in _colliding_geoms(m, foot)
        )
        for sname, x in ((contact_site, 0.0), (support_sites[0], heel), (support_sites[1], toe)):
            body.add_site(name=sname, pos=R.T @ (mid + np.array([x, 0, 0]) - p), quat=quat)
        notes.append(
            f"sole: from the foot's {geoms}: heel {heel:.4f} m and toe {toe:.4f} m along x from "
            f"its middle; sites {contact_site!r}, {support_sites[0]!r}, {support_sites[1]!r} added"
        )

    _control_step(spec, m, control_dt, notes)
    m2 = spec.compile()  # with the sites: the stance search and the check need them
    sid = mujoco.mj_name2id(m2, obj.mjOBJ_SITE, contact_site)
    if k < 0:
        if mid_foot is None:  # the sole's middle, between the model's heel and toe sites
            R = d.xmat[foot].reshape(3, 3)
            axis = d.site_xmat[sid].reshape(3, 3)[:, 0]
            mid = d.site_xpos[sid] + axis * (heel + toe) / 2
            mid_foot = R.T @ (mid - d.xpos[foot])
        st = _Stance(m2, foot, q_ref, _ground_height(m2), mid_foot)
        q = _search_stance(st, notes)
        spec.add_key(name=keyframe, qpos=q)
        m2 = spec.compile()
        k = mujoco.mj_name2id(m2, obj.mjOBJ_KEY, keyframe)
    q = m2.key_qpos[k].copy()
    why = _holding(m2, q, sid, heel, toe)
    if why:
        raise ValueError(f"the stance {keyframe!r} is not statically holdable: {'; '.join(why)}.")
    notes.append(
        "stance: statically holdable (normal force > 0, ZMP on the sole, torques in limits)"
    )
    return Prepared(
        model=m2,
        xml=spec.to_xml(),
        name=name,
        path=str(path),
        notes=tuple(notes),
        contact_site=contact_site,
        support_sites=tuple(support_sites),
        keyframe=keyframe,
    )
