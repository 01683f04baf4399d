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
"""

from __future__ import annotations

import base64
import dataclasses
import html
import io
import json
import math
import os
import re
import shlex
import struct
import tomllib
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any
from urllib.parse import quote

from homeokinesis.analysis.metric_docs import definition, key_metrics
from homeokinesis.errors import HomeokinesisError

REPORT_NAME = "report.html"
NO_DEFINITION = "no definition recorded"
#: Entries of a list value shown in a table cell before it is cut short.
MAX_LIST_ITEMS = 24
#: Resolution of the sweep's metric-against-setting figures, dots per inch.
SWEEP_DPI = 80

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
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

_CSS = """
body{font:15px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0 auto;
max-width:1200px;padding:0 1.2em 3em;color:#1d232a;background:#fff}
h1{font-size:1.5em;margin:1em 0 .2em}h2{font-size:1.2em;margin:1.8em 0 .5em;
border-bottom:1px solid #d5dbe1;padding-bottom:.2em}h3{font-size:1em;margin:1.2em 0 .4em}
nav{font-size:.9em;color:#556}nav a{margin-right:.9em}
table{border-collapse:collapse;margin:.4em 0 1em;font-size:.9em}
th,td{border:1px solid #d5dbe1;padding:.25em .55em;text-align:left;vertical-align:top}
th{background:#eef2f6}tbody tr:nth-child(even){background:#f7f9fb}
td:first-child{white-space:nowrap}.scroll{overflow-x:auto}
td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
td.def{color:#3b4450;max-width:46em}td.missing{color:#a33;font-style:italic}
code,pre{font:.88em/1.35 ui-monospace,SFMono-Regular,Menlo,Consolas,monospace}
pre{background:#f4f6f8;padding:.6em;overflow:auto;max-height:30em}
figure{margin:1em 0}figure img{max-width:100%;height:auto;border:1px solid #e3e7eb}
figcaption{font-size:.85em;color:#556}video{max-width:100%;background:#000}
.grid{display:flex;flex-wrap:wrap;gap:0 2.2em;align-items:flex-start}
.note{color:#665}.alarm,td.alarm{color:#b3141b;font-weight:600}
table.mini{margin:0;font-size:.92em}table.mini th,table.mini td{padding:.05em .4em}
table.mini th{font-weight:500}
table.mini td{text-align:right;font-variant-numeric:tabular-nums}
.muted{color:#889}details{margin:.5em 0}summary{cursor:pointer}
"""


class _Html(str):
    """Text that is already HTML: a table cell holding it is not escaped again."""


@dataclasses.dataclass(frozen=True)
class _Cell:
    """A table cell: its HTML and a class (``num``, ``def``, ``missing``)."""

    html: str
    cls: str = ""


# --- reading a run directory -----------------------------------------------------------


def _read_json(path: Path) -> dict | None:
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise HomeokinesisError(f"{path} is not valid JSON: {exc}") from exc


def _read_toml(path: Path) -> dict | None:
    if not path.is_file():
        return None
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise HomeokinesisError(f"{path} is not valid TOML: {exc}") from exc


def _run_dir(path: str | Path) -> Path:
    path = Path(path)
    if not path.is_dir():
        raise HomeokinesisError(f"run directory {path} does not exist (or is not a folder)")
    return path


# --- metrics ---------------------------------------------------------------------------


def flatten(obj: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """(dotted name, value) of every leaf of nested dicts; lists and empty dicts are leaves."""
    for key, value in obj.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            yield from flatten(value, f"{name}.")
        else:
            yield name, value


def metric_sections(metrics: dict) -> dict[str, dict[str, dict[str, Any]]]:
    """The metrics of ``metrics.json`` as flat tables, by section.

    Returns:
        ``{"agents": {prefix: {name: value}}, "entanglement": {pair: {name: value}},
        "run": {"run.rows": ...}, "thresholds": {"thresholds.X": ...}, "other": {...}}``;
        names are dotted paths, agent metrics without their prefix. The top-level copy of
        the first agent's metrics is left out; any other top-level entry goes to "other".
    """
    agents = metrics.get("agents")
    if not isinstance(agents, dict):  # no agents section: the top level is one agent
        rest = {k: v for k, v in metrics.items() if k not in ("run", "thresholds")}
        agents = {"agent": rest} if rest else {}
    first = next(iter(agents.values()), {})
    out: dict[str, dict] = {
        "agents": {p: dict(flatten(m)) for p, m in agents.items()},
        "entanglement": {
            k: dict(flatten(v)) for k, v in (metrics.get("entanglement") or {}).items()
        },
        "run": dict(flatten(metrics.get("run") or {}, "run.")),
        "thresholds": dict(flatten(metrics.get("thresholds") or {}, "thresholds.")),
        "other": {},
    }
    known = {"agents", "entanglement", "run", "thresholds"}
    for key, value in metrics.items():
        if key in known or (key in first and first[key] == value):
            continue
        if isinstance(value, dict) and value:
            out["other"].update(flatten(value, f"{key}."))
        else:
            out["other"][key] = value
    return out


def undefined_metrics(metrics: dict) -> list[str]:
    """Dotted names in ``metrics`` (a metrics.json) that have no recorded definition.

    Agent metrics are named without their prefix, entanglement ones as
    ``entanglement.PAIR.name``; sorted, without repeats.
    """
    sec = metric_sections(metrics)
    names = {n for m in sec["agents"].values() for n in m}
    names |= {f"entanglement.{pair}.{n}" for pair, m in sec["entanglement"].items() for n in m}
    names |= set(sec["run"]) | set(sec["thresholds"]) | set(sec["other"])
    return sorted(n for n in names if definition(n) is None)


# --- formatting ------------------------------------------------------------------------


def _e(text: Any) -> str:
    return html.escape(str(text), quote=True)


def _href(rel: str) -> str:
    """A relative link target, percent-encoded and escaped for an attribute."""
    return _e(quote(rel, safe="/"))


def fmt(value: Any) -> str:
    """A metric value as short text: 4 significant digits, JSON's null/true/false."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        return f"{value:.4g}" if abs(value) < 1e4 else f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        items = [fmt(v) for v in value[:MAX_LIST_ITEMS]]
        if len(value) > MAX_LIST_ITEMS:
            items.append(f"... ({len(value) - MAX_LIST_ITEMS} more)")
        return "[" + ", ".join(items) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {fmt(v)}" for k, v in value.items()) + "}"
    return str(value)


def _exact(value: Any) -> str:
    """A setting's value in full: strings as they are, anything else as JSON."""
    return value if isinstance(value, str) else json.dumps(value, ensure_ascii=False)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _value_cell(value: Any, names: Iterable[Iterable[str]] = (), *, alarm: bool = False) -> _Cell:
    """A metric's cell: a number (full precision on hover), or a list as a small table:
    a list of records (``[{"step": 10000, "area": 72.9}, ...]``) a row each, a list of
    numbers headed by the channel names in ``names`` of its length (else by index)."""
    red = " alarm" if alarm else ""
    if isinstance(value, list) and value and len(value) <= MAX_LIST_ITEMS:
        if all(isinstance(v, dict) for v in value):
            keys = list(dict.fromkeys(k for r in value for k in r))
            rows = [[_scalar_html(r.get(k)) for k in keys] for r in value]
            return _Cell(_mini_table(keys, rows), "list" + red)
        if all(_is_number(v) or v is None for v in value):
            head = next((list(n) for n in names if len(list(n)) == len(value)), None)
            head = head or [str(i) for i in range(len(value))]
            return _Cell(_mini_table(head, [[_scalar_html(v) for v in value]]), "list" + red)
    cls = "num" if _is_number(value) or value is None else ""
    return _Cell(_scalar_html(value), (cls + red).strip())


def _scalar_html(value: Any) -> str:
    text = _e(fmt(value))
    if isinstance(value, float):
        text = f'<span title="{_e(repr(value))}">{text}</span>'
    return text


def _mini_table(head: list[str], rows: list[list[str]]) -> str:
    """A small table inside a cell: ``head`` names, ``rows`` of cell HTML."""
    th = "".join(f"<th>{_e(h)}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f'<table class="mini"><tr>{th}</tr>{body}</table>'


#: Metrics whose value says something went wrong, with the test and what it means; the
#: report shows such a value in red, and the sentence above the metrics.
ALARMS: dict[str, tuple[Any, str]] = {
    "mujoco_resets": (
        lambda v: v > 0,
        "MuJoCo reset the simulation (an unstable state); the motion after a reset is "
        "not the controller's alone",
    ),
    "chatter_fraction": (
        lambda v: v > 0,
        "motors chatter (switch between their limits from step to step)",
    ),
}


def _alarm(name: str, value: Any) -> bool:
    """Whether the metric ``name`` (dotted, without an agent prefix) is an alarm's."""
    test = ALARMS.get(name.rsplit(".", 1)[-1])
    return test is not None and _is_number(value) and math.isfinite(value) and test[0](value)


def _def_cell(name: str) -> _Cell:
    text = definition(name)
    return _Cell(_e(NO_DEFINITION), "missing") if text is None else _Cell(_e(text), "def")


def _table(head: Iterable[Any], rows: Iterable[Iterable[Any]], cls: str = "") -> str:
    """An HTML table; cells are escaped text unless given as ``_Html`` or ``_Cell``."""

    def cell(tag: str, v: Any) -> str:
        if isinstance(v, _Cell):
            return (
                f'<{tag} class="{v.cls}">{v.html}</{tag}>' if v.cls else f"<{tag}>{v.html}</{tag}>"
            )
        return f"<{tag}>{v if isinstance(v, _Html) else _e(v)}</{tag}>"

    head_html = "".join(cell("th", h) for h in head)
    body = "".join("<tr>" + "".join(cell("td", v) for v in row) + "</tr>" for row in rows)
    attr = f' class="{cls}"' if cls else ""
    return f"<table{attr}><thead><tr>{head_html}</tr></thead><tbody>{body}</tbody></table>"


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n} B"


def _link(rel: str, text: str | None = None) -> _Html:
    return _Html(f'<a href="{_href(rel)}">{_e(text or rel)}</a>')


def png_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) of PNG bytes from their IHDR chunk; None if not a PNG."""
    if len(data) < 24 or not data.startswith(_PNG_SIGNATURE) or data[12:16] != b"IHDR":
        return None
    return struct.unpack(">II", data[16:24])


def _img(data: bytes, alt: str) -> str:
    """An <img> holding PNG bytes as a base64 data URI, with its size for the layout."""
    wh = png_size(data)
    size = f' width="{wh[0]}" height="{wh[1]}"' if wh else ""
    b64 = base64.b64encode(data).decode("ascii")
    return f'<img src="data:image/png;base64,{b64}" alt="{_e(alt)}"{size}>'


def _page(title: str, nav: list[tuple[str, str]], body: list[str]) -> str:
    links = "".join(f'<a href="#{_e(a)}">{_e(t)}</a>' for a, t in nav)
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{_e(title)}</title><style>{_CSS}</style></head><body>"
        f"<h1>{_e(title)}</h1><nav>{links}</nav>" + "".join(body) + "</body></html>\n"
    )


def _section(anchor: str, title: str, content: str) -> str:
    return f'<section id="{_e(anchor)}"><h2>{_e(title)}</h2>{content}</section>'


def _write_atomic(path: Path, text: str) -> Path:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    return path


# --- the run page ----------------------------------------------------------------------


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
    plots = sorted((run_dir / "plots").glob("*.png")) if (run_dir / "plots").is_dir() else []
    if not plots:
        return (
            '<p class="note">No figures in plots/: <code>homeokinesis plot '
            f"{_e(run_dir)}</code> draws them (a sweep's runs have none when it ran with "
            "<code>--no-plots</code>).</p>"
        )
    order = list(FIGURE_CAPTIONS)
    plots.sort(key=lambda p: (order.index(p.stem) if p.stem in order else len(order), p.name))
    out = []
    for path in plots:
        data = path.read_bytes()
        rel = f"plots/{path.name}"
        if png_size(data) is None:
            out.append(f'<p class="note">{_link(rel)} is not a PNG file.</p>')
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

    Reads config.toml, meta.json, metrics.json, plots/*.png, the videos (*.mp4) and the
    names of timeseries/ and checkpoints/; any of them may be missing (an interrupted
    run), the page says so. Figures are embedded, the video and the logs are linked
    relative to the run directory, so the page opens from the file system.

    Raises:
        HomeokinesisError: ``run_dir`` is not a folder, holds none of config.toml,
            meta.json and metrics.json, or one of them cannot be parsed.
    """
    run_dir = _run_dir(run_dir)
    return _write_atomic(run_dir / REPORT_NAME, render_report(run_dir))


# --- the sweep page --------------------------------------------------------------------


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
    """PNG bytes: each metric against ``setting``, a point per run, the mean per value."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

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
    fig = Figure(figsize=(width, height), dpi=SWEEP_DPI)
    # fixed margins: constrained layout would double the time to draw
    fig.subplots_adjust(
        left=0.75 / width,
        right=1 - 0.15 / width,
        bottom=0.6 / height,
        top=1 - 0.35 / height,
        wspace=0.35,
        hspace=0.45 * 3.0 / 2.3,
    )
    FigureCanvasAgg(fig)
    for k, name in enumerate(metrics):
        ax = fig.add_subplot(nrows, ncols, k + 1)
        pts = [
            (x, float(r.metrics[name]))
            for x, r in zip(xs, runs)
            if _is_number(r.metrics.get(name)) and math.isfinite(r.metrics[name])
        ]
        if pts:
            ax.scatter(*zip(*pts), s=22, alpha=0.7, color="C0", label="run")
            groups: dict[float, list[float]] = {}
            for x, y in pts:
                groups.setdefault(x, []).append(y)
            gx = sorted(groups)
            gy = [sum(groups[x]) / len(groups[x]) for x in gx]
            ax.plot(gx, gy, color="k", lw=0.8, marker="_", ms=16, mew=2, label="mean")
        else:
            ax.text(0.5, 0.5, "no values", ha="center", va="center", transform=ax.transAxes)
        if labels is not None:
            ax.set_xticks(range(len(labels)), labels, rotation=20, fontsize=8)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel(setting, fontsize=8)
        ax.tick_params(labelsize=8)
        # at most 4 intervals an axis: ticks are most of the time to draw (1.0 s -> 0.6 s
        # for 12 panels, measured), and a small panel needs no more
        ax.locator_params(nbins=4)
        ax.grid(alpha=0.3)
        if k == 0 and pts:
            ax.legend(fontsize=7)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=SWEEP_DPI)
    return buf.getvalue()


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
