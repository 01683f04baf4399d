"""What is made from a run directory's files once its run ends."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def finish(run_dir: Path) -> dict[str, Any]:
    """Compute metrics.json, the plots and report.html from the files on disk."""
    from homeokinesis.analysis.metrics import write_metrics
    from homeokinesis.analysis.plots import make_plots
    from homeokinesis.analysis.report import write_report

    metrics = write_metrics(run_dir)
    make_plots(run_dir)
    write_report(run_dir)
    return metrics
