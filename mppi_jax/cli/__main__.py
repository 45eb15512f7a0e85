"""``python -m mppi_jax.cli``: the ``mppi-leg`` command line."""

import sys

from mppi_jax.cli import main

sys.exit(main())
