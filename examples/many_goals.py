"""Many goals at once: one compiled controller, vmapped over a batch of goals.

Each goal's params are traced values, so one program serves them all (and a new goal never
recompiles). Here the batch runs open loop on the model's own one-step prediction; for
closed loops on an MJX plant, use ``mj.sim.run_mjx_batch``. Run:
``python examples/many_goals.py [ticks, default 40]``.
"""

import sys

import jax
import jax.numpy as jnp
import numpy as np

import mppi_jax as mj
from mppi_jax.robots import planar_leg

robot = mj.load_robot("planar_leg")
task = planar_leg.goal_task(robot)
# joint_stops="always": under vmap a lax.cond on the stop state would run both paths anyway.
controller = planar_leg.make_controller(robot, task, num_samples=64, joint_stops="always")
x, z = planar_leg.stance(robot)
goals = [(x + dx, z + dz) for dx in (-0.02, 0.0, 0.02) for dz in (-0.03, 0.0)]
params = mj.sim.stack_params([controller.make_params(goal=g) for g in goals])
keys = jax.random.split(jax.random.key(0), len(goals))

q0 = jnp.asarray(robot.q0, robot.dtype)
init = jax.vmap(lambda p, k: controller.init(p, q0, k))
step = jax.jit(jax.vmap(controller.step))  # one program for the whole batch
states = init(params, keys)
q = jnp.broadcast_to(q0, (len(goals), robot.nq))
qd = jnp.zeros((len(goals), robot.nv), robot.dtype)
for _ in range(int(sys.argv[1]) if len(sys.argv) > 1 else 40):
    out, states = step(params, states, q, qd)
    q, qd = out.q_des, out.qd_des  # the model's prediction as the next state

base = planar_leg.base_xz(planar_leg.planar_base(robot), np.asarray(q))
for g, b, ok in zip(goals, base, np.asarray(out.ok)):
    print(f"goal ({g[0]:+.3f}, {g[1]:.3f})  base ({b[0]:+.4f}, {b[1]:.4f})  ok {bool(ok)}")
print("compiled programs:", step._cache_size())
