"""The seed's Task 1 and Task 2 in closed loop against MuJoCo's C plant, on both legs.

Every run uses the model's defaults (``mppi_jax.robots.planar_leg.defaults``), N = 100 and
dt = 5 ms, and is judged by the goal task's own criteria (its ``evaluate``, the one the CLI
and the sweeps use), re-asserted here from the log:

- Task 1 (3 cm forward and 3 cm down from the stance): the base within 5 mm of the goal
  within 3 s and from then on; at every tick a positive normal force, the plant's CoP inside
  the sole, and less than 1 mm of foot slip in total.
- Task 2 (the goal above the stretched leg, and the goal far ahead): the same contact
  criteria, nothing NaN, no fall, and every tick of the last second within 1 cm of the
  closest point the leg can hold, found independently of the controller
  (``planar_leg.reach.closest_reachable``: statically balanced poses with the foot planted,
  from MuJoCo C quantities only, the support shrunk by the 2 cm ``SUPPORT_MARGIN``).
- The same runs on the MJX plant (one vmapped program per leg): the same criteria, and the
  final base positions within ``MJX_TOL`` of the C plant's.

What each run measured over seeds 0 to 9, and how the defaults were found:
``docs/tuning.md``.
"""

import functools

import jax
import numpy as np
import pytest
from conftest import MODELS

from mppi_jax import robots, sim
from mppi_jax.robots import planar_leg

pytestmark = pytest.mark.slow


@functools.cache
def _mujoco_episode(name, task, duration, seed=0):
    """An episode on MuJoCo's C plant, run once and shared (``test_mjx_plant_agrees`` compares
    against the same runs the task tests check)."""
    robot, fam, controller = robots.build(name, task)  # cached: one controller per model
    params = controller.make_params(**fam.scenario_params(task, fam.stance(robot)))
    log = sim.run_mujoco(controller, params, duration=duration, key=jax.random.key(seed))
    summary = sim.summarize(log, robot, controller.task, params.task)
    return robot, controller, params, log, summary


@pytest.fixture(scope="module", params=MODELS)
def reach(request):
    return _mujoco_episode(request.param, "reach", 3.0)


def _check_task1(robot, log, s, goal):
    assert s["criteria"] == "reach" and s["success"], s
    assert not s["any_nan"] and s["all_ok"]
    assert s["time_to_5mm"] is not None and s["time_to_5mm"] <= 3.0, s
    # Inside the workspace the governor's reference converges to the goal within a few ticks.
    np.testing.assert_allclose(log.reference[-1], goal, atol=1e-5)
    err = np.linalg.norm(log.position - np.asarray(goal), axis=1)[log.t >= s["time_to_5mm"]]
    assert np.all(err < 5e-3)  # and stays
    assert np.all(log.normal_force > 0) and np.all(log.n_contacts > 0)
    assert s["total_slip"] < 1e-3, s
    assert s["zmp_inside"], s
    assert np.all(np.abs(log.tau) <= robot.tau_limits[:, 1] + 1e-9)


def test_task1_reach(reach):
    robot, _, params, log, s = reach
    _check_task1(robot, log, s, params.task.goal)


def test_fixed_seed_is_repeatable(reach):
    robot, controller, params, log, _ = reach
    again = sim.run_mujoco(controller, params, duration=0.5, key=jax.random.key(0))
    n = len(again.t)
    np.testing.assert_array_equal(again.q, log.q[:n])
    np.testing.assert_array_equal(again.tau, log.tau[:n])


#: Task 2: every tick of the last second within this of the closest reachable point [m]
#: (the goal task's SETTLE_TOL; asserted here from the log too).
SETTLE_TOL = 1e-2
#: The task tests' durations [s] and "no fall" drops (``None``: the base stays above half
#: its start height, the goal task's definition, for the rail leg's goal far ahead, which
#: rightly goes 14 cm down), per model and task.
TASK2 = {
    ("planar_leg", "unreachable-up"): (4.0, 0.05),
    ("planar_leg", "unreachable-forward"): (5.0, None),
    ("planar_leg_free", "unreachable-up"): (6.0, 0.05),
    ("planar_leg_free", "unreachable-forward"): (6.0, 0.05),
}


def _task2_criteria(robot, log, s, fall_drop):
    """Task 2's criteria on one episode: the goal task's success, and from the log its
    parts; ``fall_drop``: the base may go at most this far below its start height [m]."""
    assert s["criteria"] == "unreachable" and s["success"], s
    assert not s["any_nan"] and s["all_ok"]
    assert np.all(log.normal_force > 0) and np.all(log.n_contacts > 0)
    assert s["total_slip"] < 1e-3 and s["zmp_inside"], s
    z0 = planar_leg.stance(robot)[1]
    floor = z0 - fall_drop if fall_drop is not None else 0.5 * z0
    assert np.all(log.position[:, 1] > floor)  # no fall
    closest = np.array([s["closest_x"], s["closest_z"]])
    last_second = log.t >= log.t[-1] - 1.0
    dist = np.linalg.norm(log.position[last_second] - closest, axis=1)
    assert np.all(dist < SETTLE_TOL), dist.max()


def _check_task2(name, task, seed=0):
    duration, fall_drop = TASK2[name, task]
    robot, _, _, log, s = _mujoco_episode(name, task, duration, seed)
    _task2_criteria(robot, log, s, fall_drop)


def test_task2_goal_above_rail_leg():
    _check_task2("planar_leg", "unreachable-up")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_task2_goal_above_free_leg(seed):
    """The free-pitch leg rises towards its knee stop with the torso upright and balances there
    (an inverted pendulum on the ankle); before the balance-aware cost terms it fell back.
    Three seeds: with the reference governor on and the earlier 30 ms lookahead, seeds 1
    and 2 fell, which seed 0 alone did not show; with the model-derived lookahead
    (``docs/robustness.md``) the governor is on by default here too."""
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


@pytest.fixture(scope="module", params=MODELS)
def mjx_tasks(request):
    """Task 1 and both Task 2 goals on the MJX plant, one vmapped program of three episodes
    as long as the longest C run (seed 0 each; the held-joint path taken always, as in the
    sweeps: the same dynamics, tests/test_controller.py)."""
    name = request.param
    robot, fam, controller = robots.build(name, "reach", joint_stops="always")
    tasks = ("reach", "unreachable-up", "unreachable-forward")
    params = [controller.make_params(**fam.scenario_params(t, fam.stance(robot))) for t in tasks]
    keys = jax.numpy.stack([jax.random.key(0)] * len(tasks))
    # As long as the longest of the C runs that they are compared with.
    duration = max(3.0, *(TASK2[name, t][0] for t in tasks[1:]))
    log = sim.run_mjx_batch(controller, sim.stack_params(params), keys, duration=duration)
    return name, robot, controller, params, log, tasks


def test_mjx_plant_agrees(mjx_tasks):
    """The same runs on the MJX plant: the same outcome as on MuJoCo's C plant.

    Each episode is cut at the C run's duration (the task tests'), checked against the same
    criteria as there, and its final base position compared with the C run's. Both plants
    are built from the same MjModel (the same soft contacts); they differ in float precision
    and solver details, and the controller's sampling then diverges.
    """
    name, robot, controller, params, log, tasks = mjx_tasks
    for i, task in enumerate(tasks):
        duration = 3.0 if task == "reach" else TASK2[name, task][0]
        n = int(round(duration / controller.config.dt))
        mjx_log = jax.tree.map(lambda x, i=i, n=n: np.asarray(x[i, :n]), log)
        assert mjx_log.t.shape == (n,)
        _, _, _, ref, _ = _mujoco_episode(name, task, duration)
        s = sim.summarize(mjx_log, robot, controller.task, params[i].task)
        if task == "reach":
            _check_task1(robot, mjx_log, s, params[i].task.goal)
        else:
            _task2_criteria(robot, mjx_log, s, TASK2[name, task][1])
        gap = np.linalg.norm(mjx_log.position[-1] - ref.position[-1])
        print(f"{name} {task}: MJX vs C plant final base position {gap * 1e3:.2f} mm")
        assert gap < MJX_TOL, (task, gap)
