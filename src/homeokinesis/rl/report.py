"""An RL run's ``report.html`` and its learning-curve figure, made from the files on disk.

One self-contained page (inline CSS, the figure as an SVG data URI, no script): the
summary, the learning curves (training episode returns, and the evaluation returns of
the policy alone, mean ± sd per evaluation), the settings and the provenance.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Any

import numpy as np

from homeokinesis.rl import curves
from homeokinesis.storage.files import write_atomic

REPORT_NAME = "report.html"
_CSS = (
    "body{font:15px/1.45 system-ui,sans-serif;max-width:1100px;margin:0 auto;padding:0 1em 3em}"
    "table{border-collapse:collapse}td,th{border-bottom:1px solid #ddd;padding:.2em .6em;"
    "text-align:left;vertical-align:top}pre{background:#f6f8fa;padding:.6em;overflow:auto}"
)


def eval_summary(rows: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(steps, mean, sd) of the evaluation returns per evaluation step."""
    steps = np.array(sorted({r["step"] for r in rows}), dtype=np.int64)
    by = {s: [r["return"] for r in rows if r["step"] == s] for s in steps.tolist()}
    mean = np.array([np.mean(by[s]) for s in steps.tolist()])
    sd = np.array([np.std(by[s]) for s in steps.tolist()])
    return steps, mean, sd


def curve_figure(run_dir: Path) -> bytes:
    """The learning curves of one run as SVG bytes (our own writer, no Matplotlib)."""
    from homeokinesis.analysis.figure import COLOURS, Entry, Figure
    from homeokinesis.analysis.figure.svg import to_svg

    train = curves.read(run_dir / "curves" / "train.parquet")
    ev = curves.read(run_dir / "curves" / "eval.parquet")
    fig = Figure(9.5, 4.2)
    (ax,) = fig.grid(1, 1, left=0.09, right=0.70, bottom=0.14, top=0.95, ymargin=0.05)
    ax.xlabel, ax.ylabel, ax.grid = "env steps", "episode return", True
    if train:
        st = np.array([r["step"] for r in train])
        ret = np.array([r["return"] for r in train])
        test = np.array([r["test"] for r in train])
        ax.line(st[~test], ret[~test], "#999999", marker=".", size=2.5)
        ax.legend.append(Entry("training episodes", "#999999", marker="."))
        if test.any():
            ax.line(st[test], ret[test], COLOURS[2], marker=".", size=3.5)
            ax.legend.append(Entry("test episodes", COLOURS[2], marker="."))
    if ev:
        s, m, sd = eval_summary(ev)
        ax.band(s, m - sd, m + sd, "#c7dcec")  # tab:blue at a fifth
        ax.line(s, m, COLOURS[0], width=1.2, label="evaluation (policy alone), mean ± sd")
        ax.line(s, m, COLOURS[0], marker=".", size=4)
    return to_svg(fig).encode("utf-8")


def _table(rows: list[tuple[str, Any]]) -> str:
    cells = "".join(
        f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(str(v))}</td></tr>" for k, v in rows
    )
    return f"<table>{cells}</table>"


def render_report(run_dir: Path) -> str:
    """The page's HTML."""
    run_dir = Path(run_dir)

    def read_json(name: str) -> dict[str, Any]:
        p = run_dir / name
        return json.loads(p.read_text()) if p.is_file() else {}

    meta, summ = read_json("meta.json"), read_json("summary.json")
    config = (run_dir / "config.toml").read_text() if (run_dir / "config.toml").is_file() else ""
    svg = base64.b64encode(curve_figure(run_dir)).decode()
    title = f"RL run: {meta.get('env', '?')} ({run_dir.name})"
    body = [
        f"<h1>{html.escape(title)}</h1>",
        "<h2>Summary</h2>",
        _table(sorted(summ.items())),
        "<h2>Learning curves</h2>",
        f'<img alt="learning curves" src="data:image/svg+xml;base64,{svg}">',
        "<p>Evaluation: the policy alone, deterministic; mean ± sd over its episodes.</p>",
        "<h2>Settings (config.toml)</h2>",
        f"<pre>{html.escape(config)}</pre>",
        "<h2>Provenance (meta.json)</h2>",
        _table([(k, v) for k, v in meta.items() if k != "argv"]),
        '<p>Files: <a href="curves/train.parquet">curves/train.parquet</a>, '
        '<a href="curves/eval.parquet">curves/eval.parquet</a>, '
        '<a href="config.toml">config.toml</a>, <a href="meta.json">meta.json</a></p>',
    ]
    return (
        f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}"
        f"</title><style>{_CSS}</style></head><body>{''.join(body)}</body></html>\n"
    )


def write_report(run_dir: Path) -> Path:
    """Write ``report.html`` into the run directory; return its path."""
    path = Path(run_dir) / REPORT_NAME
    write_atomic(path, render_report(Path(run_dir)))
    return path
