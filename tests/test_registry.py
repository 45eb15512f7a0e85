"""Every registered robot family x model x named task: init, 20 ticks, finite, shapes.

The controllers are the cached ones the other tests use (``robots.build``), so this adds no
compilation; the ticks feed the controller's own one-step prediction back as the state. A
family without named tasks (the biped's episodes are phases over contact sets) has its
controllers smoke-tested in its own tests (``tests/test_biped.py``).
"""

import jax
import numpy as np
import pytest

import mppi_jax as mj
from mppi_jax import robots

CASES = [
    (fam_name, model, task)
    for fam_name, fam in robots.FAMILIES.items()
    for model in fam.MODELS
    for task in getattr(fam, "SCENARIOS", ())
]


@pytest.mark.parametrize("family, model, task", CASES)
def test_smoke(family, model, task):
    robot, fam, controller = robots.build(model, task)
    assert fam is robots.FAMILIES[family] and robots.family_of(robot) is fam
    stance = fam.stance(robot)
    goal = np.asarray(stance) + (0.01, -0.01) if task == "custom" else None
    params = controller.make_params(**fam.scenario_params(task, stance, goal))
    state = controller.init(params, robot.q0, jax.random.key(0))
    q, qd = np.asarray(robot.q0, np.float32), np.zeros(robot.nv, np.float32)
    sizes = []
    for _ in range(20):
        out, state = controller.step(params, state, q, qd)
        q, qd = np.asarray(out.q_des), np.asarray(out.qd_des)
        sizes.append(controller.step._cache_size())
    assert out.ok
    assert out.tau_star.shape == (robot.nu,) and out.q_des.shape == (robot.nq,)
    assert out.qd_des.shape == (robot.nv,) and out.reference.ndim == 1
    for name, value in out._asdict().items():
        assert np.all(np.isfinite(np.asarray(value))), name
    assert np.all(np.abs(np.asarray(out.tau_star)) <= robot.tau_limits[:, 1] + 1e-4)
    assert sizes[-1] == sizes[0]  # 20 ticks, no recompilation


def test_unknown_family_is_named(tmp_path):
    xml = """<mujoco><worldbody><geom type="plane" size="1 1 .1"/>
      <body name="b"><joint name="h" type="hinge" axis="0 1 0"/><geom size=".1"/>
      <site name="foot"/><site name="heel" pos="-.1 0 0"/><site name="toe" pos=".1 0 0"/>
      <body><joint name="k" type="hinge" axis="0 1 0"/><geom size=".1"/></body></body>
      </worldbody><actuator><motor joint="k"/></actuator>
      <keyframe><key name="stance" qpos="0 0"/></keyframe></mujoco>"""
    path = tmp_path / "pendulum.xml"
    path.write_text(xml)
    robot = mj.load_robot(path)
    with pytest.raises(ValueError, match="no robot family takes this model.*slide joints"):
        robots.family_of(robot)
