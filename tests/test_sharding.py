"""Rollouts split over several devices (ControllerConfig.sample_devices), on the CPU.

The check runs in a subprocess with two host devices (XLA_FLAGS must be set before JAX
starts): the controller with its N samples split over two devices gives the same torques
as on one device (to float32 rounding), its second and later calls do not recompile, and a
sample count that does not divide over the devices is refused with a clear error.
"""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import mppi_jax as mj

SCRIPT = textwrap.dedent(
    """
    import json, os
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    import jax, numpy as np
    import mppi_jax as mj
    robot = mj.load_robot("planar_leg")
    out = {"devices": jax.device_count()}
    task = mj.robots.planar_leg.goal_task(robot)
    for k in (1, 2):
        ctrl = mj.make_controller(
            robot, task, mj.ControllerConfig(num_samples=16, horizon=3, sample_devices=k)
        )
        p = ctrl.make_params(goal=(0.03, 0.63))
        st = ctrl.init(p, robot.q0, jax.random.PRNGKey(0))
        q, qd = np.asarray(robot.q0), np.zeros(robot.nv)
        taus = []
        for _ in range(3):
            o, st = ctrl.step(p, st, q, qd)
            taus.append(np.asarray(o.tau_star).tolist())
        out[str(k)] = {"tau": taus, "compiled": ctrl.step._cache_size()}
    try:
        cfg = mj.ControllerConfig(num_samples=15, horizon=3, sample_devices=2)
        mj.make_controller(robot, task, cfg)
    except ValueError as e:
        out["error"] = str(e)
    print("RESULT" + json.dumps(out))
    """
)


@pytest.fixture(scope="module")
def two_devices():
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    env.pop("XLA_FLAGS", None)
    run = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=900
    )
    assert run.returncode == 0, run.stderr[-3000:]
    line = next(x for x in run.stdout.splitlines() if x.startswith("RESULT"))
    return json.loads(line[len("RESULT") :])


@pytest.mark.slow
def test_split_rollouts_match_one_device(two_devices):
    r = two_devices
    assert r["devices"] == 2
    one, two = np.array(r["1"]["tau"]), np.array(r["2"]["tau"])
    assert np.all(np.isfinite(two))
    np.testing.assert_allclose(two, one, rtol=1e-4, atol=1e-4)
    assert r["1"]["compiled"] == 1 and r["2"]["compiled"] == 1


@pytest.mark.slow
def test_indivisible_sample_count_is_refused(two_devices):
    assert "num_samples=15 is not a multiple of the 2 devices" in two_devices["error"]
    assert "16 samples" in two_devices["error"]


def test_bad_sample_devices():
    with pytest.raises(ValueError, match="sample_devices"):
        mj.ControllerConfig(sample_devices=0)
    robot = mj.load_robot("planar_leg")
    task = mj.robots.planar_leg.goal_task(robot)
    with pytest.raises(ValueError, match=r"sample_devices=4, but jax.devices\(\) has 1"):
        mj.make_controller(robot, task, mj.ControllerConfig(sample_devices=4))
