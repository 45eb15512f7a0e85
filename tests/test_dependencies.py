"""The dependencies: the private imports still used, and the tested lower bounds.

MJX and JAX have no public name for four things the package uses; each is checked here,
so that a release that moves one fails here, loudly, naming the version and what moved:

- ``mujoco.mjx._src.support.jac_dot`` (``dynamics/mjx_terms.py``, ``jcdot="analytic"``);
- ``mujoco.mjx._src.support.contact_force`` (``sim/mjx_plant.py``: the MJX plant's
  contact forces);
- ``jax._src.xla_bridge.backends_are_initialized`` (``runtime.tune_cpu``);
- ``jax._src.distributed.global_state.client`` (``sweep/session.py``: the multi-process
  sweep's rows sent to process 0 through the coordination service's key-value store).
"""

import importlib
import inspect
import tomllib
from importlib import metadata
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _private(module: str, name: str, dist: str, what: str):
    """``module.name``, or a failure naming the version of ``dist`` and what uses it."""
    version = metadata.version(dist)
    try:
        mod = importlib.import_module(module)
    except ImportError as e:
        pytest.fail(f"{dist} {version} no longer has the module {module} ({e}): {what}")
    if not hasattr(mod, name):
        pytest.fail(f"{dist} {version} no longer has {module}.{name}: {what}")
    return getattr(mod, name)


def _params(fn) -> list[str]:
    return list(inspect.signature(fn).parameters)


def test_mjx_jac_dot():
    what = "the MJX terms' analytic Jcdot qd (dynamics/mjx_terms.py, jcdot='analytic') uses it"
    fn = _private("mujoco.mjx._src.support", "jac_dot", "mujoco-mjx", what)
    version = metadata.version("mujoco-mjx")
    assert _params(fn)[:4] == ["m", "d", "point", "body_id"], (
        f"mujoco-mjx {version}: mujoco.mjx._src.support.jac_dot{inspect.signature(fn)} is no "
        f"longer (m, d, point, body_id): {what}"
    )
    from mppi_jax.dynamics import mjx_terms

    assert mjx_terms.ANALYTIC_JCDOT_MISSING == ""


def test_mjx_contact_force():
    what = "the MJX plant measures the contact forces with it (sim/mjx_plant.py)"
    fn = _private("mujoco.mjx._src.support", "contact_force", "mujoco-mjx", what)
    version = metadata.version("mujoco-mjx")
    params = _params(fn)
    assert params[:3] == ["m", "d", "contact_id"] and "to_world_frame" in params, (
        f"mujoco-mjx {version}: mujoco.mjx._src.support.contact_force{inspect.signature(fn)} "
        f"is no longer (m, d, contact_id, to_world_frame=...): {what}"
    )


def test_jax_backends_are_initialized():
    what = "runtime.tune_cpu asks it whether the XLA flags can still take effect"
    fn = _private("jax._src.xla_bridge", "backends_are_initialized", "jax", what)
    jnp.zeros(1).block_until_ready()  # the backends are started now
    assert fn() is True, f"jax {jax.__version__}: backends_are_initialized() is {fn()!r}: {what}"


def test_jax_distributed_client():
    what = "a multi-process sweep sends its rows to process 0 through it (sweep/session.py)"
    state = _private("jax._src.distributed", "global_state", "jax", what)
    assert hasattr(state, "client"), (
        f"jax {jax.__version__}: jax._src.distributed.global_state has no client: {what}"
    )
    client = _private("jax._src.distributed", "_jax", "jax", what).DistributedRuntimeClient
    for method in ("key_value_set", "blocking_key_value_get", "wait_at_barrier"):
        assert hasattr(client, method), (
            f"jax {jax.__version__}: the coordination client (DistributedRuntimeClient) has no "
            f"{method}: {what}"
        )


def test_installed_stack_meets_the_tested_lower_bounds():
    """The lower bounds are the versions tested: what runs these tests meets them."""
    requirements = pytest.importorskip("packaging.requirements")
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    for dep in deps:
        req = requirements.Requirement(dep)
        assert req.specifier, f"{dep}: no lower bound"
        version = metadata.version(req.name)
        assert req.specifier.contains(version, prereleases=True), (
            f"{req.name} {version} is below the bound {dep}"
        )
