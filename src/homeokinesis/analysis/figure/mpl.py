"""A :class:`~homeokinesis.analysis.figure.Figure` drawn by Matplotlib, as PNG or PDF.

For ``homeokinesis plot DIR --format png|pdf``: the same panels, limits, ticks and
legends as the SVG of :mod:`.svg`, through Matplotlib's object API on its Agg canvas (no
pyplot state, no display). Matplotlib is imported here only.
"""

from __future__ import annotations

from pathlib import Path

from homeokinesis.analysis.figure.model import (
    DPI,
    Band,
    Figure,
    Line,
    Rule,
    Span,
    Text,
    drawn_limits,
    legend_columns,
)

_LS = {None: "-", "dotted": ":", "dashed": "--"}


def draw(fig: Figure, path: str | Path, fmt: str) -> None:
    """Write ``fig`` to ``path`` in the format ``fmt`` ("png", "pdf", any Matplotlib's)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure as MplFigure
    from matplotlib.lines import Line2D

    W, H = fig.width * DPI, fig.height * DPI
    mf = MplFigure(figsize=(fig.width, fig.height), dpi=DPI)
    FigureCanvasAgg(mf)
    for ax in fig.axes:
        l, b, r, t = ax.box
        m = mf.add_axes((l, b, r - l, t - b))
        for it in ax.items:
            if isinstance(it, Line):
                if it.marker == "o":
                    m.plot(it.x, it.y, "o", color=it.color, ms=it.size, mec="k", alpha=it.alpha)
                elif it.marker == ".":
                    m.plot(it.x, it.y, "o", color=it.color, ms=it.size, mec="none", alpha=it.alpha)
                elif it.marker == "_":
                    m.plot(it.x, it.y, "_", color=it.color, ms=it.size, mew=2, alpha=it.alpha)
                else:
                    m.plot(it.x, it.y, color=it.color, lw=it.width, ls=_LS[it.dash])
            elif isinstance(it, Band):
                m.fill_between(it.x, it.lo, it.hi, color=it.color, lw=0)
            elif isinstance(it, Span):
                m.axvspan(it.a, it.b, color=it.color, alpha=it.alpha, lw=0)
            elif isinstance(it, Rule):
                line = m.axvline if it.axis == "x" else m.axhline
                line(it.value, color=it.color, lw=it.width, ls=_LS[it.dash])
            elif isinstance(it, Text):
                m.text(
                    it.x,
                    it.y,
                    it.text,
                    transform=m.get_xaxis_transform() if it.y_axes else m.transData,
                    ha=it.ha,
                    va=it.va,
                    fontsize=it.size,
                )
        xlim, ylim = drawn_limits(ax, W, H)
        m.set_xlim(*xlim)
        m.set_ylim(*ylim)
        xt, yt = ax.ticks(xlim, "x"), ax.ticks(ylim, "y")
        m.set_xticks([p for p, _ in xt], [s for _, s in xt])
        m.set_yticks([p for p, _ in yt], [s for _, s in yt])
        m.tick_params(labelsize=ax.tick_size)
        if ax.grid:
            m.grid(alpha=0.3)
        above = any(isinstance(it, Text) and it.y_axes and it.y >= 1.0 for it in ax.items)
        m.set_title(ax.title, fontsize=ax.title_size, pad=14 if above else 6)
        m.set_xlabel(ax.xlabel, fontsize=ax.label_size)
        m.set_ylabel(ax.ylabel, fontsize=ax.label_size)
        if ax.legend:
            handles = [
                Line2D(
                    [],
                    [],
                    color=e.color,
                    ls="none" if e.marker else _LS[e.dash],
                    marker="o" if e.marker == "." else e.marker,
                    mec="none" if e.marker == "." else "k",
                    label=e.label,
                )
                for e in ax.legend
            ]
            right = ax.legend_at == "right"
            ncols, _ = legend_columns(ax, W)
            if not right:  # Matplotlib fills columns first; the SVG's legend below, rows
                nrows = -(-len(handles) // ncols)
                grid = [handles[r * ncols : (r + 1) * ncols] for r in range(nrows)]
                handles = [row[c] for c in range(ncols) for row in grid if c < len(row)]
            m.legend(
                handles=handles,
                loc="upper left" if right else "upper center",
                bbox_to_anchor=(1.01, 1.0) if right else (0.5, -0.2),
                borderaxespad=0.0,
                ncols=max(1, ncols),
                handlelength=1.2,
                columnspacing=0.9,
                fontsize=ax.legend_size,
                title=ax.legend_title or None,
                title_fontsize=ax.legend_size,
            )
    if fig.title:
        mf.suptitle(fig.title, fontsize=fig.title_size)
    for x, y, s, size in fig.notes:
        mf.text(x, y, s, ha="center", fontsize=size, color="0.3")
    mf.savefig(path, format=fmt, dpi=DPI)
