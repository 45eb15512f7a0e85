"""Quick start: a planar leg's base driven to a goal by whole-body MPPI, on MuJoCo's C plant.

Run: ``python examples/quickstart.py [--duration 2] [--out out/quickstart.png]``.
"""

import argparse

import jax

import mppi_jax as mj
from mppi_jax.robots import planar_leg

p = argparse.ArgumentParser()
p.add_argument("--duration", type=float, default=2.0)
p.add_argument("--out", default="out/quickstart.png")
args = p.parse_args()

robot = mj.load_robot("planar_leg")  # the poster's leg: base on an x-z rail
task = planar_leg.goal_task(robot)  # base goal + ZMP + contact validity (+ the governor)
controller = planar_leg.make_controller(robot, task)  # N=100, T=5, dt=5 ms: the seed's
x, z = planar_leg.stance(robot)
params = controller.make_params(goal=(x + 0.03, z - 0.03))

# One tick by hand: the state in, the torque command out.
state = controller.init(params, robot.q0, jax.random.key(0))
out, state = controller.step(params, state, robot.q0, jax.numpy.zeros(robot.nv))
print("tau* at the stance:", out.tau_star, "N m")

# The closed loop: the controller at 200 Hz, Eq 4 at every 1 ms plant step.
log = mj.sim.run_mujoco(controller, params, duration=args.duration)
summary = mj.sim.summarize(log, robot, task, params.task)
print(
    f"success {summary['success']}, final error {summary['final_error'] * 1e3:.2f} mm, "
    f"median tick {summary['median_compute_ms']:.2f} ms"
)
print("wrote", mj.sim.plot_episode(log, robot, args.out, target=params.task.goal))
