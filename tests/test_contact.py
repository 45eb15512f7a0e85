"""ZMP, support region and friction from a wrench, against hand-computed cases."""

import jax.numpy as jnp
import numpy as np
import pytest

import mppi_jax as mj

FLAT = ((jnp.array([0.3, 0.0, 0.0]), jnp.eye(3)),)


@pytest.fixture(scope="module")
def robot(robots):
    return robots["planar_leg", "float32"]


def test_zmp_point_load(robot):
    # A 100 N normal load at x = +0.1 of the frame origin: my = -0.1 * 100.
    cq = mj.contact_quantities(robot, jnp.array([10.0, 100.0, -10.0]), FLAT)
    np.testing.assert_allclose(cq.zmp_local[0], 0.1, rtol=1e-6)
    np.testing.assert_allclose(cq.zmp[0], 0.4, rtol=1e-6)
    np.testing.assert_allclose(cq.support_distance, -0.05, atol=1e-6)  # 5 cm from the toe
    assert cq.inside
    np.testing.assert_allclose(cq.normal_force, 100.0)
    np.testing.assert_allclose(cq.friction_ratio, 0.1, rtol=1e-6)


def test_zmp_outside_and_no_contact(robot):
    behind = mj.contact_quantities(robot, jnp.array([0.0, 100.0, 8.0]), FLAT)  # x = -0.08
    np.testing.assert_allclose(behind.support_distance, 0.03, atol=1e-6)
    assert not behind.inside
    pulling = mj.contact_quantities(robot, jnp.array([0.0, -5.0, 0.0]), FLAT)
    assert not pulling.inside and np.isfinite(pulling.support_distance)
    assert np.isfinite(pulling.friction_ratio)


def test_zmp_in_rotated_frame(robot):
    # Frame pitched by 90 degrees: world z is the frame's -x; the same physics holds.
    c, s = 0.0, 1.0
    R = jnp.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])  # rotation about y
    f_local = jnp.array([0.0, 0.0, 50.0])
    m_local = jnp.array([0.0, -2.5, 0.0])  # load at local x = 0.05
    fw, mw = R @ f_local, R @ m_local
    cq = mj.contact_quantities(robot, jnp.array([fw[0], fw[2], mw[1]]), ((jnp.zeros(3), R),))
    np.testing.assert_allclose(cq.zmp_local[0], 0.05, rtol=1e-5)


def test_two_point_contacts_sum_about_first_frame(robots):
    import mppi_jax.robot as r

    heel_toe = r.load_robot(
        "planar_leg", contact_sites=("heel", "toe"), contact_rows=(("fx", "fz"), ("fx", "fz"))
    )
    frames = ((jnp.array([0.0, 0, 0]), jnp.eye(3)), (jnp.array([0.2, 0, 0]), jnp.eye(3)))
    # 30 N at the heel, 10 N at the toe: CoP at 0.2 * 10 / 40 = 0.05 from the heel.
    cq = mj.contact_quantities(heel_toe, jnp.array([0.0, 30.0, 0.0, 10.0]), frames)
    np.testing.assert_allclose(cq.zmp[0], 0.05, rtol=1e-5)
    np.testing.assert_allclose(cq.normal_force, 40.0)


def test_support_distance(robot):
    x = jnp.array([-0.1, -0.05, 0.0, 0.15, 0.2])
    np.testing.assert_allclose(
        mj.support_distance(robot, x), [0.05, 0.0, -0.05, 0.0, 0.05], atol=1e-7
    )


def test_bad_wrench_shape(robot):
    with pytest.raises(ValueError, match=r"wrench has shape \(2,\)"):
        mj.contact_quantities(robot, jnp.zeros(2), FLAT)
