"""Run the whole-body MPPI leg controller: a thin wrapper of ``mppi_jax.cli.main``.

Usage: ``python scripts/run_leg.py [run] [--task reach] [--duration 3] [--out out/] [--video]``.
Without arguments it runs the main job, ``run`` with its defaults (where ``mppi-leg`` alone
prints the help).
"""

import os
import sys

# Offscreen rendering needs MUJOCO_GL before mujoco is imported: default to EGL on a
# headless machine when a video is asked for (set MUJOCO_GL yourself to override).
if "--video" in sys.argv and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from mppi_jax.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:] or ["run"]))
