"""A cost term of your own, added to the planar leg's goal task (no library code changed).

The term asks the base to move no faster than 3 cm/s; it is weighted by name like the
task's own terms. Run: ``python examples/custom_cost.py [duration in s, default 2]``.
"""

import sys

import jax
import jax.numpy as jnp

import mppi_jax as mj
from mppi_jax.robots import planar_leg


def base_speed(params, ref, step):
    """Squared base speed above 3 cm/s [m^2/s^2]; step.x is the state after the step."""
    speed = jnp.sqrt(jnp.sum(jnp.square(step.x.qd[:2])))  # the base's x and z slides
    return jnp.square(jnp.maximum(speed - 0.03, 0.0))


robot = mj.load_robot("planar_leg")
task = mj.add_terms(planar_leg.goal_task(robot), {"speed": base_speed}, {"speed": 1e4})
controller = planar_leg.make_controller(robot, task)
x, z = planar_leg.stance(robot)
params = controller.make_params(goal=(x + 0.03, z - 0.03), weights={"speed": 2e4})

duration = float(sys.argv[1]) if len(sys.argv) > 1 else 2.0
log = mj.sim.run_mujoco(controller, params, duration=duration)
s = mj.sim.summarize(log, robot, task, params.task)
peak = float(jnp.max(jnp.linalg.norm(log.qd[:, :2], axis=1)))
print(
    f"success {s['success']}, final error {s['final_error'] * 1e3:.2f} mm, "
    f"peak base speed {peak * 100:.1f} cm/s"
)
state = controller.init(params, robot.q0, jax.random.key(0))
u = jnp.zeros((controller.config.horizon, robot.nu))  # no correction: the holding torque
terms = controller.cost_terms(params, state, robot.q0, jnp.zeros(robot.nv), u)
print("weighted cost terms at the stance:", {k: round(float(v.sum()), 2) for k, v in terms.items()})
