"""A sweep's report: heat maps, compute time against N, a text summary, the cheapest setting.

Everything here reads rows (dicts of ``COLUMNS``, e.g. :func:`mppi_jax.sweep.read_rows`'s)
and nothing else. The error shown for a task is its own: the final distance to the goal
for a goal task, the RMS tracking error for a tracking task.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mppi_jax.files import atomic_open, write_atomic
from mppi_jax.sweep.config import CONFIG_KEYS

__all__ = ["cheapest", "report"]

#: The keys that tell configurations apart in the report (all but the task, goal and seed).
_HYPER = tuple(k for k in CONFIG_KEYS if k not in ("task", "goal", "seed"))


def cheapest(rows: Sequence[dict]) -> dict | None:
    """The cheapest hyperparameter setting whose every episode (goals, seeds) succeeded.

    Cheapest: lowest ``N * T``, then lowest median ``wall_per_episode_s``. The report
    applies it to each task (goal) apart.

    Returns:
      ``{"config": {...}, "episodes": k, "wall_per_episode_s": ...}`` or None.
    """
    groups: dict = {}
    for r in rows:
        groups.setdefault(tuple(r.get(k) for k in _HYPER), []).append(r)
    best = None
    for k, rs in groups.items():
        if not all(r["success"] for r in rs):
            continue
        wall = float(np.median([r["wall_per_episode_s"] for r in rs]))
        cand = (rs[0]["samples"] * rs[0]["horizon"], wall)
        if best is None or cand < best[0]:
            best = (
                cand,
                {"config": dict(zip(_HYPER, k)), "episodes": len(rs), "wall_per_episode_s": wall},
            )
    return None if best is None else best[1]


def _label(r: dict) -> str:
    return r["task"] if r["task"] != "custom" else f"goal ({r['goal_x']:g}, {r['goal_z']:g})"


def _num(v) -> str:
    """An axis value (``None``: the controller's default)."""
    return "default" if v is None else f"{v:g}"


def _order(v):
    return (v is not None, 0.0 if v is None else v)


def _error(r: dict):
    """The task's error of a row [m]: tracking RMS, else the final distance to the goal."""
    return r.get("track_rms") if r.get("criteria") == "track" else r.get("final_error")


def _summary_text(rows: Sequence[dict]) -> str:
    n = len(rows)
    ok = sum(bool(r["success"]) for r in rows)
    lines = [f"{n} episodes, {ok} met the task criteria ({100.0 * ok / max(n, 1):.0f} %)."]
    by_nt: dict = {}
    for r in rows:
        by_nt.setdefault((_label(r), r["samples"], r["horizon"]), []).append(r)
    w = max([len(k[0]) for k in by_nt] + [4])
    lines.append(
        f"{'task':<{w}}  N     T   episodes  success  median error (track: RMS)  "
        "median wall/episode"
    )
    for (label, N, T), rs in sorted(by_nt.items()):
        err = [_error(r) for r in rs if _error(r) is not None]
        rate = np.mean([r["success"] for r in rs])
        lines.append(
            f"{label:<{w}}  {N:<5} {T:<3} {len(rs):>8}  {rate:7.0%}  "
            f"{(np.median(err) * 1e3 if err else float('nan')):22.2f} mm  "
            f"{np.median([r['wall_per_episode_s'] for r in rs]):15.3f} s"
        )
    by_task: dict = {}
    for r in rows:
        by_task.setdefault(_label(r), []).append(r)
    for label, rs in by_task.items():
        best = cheapest(rs)
        if best is None:
            lines.append(f"{label}: no configuration met the task criteria in all its episodes.")
            continue
        c = best["config"]
        lines.append(
            f"{label}: cheapest configuration meeting the task criteria (all "
            f"{best['episodes']} of its episodes): N={c['samples']} T={c['horizon']} "
            f"sigma={_num(c['sigma'])} lambda={c['temperature']:g} kp={c['kp']} kd={c['kd']} "
            f"weights={c['weights']} settings={c['settings']} "
            f"({best['wall_per_episode_s']:.3f} s wall per episode)."
        )
    return "\n".join(lines) + "\n"


#: Axis labels of the heat maps (the rows' column names otherwise).
_AXIS_LABELS = {"samples": "N (samples)", "horizon": "T (horizon)", "sigma": "sigma (x default)"}


def _heat(ax, rows, xk, yk, value, title, fmt, rate):
    xs = sorted({r[xk] for r in rows}, key=_order)
    ys = sorted({r[yk] for r in rows}, key=_order)
    z = np.full((len(ys), len(xs)), np.nan)
    for i, y in enumerate(ys):
        for j, x in enumerate(xs):
            v = [value(r) for r in rows if r[xk] == x and r[yk] == y]
            v = [a for a in v if a is not None]
            if v:
                z[i, j] = np.mean(v) if rate else np.median(v)
    im = ax.imshow(
        z,
        origin="lower",
        aspect="auto",
        cmap="viridis",
        vmin=0.0 if rate else None,
        vmax=1.0 if rate else None,
    )
    ax.set_xticks(range(len(xs)), [_num(x) for x in xs])
    ax.set_yticks(range(len(ys)), [_num(y) for y in ys])
    ax.set_xlabel(_AXIS_LABELS.get(xk, xk))
    ax.set_ylabel(_AXIS_LABELS.get(yk, yk))
    ax.set_title(title)
    for i in range(len(ys)):
        for j in range(len(xs)):
            if np.isfinite(z[i, j]):
                ax.text(j, i, fmt(z[i, j]), ha="center", va="center", color="w", fontsize=8)
    ax.figure.colorbar(im, ax=ax)


def report(rows: Sequence[dict], out) -> list[Path]:
    """Writes the sweep's pictures and text summary into ``out``.

    ``heatmap_N_sigma.png`` and ``heatmap_N_T.png`` (per task, the success rate and the
    median error over all other parameters), ``compute_vs_N.png`` (median wall time per
    episode against N, one line per T) and ``summary.txt`` (counts, a table per task and
    (N, T), and per task the cheapest setting whose episodes all met the task criteria:
    lowest N*T, then wall time). matplotlib (the ``plot`` extra) is imported here only;
    without it only ``summary.txt`` is written. Each file is replaced whole
    (:func:`mppi_jax.files.atomic_open`): an interruption leaves the old one.

    Returns:
      The paths written.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = list(rows)
    paths = [out / "summary.txt"]
    write_atomic(paths[0], _summary_text(rows))
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        print(
            "mppi-leg sweep: matplotlib is not installed (pip install '.[plot]'): no PNGs.",
            file=sys.stderr,
        )
        return paths
    tasks: dict = {}
    for r in rows:
        tasks.setdefault(_label(r), []).append(r)
    for yk, name in (("sigma", "heatmap_N_sigma.png"), ("horizon", "heatmap_N_T.png")):
        # One row of panels per task: errors of different goals do not mix.
        fig = Figure(figsize=(11, 3.6 * len(tasks)), layout="constrained")
        FigureCanvasAgg(fig)
        axes = np.atleast_2d(fig.subplots(len(tasks), 2))
        for (label, rs), (a1, a2) in zip(tasks.items(), axes):
            what = "tracking RMS" if rs[0].get("criteria") == "track" else "final error"
            _heat(
                a1,
                rs,
                "samples",
                yk,
                lambda r: float(r["success"]),
                f"success rate: {label}",
                lambda v: f"{v:.0%}",
                rate=True,
            )
            _heat(
                a2,
                rs,
                "samples",
                yk,
                lambda r: None if _error(r) is None else _error(r) * 1e3,
                f"median {what} [mm]: {label}",
                lambda v: f"{v:.1f}",
                rate=False,
            )
        with atomic_open(out / name) as f:
            fig.savefig(f, format="png", dpi=100)
        paths.append(out / name)
    fig = Figure(figsize=(6, 4), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for T in sorted({r["horizon"] for r in rows}):
        Ns = sorted({r["samples"] for r in rows if r["horizon"] == T})
        w = [
            np.median(
                [r["wall_per_episode_s"] for r in rows if r["horizon"] == T and r["samples"] == N]
            )
            for N in Ns
        ]
        ax.plot(Ns, w, "o-", label=f"T={T}")
    ax.set_xlabel("N (samples)")
    ax.set_ylabel("wall time per episode in a batch [s]")
    dev = rows[0]["device"] if rows else ""
    ax.set_title(f"compute time against N ({dev})")
    ax.grid(alpha=0.3)
    ax.legend()
    with atomic_open(out / "compute_vs_N.png") as f:
        fig.savefig(f, format="png", dpi=100)
    paths.append(out / "compute_vs_N.png")
    return paths
