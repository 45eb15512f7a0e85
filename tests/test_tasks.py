"""The seed's Task 1 in closed loop against MuJoCo's C plant, on both models.

Task 1 (reachable goal, 3 cm forward and 3 cm down from the stance, inside the leg's reach):
the base error falls below 5 mm within 3 s of simulated time and stays there; at every tick
the foot's normal force is positive, the ZMP (the plant's measured centre of pressure) is
inside the sole, and the foot slips less than 1 mm in total. Seed parameters N=100, T=5,
sigma=0.05, dt=0.005 on both models.

Task 2 (unreachable goal above the fully stretched leg) on the rail leg: contact kept at
every tick as above, nothing NaN, and the base settles (over the last second) within 1 cm of
the closest point the leg can hold, found independently by mppi_jax.reach (a search over
statically balanced poses with the foot planted, from MuJoCo C quantities only; see
tests/test_reach.py). The other Task 2 cases (goal far ahead; the free-pitch leg) do not pass
yet: see the README.
"""

import numpy as np
import pytest
from conftest import MODELS

from mppi_jax import cli, sim
from mppi_jax.reach import closest_reachable


@pytest.fixture(scope="module", params=MODELS)
def reach(request):
    robot, controller = cli.build_controller(request.param, 100, 5)
    goal = cli.task_goal("reach", sim.base_xz(controller.base, robot.q0))
    params = controller.make_params(goal=goal)
    log = sim.run_mujoco(controller, params, duration=3.0)
    return robot, controller, params, goal, log


def test_task1_reach(reach):
    robot, _, _, goal, log = reach
    s = sim.summarize(log, robot, goal)
    assert not s["any_nan"] and s["all_ok"]
    assert s["time_to_5mm"] is not None and s["time_to_5mm"] <= 3.0, s
    err = log.base_error[log.t >= s["time_to_5mm"]]
    assert np.all(err < 5e-3)  # and stays
    assert np.all(log.normal_force > 0) and np.all(log.n_contacts > 0)
    assert s["total_slip"] < 1e-3, s
    assert s["zmp_inside"], s
    assert np.all(np.abs(log.tau) <= robot.tau_limits[:, 1] + 1e-9)


def test_fixed_seed_is_repeatable(reach):
    robot, controller, params, goal, log = reach
    again = sim.run_mujoco(controller, params, duration=0.5)
    n = len(again.t)
    np.testing.assert_array_equal(again.q, log.q[:n])
    np.testing.assert_array_equal(again.tau, log.tau[:n])


def test_task2_goal_above_rail_leg(robots):
    robot, controller = cli.build_controller("planar_leg", 100, 5)
    goal = cli.task_goal("unreachable-up", sim.base_xz(controller.base, robot.q0))
    closest, _ = closest_reachable(robot, controller.base, goal)
    log = sim.run_mujoco(controller, controller.make_params(goal=goal), duration=4.0)
    s = sim.summarize(log, robot, goal)
    assert not s["any_nan"] and s["all_ok"]
    assert np.all(log.normal_force > 0) and np.all(log.n_contacts > 0)
    assert s["total_slip"] < 1e-3 and s["zmp_inside"], s
    last_second = log.t >= log.t[-1] - 1.0
    dist = np.linalg.norm(log.base_pos[last_second] - closest, axis=1)
    assert np.all(dist < 1e-2), dist.max()
