"""mppi_jax.runtime.tune_cpu: sets the XLA CPU flags before JAX starts, refuses after."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

SCRIPT = textwrap.dedent(
    """
    import os, warnings
    os.environ.pop("XLA_FLAGS", None)
    import jax, jax.numpy as jnp
    from mppi_jax import runtime
    assert runtime.tune_cpu() is True
    assert os.environ["XLA_FLAGS"] == " ".join(runtime.CPU_FLAGS)
    assert runtime.tune_cpu() is True  # idempotent
    assert os.environ["XLA_FLAGS"] == " ".join(runtime.CPU_FLAGS)
    del os.environ["XLA_FLAGS"]
    jnp.zeros(1).block_until_ready()  # JAX starts its backend
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        assert runtime.tune_cpu() is False
    assert "already started" in str(w[0].message) and "XLA_FLAGS" not in os.environ
    print("OK")
    """
)


def test_tune_cpu_before_and_after_backend_start():
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    run = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=300
    )
    assert run.returncode == 0 and "OK" in run.stdout, run.stderr[-2000:]
