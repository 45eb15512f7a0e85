"""The balance stress catalogue (:mod:`mppi_jax.stress`): table, JSON, plots.

For each model and preset one controller is compiled; every case of the catalogue runs at
every seed (pushes by bisection). Each finished episode is appended to the JSON file at once
(written atomically: an interrupted run keeps every case it finished, and ``--resume`` skips
them). ``--plant c`` (the default) runs every episode on MuJoCo's C plant; ``--plant mjx``
runs the holds, rings, long hold and pushes in batches on the MJX plant
(:mod:`mppi_jax.stress_mjx`; pushes by a batched 7-point search of the bisection's
resolution) and the rest on the C plant: the choice for a GPU.

Usage (not part of the test suite; about 3 minutes of a 2-core CPU per model, preset and seed
for the quick catalogue)::

    python benchmarks/robustness.py --quick --seeds 3                    # both legs, both presets
    python benchmarks/robustness.py --models planar_leg_free --seeds 10  # the full catalogue
    python benchmarks/robustness.py --set rollout_dt=0.02 --label long   # a controller variant
    python benchmarks/robustness.py --plant mjx --batch 256 --seeds 10   # batches on a GPU
    python benchmarks/robustness.py --report out/robustness.json         # table + figures only

Output (``--out``, default ``out/robustness``): ``<label>.json`` (one row per episode or
bisection), ``<label>.md`` (the table), ``<label>_rings.png`` (success maps of the goal
rings) and ``<label>_pushes.png`` (recovered impulse against the ankle-strategy bound).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mppi_jax import stress  # noqa: E402
from mppi_jax.files import dumps, write_atomic  # noqa: E402


def _value(text: str):
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return {"none": None, "true": True, "false": False}.get(text.lower(), text)


def parse_set(items) -> dict:
    out = {}
    for item in items or ():
        if "=" not in item:
            raise SystemExit(f"--set {item!r}: write FIELD=VALUE, e.g. rollout_dt=0.02.")
        k, v = item.split("=", 1)
        out[k.strip()] = _value(v.strip())
    return out


def run(args) -> Path:
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{args.label}.json"
    doc = {"meta": {}, "rows": []}
    if args.resume and path.exists():
        doc = json.loads(path.read_text())
    done = {(r["robot"], r["preset"], r["case"], r["seed"]) for r in doc["rows"]}
    overrides = parse_set(args.set)
    weights, settings = parse_set(args.weight), parse_set(args.setting)
    doc["meta"] = {
        "machine": f"{platform.machine()} {platform.processor() or ''} {platform.node()}".strip(),
        "python": platform.python_version(),
        "overrides": overrides,
        "weights": weights,
        "settings": settings,
        "temperature": args.temperature,
        "governor": args.governor,
        "sigma_scale": args.sigma_scale,
        "samples": args.samples,
        "plant": args.plant,
        "quick": args.quick,
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    cases, pushes = stress.catalogue(quick=args.quick)
    if args.groups:
        keep = set(args.groups.split(","))
        cases = [c for c in cases if c.group in keep]
        pushes = pushes if "push" in keep else []
    if args.cases:
        pats = [x.strip() for x in args.cases.split(",")]

        def wanted(name):
            return any(name.startswith(p[:-1]) if p.endswith("*") else name == p for p in pats)

        cases = [c for c in cases if wanted(c.name)]
        pushes = [p for p in pushes if wanted(p.name)]
    for model in args.models:
        for preset in args.presets:
            setup = stress.make_setup(
                model,
                preset,
                samples=args.samples,
                weights=weights,
                settings=settings,
                temperature=args.temperature,
                governor={"on": True, "off": False, None: None}[args.governor],
                sigma_scale=args.sigma_scale,
                **overrides,
            )
            todo = [(c, s) for c in list(cases) + list(pushes) for s in range(args.seeds)]
            todo = [(c, s) for c, s in todo if (setup.robot.name, preset, c.name, s) not in done]

            def keep(row):
                doc["rows"].append(row)
                write_atomic(path, dumps(doc, indent=1))
                if row["group"] == "push":
                    msg = f"impulse {row['impulse']:.2f} N s ({row['fraction']:.0%} of bound)"
                else:
                    msg = "ok" if row["success"] else row["reason"]
                print(
                    f"{row['robot']:16s} {row['preset']:8s} {row['case']:24s} "
                    f"seed {row['seed']}: {msg}  "
                    f"[{row['plant']} {row['wall_s']:.1f} s]",
                    flush=True,
                )

            if args.plant == "mjx":
                from mppi_jax import stress_mjx

                batched = [(c, s) for c, s in todo if stress_mjx.mjx_ready(c)]
                todo = [(c, s) for c, s in todo if not stress_mjx.mjx_ready(c)]
                if todo:
                    print(f"{len(todo)} episodes need the C plant (model error, sensing, goals).")
                plain = [(c, s) for c, s in batched if not isinstance(c, stress.PushCase)]
                stress_mjx.run_cases_mjx(setup, plain, batch=args.batch, on_row=keep)
                for pc in pushes:
                    seeds = [s for c, s in batched if c is pc]
                    if seeds:
                        for row in stress_mjx.run_pushes_mjx(setup, pc, seeds, batch=args.batch):
                            keep(row)
            for c, seed in todo:
                if isinstance(c, stress.PushCase):
                    keep(stress.run_push(setup, c, seed))
                else:
                    keep(stress.run_case(setup, c, seed))
    return path


def _median(xs):
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return float(np.median(xs)) if xs else math.nan


def table(doc) -> str:
    rows = doc["rows"]
    by = defaultdict(list)
    for r in rows:
        by[(r["robot"], r["preset"], r["group"], r["case"])].append(r)
    meta = doc.get("meta", {})
    lines = [
        f"Machine: {meta.get('machine', '?')}; controller overrides: "
        f"{meta.get('overrides') or 'none'}; weights {meta.get('weights') or 'default'}; "
        f"settings {meta.get('settings') or 'default'}; N = {meta.get('samples', '?')}; "
        f"{'quick' if meta.get('quick') else 'full'} catalogue.",
        "",
        "| model | preset | case | passed | median final error [mm] | failures |",
        "|---|---|---|---|---|---|",
    ]
    pushes = []
    for (robot, preset, group, case), rs in by.items():
        if group == "push":
            pushes.append((robot, preset, case, rs))
            continue
        ok = sum(r["success"] for r in rs)
        err = _median([r["final_error"] for r in rs]) * 1e3
        if rs[0]["criterion"] == "settle":
            err = _median([r["dist_closest"] for r in rs]) * 1e3
        why = "; ".join(sorted({r["reason"] for r in rs if r["reason"]}))[:120]
        lines.append(f"| {robot} | {preset} | {case} | {ok}/{len(rs)} | {err:.2f} | {why} |")
    if pushes:
        lines += [
            "",
            "| model | preset | push | recovered impulse [N s] median (min-max) | ankle bound "
            "[N s] | median fraction | >= 80 % | failed by |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for robot, preset, case, rs in pushes:
            imp = [r["impulse"] for r in rs]
            frac = [r["fraction"] for r in rs]
            cap = " (capped)" if any(r["capped"] for r in rs) else ""
            why = "; ".join(sorted({r["failure"] for r in rs if r["failure"]}))[:80]
            lines.append(
                f"| {robot} | {preset} | {case} | {np.median(imp):.2f} ({min(imp):.2f}-"
                f"{max(imp):.2f}){cap} | {_median([r['ankle_bound'] for r in rs]):.2f} | "
                f"{_median(frac):.0%} | {sum(f >= 0.8 for f in frac)}/{len(rs)} | {why} |"
            )
    groups = _groups(doc)
    lines += ["", "| model | preset | group | passed |", "|---|---|---|---|"]
    for (robot, preset, group), (ok, n) in groups.items():
        lines.append(f"| {robot} | {preset} | {group} | {ok}/{n} |")
    return "\n".join(lines) + "\n"


def _groups(doc) -> dict:
    out = defaultdict(lambda: [0, 0])
    for r in doc["rows"]:
        if r["group"] == "push":
            g = out[(r["robot"], r["preset"], "push >= 80 % of bound")]
            g[0] += r["fraction"] >= 0.8
        else:
            g = out[(r["robot"], r["preset"], r["group"])]
            g[0] += bool(r["success"])
        g[1] += 1
    return out


def _falls(doc) -> dict:
    out = defaultdict(int)
    for r in doc["rows"]:
        if r["group"] != "push" and r["reason"] in ("contact lost", "fell"):
            out[(r["robot"], r["preset"])] += 1
    return out


def compare(docs: dict) -> str:
    """A table of the groups' pass counts, one column per labelled run."""
    labels = list(docs)
    groups = {k: _groups(d) for k, d in docs.items()}
    falls = {k: _falls(d) for k, d in docs.items()}
    keys = []
    for g in groups.values():
        keys += [k for k in g if k not in keys]
    head = "| model | preset | group | " + " | ".join(labels) + " |"
    lines = [head, "|---|---|---|" + "---|" * len(labels)]
    for key in keys:
        cells = []
        for lab in labels:
            ok, n = groups[lab].get(key, (0, 0))
            cells.append(f"{ok}/{n}" if n else "")
        lines.append(f"| {key[0]} | {key[1]} | {key[2]} | " + " | ".join(cells) + " |")
    for combo in sorted({k[:2] for k in keys}):
        has = {lab: any(k[:2] == combo for k in groups[lab]) for lab in labels}
        cells = [str(falls[lab].get(combo, 0)) if has[lab] else "" for lab in labels]
        lines.append(f"| {combo[0]} | {combo[1]} | falls (episodes) | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def figures(doc, stem: Path) -> list[Path]:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib is not installed: no figures (pip install '.[plot]').")
        return []
    rows = doc["rows"]
    written = []
    combos = sorted({(r["robot"], r["preset"]) for r in rows})
    rings = [r for r in rows if r["group"] == "rings"]
    if rings:
        fig, axes = plt.subplots(1, len(combos), figsize=(4.2 * len(combos), 4.2), squeeze=False)
        for ax, (robot, preset) in zip(axes[0], combos):
            pts = defaultdict(list)
            for r in rings:
                if (r["robot"], r["preset"]) == (robot, preset):
                    pts[tuple(r["offset"])].append(r["success"])
            for g, oks in pts.items():
                frac = np.mean(oks)
                ax.scatter(g[0], g[1], s=60, c=[[1 - frac, frac, 0.2]], edgecolors="k")
            ax.scatter([0], [0], marker="+", c="k", s=80)
            ax.set_title(f"{robot}, {preset}\n(green: all seeds pass)", fontsize=9)
            ax.set_xlabel("goal x - stance x [m]")
            ax.set_ylabel("goal z - stance z [m]")
            ax.set_aspect("equal")
        fig.tight_layout()
        p = stem.with_name(stem.name + "_rings.png")
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    pushes = [r for r in rows if r["group"] == "push"]
    if pushes:
        names = sorted({r["case"] for r in pushes})
        fig, ax = plt.subplots(figsize=(7.5, 3.8))
        width = 0.8 / max(1, len(combos))
        for i, (robot, preset) in enumerate(combos):
            med, lo, hi, bound = [], [], [], []
            for n in names:
                key = (robot, preset, n)
                rs = [r for r in pushes if (r["robot"], r["preset"], r["case"]) == key]
                imp = [r["impulse"] for r in rs] or [math.nan]
                med.append(np.median(imp))
                lo.append(np.median(imp) - min(imp))
                hi.append(max(imp) - np.median(imp))
                bound.append(_median([r["ankle_bound"] for r in rs]))
            x = np.arange(len(names)) + i * width
            ax.bar(x, med, width, yerr=[lo, hi], label=f"{robot}, {preset}", alpha=0.8)
            ax.scatter(x, bound, marker="_", s=300, c="k")
        ax.set_xticks(np.arange(len(names)) + 0.4 - width / 2, names, fontsize=8)
        ax.set_ylabel("impulse [N s]")
        ax.set_title(
            "largest recovered push (bars: median, min-max) vs ankle bound (-)", fontsize=9
        )
        ax.legend(fontsize=7)
        fig.tight_layout()
        p = stem.with_name(stem.name + "_pushes.png")
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    return written


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", nargs="+", default=["planar_leg", "planar_leg_free"])
    ap.add_argument("--presets", nargs="+", default=list(stress.PRESETS), choices=stress.PRESETS)
    ap.add_argument("--seeds", type=int, default=3, help="seeds 0..K-1 per case (default 3)")
    ap.add_argument("--samples", type=int, default=100, help="MPPI samples N (default 100)")
    ap.add_argument(
        "--plant",
        choices=("c", "mjx"),
        default="c",
        help="c: MuJoCo's C plant, episode by episode (default); mjx: the cases without "
        "model error, sensing or goal changes in batches on the MJX plant",
    )
    ap.add_argument("--batch", type=int, default=64, help="MJX episodes per batch (default 64)")
    ap.add_argument("--quick", action="store_true", help="fewer rings and model errors")
    ap.add_argument("--groups", help="only these groups: hold,rings,model,sensing,goals,drift,push")
    ap.add_argument("--set", action="append", help="FIELD=VALUE of ControllerConfig (repeat)")
    ap.add_argument("--weight", action="append", help="NAME=VALUE, a cost weight (repeat)")
    ap.add_argument("--setting", action="append", help="NAME=VALUE, a cost setting (repeat)")
    ap.add_argument("--temperature", type=float, help="MPPI's relative temperature")
    ap.add_argument("--governor", choices=("on", "off"), help="the reference governor")
    ap.add_argument("--sigma-scale", type=float, default=1.0, help="multiplies the noise")
    ap.add_argument("--cases", help="only these cases, by name, comma-separated (NAME* a prefix)")
    ap.add_argument("--label", default="robustness", help="the output files' name")
    ap.add_argument("--out", default="out/robustness", help="output folder")
    ap.add_argument("--resume", action="store_true", help="skip the cases already in the JSON")
    ap.add_argument("--report", help="only write the table and figures of this JSON file")
    ap.add_argument(
        "--compare", nargs="+", metavar="LABEL=FILE", help="print the groups of runs side by side"
    )
    args = ap.parse_args(argv)
    if args.seeds < 1:
        raise SystemExit(f"--seeds {args.seeds}: give at least 1.")
    if args.batch < 1:
        raise SystemExit(f"--batch {args.batch}: give at least 1.")
    if args.compare:
        docs = {}
        for item in args.compare:
            label, _, f = item.partition("=")
            docs[label] = json.loads(Path(f or label).read_text())
        print(compare(docs))
        return 0
    path = Path(args.report) if args.report else run(args)
    doc = json.loads(path.read_text())
    stem = path.with_suffix("")
    text = table(doc)
    write_atomic(stem.with_suffix(".md"), text)
    print(text)
    for p in figures(doc, stem):
        print(f"wrote {p}")
    print(f"wrote {path} and {stem.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
