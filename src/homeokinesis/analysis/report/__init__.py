"""A run's or a sweep's ``report.html``: one self-contained page, made from files on disk.

The run page (:func:`write_report`) shows the scenario and key settings, provenance, every
metric of ``metrics.json`` with its definition (:mod:`homeokinesis.analysis.metric_docs`),
the figures of ``plots/`` embedded as PNG data URIs, the video (``<video src="video.mp4">``,
relative, since embedding megabytes is wasteful) and relative links to the logs. CSS is
inline and the page runs no script, so it opens from the file system in any browser and
can be copied along with its run directory.

The sweep page (:func:`write_sweep_report`) compares the run directories in a folder: a
row per run with the settings that differ and the key metrics, and plots of each metric
against each setting that varies (matplotlib, imported there only).

The package's parts: what a page reads from a run directory (:mod:`.reading`: its files,
metrics.json as tables by section), the HTML both pages are made of (:mod:`.html`), the
run's page (:mod:`.run_page`) and the sweep's (:mod:`.sweep_page`). Every public name is
importable from here.
"""

from homeokinesis.analysis.report.html import (
    ALARMS,
    MAX_LIST_ITEMS,
    NO_DEFINITION,
    REPORT_NAME,
    fmt,
    image_size,
    png_size,
)
from homeokinesis.analysis.report.reading import flatten, metric_sections, undefined_metrics
from homeokinesis.analysis.report.run_page import (
    FIGURE_CAPTIONS,
    render_report,
    run_title,
    write_report,
)
from homeokinesis.analysis.report.sweep_page import (
    SweepRun,
    flatten_config,
    is_sweep_dir,
    read_sweep,
    render_sweep_report,
    sweep_key_metrics,
    varying_settings,
    write_report_for,
    write_sweep_report,
)

__all__ = [
    "ALARMS",
    "FIGURE_CAPTIONS",
    "MAX_LIST_ITEMS",
    "NO_DEFINITION",
    "REPORT_NAME",
    "SweepRun",
    "flatten",
    "flatten_config",
    "fmt",
    "image_size",
    "is_sweep_dir",
    "metric_sections",
    "png_size",
    "read_sweep",
    "render_report",
    "render_sweep_report",
    "run_title",
    "sweep_key_metrics",
    "undefined_metrics",
    "varying_settings",
    "write_report",
    "write_report_for",
    "write_sweep_report",
]
