"""A figure as data, drawn to SVG by our own writer or to PNG/PDF through Matplotlib.

The run's figures are described once (:mod:`.model`: panels of lines, bands, spans,
rules and text, with their limits, ticks and legends) and drawn by one of two renderers:
:mod:`.svg` (what every run writes: numpy and string joins, no Matplotlib, a few
milliseconds a figure) or :mod:`.mpl` (PNG or PDF on demand, ``homeokinesis plot DIR
--format png``).
"""

from __future__ import annotations

from pathlib import Path

from homeokinesis.analysis.figure.model import (
    CHAR_WIDTH,
    COLOURS,
    DPI,
    FORMATS,
    LEGEND_PAD,
    LEGEND_ROWS,
    Axes,
    Band,
    Entry,
    Figure,
    Item,
    Line,
    Rule,
    Span,
    Text,
    colour,
    drawn_limits,
    legend_columns,
    nice_ticks,
    right_legend_width,
    sub,
    text_width,
)

__all__ = [
    "CHAR_WIDTH",
    "COLOURS",
    "DPI",
    "FORMATS",
    "LEGEND_PAD",
    "LEGEND_ROWS",
    "Axes",
    "Band",
    "Entry",
    "Figure",
    "Item",
    "Line",
    "Rule",
    "Span",
    "Text",
    "colour",
    "drawn_limits",
    "legend_columns",
    "nice_ticks",
    "right_legend_width",
    "save",
    "sub",
    "text_width",
]


def save(fig: Figure, path: str | Path, fmt: str = "svg") -> Path:
    """Write ``fig`` to ``path`` as ``fmt`` ("svg": our writer; "png", "pdf": Matplotlib),
    atomically (a temporary file renamed). Returns the path."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    if fmt == "svg":
        from homeokinesis.analysis.figure.svg import to_svg

        tmp.write_text(to_svg(fig), encoding="utf-8")
    else:
        from homeokinesis.analysis.figure.mpl import draw

        draw(fig, tmp, fmt)
    tmp.replace(path)
    return path
