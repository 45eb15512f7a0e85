"""The planar biped with the library's defaults: hold, reach, and stand on one foot.

Over several seeds, on the MuJoCo C plant, the shipped ``planar_biped``: a hold of the
stance on both feet (``--hold`` s), a reach of a base goal 3 cm ahead on both feet
(``--reach`` s), and for each foot the lift episode of
:func:`mppi_jax.robots.planar_biped.lift_phases` (weight onto that foot, the other lifted
and held up for ``--stand`` s, set down, back to the middle on both). Success as
:func:`mppi_jax.robots.planar_biped.biped_metrics` judges it (contact kept by the feet that
should be down at every tick, their slip under 1 mm, the lifted foot off the floor and
carrying nothing, goals reached within 5 mm, nothing non-finite). Writes a JSON file and a
Markdown table.

Run: ``python benchmarks/biped.py [--seeds 0 1 2 3 4] [--out benchmarks/results/biped]
[--stress | --tick]``

``--stress``: instead, the balance catalogue's disturbances on both feet
(:mod:`mppi_jax.sim.disturb` through ``run_biped``): pushes on the base forward and back
during a hold (at 1 s, 20 ms; the largest impulse after which the base is back within 5 mm
3 s later, by bisection from 1.5 x the ankle bound of both soles, 6 halvings), the reach
under model error (base mass -20 % / +20 %, a 1 kg payload, ground friction 0.5: within 1 cm
at 4 s, with contact kept and no slip over 1 mm) and under sensing and actuation error
(2 mrad, 0.05 rad/s, one tick of delay, 70 % torque: within 5 mm). Writes
``biped_stress.json`` and ``biped_stress.md``.

``--tick``: instead, the both-feet controller's tick with the load shared by the lever rule
(the default) and without (``share_load=False``), interleaved call by call in one process
at the stance and at states of a pushed run, the compile apart. Writes ``biped_tick.json``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import jax
import numpy as np

from mppi_jax import stress
from mppi_jax.files import write_atomic
from mppi_jax.robots import planar_biped as pb
from mppi_jax.robots.planar_leg.base import base_xz, planar_base
from mppi_jax.sim import disturb

PUSH_AT, PUSH_FOR, RECOVER = 1.0, 0.02, 3.0


def _push_search(biped, home, direction: float, seed: int, iters: int = 6) -> dict:
    """The largest recovered push along ``direction`` at ``seed`` (bisection)."""
    q = pb.run_biped(biped, pb.goal_phases(biped, home, PUSH_AT), seed=seed).q[-1]
    fwd, back = stress.ankle_bound(biped.double, q)
    bound = fwd if direction > 0 else back
    phases = pb.goal_phases(biped, home, PUSH_AT + RECOVER)

    def ok(j):
        push = disturb.Push(PUSH_AT, (direction * j, 0.0), PUSH_FOR)
        log = pb.run_biped(biped, phases, seed=seed, pushes=(push,))
        m = pb.biped_metrics(log, biped, phases)
        why = m["failed"] or ("contact lost" if not m["contact_kept"] else "")
        if not why and m["max_slip"] >= 1e-3:
            why = f"slip {m['max_slip'] * 1e3:.2f} mm"
        if not why and not m["success"]:
            why = f"{m['reach'][-1]['final_error'] * 1e3:.1f} mm off at the end"
        return m["success"], why

    search = stress.bisect_push(ok, 1.5 * bound, iters)
    return {"seed": seed, **search, "ankle_bound": bound, "fraction": search["impulse"] / bound}


def _stress(biped, home, seeds, out: Path) -> None:
    reach_goal = (home[0] + 0.03, home[1])
    err = disturb.ModelError
    model = {
        "base mass -20%": err(mass_scale={"base": 0.8}),
        "base mass +20%": err(mass_scale={"base": 1.2}),
        "payload 1 kg": err(payload=1.0),
        "ground mu 0.5": err(ground_friction=0.5),
    }
    sense = {
        "q noise 2 mrad": (disturb.Sensing(q_noise=0.002), None),
        "qd noise 0.05 rad/s": (disturb.Sensing(qd_noise=0.05), None),
        "delay 1 tick": (disturb.Sensing(delay=1), None),
        "torque 70%": (None, err(torque_scale=0.7)),
    }
    doc = {
        "machine": f"{platform.processor() or platform.machine()}, {platform.system()}",
        "jax": jax.__version__,
        "rows": [],
    }
    path = out / "biped_stress.json"
    phases = pb.goal_phases(biped, reach_goal, 4.0)
    t0 = time.perf_counter()
    for seed in seeds:
        cases = [(name, "model", None, e, 1e-2) for name, e in model.items()]
        cases += [(name, "sensing", sn, e, 5e-3) for name, (sn, e) in sense.items()]
        for name, group, sn, e, tol in cases:
            log = pb.run_biped(biped, phases, seed=seed, error=e, sensing=sn)
            m = pb.biped_metrics(log, biped, phases)
            final = m["reach"][-1]["final_error"] if m["reach"] else float("nan")
            ok = bool(
                not m["failed"]
                and m["contact_kept"]
                and m["max_slip"] < 1e-3
                and not m["any_nan"]
                and final < tol
            )
            doc["rows"].append(
                {
                    "case": name,
                    "group": group,
                    "seed": seed,
                    "success": ok,
                    "final_error": final,
                    "max_slip": m["max_slip"],
                    "failed": m["failed"],
                }
            )
            print(name, seed, ok, f"{final * 1e3:.2f} mm", flush=True)
            write_atomic(path, json.dumps(doc, indent=1))
        for name, direction in (("push hold fwd", 1.0), ("push hold back", -1.0)):
            r = _push_search(biped, home, direction, seed)
            doc["rows"].append({"case": name, "group": "push", **r})
            print(name, seed, f"{r['impulse']:.2f} N s ({r['fraction']:.0%})", flush=True)
            write_atomic(path, json.dumps(doc, indent=1))
    doc["wall_s"] = time.perf_counter() - t0
    write_atomic(path, json.dumps(doc, indent=1))
    print(stress_table(doc, seeds, out))


def stress_table(doc: dict, seeds, out: Path) -> str:
    """The tables of a ``--stress`` run's rows, written to ``out/biped_stress.md``."""
    lines = [
        f"Machine: {doc['machine']}; seeds {list(seeds)}.",
        "",
        "| case | passed | final error [mm] | max slip [mm] |",
        "|---|---|---|---|",
    ]
    names = list(dict.fromkeys(r["case"] for r in doc["rows"] if r["group"] != "push"))
    for name in names:
        rs = [r for r in doc["rows"] if r["case"] == name]
        e = [r["final_error"] * 1e3 for r in rs]
        lines.append(
            f"| {name} | {sum(r['success'] for r in rs)}/{len(rs)} | {min(e):.2f} to "
            f"{max(e):.2f} | {max(r['max_slip'] for r in rs) * 1e3:.3f} |"
        )
    lines += [
        "",
        "| push | recovered [N s], min to max | ankle bound [N s] | fraction, min "
        "to max | >= 80 % | failed by |",
        "|---|---|---|---|---|---|",
    ]
    for name in ("push hold fwd", "push hold back"):
        rs = [r for r in doc["rows"] if r["case"] == name]
        imp = [r["impulse"] for r in rs]
        fr = [r["fraction"] for r in rs]
        cap = " (capped)" if any(r["capped"] for r in rs) else ""
        why = "; ".join(sorted({r["failure"] for r in rs if r["failure"]}))[:80]
        lines.append(
            f"| {name} | {min(imp):.2f} to {max(imp):.2f}{cap} | "
            f"{np.median([r['ankle_bound'] for r in rs]):.2f} | {min(fr):.0%} to {max(fr):.0%} "
            f"| {sum(f >= 0.8 for f in fr)}/{len(rs)} | {why} |"
        )
    write_atomic(out / "biped_stress.md", "\n".join(lines) + "\n")
    return "\n".join(lines)


def _tick(biped, home, out: Path, calls: int = 300) -> None:
    dt = np.dtype(biped.double.dtype)
    runs = {}
    for share in (True, False):
        ctrl = pb.controllers(biped, share_load=share)[pb.BOTH]
        params = ctrl.make_params(goal=home)
        q0 = biped.double.q0.astype(dt)
        state = ctrl.init(params, q0, jax.random.key(0))
        t0 = time.perf_counter()
        jax.block_until_ready(ctrl.step(params, state, q0, np.zeros(biped.double.nv, dt)))
        runs[share] = {
            "ctrl": ctrl,
            "params": params,
            "state": state,
            "times": [],
            "compile_s": time.perf_counter() - t0,
        }
    # States to tick at: a hold pushed forward (its controller compiled above).
    phases = pb.goal_phases(biped, home, 1.5)
    push = disturb.Push(PUSH_AT, (3.0, 0.0), PUSH_FOR)
    log = pb.run_biped(biped, phases, seed=0, pushes=(push,))
    states = [(log.q[k], log.qd[k]) for k in range(0, len(log.t), max(1, len(log.t) // 30))]
    for i in range(calls):
        q, qd = states[i % len(states)]
        for share in (True, False):
            r = runs[share]
            t0 = time.perf_counter()
            out_, r["state"] = r["ctrl"].step(r["params"], r["state"], q.astype(dt), qd.astype(dt))
            jax.block_until_ready(out_.tau_star)
            r["times"].append(time.perf_counter() - t0)
    doc = {
        "machine": f"{platform.processor() or platform.machine()}, {platform.system()}",
        "jax": jax.__version__,
        "calls": calls,
        "rows": [],
    }
    for share in (True, False):
        t = np.asarray(runs[share]["times"][10:]) * 1e3
        row = {
            "share_load": share,
            "median_ms": float(np.median(t)),
            "p99_ms": float(np.percentile(t, 99)),
            "compile_s": runs[share]["compile_s"],
        }
        doc["rows"].append(row)
        print(
            f"share_load={share}: median {row['median_ms']:.3f} ms, p99 {row['p99_ms']:.3f} ms, "
            f"compile {row['compile_s']:.1f} s",
            flush=True,
        )
    write_atomic(out / "biped_tick.json", json.dumps(doc, indent=1))


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--hold", type=float, default=10.0)
    p.add_argument("--reach", type=float, default=4.0)
    p.add_argument("--stand", type=float, default=5.0)
    p.add_argument("--out", type=Path, default=Path("benchmarks/results/biped"))
    p.add_argument("--stress", action="store_true", help="pushes, model and sensing error")
    p.add_argument("--tick", action="store_true", help="the tick with and without load sharing")
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    biped = pb.load_biped()
    x, z = (float(v) for v in base_xz(planar_base(biped.double), biped.double.q0))
    if args.stress:
        _stress(biped, (x, z), args.seeds, args.out)
        return
    if args.tick:
        _tick(biped, (x, z), args.out)
        return
    cases = {
        "hold": pb.goal_phases(biped, (x, z), args.hold),
        "reach": pb.goal_phases(biped, (x + 0.03, z), args.reach),
    }
    for foot in biped.feet:
        cases[f"stand on {foot}"] = pb.lift_phases(biped, foot, stand=args.stand)
    results = {
        "machine": f"{platform.processor() or platform.machine()}, {platform.system()}",
        "jax": jax.__version__,
        "mujoco": __import__("mujoco").__version__,
        "robots": {s: repr(biped.on(s)) for s in (pb.BOTH,) + biped.feet},
        "sigma": {s: pb.default_sigma(biped, s).tolist() for s in (pb.BOTH,) + biped.feet},
        "cases": {name: [] for name in cases},
    }
    t0 = time.perf_counter()
    for seed in args.seeds:
        for name, phases in cases.items():
            log = pb.run_biped(biped, phases, seed=seed)
            m = pb.biped_metrics(log, biped, phases)
            m["seed"] = seed
            m["phase_end_s"] = [float(e) * 0.005 if e >= 0 else None for e in log.phase_end]
            results["cases"][name].append(m)
            print(
                name,
                seed,
                {k: m[k] for k in ("success", "failed", "max_slip", "lift_min")},
                flush=True,
            )
        results["wall_s"] = time.perf_counter() - t0
        write_atomic(args.out / "biped.json", json.dumps(results, indent=1))
    lines = [
        "| case | ok | final error [mm] | time to 5 mm [s] | max slip [mm] "
        "| lifted foot's least clearance [mm] | median tick [ms] |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, rows in results["cases"].items():
        errs = [r["reach"][-1]["final_error"] * 1e3 for r in rows if r["reach"]]
        t5 = [r["reach"][-1]["time_to_5mm"] for r in rows if r["reach"]]
        t5 = [t for t in t5 if t is not None]
        lifts = [r["lift_min"] * 1e3 for r in rows if r["lift_min"] is not None]
        lines.append(
            f"| {name} | {sum(r['success'] for r in rows)}/{len(rows)} "
            f"| {f'{min(errs):.2f} to {max(errs):.2f}' if errs else '-'} "
            f"| {f'{min(t5):.2f} to {max(t5):.2f}' if t5 else '-'} "
            f"| {max(r['max_slip'] for r in rows) * 1e3:.3f} "
            f"| {f'{min(lifts):.1f} to {max(lifts):.1f}' if lifts else '-'} "
            f"| {np.median([r['tick_median_ms'] for r in rows]):.2f} |"
        )
    write_atomic(args.out / "biped.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
