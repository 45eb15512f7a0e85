"""``mppi-leg sweep``: a grid of batched closed-loop MJX episodes into a resumable table."""

from __future__ import annotations

import jax

from mppi_jax.cli.options import read_json

__all__ = ["sweep", "read_configs"]


def read_configs(path) -> list:
    """The list of configuration dicts in the JSON file ``path`` (``--configs``).

    Raises:
      FileNotFoundError: if there is no such file.
      PermissionError: if it cannot be read.
      ValueError: if it is a folder, not UTF-8, not JSON (naming the line and column) or
        not a JSON list; each naming the file.
    """
    return read_json(path, "--configs", list, "a JSON list of configuration dicts")


def sweep(args, parser) -> int:
    """Runs the ``sweep`` command; the exit code.

    A bad value in the grid or in ``--configs`` exits through ``parser.error`` (exit code 2,
    the message naming it); the other user errors raise ``ValueError`` or ``OSError``
    (``FileNotFoundError``, ``NotADirectoryError``, ``PermissionError``,
    :class:`mppi_jax.sweep.FolderLocked`) with a message naming the culprit, all before
    anything compiles: a missing or malformed ``--configs`` file, an ``--out`` that is a
    file or not writable, a folder another sweep holds, a chunk too big for the memory.
    """
    if args.distributed:
        kw = {
            k: v
            for k, v in (
                ("coordinator_address", args.coordinator),
                ("num_processes", args.num_processes),
                ("process_id", args.process_id),
            )
            if v is not None
        }
        jax.distributed.initialize(**kw)
    from mppi_jax import sweep

    if args.merge_only:
        rows = sweep.merge(args.out, plots=not args.no_plots)
        print(f"merged {len(rows)} rows into {args.out / 'rows.csv'} and merged.jsonl")
        return 0
    try:
        if args.configs is not None:
            items = read_configs(args.configs)
            try:
                configs = sweep.configs_from_dicts(items)
            except ValueError as e:
                raise ValueError(f"--configs {args.configs}: {e}") from None
        else:
            weights, settings = [{}], [{}]
            for name, vals in args.weight:
                weights = [dict(w, **{name: v}) for w in weights for v in vals]
            for name, vals in args.setting:
                settings = [dict(w, **{name: v}) for w in settings for v in vals]
            kw = {}
            if args.kp is not None:
                kw["kp"] = args.kp
            if args.kd is not None:
                kw["kd"] = args.kd
            tasks = args.task if args.task is not None else ([] if args.goal else ["reach"])
            configs = sweep.grid(
                model=args.model,
                samples=args.samples,
                horizon=args.horizon,
                sigma=args.sigma,
                temperature=args.temperature,
                weights=weights,
                settings=settings,
                tasks=tasks,
                goals=args.goal,
                seeds=args.seeds,
                duration=args.duration,
                weighting=args.weighting,
                zmp=args.zmp,
                **kw,
            )
        if args.limit is not None and args.limit < 0:
            raise ValueError(f"--limit {args.limit} must be >= 0.")
    except (ValueError, OSError) as e:
        parser.error(str(e))
    res = sweep.run_sweep(
        configs,
        args.out,
        chunk=args.chunk,
        limit=args.limit,
        progress=not args.no_progress,
        plots=not args.no_plots,
    )
    pid = jax.process_index()
    print(
        f"mppi-leg sweep (process {pid}): {res.new_rows} episodes run, {res.skipped} already "
        f"done; {len(res.rows)} rows of this process's share in {res.out}"
    )
    if res.merged is not None:
        print(f"wrote {res.out / 'rows.csv'} and merged.jsonl ({len(res.merged)} rows)")
        summary = res.out / "summary.txt"
        if summary.is_file():
            print(summary.read_text(), end="")
    return 0
