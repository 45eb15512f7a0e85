"""The stress catalogue's episodes in batches on the MJX plant.

:mod:`mppi_jax.stress` runs each case as one episode of MuJoCo's C plant; here the cases
that need nothing host-side (no model error, no sensing, no goal changes: the holds, the
rings, the long hold and the pushes) run as vmapped batches of MJX episodes
(:func:`mppi_jax.sim.run_mjx_batch`), judged by the same :func:`mppi_jax.stress.judge` into
the same rows (``"plant": "mjx"``). MJX and the C plant step the same model; a pushed
episode agrees with the C plant's to about 1e-6 m in the base (the test suite checks it).

The episodes of one length run in even chunks (the last padded), one program per length.
A push's bisection becomes a ``k``-ary search: each round tries ``points`` impulses of the
bracket for every seed at once, and two rounds of 7 points (top included in the first)
give the C bisection's resolution (``1.5 x bound / 64``) in two batches instead of seven
sequential episodes. The search assumes, as the bisection does, that a push is recovered
below the least one that is not; it takes the first failure of each round. The ankle
bound's state comes from the C plant (a short undisturbed episode), as the C rows'.

Which is faster depends on the machine: a batch pays one compile per episode length and
wins where a GPU runs the batch in parallel; ``benchmarks/RESULTS.md`` has the measured
break-even on a CPU.
"""

from __future__ import annotations

import time

import jax
import numpy as np

from mppi_jax import stress
from mppi_jax.sim.log import EpisodeLog
from mppi_jax.sim.mjx_plant import run_mjx_batch, stack_params

__all__ = ["mjx_ready", "run_cases_mjx", "run_pushes_mjx"]

#: The default batch size (episodes per program call).
BATCH = 64


def mjx_ready(case) -> bool:
    """Whether ``case`` runs on the MJX plant (pushes only: nothing host-side)."""
    if isinstance(case, stress.PushCase):
        return True
    return case.error is None and case.sensing is None and not case.goals


def _episodes(
    setup: stress.Setup, jobs: list, batch: int, stats: list | None = None, fixed: bool = False
):
    """Runs ``jobs`` (``(Case, seed)``) in batches; yields ``(i, log, wall_s)``.

    The jobs of one duration are cut into even chunks of at most ``batch`` (``fixed``: of
    exactly ``batch``), the last one padded, so they share one program; ``wall_s`` is a
    batch's wall time over its real episodes, its compile excluded. ``stats`` (a list) gets
    one dict per batch: ``size``, ``episodes`` (real ones), ``run_s`` and ``compile_s``.
    """
    ctl = setup.controller
    by_len: dict = {}
    for i, (case, _) in enumerate(jobs):
        if not mjx_ready(case):
            raise ValueError(
                f"case {case.name!r} needs the C plant (model error, sensing or goal "
                "changes): run it with mppi_jax.stress.run_case."
            )
        by_len.setdefault(float(case.duration), []).append(i)
    for duration, idx in by_len.items():
        size = batch if fixed else -(-len(idx) // -(-len(idx) // batch))
        for c0 in range(0, len(idx), size):
            chunk = idx[c0 : c0 + size]
            padded = chunk + [chunk[-1]] * (size - len(chunk))
            params = stack_params([setup.params(jobs[i][0].goal) for i in padded])
            keys = jax.numpy.stack([jax.random.key(jobs[i][1]) for i in padded])
            pushes = [list(jobs[i][0].pushes) for i in padded]
            compiled: list = []
            t0 = time.perf_counter()
            log = run_mjx_batch(
                ctl,
                params,
                keys,
                duration=duration,
                pushes=pushes,
                on_compile=lambda s, into=compiled: into.append(s or 0.0),
            )
            compile_s = sum(compiled)
            run_s = time.perf_counter() - t0 - compile_s
            wall = run_s / len(chunk)
            if stats is not None:
                stats.append(
                    {"size": size, "episodes": len(chunk), "run_s": run_s, "compile_s": compile_s}
                )
            for b, i in enumerate(chunk):
                yield i, EpisodeLog(*(np.asarray(f)[b] for f in log)), wall


def run_cases_mjx(
    setup: stress.Setup, jobs: list, *, batch: int = BATCH, on_row=None, stats=None
) -> list:
    """The rows of ``jobs`` (``(Case, seed)`` pairs) from batched MJX episodes.

    ``on_row`` (optional) is called with each row as soon as its batch is judged; ``stats``
    (optional, a list) gets each batch's size and times (``_episodes``).

    Raises:
      ValueError: for a case that needs the C plant (:func:`mjx_ready`), or a batch < 1.
    """
    if batch < 1:
        raise ValueError(f"batch={batch!r}: give at least 1 episode per batch.")
    rows: list = [None] * len(jobs)
    for i, log, wall in _episodes(setup, jobs, batch, stats):
        case, seed = jobs[i]
        rows[i] = stress.case_row(setup, case, seed, log, wall, plant="mjx")
        if on_row is not None:
            on_row(rows[i])
    return rows


def run_pushes_mjx(
    setup: stress.Setup,
    pc: stress.PushCase,
    seeds,
    *,
    points: int = 7,
    rounds: int = 2,
    batch: int | None = None,
) -> list:
    """The push search of ``pc`` for every seed at once: one row per seed.

    Round one tries ``(i / (points + 1)) x top`` for ``i = 1 .. points + 1`` (``top`` = 1.5 x
    the ankle bound; recovered at the top: ``capped``); each later round tries ``points``
    impulses evenly inside the bracket left (the last recovered, the first failed).

    Raises:
      ValueError: for ``points`` or ``rounds`` < 1.
    """
    if points < 1 or rounds < 1:
        raise ValueError(f"points={points!r}, rounds={rounds!r}: give at least 1 of each.")
    seeds = list(seeds)
    t_start = time.perf_counter()
    bound = {s: stress.push_bound(setup, pc, s) for s in seeds}
    state = {
        s: {"lo": 0.0, "hi": 1.5 * bound[s], "failure": "", "capped": False, "done": False}
        for s in seeds
    }
    per_round = points + 1
    batch = batch or per_round * len(seeds)
    for r in range(rounds):
        jobs, owner = [], []
        for s in seeds:
            st = state[s]
            if st["done"]:
                continue
            lo, hi = st["lo"], st["hi"]
            grid = (
                [hi * i / per_round for i in range(1, per_round + 1)]
                if r == 0
                else [lo + (hi - lo) * i / per_round for i in range(1, per_round)]
            )
            for j in grid:
                jobs.append((stress.push_episode(pc, j), s))
                owner.append((s, j))
        if not jobs:
            break
        results: dict = {}
        for i, log, _ in _episodes(setup, jobs, batch, fixed=True):  # one program
            row = stress.case_row(setup, jobs[i][0], jobs[i][1], log, 0.0, plant="mjx")
            results[owner[i]] = (row["success"], row["reason"])
        for s in seeds:
            st = state[s]
            if st["done"]:
                continue
            tried = sorted((j, ok) for (s2, j), ok in results.items() if s2 == s)
            fail = next(((j, why) for j, (ok, why) in tried if not ok), None)
            if fail is None:
                st["lo"] = tried[-1][0]
                if r == 0:  # the top recovered
                    st["capped"] = st["done"] = True
            else:
                st["lo"] = max([j for j, (ok, _) in tried if ok and j < fail[0]], default=st["lo"])
                st["hi"], st["failure"] = fail
    wall = (time.perf_counter() - t_start) / max(1, len(seeds))
    rows = []
    for s in seeds:
        st = state[s]
        search = {
            "impulse": st["lo"],
            "failed_at": None if st["capped"] else st["hi"],
            "failure": st["failure"],
            "capped": st["capped"],
        }
        rows.append(stress.push_row(setup, pc, s, search, bound[s], plant="mjx", wall_s=wall))
    return rows
