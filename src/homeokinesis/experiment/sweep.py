"""Runs of one scenario over several seeds on a local process pool.

Each run is a full run directory (``OUT/seed{S}``) with its metrics; the figures of
the README's reproduction tables come from here.
"""

from __future__ import annotations

import dataclasses
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from homeokinesis.experiment.config import RunConfig, build_config


def run_one(cfg: RunConfig, out: Path, *, plots: bool = False) -> dict[str, Any]:
    """Run ``cfg`` into the run directory ``out``; return its metrics."""
    from homeokinesis.analysis.metrics import write_metrics
    from homeokinesis.experiment import rundir

    sim = rundir.create(cfg, out)
    sim.run(cfg.steps)
    metrics = write_metrics(out)
    if plots:
        from homeokinesis.analysis.plots import make_plots

        make_plots(out)
    metrics["mujoco_warnings"] = sim.mujoco_warnings()
    return metrics


def _job(args: tuple[RunConfig, str, bool]) -> dict[str, Any]:
    cfg, out, plots = args
    return run_one(cfg, Path(out), plots=plots)


def run_seeds(
    name: str,
    seeds: list[int],
    out: Path,
    *,
    steps: int | None = None,
    settings: list[tuple[str, str]] = (),
    workers: int = 2,
    plots: bool = False,
) -> list[dict[str, Any]]:
    """Run scenario ``name`` once per seed, ``workers`` at a time; metrics in seed order.

    Args:
        name: scenario name.
        seeds: the seeds.
        out: parent folder; run s goes to ``out/seed{s}``.
        steps: control steps (default: the scenario's).
        settings: (dotted key, value text) pairs applied like ``--set``.
        workers: processes in parallel.
        plots: also draw each run's plots.
    """
    base = build_config(name, settings=list(settings), steps=steps)
    jobs = [(dataclasses.replace(base, seed=s), str(Path(out) / f"seed{s}"), plots) for s in seeds]
    if workers <= 1:
        return [_job(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(_job, jobs))
