"""The seed's Task 1 and Task 2 in closed loop against MuJoCo's C plant.

Task 1 (reachable goal, 3 cm forward and 3 cm down from the stance, inside the leg's reach),
on both models: the base error falls below 5 mm within 3 s of simulated time and stays there;
at every tick the foot's normal force is positive, the ZMP (the plant's measured centre of
pressure) is inside the sole, and the foot slips less than 1 mm in total. Seed parameters
N=100, dt=0.005 on both models; T=5 on the rail leg, 6 on the free-pitch leg
(controller.default_horizon); sigma=0.05 of each torque limit, except the free-pitch leg's hip
at 0.015 (controller.default_sigma). Every run here uses the model's defaults
(controller.default_weights: on the free-pitch leg capture weight 5000 and horizontal goal
speed 0.025 m/s). Free-pitch leg, seeds 0/1/2 (the fixture runs seed 0): 2.01/3.64/2.57 mm
from the goal at 3 s, below 5 mm from 1.33/1.23/1.40 s (seeds 3 to 9 also pass).

Task 2 (unreachable goal above the fully stretched leg, (stance x, 0.85)), on both models:
contact kept at every tick as above (fz > 0, slip < 1 mm, plant ZMP inside the sole), nothing
NaN, the robot does not fall, and the base settles (every tick of the last second) within
1 cm of the closest point the leg can hold. That point is found independently of the
controller by mppi_jax.reach.closest_reachable: a search over statically balanced poses with
the foot planted, from MuJoCo C quantities only (tests/test_reach.py), with the support
region shrunk by contact.SUPPORT_MARGIN (2 cm; the same margin the controller's capture-point
terms keep). Above the leg the margin does not move the point, (0, 0.7465): the knee on its
stop, the CoM 5 cm inside the heel. Free-pitch leg (checked over 6 s, since with a longer
horizon it reached the point at about 2 s and then drifted away after the 4 s the rail leg's
test runs), seeds 0/1/2: 5.93/7.13/4.68 mm from it at 6 s (at most 6.45/7.13/5.49 mm over
the last second), within 1 mm of it at about 2 s and then back off it to a level of 4 to 7 mm
from about 4 s (not trending away: 5.47/4.53/4.77 mm at 8 s; with the earlier 0.03 m/s speed
cap 4.5/5.3/4.6 mm at 12 s). Seeds 3 to 9 over 8 s: 4.3 to 6.1 mm at the end.

Task 2, goal far ahead ((stance x + 0.6, 0.6)), rail leg: the same criteria; the closest
point is (0.513, 0.521), the leg stretched towards the goal with the knee on its stop (the
rail carries the pitch moment, so the margin does not move it). The controller gets there
through its reference governor (mppi_jax.governor: the goal projected onto the poses it can
hold, by Gauss-Newton on MJX kinematics, not reach.py's grid search), 2.7 to 4.1 mm from the
reference at 6 s over seeds 0 to 2 (the governor keeps the ankle 0.05 rad inside its range,
about 3 mm short of the reference). "No fall" there is the sweep's definition (the base stays
above half its start height), since the base rightly goes 14 cm down on the way.

Task 2, goal far ahead, free-pitch leg: the same criteria; the closest point with the 2 cm
margin is (0.1492, 0.7300) (the knee on its stop, the CoM 2 cm inside the toe). With the
model's defaults (no governor; T = 6, capture weight 5000, horizontal goal speed 0.025 m/s;
see controller.default_weights for why each), seeds 0/1/2: 1.08/0.96/1.10 mm from it at 6 s
(at most 1.12/1.01/1.10 mm over the last second), within 5 mm from about 3 to 4 s; seeds 3 to
9 over 8 s: 0.84 to 1.17 mm at the end. The plant's CoP touched the toe in seeds 0 and 1
(0.006/0.011 mm past it, inside the summary's 0.1 mm tolerance; in 7 of seeds 0 to 9 over
8 s), so
there the criteria hold with no margin; in seed 2 it kept 12 mm. With a 0.03 m/s speed cap
seed 3 ran past the point and fell. (The earlier settings, governor on, T = 10, capture
5000, reference at 0.03 m/s, broke the goal above.)

The same runs on the MJX plant (test_mjx_plant_agrees, seed 0, both models, the three tasks in
one vmapped program): the same criteria hold there, and the final base positions agree with
the C plant's within MJX_TOL.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import MODELS

from mppi_jax import cli, sim
from mppi_jax.contact import SUPPORT_MARGIN
from mppi_jax.reach import closest_reachable


@functools.cache
def _mujoco_episode(name, task, duration, seed=0):
    """An episode on MuJoCo's C plant, run once and shared (``test_mjx_plant_agrees`` compares
    against the same runs the task tests check)."""
    robot, controller = cli.build_controller(name, 100)  # cached: one per model
    goal = cli.task_goal(task, sim.base_xz(controller.base, robot.q0))
    params = controller.make_params(goal=goal)
    log = sim.run_mujoco(controller, params, duration=duration, key=jax.random.key(seed))
    return robot, controller, params, goal, log


@pytest.fixture(scope="module", params=MODELS)
def reach(request):
    return _mujoco_episode(request.param, "reach", 3.0)


def _check_task1(robot, goal, log):
    s = sim.summarize(log, robot, goal)
    assert not s["any_nan"] and s["all_ok"]
    assert s["time_to_5mm"] is not None and s["time_to_5mm"] <= 3.0, s
    err = log.base_error[log.t >= s["time_to_5mm"]]
    assert np.all(err < 5e-3)  # and stays
    assert np.all(log.normal_force > 0) and np.all(log.n_contacts > 0)
    assert s["total_slip"] < 1e-3, s
    assert s["zmp_inside"], s
    assert np.all(np.abs(log.tau) <= robot.tau_limits[:, 1] + 1e-9)


def test_task1_reach(reach):
    robot, _, _, goal, log = reach
    _check_task1(robot, goal, log)


def test_fixed_seed_is_repeatable(reach):
    robot, controller, params, goal, log = reach
    again = sim.run_mujoco(controller, params, duration=0.5, key=jax.random.key(0))
    n = len(again.t)
    np.testing.assert_array_equal(again.q, log.q[:n])
    np.testing.assert_array_equal(again.tau, log.tau[:n])


#: Task 2: every tick of the last second within this of the closest reachable point [m].
SETTLE_TOL = 1e-2
#: Task 2: total foot slip below this [m].
SLIP_TOL = 1e-3
#: The task tests' durations [s] and "no fall" drops (``None``: the base stays above half
#: its start height, the sweep's definition, for the rail leg's goal far ahead, which rightly
#: goes 14 cm down), per model and task.
TASK2 = {
    ("planar_leg", "unreachable-up"): (4.0, 0.05),
    ("planar_leg", "unreachable-forward"): (5.0, None),
    ("planar_leg_free", "unreachable-up"): (6.0, 0.05),
    ("planar_leg_free", "unreachable-forward"): (6.0, 0.05),
}


def _task2_criteria(robot, controller, goal, log, fall_drop):
    """Task 2's criteria on one episode; ``fall_drop``: the base may go at most this far
    below its start height [m] (``None``: it must stay above half its start height)."""
    closest, _ = closest_reachable(robot, controller.base, goal, margin=SUPPORT_MARGIN)
    s = sim.summarize(log, robot, goal)
    assert not s["any_nan"] and s["all_ok"]
    assert np.all(log.normal_force > 0) and np.all(log.n_contacts > 0)
    assert s["total_slip"] < SLIP_TOL and s["zmp_inside"], s
    z0 = sim.base_xz(controller.base, robot.q0)[1]
    floor = z0 - fall_drop if fall_drop is not None else 0.5 * z0
    assert np.all(log.base_pos[:, 1] > floor)  # no fall
    last_second = log.t >= log.t[-1] - 1.0
    dist = np.linalg.norm(log.base_pos[last_second] - closest, axis=1)
    assert np.all(dist < SETTLE_TOL), dist.max()


def _check_task2(name, task, seed=0):
    duration, fall_drop = TASK2[name, task]
    robot, controller, _, goal, log = _mujoco_episode(name, task, duration, seed)
    _task2_criteria(robot, controller, goal, log, fall_drop)


def test_task2_goal_above_rail_leg():
    _check_task2("planar_leg", "unreachable-up")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_task2_goal_above_free_leg(seed):
    """The free-pitch leg rises onto its knee stop with the torso upright and balances there
    (an inverted pendulum on the ankle); before the balance-aware cost terms it fell back.
    Three seeds: with the reference governor on (its target keeps the knee off its stop),
    seeds 1 and 2 fell, which seed 0 alone did not show; the governor is off by default on
    this leg."""
    _check_task2("planar_leg_free", "unreachable-up", seed)


def test_task2_goal_far_ahead_rail_leg():
    """The rail leg stretches out towards a goal 0.6 m ahead and 6 cm down, at the 0.15 m/s
    speed cap (about 4 s), and settles with its knee on the stop. Before the reference
    governor it chased the unreachable goal along the knee-stop arc, its CoP on the toe."""
    _check_task2("planar_leg", "unreachable-forward")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_task2_goal_far_ahead_free_leg(seed):
    """The free-pitch leg leans out onto its knee stop, its CoM brought to rest 2 cm inside the
    toe, and balances there (within 5 mm from about 3 s; the last second is checked), with
    the model's defaults: the same controller as the goal above and Task 1."""
    _check_task2("planar_leg_free", "unreachable-forward", seed)


#: MJX plant against C plant: final base positions within this [m] (as tests/test_sim.py's
#: reach check). Measured on the development machine: at most 0.01 mm on every task of both
#: models (the same PRNG key on both plants; the torques differ by up to 0.04 N m, and the
#: closed loop pulls both to the same point); the margin is for other machines' rounding,
#: where the sampling may diverge between the plants.
MJX_TOL = 2e-3
MJX_DURATION = 6.0


@pytest.fixture(scope="module", params=MODELS)
def mjx_tasks(request):
    """Task 1 and both Task 2 goals on the MJX plant, one vmapped program of three 6 s
    episodes (seed 0 each; the held-joint path taken always, as in the sweeps: the same
    dynamics, tests/test_controller.py)."""
    name = request.param
    robot, controller = cli.build_controller(name, 100, stop_path="always")
    tasks = ("reach", "unreachable-up", "unreachable-forward")
    goals = [cli.task_goal(t, sim.base_xz(controller.base, robot.q0)) for t in tasks]
    batch = jax.tree.map(lambda *x: jnp.stack(x), *[controller.make_params(goal=g) for g in goals])
    keys = jnp.stack([jax.random.key(0)] * len(tasks))
    log = sim.run_mjx_batch(controller, batch, keys, duration=MJX_DURATION)
    return name, robot, controller, dict(zip(tasks, goals)), log, tasks


def test_mjx_plant_agrees(mjx_tasks):
    """The same runs on the MJX plant: the same outcome as on MuJoCo's C plant.

    Each episode is cut at the C run's duration (the task tests'), checked against the same
    criteria as there, and its final base position compared with the C run's. Both plants
    are built from the same MjModel (the same soft contacts); they differ in float precision
    and solver details, and the controller's sampling then diverges.
    """
    name, robot, controller, goals, log, tasks = mjx_tasks
    for i, task in enumerate(tasks):
        duration = 3.0 if task == "reach" else TASK2[name, task][0]
        n = int(round(duration / controller.config.dt))
        mjx_log = jax.tree.map(lambda x, i=i, n=n: np.asarray(x[i, :n]), log)
        assert mjx_log.t.shape == (n,)
        _, _, _, _, ref = _mujoco_episode(name, task, duration)
        if task == "reach":
            _check_task1(robot, goals[task], mjx_log)
        else:
            _task2_criteria(robot, controller, goals[task], mjx_log, TASK2[name, task][1])
        gap = np.linalg.norm(mjx_log.base_pos[-1] - ref.base_pos[-1])
        print(f"{name} {task}: MJX vs C plant final base position {gap * 1e3:.2f} mm")
        assert gap < MJX_TOL, (task, gap)
