"""The independent reference for Task 2: the closest base position the leg can hold.

The search (mppi_jax/robots/planar_leg/reach.py) uses only MuJoCo C quantities: poses with
the foot planted flat at its stance position, inside the joint ranges, whose static
equilibrium admits torques within limits with fz > 0, the ZMP inside the sole and friction
within the cone.
"""

import numpy as np
import pytest
from conftest import MODELS

from mppi_jax.robots.planar_leg import closest_reachable, planar_base, static_feasible

L = 0.35  # thigh and shank length [m]
KNEE_STOP = 0.2  # knee range starts here [rad]


@pytest.mark.parametrize("name", MODELS)
def test_goal_above_the_leg(robots, name):
    """Straight above the ankle the closest point is the leg at its knee stop, symmetric:
    hip = -0.1, knee = 0.2, so z = ankle height + 2 L cos(0.1)."""
    robot = robots[name, "float32"]
    p, q = closest_reachable(robot, planar_base(robot), (0.0, 0.85))
    np.testing.assert_allclose(p, (0.0, 0.05 + 2 * L * np.cos(KNEE_STOP / 2)), atol=2e-3)
    assert static_feasible(robot, q)


@pytest.mark.parametrize("name", MODELS)
def test_reachable_goal_is_its_own_closest_point(robots, name):
    robot = robots[name, "float32"]
    base = planar_base(robot)
    goal = (base.origin[0] + 0.03, base.origin[1] + robot.q0[base.z] - 0.03)
    p, _ = closest_reachable(robot, base, goal)
    np.testing.assert_allclose(p, goal, atol=2e-3)


def test_balance_limits_the_free_leg_more_than_the_rail(robots):
    """Far ahead, the rail leg may lean out to its joint limits (the rail carries the moment);
    the free-pitch leg must keep its centre of mass over the sole."""
    goal = (0.6, 0.6)
    rail = robots["planar_leg", "float32"]
    free = robots["planar_leg_free", "float32"]
    p_rail, q_rail = closest_reachable(rail, planar_base(rail), goal)
    p_free, q_free = closest_reachable(free, planar_base(free), goal)
    assert p_rail[0] > 0.4 and p_free[0] < 0.25
    assert np.linalg.norm(p_rail - goal) < np.linalg.norm(p_free - goal)
    assert static_feasible(rail, q_rail) and static_feasible(free, q_free)
    # The free leg's answer is at the edge of balance: tilting the thigh 0.01 rad further
    # forward (ankle back by as much, so the foot stays flat) puts the CoM past the toe.
    assert not static_feasible(free, q_free + np.r_[0, 0, 0, 0.01, 0, -0.01])


def test_stance_is_feasible_and_limits_are_enforced(robots):
    robot = robots["planar_leg_free", "float32"]
    assert static_feasible(robot, robot.q0)
    bent = robot.q0.copy()
    bent[4] = 0.1  # knee below its stop
    assert not static_feasible(robot, bent)


@pytest.mark.parametrize("name", MODELS)
def test_far_goals(robots, name):
    """A goal however far keeps its direction: 1e17 m ahead the closest point is the one of a
    goal 1 km ahead (not, as when every pose rounded to the same distance, the grid's first
    pose), and behind the leg it lies behind the stance."""
    robot = robots[name, "float32"]
    base = planar_base(robot)
    z = 0.6
    near, _ = closest_reachable(robot, base, (1e3, z))
    far, _ = closest_reachable(robot, base, (1e17, z))
    np.testing.assert_allclose(far, near, atol=2e-3)
    stance_x = base.origin[0] + robot.q0[base.x]
    assert far[0] > stance_x + 0.05
    back, _ = closest_reachable(robot, base, (-1e17, z))
    assert back[0] < stance_x
    with pytest.raises(ValueError, match="finite base position"):
        closest_reachable(robot, base, (np.inf, z))
