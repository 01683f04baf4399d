"""The ``homeokinesis sweep`` command: its arguments and what it does.

Kept apart from :mod:`homeokinesis.cli` so the sweep machinery (:mod:`.sweep`) and its
command change together; nothing heavy is imported until the command runs.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import sys
from pathlib import Path
from typing import Any


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add the ``sweep`` subcommand to the CLI's subparsers ``sub``."""
    w = sub.add_parser("sweep", help="run a scenario over several seeds, print a metrics table")
    w.add_argument("scenario", help="scenario name or the path of a MuJoCo model file (.xml)")
    w.add_argument("--seeds", default="0-4", help="e.g. 0-4 or 0,3,7 (default 0-4)")
    w.add_argument("--steps", type=int)
    w.add_argument("--out", help="parent folder of the runs")
    w.add_argument("--set", action="append", metavar="KEY=VALUE")
    w.add_argument("--workers", type=int, default=2, help="processes in parallel (default 2)")
    w.add_argument("--plots", action="store_true", help="also draw each run's plots")
    w.set_defaults(func=command)
    return w


def command(args: argparse.Namespace) -> int:
    """Run the sweep ``args`` describe and print its table; the exit status."""
    from homeokinesis.cli import _seeds, _settings, _summary_columns, metric_value
    from homeokinesis.experiment.config import scenario
    from homeokinesis.experiment.sweep import run_seeds

    settings = _settings(args.set)
    seeds = _seeds(args.seeds)
    base = scenario(args.scenario)  # a model file's scenario is named after the file
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) if args.out else Path("runs") / f"sweep-{base.scenario}-{stamp}"
    results = run_seeds(
        args.scenario,
        seeds,
        out,
        steps=args.steps,
        settings=settings,
        workers=args.workers,
        plots=args.plots,
    )
    columns = _summary_columns(base.robot)
    head = ["seed", *(name for name, _ in columns)]
    print(" | ".join(head))
    print(" | ".join("---" for _ in head))
    for seed, m in zip(seeds, results):
        cells = [str(seed)]
        for _, key in columns:
            v = metric_value(m, key)
            cells.append("-" if v is None else f"{v:.3g}" if isinstance(v, float) else str(v))
        print(" | ".join(cells))
    print(f"run directories: {out}", file=sys.stderr)
    return 0
