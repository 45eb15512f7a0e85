"""Shared fixtures: robots are loaded once per session, per model and float type.

Compiled programs are shared across the session through JAX's persistent compilation cache
in a fresh temporary folder (removed at the end): the examples, the command line and the
sweeps run in subprocesses of their own, and the suite runs on pytest-xdist's workers;
without it each would compile again what another process compiled already. Every session
starts empty, so each program still compiles once per run.
"""

import os
import shutil
import tempfile

# One folder for the run: the process that starts it makes it and removes it at the end;
# pytest-xdist's workers (and every subprocess) inherit its name and share it, so that what
# one compiled another finds.
_CACHE = os.environ.get("MPPI_JAX_TESTS_XLA_CACHE")
_OWNER = _CACHE is None
if _OWNER:
    _CACHE = tempfile.mkdtemp(prefix="mppi_jax_tests_xla_")
    os.environ["MPPI_JAX_TESTS_XLA_CACHE"] = _CACHE
os.environ["JAX_COMPILATION_CACHE_DIR"] = _CACHE  # read by this process and subprocesses
os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0.2"

import jax  # noqa: E402  (after the cache's environment)
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import mppi_jax as mj  # noqa: E402
from mppi_jax import runtime  # noqa: E402

# The XLA CPU flags the entry points use (mppi_jax.runtime), before JAX starts its backend.
runtime.tune_cpu()


def pytest_sessionfinish(session, exitstatus):
    if _OWNER:
        shutil.rmtree(_CACHE, ignore_errors=True)


MODELS = ("planar_leg", "planar_leg_free")
DTYPES = ("float32", "float64")
#: Planar models written by others, shipped inside Python packages (the models extra, in
#: dev): (distribution, file). Read from the installed package, made ready by
#: mppi_jax.prepare_model; tests on them skip where the package is not installed.
OTHERS = {
    "dm_control_hopper": ("dm_control", "dm_control/suite/hopper.xml"),
    "gymnasium_hopper": ("gymnasium", "gymnasium/envs/mujoco/assets/hopper.xml"),
}
#: The shipped biped on both feet, and standing on its left foot alone (its contact sets).
BIPEDS = {"planar_biped": "both", "planar_biped_l": "l"}
#: Every robot whose physics is checked against MuJoCo C.
ALL_MODELS = MODELS + tuple(OTHERS) + tuple(BIPEDS)


def other_model(name: str) -> str:
    """The installed file of a model in :data:`OTHERS` (skips the test if not installed)."""
    try:
        return mj.prepare.packaged_model(*OTHERS[name])
    except FileNotFoundError as e:
        pytest.skip(str(e))


class _Robots(dict):
    """Robots keyed by (model name, dtype name), each loaded on first use."""

    def __missing__(self, key):
        name, dtype = key
        with jax.enable_x64(dtype == "float64"):
            if name in BIPEDS:
                from mppi_jax.robots.planar_biped import load_biped

                robot = load_biped().on(BIPEDS[name])
            elif name in OTHERS:
                robot = mj.load_robot(mj.prepare_model(other_model(name)))
            else:
                robot = mj.load_robot(name)
        self[key] = robot
        return robot


@pytest.fixture(scope="session")
def robots():
    """Robots keyed by (model name, dtype name); float64 ones are loaded under x64."""
    return _Robots()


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
