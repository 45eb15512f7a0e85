"""ZMP, support region and friction from a wrench, against hand-computed cases."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mppi_jax as mj
from mppi_jax.contact import (
    SupportRegion,
    support_region_from_interval,
    support_region_from_points,
)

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


def _old_support_distance(robot, x):
    """The formula before the support region was a set of half-planes."""
    heel, toe = robot.sole
    return jnp.maximum(heel - x, x - toe)


@pytest.mark.parametrize("dtype", ["float32", "float64"])
def test_interval_region_is_the_old_formula_bit_for_bit(robots, dtype):
    robot = robots["planar_leg", dtype]
    assert robot.support.dim == 1 and robot.support.normals.shape == (2, 1)
    rng = np.random.default_rng(0)
    with jax.enable_x64(dtype == "float64"):
        x = jnp.asarray(rng.uniform(-0.5, 0.5, 1000), dtype)
        x = jnp.concatenate([x, jnp.asarray(robot.sole, dtype)])  # the ends themselves
        got = np.asarray(jax.jit(lambda x: mj.support_distance(robot, x))(x))
        ref = np.asarray(jax.jit(lambda x: _old_support_distance(robot, x))(x))
        eager = np.asarray(mj.support_distance(robot, x))
    assert got.dtype == np.dtype(dtype)
    np.testing.assert_array_equal(got.view(np.uint8), ref.view(np.uint8))
    np.testing.assert_array_equal(eager.view(np.uint8), ref.view(np.uint8))


def test_interval_region_keeps_the_hot_path_elementwise(robot):
    """No dot, gather or reduction in the traced distance (each a kernel on a GPU)."""
    jaxpr = str(jax.make_jaxpr(lambda x: mj.support_distance(robot, x))(jnp.zeros(7)))
    for prim in ("dot_general", "gather", "reduce_max", "reduce_sum"):
        assert prim not in jaxpr, (prim, jaxpr)


def test_square_polygon_signed_distances(robot):
    square = support_region_from_points([(-1, -1), (1, -1), (1, 1), (-1, 1)])
    assert square.dim == 2 and square.normals.shape == (4, 2)
    r = dataclasses.replace(robot, support=square)
    p = jnp.array(
        [
            [0.0, 0.0],  # centre: 1 from every edge
            [0.5, 0.0],  # 0.5 from the right edge
            [0.0, -0.75],  # 0.25 from the bottom edge
            [1.0, 0.3],  # on the right edge
            [1.5, 0.0],  # 0.5 outside the right edge
            [-1.0, 3.0],  # 2 above the top edge, on the left edge's line
            [2.0, 2.0],  # past a corner: max(1, 1) = 1 <= the distance sqrt(2)
        ]
    )
    np.testing.assert_allclose(
        mj.support_distance(r, p), [-1.0, -0.5, -0.25, 0.0, 0.5, 2.0, 1.0], atol=1e-7
    )
    # A batch of points keeps its leading shape; the contact quantities use the 2-D ZMP.
    assert mj.support_distance(r, jnp.zeros((3, 4, 2))).shape == (3, 4)
    cq = mj.contact_quantities(r, jnp.array([0.0, 100.0, -10.0]), FLAT)  # ZMP (0.1, 0)
    np.testing.assert_allclose(cq.support_distance, -0.9, atol=1e-6)
    assert cq.inside


def test_hull_drops_interior_and_collinear_points():
    corners = np.array([(-0.05, -0.04), (0.15, -0.04), (0.15, 0.04), (-0.05, 0.04)])
    extra = np.array([(0.0, 0.0), (0.05, 0.01), (0.15, 0.0), (0.05, -0.04), (0.15, 0.04)])
    region = support_region_from_points(np.concatenate([extra, corners]))
    assert region.normals.shape == (4, 2)  # only the four edges of the rectangle
    ref = support_region_from_points(corners)
    # Same half-planes (order: counter-clockwise from the lowest-x, lowest-y corner).
    np.testing.assert_allclose(region.normals, ref.normals, atol=1e-12)
    np.testing.assert_allclose(region.offsets, ref.offsets, atol=1e-12)
    np.testing.assert_allclose(
        sorted(region.offsets.tolist()), [0.04, 0.04, 0.05, 0.15], atol=1e-12
    )
    # Every input point is inside or on the boundary.
    pts = np.concatenate([extra, corners])
    assert np.all(pts @ region.normals.T - region.offsets <= 1e-12)


def test_support_region_errors():
    with pytest.raises(ValueError, match="on one line"):
        support_region_from_points([(0, 0), (1, 1), (2, 2), (0.5, 0.5)])
    with pytest.raises(ValueError, match=r"points has shape \(2, 2\)"):
        support_region_from_points([(0, 0), (1, 1)])
    with pytest.raises(ValueError, match="heel < toe"):
        support_region_from_interval(0.1, -0.1)
    with pytest.raises(ValueError, match="unit vectors"):
        SupportRegion(normals=np.array([[2.0], [1.0]]), offsets=np.array([0.0, 1.0]))
    region = support_region_from_interval(-0.05, 0.15)
    np.testing.assert_array_equal(region.normals, [[-1.0], [1.0]])
    np.testing.assert_array_equal(region.offsets, [0.05, 0.15])


def test_capture_point_with_a_nominal_pendulum():
    """With ``omega`` given, the capture point is ``x + v / omega`` whatever the CoM's height
    (a sample cannot pull it in by dropping the CoM); without, ``omega = sqrt(g / h)``."""
    from mppi_jax import costs

    v = jnp.array([0.3, 0.0, -0.5])
    for h in (0.3, 0.6):
        com = jnp.array([0.02, 0.0, h])
        assert float(costs.capture_point(com, v, 0.0, omega=4.0)) == pytest.approx(0.095)
        own = 0.02 + 0.3 / np.sqrt(9.81 / h)
        assert float(costs.capture_point(com, v, 0.0)) == pytest.approx(own, rel=1e-6)
        lo, hi = costs.capture_velocity_bounds(com, -0.05, 0.1, 0.0, omega=4.0)
        assert (float(lo), float(hi)) == pytest.approx((-0.28, 0.32))


def test_zmp_terms_inside_at_the_margin_and_beyond_the_edge():
    """The smooth ZMP term: 0 inside the shrunk sole, 1 per cm beyond the margin; the edge
    term (no margin) 1 per cm beyond the sole itself."""
    from mppi_jax import costs

    d = jnp.array([-0.02, -0.01, 0.0, 0.005])  # signed distance outside the sole [m]
    np.testing.assert_allclose(costs.zmp_smooth(d, 0.01), [0.0, 0.0, 1.0, 1.5], atol=1e-6)
    np.testing.assert_allclose(costs.zmp_smooth(d), [0.0, 0.0, 0.0, 0.5], atol=1e-6)
