"""The ``homeokinesis sweep`` command: its arguments, and the summary it prints.

Kept apart from :mod:`homeokinesis.cli` so the sweep machinery (:mod:`.sweep`, which
documents the folder, the table, resume and the backends) and its command change
together; nothing heavy is imported until the command runs.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import statistics
import sys
from pathlib import Path
from typing import Any

# the columns of a robot that registers no summary of its own
GENERIC_COLUMNS = (
    ("flip", "flip_fraction"),
    ("sat max", "saturation_fraction_max"),
    ("nonfinite", "nonfinite_params"),
)


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add the ``sweep`` subcommand to the CLI's subparsers ``sub``."""
    w = sub.add_parser(
        "sweep",
        help="run a grid of settings times seeds; a results table (sweep.parquet), a summary",
        description="Run SCENARIO at every point of the grids (their Cartesian product), "
        "once per seed, each run a run directory under --out, with a results table "
        "OUT/sweep.parquet written as runs finish and OUT/report.html. Running the same "
        "command into the same --out again reuses the finished runs and does the rest.",
    )
    w.add_argument("scenario", help="scenario name or the path of a MuJoCo model file (.xml)")
    w.add_argument("--seeds", help="e.g. 0-99 or 0,3,7 (default: the config file's, else 0-4)")
    w.add_argument(
        "--grid",
        action="append",
        metavar="KEY=V1,V2,...",
        help="sweep a setting over values, e.g. controller.eps_c=0.05,0.1,0.2 (repeatable: "
        "the Cartesian product)",
    )
    w.add_argument("--set", action="append", metavar="KEY=VALUE", help="a setting every run shares")
    w.add_argument(
        "--config",
        help="a TOML file of settings; its [sweep] table may hold seeds and grid",
    )
    w.add_argument("--steps", type=int, help="control steps of every run")
    w.add_argument("--out", help="the sweep folder (default runs/sweep-SCENARIO-TIME)")
    w.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local: a process pool here (default); ray: a Ray task per run",
    )
    w.add_argument(
        "--workers",
        type=int,
        help="runs at a time (local: default the number of CPUs; ray: the cluster's CPUs)",
    )
    w.add_argument(
        "--address",
        help="Ray cluster to join: auto or ray://HOST:PORT (default: start a local one)",
    )
    w.add_argument(
        "--plots",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="draw each run's plots into its plots/ for its report (default; about 1-2 s a "
        "run): --no-plots skips them (`homeokinesis plot RUN` draws them later)",
    )
    w.add_argument(
        "--retry-failed", action="store_true", help="redo runs that failed in an earlier sweep"
    )
    w.add_argument("--quiet", action="store_true", help="no progress display")
    w.set_defaults(func=command)
    return w


def command(args: argparse.Namespace) -> int:
    """Run the sweep ``args`` describe and print its summary; the exit status (0: all
    ok, 1: some run failed, 130: interrupted)."""
    from homeokinesis.run.config import scenario
    from homeokinesis.storage.tomlfile import load_config_file
    from homeokinesis.sweeps.sweep import (
        parse_grid_arg,
        parse_seeds,
        parse_set_arg,
        plan,
        run_sweep,
        sweep_options,
    )

    file = load_config_file(args.config) if args.config else None
    file, file_seeds, grid = sweep_options(file)
    for item in args.grid or []:
        key, values = parse_grid_arg(item)
        grid[key] = values  # the command line's replaces the file's
    seeds = parse_seeds(args.seeds) if args.seeds else file_seeds or parse_seeds("0-4")
    settings = [parse_set_arg(item) for item in args.set or []]
    base = scenario(args.scenario)  # a model file's scenario is named after the file
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) if args.out else Path("runs") / f"sweep-{base.scenario}-{stamp}"
    # every point's config first (milliseconds): a bad grid value stops the sweep before
    # it names a folder it would not make
    plan(args.scenario, seeds=seeds, grid=grid, settings=settings, file=file, steps=args.steps)
    print(f"sweep folder: {out}", file=sys.stderr)
    result = run_sweep(
        args.scenario,
        out,
        seeds=seeds,
        grid=grid,
        settings=settings,
        file=file,
        steps=args.steps,
        backend=args.backend,
        workers=args.workers,
        address=args.address,
        plots=args.plots,
        retry_failed=args.retry_failed,
        progress=not args.quiet,
    )
    robot = result.points[0].cfg.robot
    for line in summary_lines(result.keys, result.rows, summary_columns(robot)):
        print(line)
    failed = result.failed
    for row in failed[:5]:
        print(f"failed: {out / row['run']}: {row['error']}", file=sys.stderr)
    if len(failed) > 5:
        print(f"... and {len(failed) - 5} more failed runs", file=sys.stderr)
    print(
        f"results: {out / 'sweep.parquet'}; report: {out / 'report.html'}"
        + (f"; {result.reused} runs reused from before" if result.reused else ""),
        file=sys.stderr,
    )
    if result.interrupted:
        print(
            f"interrupted: run the same command with --out {out} to do the rest",
            file=sys.stderr,
        )
        return 130
    return 1 if failed else 0


def summary_columns(robot: str) -> tuple[tuple[str, str], ...]:
    """(label, dotted metrics key) of a robot's summary (its registry entry's)."""
    from homeokinesis.errors import ConfigError
    from homeokinesis.worlds.registry import robot_entry

    try:
        return robot_entry(robot).summary or GENERIC_COLUMNS
    except ConfigError:
        return GENERIC_COLUMNS


def summary_lines(
    keys: list[str],
    rows: list[dict[str, Any] | None],
    columns: tuple[tuple[str, str], ...],
) -> list[str]:
    """The summary table, as lines of ``a | b | c``.

    Without a grid, one line per seed, then the mean and the standard deviation over
    the runs that finished ok. With one, one line per grid point: its values, how many
    runs finished ok, failed and are missing, and ``mean ± sd`` over its ok seeds of
    each column (with ``(k/n)`` where only k of its n ok runs have the metric).
    """
    head = [*keys, "runs ok", "failed"] if keys else ["seed"]
    lines = [[*head, *(label for label, _ in columns), *([] if keys else ["status"])]]
    if not keys:
        done = [r for r in rows if r is not None]
        for r in done:
            lines.append([str(r["seed"]), *(_cell(r.get(k)) for _, k in columns), r["status"]])
        ok = [r for r in done if r["status"] == "ok"]
        if len(ok) > 1:
            lines.append(["mean", *(_stat(ok, k, statistics.fmean) for _, k in columns), ""])
            lines.append(["sd", *(_stat(ok, k, statistics.stdev) for _, k in columns), ""])
    else:
        groups: dict[tuple, list[dict[str, Any] | None]] = {}
        for r in rows:
            if r is not None:
                groups.setdefault(tuple(_cell(r.get(k)) for k in keys), []).append(r)
        for values, group in groups.items():
            ok = [r for r in group if r["status"] == "ok"]
            failed = sum(r["status"] == "failed" for r in group)
            lines.append(
                [*values, str(len(ok)), str(failed), *(_mean_sd(ok, k) for _, k in columns)]
            )
    lines.insert(1, ["---"] * len(lines[0]))
    return [" | ".join(cells) for cells in lines]


def _numbers(rows: list[dict[str, Any]], key: str) -> list[float]:
    values = [r.get(key) for r in rows]
    return [
        float(v)
        for v in values
        if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    ]


def _stat(rows: list[dict[str, Any]], key: str, fn: Any) -> str:
    values = _numbers(rows, key)
    return _cell(fn(values)) if len(values) > 1 else "-"


def _mean_sd(rows: list[dict[str, Any]], key: str) -> str:
    values = _numbers(rows, key)
    if not values:
        return "-"
    text = _cell(statistics.fmean(values))
    if len(values) > 1:
        text += f" ± {_cell(statistics.stdev(values))}"
    return text + (f" ({len(values)}/{len(rows)})" if len(values) < len(rows) else "")


def _cell(v: Any) -> str:
    if v is None:
        return "-"
    return f"{v:.3g}" if isinstance(v, float) else str(v)
