"""A run's ``report.html`` (:func:`write_report`), from the files of its run directory.

Sections: the scenario and key settings, provenance, every metric of ``metrics.json`` with
its definition (:mod:`homeokinesis.analysis.metric_docs`), the figures of ``plots/``
embedded as PNG data URIs, the video (linked, relative) and relative links to the logs.
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path
from typing import Any

from homeokinesis.analysis.report.html import (
    ALARMS,
    REPORT_NAME,
    _alarm,
    _Cell,
    _def_cell,
    _e,
    _exact,
    _href,
    _Html,
    _img,
    _link,
    _page,
    _section,
    _size,
    _table,
    _value_cell,
    _write_atomic,
    fmt,
    image_size,
)
from homeokinesis.analysis.report.reading import (
    _read_json,
    _read_toml,
    _run_dir,
    flatten,
    metric_sections,
    undefined_metrics,
)
from homeokinesis.errors import HomeokinesisError

_LOG_FILES = ("config.toml", "model.xml", "meta.json", "metrics.json", "mujoco_warnings.json")
_PROVENANCE = ("homeokinesis", "mujoco", "numpy", "python", "platform", "git_revision")
_META_LAYOUT = {"agents", "events", "signal_columns", "param_columns"}
_RUN_KEYS = (
    ("steps", "control steps"),
    ("seed", ""),
    ("control_interval", "s"),
    ("log_every", "control steps per signals row"),
    ("param_log_every", "control steps per params row"),
    ("learn", ""),
    ("chunk_steps", "control steps per log chunk"),
    ("checkpoint_every", "control steps"),
)


def run_title(config: dict, meta: dict) -> str:
    """'scenario, seed S, robots, rule' of a run, from its config.toml and meta.json."""
    scenario = config.get("scenario") or meta.get("scenario") or "run"
    seed = config.get("seed", meta.get("seed"))
    robots = [f"{a.get('prefix')} ({a.get('robot')})" for a in meta.get("agents") or []]
    if not robots and _body(config)[1]:
        robots = [str(_body(config)[1])]
    rule = (config.get("controller") or {}).get("rule")
    parts = [str(scenario), f"seed {seed}" if seed is not None else None, ", ".join(robots)]
    parts.append(f"rule {rule}" if rule else None)
    return " · ".join(p for p in parts if p)


def _settings_html(config: dict | None, config_text: str | None) -> str:
    if config is None:
        return '<p class="note">config.toml not found.</p>'
    out = []
    rows = [(k, _exact(config[k]), unit) for k, unit in _RUN_KEYS if k in config]
    world = config.get("world") or {}
    if "timestep" in world:
        rows.append(("world.timestep", _exact(world["timestep"]), "s, physics step"))
    body, robot = _body(config)
    rows.insert(0, ("robot", _exact(robot or ""), "body.robot"))
    out.append(
        "<div><h3>Run</h3>" + _table(("setting", "value", "unit / meaning"), rows) + "</div>"
    )
    for values, title in (
        (
            config.get("controller"),
            f"Controller ({(config.get('controller') or {}).get('rule', '')})",
        ),
        ({k: v for k, v in body.items() if k != "robot"}, f"Body ({robot})"),
        (config.get("wiring"), "Wiring (noise)"),
    ):
        if isinstance(values, dict) and values:
            flat = [(k, _exact(v)) for k, v in flatten(values)]
            out.append(f"<div><h3>{_e(title)}</h3>" + _table(("setting", "value"), flat) + "</div>")
    out = ['<div class="grid">', *out, "</div>"]
    agents = config.get("agents") or []
    if agents:
        out.append("<h3>Agents</h3>" + _records_table(agents))
    events = config.get("events") or []
    out.append("<h3>Events</h3>")
    out.append(_records_table(events) if events else '<p class="note">No scripted events.</p>')
    if world:
        flat = [(k, _exact(v)) for k, v in flatten(world)]
        out.append("<details><summary>World settings</summary>")
        out.append(_table(("setting", "value"), flat) + "</details>")
    if config_text is not None:
        out.append("<details><summary>config.toml in full</summary>")
        out.append(f"<pre>{_e(config_text)}</pre></details>")
    return "".join(out)


def _body(config: dict) -> tuple[dict, str | None]:
    """The body's settings and the robot's name: ``[body]`` with its ``robot`` key (the
    config of today), or an older config's top-level ``robot`` and its ``[ROBOT]`` table."""
    body = config.get("body")
    if isinstance(body, dict) and body:
        return body, body.get("robot")
    robot = config.get("robot")
    old = config.get(robot) if isinstance(robot, str) else None
    return (old if isinstance(old, dict) else {}), robot


def _records_table(records: list[dict]) -> str:
    """A table of dicts (events, agents): a row each, a column per key any of them has."""
    keys = list(dict.fromkeys(k for r in records for k in r))
    rows = [[_exact(r[k]) if k in r else "" for k in keys] for r in records]
    return _table(keys, rows)


def _provenance_html(meta: dict | None) -> str:
    if meta is None:
        return '<p class="note">meta.json not found.</p>'
    rows = [(k, _exact(meta[k])) for k in _PROVENANCE if k in meta]
    command = meta.get("command")
    if command is not None:
        text = shlex.join(map(str, command)) if isinstance(command, list) else str(command)
        rows.append(("command", _Html(f"<code>{_e(text)}</code>")))
    if "started" in meta:
        rows.append(("started", _exact(meta["started"])))
    shown = {*_PROVENANCE, "command", "started", *_META_LAYOUT}
    for key, value in meta.items():
        if key not in shown and not isinstance(value, (dict, list)):
            rows.append((key, _exact(value)))
    for stream in ("signal_columns", "param_columns"):
        if isinstance(meta.get(stream), list):
            rows.append((stream, f"{len(meta[stream])} columns"))
    out = [_table(("item", "value"), rows)]
    agents = meta.get("agents") or []
    if agents:
        head = ("prefix", "robot", "sensors", "motors", "sensor channels", "motor channels")
        body = [
            (
                a.get("prefix", ""),
                a.get("robot", ""),
                a.get("n_sensors", ""),
                a.get("n_motors", ""),
                ", ".join(map(str, a.get("sensor_names") or [])),
                ", ".join(map(str, a.get("channel_names") or [])),
            )
            for a in agents
        ]
        out.append("<h3>Agents (meta.json)</h3>" + _table(head, body))
        for a in agents:
            ch = a.get("characterization")
            if ch:
                out.append(f"<details><summary>characterization of {_e(a.get('prefix'))}</summary>")
                out.append(f"<pre>{_e(json.dumps(ch, indent=1))}</pre></details>")
    return "".join(out)


def _hints(metrics: dict) -> list[tuple[str, str]]:
    """(where, text) of every hint line in metrics.json: a ``hints`` entry (a string or a
    list of strings) at the top level or in an agent's metrics."""
    found: list[tuple[str, str]] = []

    def add(where: str, value: Any) -> None:
        lines = [value] if isinstance(value, str) else value if isinstance(value, list) else []
        found.extend((where, str(line)) for line in lines if line)

    add("", metrics.get("hints"))
    agents = metrics.get("agents") or {}
    for prefix, m in agents.items():
        if isinstance(m, dict):
            add(prefix if len(agents) > 1 else "", m.get("hints"))
    return list(dict.fromkeys(found))  # the top level repeats the first agent's


def _metrics_html(metrics: dict | None, meta: dict | None = None) -> str:
    if metrics is None:
        return (
            '<p class="note">metrics.json not found (an interrupted run?): '
            "<code>homeokinesis plot DIR</code> computes it from the logs.</p>"
        )
    sec = metric_sections(metrics)
    out = []
    agents = {p: {n: v for n, v in m.items() if n != "hints"} for p, m in sec["agents"].items()}
    warnings = [
        (f"{p}: " if len(agents) > 1 else "", n, v)
        for p, m in agents.items()
        for n, v in m.items()
        if _alarm(n, v)
    ]
    warnings += [("", n, v) for n, v in sec["other"].items() if _alarm(n, v)]
    for where, name, value in warnings:
        why = ALARMS[name.rsplit(".", 1)[-1]][1]
        out.append(f'<p class="alarm">{_e(where)}<code>{_e(name)}</code> = {_e(fmt(value))}: ')
        out.append(f"{_e(why)}.</p>")
    for where, line in _hints(metrics):
        out.append(f'<p class="alarm">{_e(where + ": " if where else "")}{_e(line)}</p>')
    channels = _channel_names(meta or {})
    if agents:
        out.append(_wide_table("metric", agents, lambda n: n, channels))
    if sec["entanglement"]:
        out.append("<h3>Entanglement (agent pairs)</h3>")
        out.append(_wide_table("metric", sec["entanglement"], lambda n: f"entanglement.*.{n}"))
    for key, title in (("run", "Run"), ("other", "Other entries")):
        if sec[key]:
            rows = [
                (n, _value_cell(v, alarm=_alarm(n, v)), _def_cell(n))
                for n, v in sec[key].items()
                if n != "hints"
            ]
            out.append(f"<h3>{title}</h3>" + _table(("name", "value", "definition"), rows))
    if sec["thresholds"]:
        rows = [(n, _value_cell(v), _def_cell(n)) for n, v in sec["thresholds"].items()]
        out.append("<details><summary>Thresholds of the definitions</summary>")
        out.append(_table(("name", "value", "definition"), rows) + "</details>")
    missing = undefined_metrics(metrics)
    if missing:
        out.append(f'<p class="note">{len(missing)} without a recorded definition: ')
        out.append(_e(", ".join(missing)) + "</p>")
    return "".join(out)


def _channel_names(meta: dict) -> dict[str, list[list[str]]]:
    """Each agent's channel names, motors' first, then sensors' (meta.json's), by prefix;
    also under ``agent`` for the first agent (the key of a metrics.json without agents)."""
    out: dict[str, list[list[str]]] = {}
    for a in meta.get("agents") or []:
        names = [a.get("channel_names"), a.get("sensor_names")]
        out[str(a.get("prefix"))] = [list(map(str, n)) for n in names if isinstance(n, list)]
    if out:
        out.setdefault("agent", next(iter(out.values())))
    return out


def _wide_table(
    label: str,
    columns: dict[str, dict[str, Any]],
    doc_name,
    channels: dict[str, list[list[str]]] | None = None,
) -> str:
    """Rows of metric names (in order of first appearance), a value column per key; a list
    value as a small table headed by that key's channel names (``channels``) of its length."""
    names = list(dict.fromkeys(n for m in columns.values() for n in m))
    head = [label, *columns, "definition"]
    rows = []
    channels = channels or {}
    for n in names:
        cells = [
            _value_cell(m[n], channels.get(key, ()), alarm=_alarm(n, m[n]))
            if n in m
            else _Cell("", "")
            for key, m in columns.items()
        ]
        rows.append([_Html(f"<code>{_e(n)}</code>"), *cells, _def_cell(doc_name(n))])
    return _table(head, rows, "metrics")


#: What each figure of plots/ shows (analysis/plots.py and the robots' own plots draw
#: them), in the order the report shows them; any other PNG comes after, by name.
FIGURE_CAPTIONS = {
    "sensors_motors": "Sensors (top rows) and motors: three short windows at full "
    "resolution (early: the first steps; onset: around the motion onset, or the middle of "
    "the run where no onset is found; late: the last steps), and below, every channel's "
    "minimum and maximum per bin over the whole run, the windows shaded.",
    "parameters": "Every matrix and vector the controller logs, one panel each: a "
    "matrix's entries as their means per bin (the diagonal in colour, the others grey), a "
    "vector's as their min and max per bin. The y range leaves out a start-up outlier "
    "(its value is printed in the panel's title).",
    "figure6": "Paper Fig. 6: the world model's column and the controller's row of motor 0 "
    "in the initial phase, the motion onset marked.",
    "figure7": "Paper Fig. 7: rows of joints 1 and 2 of A and C late in the run.",
    "figure8": "Paper Fig. 8: the path of the centre on the floor, and the segments' "
    "highest and lowest altitudes over a window (jumps above the dashed line).",
    "figure2": "Paper Fig. 2 (stamper): sensors and controller from a low initialisation.",
    "figure3": "Paper Fig. 3 (stamper): the pole moved into a corner and out again.",
}


def _figures_html(run_dir: Path) -> str:
    folder = run_dir / "plots"
    found = sorted(folder.glob("*.svg")) + sorted(folder.glob("*.png")) if folder.is_dir() else []
    plots: dict[str, Path] = {}
    for path in found:  # a figure's SVG (what runs write) before a PNG drawn on demand
        plots.setdefault(path.stem, path)
    if not plots:
        return (
            '<p class="note">No figures in plots/: <code>homeokinesis plot '
            f"{_e(run_dir)}</code> draws them (a sweep's runs have none when it ran with "
            "<code>--no-plots</code>).</p>"
        )
    order = list(FIGURE_CAPTIONS)
    ranked = sorted(
        plots.values(),
        key=lambda p: (order.index(p.stem) if p.stem in order else len(order), p.name),
    )
    out = []
    for path in ranked:
        data = path.read_bytes()
        rel = f"plots/{path.name}"
        if image_size(data) is None:
            out.append(f'<p class="note">{_link(rel)} is not a figure (PNG or SVG).</p>')
            continue
        caption = FIGURE_CAPTIONS.get(path.stem)
        out.append(f'<figure id="fig-{_e(path.stem)}">{_img(data, path.name)}')
        text = f" {_e(caption)}" if caption else ""
        out.append(f"<figcaption>{_link(rel)}{text}</figcaption></figure>")
    return "".join(out)


def _videos(run_dir: Path) -> list[Path]:
    found = sorted(run_dir.glob("*.mp4"))
    return sorted(found, key=lambda p: p.name != "video.mp4")


def _video_html(videos: list[Path]) -> str:
    out = []
    for path in videos:
        out.append(
            f'<figure><video src="{_href(path.name)}" controls preload="metadata" '
            f"playsinline></video><figcaption>{_link(path.name)} "
            f"({_size(path.stat().st_size)}). {_e(_video_shows(path))}</figcaption></figure>"
        )
    return "".join(out)


def _video_shows(path: Path) -> str:
    """The sentence saying what a video shows, from the record beside it
    (``NAME.mp4.json``, written with the video); empty without one."""
    try:
        record = _read_json(path.with_name(path.name + ".json"))
    except HomeokinesisError:  # a damaged record: the video is still worth showing
        return ""
    shows = record.get("shows") if isinstance(record, dict) else None
    return shows if isinstance(shows, str) else ""


def _logs_html(run_dir: Path) -> str:
    rows = []

    def add(path: Path, what: str) -> None:
        rel = path.relative_to(run_dir).as_posix()
        size = _size(path.stat().st_size) if path.is_file() else "folder"
        rows.append((_link(rel), size, what))

    for name in _LOG_FILES:
        if (run_dir / name).is_file():
            add(run_dir / name, "")
    ts = run_dir / "timeseries"
    if ts.is_dir():
        for path in sorted(ts.glob("*.parquet")):
            stream, _, first = path.stem.rpartition("-")
            add(path, f"{stream} from step {int(first)}" if first.isdigit() else "")
    cp = run_dir / "checkpoints"
    if cp.is_dir():
        for path in sorted(p for p in cp.iterdir() if p.is_dir()):
            add(path, "checkpoint")
    if not rows:
        return '<p class="note">No log files found.</p>'
    note = (
        '<p class="note">Read all chunks of a stream in step order, e.g. with duckdb: '
        "<code>SELECT * FROM 'timeseries/signals-*.parquet' ORDER BY step</code>.</p>"
    )
    return _table(("file", "size", "holds"), rows) + note


def render_report(run_dir: str | Path) -> str:
    """The HTML of a run's report (see :func:`write_report`), from its files on disk."""
    run_dir = _run_dir(run_dir)
    config_path = run_dir / "config.toml"
    config = _read_toml(config_path)
    config_text = config_path.read_text() if config is not None else None
    meta = _read_json(run_dir / "meta.json")
    metrics = _read_json(run_dir / "metrics.json")
    if config is None and meta is None and metrics is None:
        raise HomeokinesisError(
            f"{run_dir} is not a run directory: it has no config.toml, meta.json or metrics.json"
        )
    videos = _videos(run_dir)
    sections = [
        ("settings", "Settings", _settings_html(config, config_text)),
        ("provenance", "Provenance", _provenance_html(meta)),
        ("metrics", "Metrics", _metrics_html(metrics, meta)),
        ("figures", "Figures", _figures_html(run_dir)),
    ]
    if videos:
        sections.append(("video", "Video", _video_html(videos)))
    sections.append(("logs", "Logs", _logs_html(run_dir)))
    title = run_title(config or {}, meta or {})
    body = [f'<p class="muted">Run directory <code>{_e(run_dir.resolve())}</code></p>']
    body += [_section(a, t, c) for a, t, c in sections]
    return _page(title, [(a, t) for a, t, _ in sections], body)


def write_report(run_dir: str | Path) -> Path:
    """Write ``run_dir/report.html`` from the run's files on disk; return its path.

    Reads config.toml, meta.json, metrics.json, plots/*.svg (or *.png), the videos (*.mp4) and the
    names of timeseries/ and checkpoints/; any of them may be missing (an interrupted
    run), the page says so. Figures are embedded, the video and the logs are linked
    relative to the run directory, so the page opens from the file system.

    Raises:
        HomeokinesisError: ``run_dir`` is not a folder, holds none of config.toml,
            meta.json and metrics.json, or one of them cannot be parsed.
    """
    run_dir = _run_dir(run_dir)
    return _write_atomic(run_dir / REPORT_NAME, render_report(run_dir))
