"""The HTML of a report page: values as text, cells, tables, images, the page and its file.

Shared by the run's page (:mod:`.run_page`) and the sweep's (:mod:`.sweep_page`): the
page's inline CSS, escaping and links, a metric's value as a cell (a number, or a list as
a small table), its definition's cell, the alarms (metrics whose value says something went
wrong), PNG bytes as an embedded image, and writing the page atomically.
"""

from __future__ import annotations

import base64
import dataclasses
import html
import json
import math
import os
import struct
from collections.abc import Iterable
from pathlib import Path
from typing import Any
from urllib.parse import quote

from homeokinesis.analysis.metric_docs import definition

REPORT_NAME = "report.html"
NO_DEFINITION = "no definition recorded"
#: Entries of a list value shown in a table cell before it is cut short.
MAX_LIST_ITEMS = 24

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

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


def image_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) in pixels of PNG bytes or of an SVG our figures write; None if
    neither."""
    if data.startswith(_PNG_SIGNATURE):
        return png_size(data)
    from homeokinesis.analysis.figure.svg import svg_size

    return svg_size(data)


def _img(data: bytes, alt: str) -> str:
    """An <img> holding PNG or SVG bytes as a base64 data URI, with its size for the
    layout."""
    wh = image_size(data)
    size = f' width="{wh[0]}" height="{wh[1]}"' if wh else ""
    kind = "png" if data.startswith(_PNG_SIGNATURE) else "svg+xml"
    b64 = base64.b64encode(data).decode("ascii")
    return f'<img src="data:image/{kind};base64,{b64}" alt="{_e(alt)}"{size}>'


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
