"""A sweep from Python, and its rows read back with pandas into a pivot table.

Four closed-loop MJX episodes of the reach task (N = 16, T = 5, sigma 0.6 and 1.0 times the
model's per-joint noise, seeds 0 and 1; 1 s each, 4 per compiled call) into a sweep folder,
then ``rows.csv`` read with pandas: the success rate and the median final error over
N x sigma (the numbers of the sweep's ``heatmap_N_sigma.png``). A rerun finds the rows done
and runs nothing. Needs pandas (the ``examples`` extra). Run:
``python examples/sweep_from_python.py [folder, default out/sweep_example]``.
"""

import sys
from pathlib import Path

import pandas as pd

from mppi_jax import runtime, sweep

runtime.tune_cpu()  # the command line's XLA CPU flags, set before JAX starts its backend

out = Path(sys.argv[1] if len(sys.argv) > 1 else "out/sweep_example")
configs = sweep.grid(
    samples=[16],
    horizon=[5],
    sigma=[0.6, 1.0],  # scales of the model's per-joint default noise
    tasks=["reach"],
    seeds=[0, 1],
    duration=1.0,
)
result = sweep.run_sweep(configs, out, chunk=4)
print(f"{result.new_rows} episodes run, {result.skipped} already done, in {out}")

rows = pd.read_csv(out / "rows.csv")
rows["final_error_mm"] = rows["final_error"] * 1e3
table = rows.pivot_table(
    index="samples",
    columns="sigma",
    values=["success", "final_error_mm"],
    aggfunc={"success": "mean", "final_error_mm": "median"},
)
table = table.rename(columns={"success": "success rate", "final_error_mm": "median error [mm]"})
print(table.round(2).to_string())
