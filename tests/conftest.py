"""Shared fixtures: robots are loaded once per session, per model and float type."""

import jax
import numpy as np
import pytest

import mppi_jax as mj
from mppi_jax import runtime

# The XLA CPU flags the entry points use (mppi_jax.runtime), before JAX starts its backend.
runtime.tune_cpu()

MODELS = ("planar_leg", "planar_leg_free")
DTYPES = ("float32", "float64")


@pytest.fixture(scope="session")
def robots():
    """Robots keyed by (model name, dtype name); float64 ones are loaded under x64."""
    out = {}
    for name in MODELS:
        out[name, "float32"] = mj.load_robot(name)
        with jax.enable_x64(True):
            out[name, "float64"] = mj.load_robot(name)
    return out


def random_states(robot, n, seed=0, spread=0.4, speed=1.0):
    """Random positions inside the joint ranges around the stance, and random velocities."""
    rng = np.random.default_rng(seed)
    m = robot.mj_model
    q = robot.q0 + rng.uniform(-spread, spread, (n, robot.nq))
    lo = np.where(m.jnt_limited, m.jnt_range[:, 0], -np.inf)
    hi = np.where(m.jnt_limited, m.jnt_range[:, 1], np.inf)
    q = np.clip(q, lo + 0.05, hi - 0.05)
    qd = rng.normal(0.0, speed, (n, robot.nv))
    tau = rng.uniform(-1, 1, (n, robot.nu)) * np.minimum(robot.tau_limits[:, 1], 30.0)
    return q, qd, tau
