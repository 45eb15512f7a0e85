"""Run the whole-body MPPI leg controller: a thin wrapper of ``mppi_jax.cli.main``.

Usage: ``python scripts/run_leg.py [run] [--task reach] [--duration 3] [--out out/] [--video]``.
Without arguments it runs the main job, ``run`` with its defaults (where ``mppi-leg`` alone
prints the help).
"""

import sys

from mppi_jax.cli import main

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:] or ["run"]))
