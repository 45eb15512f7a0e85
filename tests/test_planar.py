"""The closed-form planar-tree terms (mppi_jax.dynamics.planar) against MJX and MuJoCo's C engine.

Tolerances, relative to the largest entry of the quantity compared:
  - planar vs MJX (the same quantities by two codes): float64 1e-12, float32 1e-5;
  - planar vs MuJoCo C on modified models (damping, springs, armature, a body turned about y,
    a joint reference, a slide on a turned body): float64 1e-10, as tests/test_dynamics.py;
  - Jcdot qd vs a central difference of MuJoCo C's Jc along qd: 1e-6 (truncation error).
The shipped models take this path by default, so tests/test_dynamics.py also checks it
against MuJoCo C; these tests pin the agreement with MJX and cover model features the
shipped models lack.
"""

import functools
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from conftest import DTYPES, MODELS, random_states

import mppi_jax as mj
from mppi_jax.dynamics import mjx_terms, planar
from mppi_jax.robot import model_path

TO_MJX_RTOL = {"float32": 1e-5, "float64": 1e-12}
TO_C_RTOL = 1e-10


def _rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-12)


@functools.cache
def _both(robot):
    """One compiled batch of (planar terms, frames) and (MJX terms, frames) per robot."""

    def f(q, qd):
        p = planar.terms_and_frames(robot, q, qd)
        return p, mjx_terms.terms_and_frames(robot, q, qd)

    return jax.jit(jax.vmap(f))


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("name", MODELS)
def test_planar_matches_mjx(robots, name, dtype):
    robot = robots[name, dtype]
    assert planar.why_not_planar(robot.mj_model, robot.contact_sites) == []
    q, qd, _ = random_states(robot, 16, seed=11, speed=2.0)
    with jax.enable_x64(dtype == "float64"):
        (tp, fp), (tm, fm) = _both(robot)(jnp.asarray(q, dtype), jnp.asarray(qd, dtype))
    for field in tm._fields:
        a, b = getattr(tp, field), getattr(tm, field)
        assert a.dtype == np.dtype(dtype), field
        for i in range(len(q)):
            assert _rel(a[i], b[i]) < TO_MJX_RTOL[dtype], (field, i)
    for (pp, Rp), (pm, Rm) in zip(fp, fm):
        assert _rel(pp, pm) < TO_MJX_RTOL[dtype]
        assert _rel(Rp, Rm.reshape(Rp.shape)) < TO_MJX_RTOL[dtype]


def _variant(tmp_path: Path, name: str, edits) -> Path:
    xml = model_path("planar_leg_free").read_text()
    for old, new in edits:
        assert old in xml, old
        xml = xml.replace(old, new)
    path = tmp_path / f"{name}.xml"
    path.write_text(xml)
    return path


# A planar model with what the shipped ones lack: joint damping and a spring with a reference
# position, more armature, the shank turned about y (and its knee moved to keep the pose),
# a joint whose qpos0 is not zero (ref), and the whole leg hanging on a turned body.
_FEATURES = [
    (
        '<joint name="hip" type="hinge" axis="0 1 0" range="-2.0 1.2"/>',
        '<joint name="hip" type="hinge" axis="0 -1 0" range="-1.2 2.0" damping="0.7" '
        'armature="0.05"/>',
    ),
    (
        '<joint name="knee" type="hinge" axis="0 1 0" range="0.2 2.6"/>',
        '<joint name="knee" type="hinge" axis="0 1 0" range="0.2 2.6" stiffness="3" '
        'springref="0.4" ref="0.1" pos="0.01 0 0.02"/>',
    ),
    (
        '<body name="shank" pos="0 0 -0.35">',
        '<body name="shank" pos="0.02 0 -0.35" euler="0 0.3 0">',
    ),
    (
        '<joint name="base_z" type="slide" axis="0 0 1" armature="0"/>',
        '<joint name="base_z" type="slide" axis="0.3 0 1" armature="0.02" damping="0.2"/>',
    ),
]


def _c_terms(m, d, q, qd, site):
    d.qpos[:] = q
    d.qvel[:] = qd
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, M)
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jp, jr, site)
    return M, d.qfrc_bias - d.qfrc_passive, np.concatenate([jp, jr])


def test_planar_features_match_mujoco_c(tmp_path):
    path = _variant(tmp_path, "features", _FEATURES)
    with jax.enable_x64(True):
        robot = mj.load_robot(path, keyframe=0)
        assert planar.why_not_planar(robot.mj_model, robot.contact_sites) == []
        assert robot.terms == "planar" and robot.planar_tree is not None
        f = jax.jit(lambda q, qd: planar.terms_and_frames(robot, q, qd))
        m = robot.mj_model
        d = mujoco.MjData(m)
        site = robot.contact_sites[0]
        sel = np.asarray(robot.contact_rows[0])
        q, qd, _ = random_states(robot, 8, seed=3, speed=2.0)
        for i in range(len(q)):
            (terms, frames) = f(jnp.asarray(q[i]), jnp.asarray(qd[i]))
            M, h, J6 = _c_terms(m, d, q[i], qd[i], site)
            assert _rel(terms.M, M) < TO_C_RTOL, i
            assert _rel(terms.h, h) < TO_C_RTOL, i
            assert _rel(terms.Jc, J6[sel]) < TO_C_RTOL, i
            assert _rel(frames[0][0], d.site_xpos[site]) < TO_C_RTOL
            assert _rel(frames[0][1], d.site_xmat[site].reshape(3, 3)) < TO_C_RTOL
            # Jcdot qd against a central difference of C's Jc along qd.
            eps = 1e-5
            _, _, Jp = _c_terms(m, d, q[i] + eps * qd[i], qd[i], site)
            _, _, Jm = _c_terms(m, d, q[i] - eps * qd[i], qd[i], site)
            fd = ((Jp - Jm) / (2 * eps))[sel] @ qd[i]
            assert _rel(terms.Jcdot_qd, fd) < 1e-6, i
            # Whole-body CoM and its velocity from C's subtree quantities (back at q).
            _c_terms(m, d, q[i], qd[i], site)
            mujoco.mj_subtreeVel(m, d)
            assert _rel(terms.com, d.subtree_com[0]) < TO_C_RTOL
            assert _rel(terms.com_vel, d.subtree_linvel[0]) < TO_C_RTOL


def test_non_planar_model_falls_back_to_mjx(tmp_path):
    """A hip that turns about a tilted axis: not planar; the dynamics use MJX and still agree
    with MuJoCo C, and asking for the planar terms names the joint."""
    path = _variant(
        tmp_path,
        "tilted",
        [
            (
                '<joint name="hip" type="hinge" axis="0 1 0"',
                '<joint name="hip" type="hinge" axis="0.2 1 0"',
            )
        ],
    )
    with jax.enable_x64(True):
        robot = mj.load_robot(path, keyframe=0)
        why = planar.why_not_planar(robot.mj_model, robot.contact_sites)
        assert len(why) == 1 and "hinge hip" in why[0] and "not the y axis" in why[0]
        assert robot.terms == "mjx" and robot.planar_tree is None
        with pytest.raises(ValueError, match="not a planar tree.*hinge hip"):
            planar.terms_and_frames(robot, jnp.asarray(robot.q0), jnp.zeros(robot.nv))
        # Asking for the closed forms of it at load (or later) names the joint too.
        with pytest.raises(ValueError, match="terms='planar'.*not a planar tree.*hinge hip"):
            mj.load_robot(path, keyframe=0, terms="planar")
        with pytest.raises(ValueError, match="not a planar tree.*hinge hip"):
            robot.with_options(terms="planar")
        q, qd, _ = random_states(robot, 3, seed=4)
        m, d = robot.mj_model, mujoco.MjData(robot.mj_model)
        for i in range(3):
            terms = mj.rigid_body_terms(robot, jnp.asarray(q[i]), jnp.asarray(qd[i]))
            M, h, _ = _c_terms(m, d, q[i], qd[i], robot.contact_sites[0])
            assert _rel(terms.M, M) < TO_C_RTOL and _rel(terms.h, h) < TO_C_RTOL


@pytest.mark.slow
def test_terms_method_switch_gives_same_dynamics():
    """``terms="mjx"`` and the planar default give the same Eq 3 result."""
    with jax.enable_x64(True):
        q, qd, tau = random_states(mj.load_robot("planar_leg_free"), 4, seed=8)

    def run(**options):
        with jax.enable_x64(True):
            robot = mj.load_robot("planar_leg_free", **options)
            f = jax.jit(jax.vmap(lambda q, qd, t: mj.contact_dynamics(robot, q, qd, t)))
            return robot, f(jnp.asarray(q), jnp.asarray(qd), jnp.asarray(tau))

    ra, a = run()
    rb, b = run(terms="mjx")
    assert (ra.terms, rb.terms) == ("planar", "mjx")
    assert _rel(a.qdd, b.qdd) < 1e-11 and _rel(a.wrench, b.wrench) < 1e-11
    # The same switch on a loaded robot, without reloading it.
    rc = ra.with_options(terms="mjx")
    assert rc.terms == "mjx" and rc.model is ra.model and rc.planar_tree is None
    with jax.enable_x64(True):
        c = jax.jit(jax.vmap(lambda q, qd, t: mj.contact_dynamics(rc, q, qd, t)))(
            jnp.asarray(q), jnp.asarray(qd), jnp.asarray(tau)
        )
    assert _rel(a.qdd, c.qdd) < 1e-11 and _rel(a.wrench, c.wrench) < 1e-11
