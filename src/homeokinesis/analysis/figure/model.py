"""A figure as data: panels of lines, bands, spans, rules and text (the package's model;
:mod:`homeokinesis.analysis.figure` re-exports it with :func:`save`).

The run's figures are described here once and drawn by one of two renderers: our own SVG
writer (:mod:`.svg`, what every run writes: numpy and string joins, no Matplotlib, a few
milliseconds a figure) or Matplotlib (:mod:`.mpl`, PNG or PDF on demand,
``homeokinesis plot DIR --format png``). Both draw the same ticks, limits and legends,
which are computed here.

Sizes: a figure's width and height in inches at :data:`DPI` pixels an inch; positions of
panels as fractions of the figure (``box = (left, bottom, right, top)``, 0 at the bottom
left, as Matplotlib's); font sizes and line widths in points (1/72 inch).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

#: Pixels an inch of the figures (their PNGs, and the SVG's user units).
DPI = 100
#: Matplotlib's ten default colours ("tab10"), channel i gets COLOURS[i] when there are
#: at most ten.
COLOURS = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)


def colour(i: int, n: int) -> str:
    """Channel ``i`` of ``n``: :data:`COLOURS` for up to ten, else a hue running from
    blue (i = 0) to red (i = n - 1)."""
    if n <= 10:
        return COLOURS[i % 10]
    hue = 240.0 * (1.0 - i / max(1, n - 1))  # degrees: 240 blue ... 0 red
    return _hsv(hue, 0.85, 0.85)


def _hsv(h: float, s: float, v: float) -> str:
    c = v * s
    x = c * (1 - abs((h / 60.0) % 2 - 1))
    r, g, b = [(c, x, 0), (x, c, 0), (0, c, x), (0, x, c), (x, 0, c), (c, 0, x)][int(h // 60) % 6]
    m = v - c
    return "#" + "".join(f"{round(255 * (u + m)):02x}" for u in (r, g, b))


@dataclass
class Line:
    """A polyline through (x, y), both (T,); NaN breaks it. ``dash`` "dotted" or "dashed".
    A ``marker`` draws a mark of ``size`` points at each point instead of a line: "o" a dot
    edged in black, "." a plain dot (``alpha`` its opacity), "_" a short horizontal bar."""

    x: np.ndarray
    y: np.ndarray
    color: str
    width: float = 0.8
    dash: str | None = None
    marker: str | None = None
    size: float = 7.0
    alpha: float = 1.0


@dataclass
class Band:
    """The area between ``lo`` and ``hi`` over ``x``, all (T,), filled."""

    x: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    color: str


@dataclass
class Span:
    """A shaded stretch of x from ``a`` to ``b``, over the panel's whole height."""

    a: float
    b: float
    color: str = "#e0e0e0"
    alpha: float = 1.0


@dataclass
class Rule:
    """A straight line across the panel at x = value (``axis="x"``) or y = value."""

    value: float
    axis: Literal["x", "y"] = "x"
    color: str = "#808080"
    width: float = 1.0
    dash: str | None = "dotted"


@dataclass
class Text:
    """Text at (x, y): x in data units; y in data units or, with ``y_axes``, as a fraction
    of the panel's height (1 = its top)."""

    x: float
    y: float
    text: str
    size: float = 8.0
    ha: Literal["left", "center", "right"] = "left"
    va: Literal["bottom", "center", "top"] = "bottom"
    y_axes: bool = True


@dataclass
class Entry:
    """A legend entry: a short line (or dot) in ``color`` and its label."""

    label: str
    color: str
    dash: str | None = None
    marker: str | None = None


Item = Line | Band | Span | Rule | Text


@dataclass
class Axes:
    """One panel: its place in the figure, what it draws, its labels and legend.

    ``xlim``/``ylim`` None: the data's range (``xmargin``/``ymargin`` of it added on each
    side). ``xticks`` None: round numbers, at most ``xbins`` intervals (likewise y); else
    ``[(position, label)]``. ``equal``: one unit as long along x as along y (the limits
    widened to fit the panel). ``legend_at`` "right" (outside, right of the panel,
    :data:`LEGEND_ROWS` entries a column) or "below" (under the x label, ``legend_cols``
    entries a row). ``grid``: light lines at the ticks.
    """

    box: tuple[float, float, float, float]
    title: str = ""
    title_size: float = 10.0
    xlabel: str = ""
    ylabel: str = ""
    label_size: float = 9.0
    tick_size: float = 8.0
    xlim: tuple[float, float] | None = None
    ylim: tuple[float, float] | None = None
    xmargin: float = 0.0
    ymargin: float = 0.05
    xticks: list[tuple[float, str]] | None = None
    xbins: int = 5
    ybins: int = 4
    equal: bool = False
    items: list[Item] = field(default_factory=list)
    legend: list[Entry] = field(default_factory=list)
    legend_at: Literal["right", "below"] = "right"
    legend_title: str = ""
    legend_cols: int | None = None
    legend_size: float = 8.0
    grid: bool = False

    def line(self, x, y, color: str, *, label: str | None = None, **kw) -> Line:
        """Add a :class:`Line` (and its legend entry, given a ``label``)."""
        item = Line(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64), color, **kw)
        self.items.append(item)
        if label is not None:
            self.legend.append(Entry(label, color, item.dash, item.marker))
        return item

    def band(self, x, lo, hi, color: str) -> Band:
        """Add a filled :class:`Band` between ``lo`` and ``hi``."""
        as_f = lambda v: np.asarray(v, dtype=np.float64)  # noqa: E731
        item = Band(as_f(x), as_f(lo), as_f(hi), color)
        self.items.append(item)
        return item

    def add(self, item: Item) -> Item:
        self.items.append(item)
        return item

    def limits(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The x and y limits drawn (module docstring of :class:`Axes`)."""
        xs, ys = [], []
        for it in self.items:
            if isinstance(it, Line):
                xs.append(it.x)
                ys.append(it.y)
            elif isinstance(it, Band):
                xs.append(it.x)
                ys += [it.lo, it.hi]
        xlim = self.xlim or _span(xs, self.xmargin)
        ylim = self.ylim or _span(ys, self.ymargin)
        return xlim, ylim

    def ticks(self, lim: tuple[float, float], axis: str) -> list[tuple[float, str]]:
        """The ticks along ``axis`` ("x" or "y") within ``lim``: (position, label)."""
        if axis == "x" and self.xticks is not None:
            return [(p, s) for p, s in self.xticks if lim[0] <= p <= lim[1]]
        return nice_ticks(*lim, self.xbins if axis == "x" else self.ybins)


@dataclass
class Figure:
    """A figure of ``width`` x ``height`` inches: its panels, a title and notes (text at
    figure fractions ``(x, y)``, centred)."""

    width: float
    height: float
    title: str = ""
    title_size: float = 12.0
    axes: list[Axes] = field(default_factory=list)
    notes: list[tuple[float, float, str, float]] = field(default_factory=list)

    def panel(self, box: tuple[float, float, float, float], **kw) -> Axes:
        """Add a panel at ``box`` = (left, bottom, right, top), fractions of the figure."""
        ax = Axes(box, **kw)
        self.axes.append(ax)
        return ax

    def grid(
        self,
        nrows: int,
        ncols: int,
        *,
        left: float = 0.08,
        right: float = 0.98,
        bottom: float = 0.12,
        top: float = 0.86,
        wspace: float = 0.22,
        hspace: float = 0.45,
        **kw,
    ) -> list[Axes]:
        """Panels in ``nrows`` x ``ncols``, row by row from the top; ``wspace``/``hspace``
        are the gaps as fractions of a panel's width/height (Matplotlib's meaning)."""
        w = (right - left) / (ncols + wspace * (ncols - 1))
        h = (top - bottom) / (nrows + hspace * (nrows - 1))
        out = []
        for r in range(nrows):
            t = top - r * h * (1 + hspace)
            for c in range(ncols):
                x0 = left + c * w * (1 + wspace)
                out.append(self.panel((x0, t - h, x0 + w, t), **kw))
        return out


#: Most legend entries a column of a legend on the right holds.
LEGEND_ROWS = 12
#: A character's mean width as a fraction of the font size (sans-serif), for layout.
CHAR_WIDTH = 0.58


def text_width(s: str, size: float) -> float:
    """Estimated width, px, of the longest line of ``s`` at ``size`` points."""
    longest = max((len(line) for line in s.split("\n")), default=0)
    return longest * CHAR_WIDTH * size * DPI / 72.0


def _column_width(labels: list[str], size: float) -> float:
    """Pixels a legend column of ``labels`` at ``size`` points takes: handle, gap, text."""
    fs = size * DPI / 72.0
    return 3.5 * fs + max((text_width(s, size) for s in labels), default=0)


#: A legend's frame adds this many font sizes to its columns' widths (both sides).
LEGEND_PAD = 0.6


def right_legend_width(labels: list[str], size: float = 8.0) -> float:
    """Pixels a legend of ``labels`` right of a panel takes, laid out as
    :func:`legend_columns` lays it (:data:`LEGEND_ROWS` entries a column), with its frame."""
    cols = [labels[k : k + LEGEND_ROWS] for k in range(0, len(labels), LEGEND_ROWS)]
    return sum(_column_width(c, size) for c in cols) + LEGEND_PAD * size * DPI / 72.0


def legend_columns(ax: Axes, W: float) -> tuple[int, list[float]]:
    """Columns of ``ax``'s legend in a figure W pixels wide, and each column's width (px):
    on the right, :data:`LEGEND_ROWS` entries a column; below, ``legend_cols`` a row, fewer
    where the legend would be wider than its panel."""
    n = len(ax.legend)
    if not n:
        return 0, []
    if ax.legend_at == "right":
        ncols = max(1, math.ceil(n / LEGEND_ROWS))
    else:
        ncols = max(1, min(n, ax.legend_cols or 7))
    panel = (ax.box[2] - ax.box[0]) * W
    while True:
        nrows = math.ceil(n / ncols)
        widths = []
        for c in range(ncols):
            col = (
                ax.legend[c * nrows : (c + 1) * nrows]
                if ax.legend_at == "right"
                else (ax.legend[c::ncols])
            )
            widths.append(_column_width([e.label for e in col], ax.legend_size))
        if ax.legend_at == "right" or ncols == 1 or sum(widths) <= panel:
            return ncols, widths
        ncols -= 1


def _span(arrays: list[np.ndarray], margin: float) -> tuple[float, float]:
    lo, hi = math.inf, -math.inf
    for a in arrays:
        f = a[np.isfinite(a)]
        if f.size:
            lo, hi = min(lo, float(f.min())), max(hi, float(f.max()))
    if lo > hi:
        return 0.0, 1.0
    if hi == lo:
        pad = max(abs(lo) * 0.1, 0.05)
        return lo - pad, hi + pad
    pad = margin * (hi - lo)
    if not math.isfinite(pad) or not math.isfinite(hi - lo):  # near the float maximum
        return lo, hi
    return lo - pad, hi + pad


def nice_ticks(lo: float, hi: float, bins: int) -> list[tuple[float, str]]:
    """Round ticks within [lo, hi], at most ``bins`` intervals between the first and the
    last (steps of 1, 2, 2.5 or 5 times a power of ten, as Matplotlib's MaxNLocator), with
    labels of as many decimals as the step needs."""
    if not (math.isfinite(lo) and math.isfinite(hi) and math.isfinite(hi - lo)) or hi <= lo:
        return []
    bins = max(1, bins)
    e = math.floor(math.log10((hi - lo) / bins)) - 1
    # the smallest round step whose ticks inside [lo, hi] span at most `bins` intervals
    for step in (m * 10.0**k for k in range(e, e + 3) for m in (1, 2, 2.5, 5)):
        first = math.ceil(lo / step - 1e-9)
        last = math.floor(hi / step + 1e-9)
        if last - first <= bins:
            break
    decimals = max(0, -math.floor(math.log10(step) + 1e-9))
    if round(step / 10.0 ** math.floor(math.log10(step) + 1e-9), 6) == 2.5:
        decimals += 1  # 0.25, 2.5: one more digit than the power of ten says
    top = max(abs(lo), abs(hi))
    # large values or tiny steps in exponent form, with as many digits as the step needs
    # (2e+06 +- 100 is 1.9999e+06 ... 2.0001e+06, never five labels "2e+06")
    digits = max(1, math.floor(math.log10(top)) - math.floor(math.log10(step) + 1e-9) + 1)
    big = top >= 1e6 or step < 1e-4
    out = []
    for k in range(first, last + 1):
        v = k * step
        if abs(v) < step * 1e-9:
            v = 0.0
        out.append((v, f"{v:.{digits}g}" if big else f"{v:.{decimals}f}"))
    return out


_SUBSCRIPTS = str.maketrans("0123456789", "₀₁₂₃₄₅₆₇₈₉")


def sub(name: str, *index: int) -> str:
    """A label with Unicode subscripts, ``sub("A", 1, 0)`` = A₁,₀."""
    return name + ",".join(str(i) for i in index).translate(_SUBSCRIPTS)


def drawn_limits(ax: Axes, W: float, H: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """The x and y limits ``ax`` is drawn with in a figure of W x H pixels: its
    :meth:`Axes.limits`, widened about their centres for an ``equal`` panel so that a
    unit is as long along x as along y."""
    xlim, ylim = ax.limits()
    if not ax.equal:
        return xlim, ylim
    l, b, r, t = ax.box
    pw, ph = (r - l) * W, (t - b) * H
    per = max((xlim[1] - xlim[0]) / pw, (ylim[1] - ylim[0]) / ph)
    cx, cy = 0.5 * (xlim[0] + xlim[1]), 0.5 * (ylim[0] + ylim[1])
    return (cx - per * pw / 2, cx + per * pw / 2), (cy - per * ph / 2, cy + per * ph / 2)


#: The formats :func:`save` writes.
FORMATS = ("svg", "png", "pdf")
