"""A sweep's ``report.html`` (:func:`write_sweep_report`): one page comparing its runs.

A row per run with the settings that differ and the key metrics, a row per grid point
with their mean and sd over its seeds, and plots of each metric against each setting that
varies (matplotlib, imported there only).
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path
from typing import Any

from homeokinesis.analysis.metric_docs import key_metrics
from homeokinesis.analysis.report.html import (
    REPORT_NAME,
    _Cell,
    _def_cell,
    _e,
    _exact,
    _Html,
    _img,
    _is_number,
    _link,
    _page,
    _section,
    _size,
    _table,
    _value_cell,
    _write_atomic,
    fmt,
)
from homeokinesis.analysis.report.reading import _read_json, _read_toml, metric_sections
from homeokinesis.analysis.report.run_page import write_report
from homeokinesis.errors import HomeokinesisError


@dataclasses.dataclass(frozen=True)
class SweepRun:
    """One run of a sweep, as read from its run directory."""

    name: str
    path: Path
    settings: dict[str, Any]  # config.toml flattened to dotted names (events.0.step)
    metrics: dict[str, Any]  # scalar metrics by column name (prefix/metric with several agents)
    robots: dict[str, str]  # agent prefix -> robot


def flatten_config(config: dict, prefix: str = "") -> dict[str, Any]:
    """A config as {dotted name: value}, lists of tables by index, as ``--set`` names them."""
    out: dict[str, Any] = {}
    for key, value in config.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            out.update(flatten_config(value, f"{name}."))
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for i, item in enumerate(value):
                out.update(flatten_config(item, f"{name}.{i}."))
        else:
            out[name] = value
    return out


def _natural(name: str) -> list:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", name)]


def _order(value: Any) -> tuple:
    """Sort key of a setting's value: numbers by value, before anything else as text."""
    if _is_number(value):
        return (0, float(value), "")
    return (1, 0.0, "" if value is None else _exact(value))


def read_sweep(sweep_dir: str | Path) -> list[SweepRun]:
    """The runs of a sweep folder: each sub-folder with a config.toml, in natural order.

    Raises:
        HomeokinesisError: the folder is missing or holds no run directory.
    """
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise HomeokinesisError(f"sweep folder {sweep_dir} does not exist (or is not a folder)")
    dirs = [d for d in sweep_dir.iterdir() if d.is_dir() and (d / "config.toml").is_file()]
    if not dirs:
        raise HomeokinesisError(
            f"no run directories (sub-folders with a config.toml) in sweep folder {sweep_dir}"
        )
    runs = []
    for d in sorted(dirs, key=lambda p: _natural(p.name)):
        config = _read_toml(d / "config.toml") or {}
        metrics = _read_json(d / "metrics.json") or {}
        sec = metric_sections(metrics) if metrics else {"agents": {}, "entanglement": {}}
        many = len(sec["agents"]) > 1
        values: dict[str, Any] = {}
        for prefix, m in sec["agents"].items():
            values.update({(f"{prefix}/{n}" if many else n): v for n, v in m.items()})
        for pair, m in sec["entanglement"].items():
            values.update({f"entanglement.{pair}.{n}": v for n, v in m.items()})
        robots = {p: str(m.get("robot")) for p, m in sec["agents"].items()}
        runs.append(SweepRun(d.name, d, flatten_config(config), values, robots))
    return runs


def varying_settings(runs: list[SweepRun]) -> list[str]:
    """Dotted names of the settings whose values differ between the runs, in config order."""
    names = list(dict.fromkeys(n for r in runs for n in r.settings))
    out = []
    for n in names:
        seen = {json.dumps(r.settings.get(n), sort_keys=True) for r in runs}
        if len(seen) > 1:
            out.append(n)
    return out


def sweep_key_metrics(runs: list[SweepRun]) -> list[str]:
    """Column names of the key metrics (the robot's registry summary) that some run has."""
    wanted = []
    for r in runs:
        many = len(r.robots) > 1
        for prefix, robot in r.robots.items():
            wanted += [f"{prefix}/{n}" if many else n for n in key_metrics(robot)]
    wanted = list(dict.fromkeys(wanted))
    return [n for n in wanted if any(_is_number(r.metrics.get(n)) for r in runs)]


def _doc_name(column: str) -> str:
    """The metric_docs name of a sweep column (``snake0/jump_count`` -> ``jump_count``)."""
    return (
        column.split("/", 1)[1] if "/" in column and not column.startswith("entangle") else column
    )


def _mean_sd(values: list[Any]) -> tuple[float | None, float | None]:
    v = [float(x) for x in values if _is_number(x) and math.isfinite(x)]
    if not v:
        return None, None
    mean = sum(v) / len(v)
    sd = math.sqrt(sum((x - mean) ** 2 for x in v) / (len(v) - 1)) if len(v) > 1 else None
    return mean, sd


def _grid_table(runs: list[SweepRun], shown: list[str], metrics: list[str]) -> str:
    """A row per grid point (the values of the settings ``shown``, in the runs' order):
    its number of runs, and each metric's ``mean ± sd`` over them (``(k/n)`` where only k
    of its n runs have the metric)."""
    groups: dict[tuple, list[SweepRun]] = {}
    for r in runs:
        groups.setdefault(tuple(_exact(r.settings.get(s)) for s in shown), []).append(r)
    rows = []
    for values, group in groups.items():
        row: list[Any] = [*values, _Cell(str(len(group)), "num")]
        for m in metrics:
            got = [r.metrics.get(m) for r in group]
            mean, sd = _mean_sd(got)
            n = sum(_is_number(v) and math.isfinite(v) for v in got)
            text = "-" if mean is None else fmt(mean) + (f" ± {fmt(sd)}" if sd is not None else "")
            if mean is not None and n < len(group):
                text += f" ({n}/{len(group)})"
            row.append(_Cell(_e(text), "num"))
        rows.append(row)
    return _table([*shown, "runs", *metrics], rows, "metrics")


def _sweep_figure(setting: str, runs: list[SweepRun], metrics: list[str]) -> bytes:
    """SVG bytes: each metric against ``setting``, a point per run, the mean per value
    (a black bar, the means joined)."""
    from homeokinesis.analysis.figure import COLOURS, Figure, Text
    from homeokinesis.analysis.figure.svg import to_svg

    raw = [r.settings.get(setting) for r in runs]
    numeric = all(_is_number(v) for v in raw)
    if numeric:
        xs = [float(v) for v in raw]
        labels = None
    else:
        labels = list(dict.fromkeys(_exact(v) for v in raw))
        xs = [float(labels.index(_exact(v))) for v in raw]
    ncols = min(3, len(metrics))
    nrows = math.ceil(len(metrics) / ncols)
    width, height = 4.2 * ncols, 3.0 * nrows
    fig = Figure(width, height)
    panels = fig.grid(
        nrows,
        ncols,
        left=0.75 / width,
        right=1 - 0.15 / width,
        bottom=0.6 / height,
        top=1 - 0.35 / height,
        wspace=0.35,
        hspace=0.45 * 3.0 / 2.3,
        title_size=9,
        label_size=8,
        tick_size=8,
        xbins=4,
        xmargin=0.08,
        grid=True,
    )
    fig.axes = panels[: len(metrics)]
    for ax, name in zip(panels, metrics):
        pts = [
            (x, float(r.metrics[name]))
            for x, r in zip(xs, runs)
            if _is_number(r.metrics.get(name)) and math.isfinite(r.metrics[name])
        ]
        if pts:
            px, py = zip(*pts)
            ax.line(px, py, COLOURS[0], marker=".", size=5.5, alpha=0.7)
            groups: dict[float, list[float]] = {}
            for x, y in pts:
                groups.setdefault(x, []).append(y)
            gx = sorted(groups)
            gy = [sum(groups[x]) / len(groups[x]) for x in gx]
            ax.line(gx, gy, "#000000", width=0.8)
            ax.line(gx, gy, "#000000", marker="_", size=16)
        else:
            ax.xlim, ax.ylim = (0.0, 1.0), (0.0, 1.0)
            ax.add(Text(0.5, 0.5, "no values", 9, "center", "center"))
        if labels is not None:
            ax.xticks = [(float(i), str(v)) for i, v in enumerate(labels)]
            ax.xlim = (-0.5, len(labels) - 0.5)
        ax.title, ax.xlabel = name, setting
    return to_svg(fig).encode("utf-8")


def render_sweep_report(sweep_dir: str | Path) -> str:
    """The HTML of a sweep's comparison page (see :func:`write_sweep_report`)."""
    sweep_dir = Path(sweep_dir)
    runs = read_sweep(sweep_dir)
    varying = varying_settings(runs)
    shown = [s for s in varying if s != "seed"]
    runs.sort(key=lambda r: [_order(r.settings.get(s)) for s in (*shown, "seed")])
    metrics = sweep_key_metrics(runs)

    def run_link(r: SweepRun) -> _Html:
        if (r.path / REPORT_NAME).is_file():
            return _link(f"{r.name}/{REPORT_NAME}", r.name)
        return _Html(_e(r.name))

    head = ["run", "seed", *shown, *metrics]
    rows: list[list[Any]] = []
    for r in runs:
        row = [run_link(r), _value_cell(r.settings.get("seed"))]
        row += [_exact(r.settings.get(s)) for s in shown]
        row += [_value_cell(r.metrics.get(m)) for m in metrics]
        rows.append(row)
    if not shown:  # replicates of one setting: their mean and sd
        stats = [_mean_sd([r.metrics.get(m) for r in runs]) for m in metrics]
        for label, k in (("mean", 0), ("sd", 1)):
            rows.append([_Html(f"<b>{label}</b>"), "", *([""] * len(shown))])
            rows[-1] += [_value_cell(s[k]) for s in stats]
    content = []
    if shown:  # never pool runs of different settings: a row per grid point
        content.append("<h3>By grid point (mean ± sd over its seeds)</h3>")
        content.append(f'<div class="scroll">{_grid_table(runs, shown, metrics)}</div>')
        content.append("<h3>Every run</h3>")
    content.append(f'<div class="scroll">{_table(head, rows, "metrics")}</div>')
    defs = [(m, _def_cell(_doc_name(m))) for m in metrics]
    content += ["<h3>Definitions</h3>", _table(("metric", "definition"), defs)]

    scalars = [
        n
        for n in dict.fromkeys(n for r in runs for n in r.metrics)
        if any(_is_number(r.metrics.get(n)) for r in runs)
    ]
    wide = []
    for n in scalars:
        values = [_value_cell(r.metrics.get(n)) for r in runs]
        wide.append([_Html(f"<code>{_e(n)}</code>"), *values, _def_cell(_doc_name(n))])
    wide_table = _table(["metric", *(r.name for r in runs), "definition"], wide)
    content.append("<details><summary>Every scalar metric</summary>")
    content.append(f'<div class="scroll">{wide_table}</div></details>')

    plots = []
    against = shown or (["seed"] if "seed" in varying else [])
    for setting in against if metrics else []:
        data = _sweep_figure(setting, runs, metrics)
        plots.append(
            f'<figure id="against-{_e(setting)}">{_img(data, f"metrics against {setting}")}'
        )
        plots.append(
            f"<figcaption>The key metrics against <code>{_e(setting)}</code>: a point per "
            "run, the mean per value marked.</figcaption></figure>"
        )
    if not plots:
        plots.append('<p class="note">No setting varies between the runs, or no metrics.</p>')

    common = [(n, _exact(v)) for n, v in runs[0].settings.items() if n not in varying]
    files = sorted(p for p in sweep_dir.iterdir() if p.is_file() and p.name != REPORT_NAME)
    file_rows = [(_link(p.name), _size(p.stat().st_size)) for p in files]
    file_rows += [(_link(f"{r.name}/"), "run directory") for r in runs]

    s0 = runs[0].settings
    title = f"Sweep {sweep_dir.name}: {s0.get('scenario', '')}, {len(runs)} runs"
    sections = [
        ("runs", "Runs", "".join(content)),
        ("plots", "Metrics against settings", "".join(plots)),
        (
            "settings",
            "Settings",
            "<p>Varying: " + _e(", ".join(varying) or "none") + "</p>"
            "<details><summary>Settings common to all runs</summary>"
            + _table(("setting", "value"), common)
            + "</details>",
        ),
        ("files", "Files", _table(("file", "size"), file_rows)),
    ]
    body = [f'<p class="muted">Sweep folder <code>{_e(sweep_dir.resolve())}</code></p>']
    body += [_section(a, t, c) for a, t, c in sections]
    return _page(title, [(a, t) for a, t, _ in sections], body)


def write_sweep_report(sweep_dir: str | Path, *, run_reports: bool = True) -> Path:
    """Write ``sweep_dir/report.html``, one page comparing the sweep's runs; return its path.

    The runs are the sub-folders holding a config.toml (each a run directory). The page
    has a row per run (its folder, linked to its report.html, its seed, the settings that
    differ between the runs, the key metrics of the robot's registry summary), ordered by those
    settings, then the seed, then the folder's name (naturally: seed2 before seed10), the mean and
    standard deviation of each metric, every scalar metric in a table, and for each
    setting that varies (the seed when nothing else does) a figure of the key metrics
    against it. Files in the folder itself (a ``sweep.parquet`` results table) are linked.

    Args:
        sweep_dir: the sweep folder.
        run_reports: first write each run's report.html (:func:`write_report`).

    Raises:
        HomeokinesisError: the folder is missing, holds no run directory, or a run's files
            cannot be parsed.
    """
    sweep_dir = Path(sweep_dir)
    if run_reports:
        for r in read_sweep(sweep_dir):
            write_report(r.path)
    return _write_atomic(sweep_dir / REPORT_NAME, render_sweep_report(sweep_dir))


def is_sweep_dir(path: str | Path) -> bool:
    """Whether ``path`` is a sweep folder: no run directory itself, sub-folders that are."""
    path = Path(path)
    if not path.is_dir() or (path / "config.toml").is_file() or (path / "meta.json").is_file():
        return False
    return any(d.is_dir() and (d / "config.toml").is_file() for d in path.iterdir())


def write_report_for(path: str | Path) -> Path:
    """The report of a run directory or of a sweep folder, whichever ``path`` is."""
    return write_sweep_report(path) if is_sweep_dir(path) else write_report(path)
