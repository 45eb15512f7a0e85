"""Run the whole-body MPPI leg controller: a thin wrapper of ``mppi_jax.cli.main``.

Usage: ``python scripts/run_leg.py [run] [--task reach] [--duration 3] [--out out/] [--video]``.
"""

import sys

from mppi_jax.cli import main

if __name__ == "__main__":
    sys.exit(main())
