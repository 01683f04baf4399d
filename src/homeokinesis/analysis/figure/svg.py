"""A :class:`~homeokinesis.analysis.figure.Figure` as SVG text, by our own code.

Why not Matplotlib's SVG: importing Matplotlib and laying out five figures took 0.8 s of
a 1.4 s run (docs/speed.md); this writer needs numpy and string joins. Text is SVG text
(the browser sets it), so text widths for layout are estimated
(:func:`~homeokinesis.analysis.figure.text_width`).

Coordinates are written in tenths of a pixel as integers, inside a group scaled by 0.1
(shorter than decimals, and exact to 0.1 px), and clamped to a few panel sizes around
the panel first: a point far off scale (DEP's normmot of 1.5e12 at step 0, outside the
limits) would otherwise overflow the integers, or the browser's float sums of relative
steps would carry its rounding into every later point. A line with more points than its
panel has pixel columns keeps each column's lowest and highest point: it looks the same
as every point (a flipping signal stays a band of its range, never a constant).
"""

from __future__ import annotations

import math
import re
from xml.sax.saxutils import escape

import numpy as np

from homeokinesis.analysis.figure.model import (
    DPI,
    LEGEND_PAD,
    Axes,
    Band,
    Entry,
    Figure,
    Line,
    Rule,
    Span,
    Text,
    drawn_limits,
    legend_columns,
    text_width,
)

FONT = "DejaVu Sans, Helvetica, Arial, sans-serif"
_PT = DPI / 72.0  # pixels a point
_DASH = {"dotted": (1.0, 1.65), "dashed": (3.7, 1.6)}  # in line widths, as Matplotlib's


def _px(pt: float) -> float:
    return pt * _PT


def _f(v: float) -> str:
    return f"{v:.1f}".rstrip("0").rstrip(".")


#: Characters XML 1.0 does not allow (a channel name from meta.json may hold one).
_INVALID_XML = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f]")


def _text(
    x: float,
    y: float,
    s: str,
    size: float,
    *,
    anchor: str = "start",
    baseline: str = "auto",
    color: str = "#000",
    rotate: bool = False,
    weight: str = "",
) -> str:
    """``s`` at (x, y) px, ``size`` in points; several lines for a text with newlines,
    stacked downwards from y (upwards for ``baseline="text-after-edge"``, a title)."""
    lines = s.split("\n")
    fs = _px(size)
    rot = f' transform="rotate(-90 {_f(x)} {_f(y)})"' if rotate else ""
    w = f' font-weight="{weight}"' if weight else ""
    if baseline == "text-after-edge":  # the last line sits on y
        y0 = y - (len(lines) - 1) * 1.2 * fs
    elif baseline == "central":
        y0 = y - (len(lines) - 1) * 0.6 * fs
    else:
        y0 = y
    db = "" if baseline == "auto" else f' dominant-baseline="{baseline}"'
    out = []
    for k, line in enumerate(lines):
        line = escape(_INVALID_XML.sub("?", line))
        out.append(
            f'<text x="{_f(x)}" y="{_f(y0 + k * 1.2 * fs)}" font-size="{_f(fs)}" '
            f'text-anchor="{anchor}"{db} fill="{color}"{rot}{w}>{line}</text>'
        )
    return "".join(out)


def _thin(px: np.ndarray, py: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """At most two points a pixel column (its lowest, then its highest) for a run of
    points with x increasing; others as they are. Within a column of one pixel the order
    cannot be seen."""
    n = len(px)
    if n < 8:
        return px, py
    col = np.floor(px)
    if n <= 3 * (col[-1] - col[0] + 1) or np.any(col[1:] < col[:-1]):
        return px, py
    starts = np.flatnonzero(np.r_[True, col[1:] != col[:-1]])
    lo = np.minimum.reduceat(py, starts)
    hi = np.maximum.reduceat(py, starts)
    xs = np.repeat(col[starts] + 0.5, 2)
    ys = np.column_stack((lo, hi)).ravel()
    return xs, ys


def _stretches(*arrays: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) of each stretch of rows where all ``arrays`` are finite."""
    ok = np.logical_and.reduce([np.isfinite(a) for a in arrays])
    if ok.all():
        return [(0, len(ok))]
    edges = np.flatnonzero(np.diff(np.r_[False, ok, False].astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def _runs(px: np.ndarray, py: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The stretches of finite points of a line (NaN and inf break it)."""
    return [(px[a:b], py[a:b]) for a, b in _stretches(px, py)]


def _path_d(runs: list[tuple[np.ndarray, np.ndarray]], close: bool = False) -> str:
    """SVG path data in tenths of a pixel: each run as a move and relative lines."""
    parts = []
    for px, py in runs:
        if not len(px):
            continue
        xi = np.rint(px * 10).astype(np.int64)
        yi = np.rint(py * 10).astype(np.int64)
        head = f"M{xi[0]} {yi[0]}"
        if len(xi) > 1:
            d = np.column_stack((np.diff(xi), np.diff(yi))).ravel()
            head += "l" + " ".join(map(str, d.tolist()))
        parts.append(head + ("z" if close else ""))
    return "".join(parts)


#: Points are clamped to this many panel sizes beyond the panel (module docstring): far
#: enough that a line to a clamped point leaves the panel at the same angle, to the eye.
REACH = 4.0


def _clamp(p: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Pixels ``p`` within :data:`REACH` spans ``hi - lo`` of [lo, hi]; a non-finite value
    (which breaks a line) stays non-finite."""
    reach = REACH * (hi - lo)
    with np.errstate(invalid="ignore"):
        return np.where(np.isfinite(p), np.clip(p, lo - reach, hi + reach), np.nan)


class _Frame:
    """Data -> pixel transforms of one panel."""

    def __init__(self, ax: Axes, W: float, H: float):
        l, b, r, t = ax.box
        self.x0, self.x1 = l * W, r * W
        self.y0, self.y1 = (1 - t) * H, (1 - b) * H  # top, bottom (px grow downwards)
        (xa, xb), (ya, yb) = drawn_limits(ax, W, H)
        self.xlim, self.ylim = (xa, xb), (ya, yb)
        self.sx = (self.x1 - self.x0) / ((xb - xa) or 1.0)
        self.sy = (self.y1 - self.y0) / ((yb - ya) or 1.0)

    def x(self, v):
        """Pixels of the data x ``v``, clamped to :data:`REACH` panel widths around it."""
        px = self.x0 + (np.asarray(v, dtype=np.float64) - self.xlim[0]) * self.sx
        return _clamp(px, self.x0, self.x1)

    def y(self, v):
        """Pixels of the data y ``v`` (down from the top), clamped likewise."""
        py = self.y1 - (np.asarray(v, dtype=np.float64) - self.ylim[0]) * self.sy
        return _clamp(py, self.y0, self.y1)


def _stroke(color: str, width: float, dash: str | None) -> str:
    w = _px(width)
    s = f'fill="none" stroke="{color}" stroke-width="{_f(w * 10)}" stroke-linejoin="round"'
    if dash in _DASH:
        on, off = _DASH[dash]
        s += f' stroke-dasharray="{_f(on * w * 10)} {_f(off * w * 10)}"'
    return s


def _marks(it: Line, px: np.ndarray, py: np.ndarray) -> str:
    """The marks of a line drawn as markers (:class:`Line`): one element for them all."""
    ok = np.isfinite(px) & np.isfinite(py)
    xs, ys = np.rint(px[ok] * 10).astype(np.int64), np.rint(py[ok] * 10).astype(np.int64)
    size = _px(it.size) * 10
    op = f' opacity="{it.alpha:g}"' if it.alpha < 1 else ""
    if it.marker == "_":
        d = "".join(f"M{a - size / 2:.0f} {b}h{size:.0f}" for a, b in zip(xs, ys))
        return f'<path d="{d}" stroke="{it.color}" stroke-width="{_f(2 * _PT * 10)}"{op}/>'
    edge = f' stroke="#000" stroke-width="{_f(_PT * 10)}"' if it.marker == "o" else ""
    r = _f(size / 2)
    dots = "".join(f'<circle cx="{a}" cy="{b}" r="{r}"/>' for a, b in zip(xs, ys))
    return f'<g fill="{it.color}"{edge}{op}>{dots}</g>'


def _item(it, fr: _Frame) -> str:
    if isinstance(it, Line):
        px, py = fr.x(it.x), fr.y(it.y)
        if it.marker is not None:
            return _marks(it, px, py)
        runs = [_thin(a, b) for a, b in _runs(px, py)]
        return f'<path d="{_path_d(runs)}" {_stroke(it.color, it.width, it.dash)}/>'
    if isinstance(it, Band):
        px, lo, hi = fr.x(it.x), fr.y(it.lo), fr.y(it.hi)
        polys = []
        for a, b in _stretches(px, lo, hi):
            xs = np.concatenate((px[a:b], px[a:b][::-1]))
            ys = np.concatenate((hi[a:b], lo[a:b][::-1]))
            polys.append((xs, ys))
        return f'<path d="{_path_d(polys, close=True)}" fill="{it.color}" stroke="none"/>'
    if isinstance(it, Span):
        a, b = sorted((float(fr.x(it.a)), float(fr.x(it.b))))
        op = f' fill-opacity="{it.alpha:g}"' if it.alpha < 1 else ""
        return (
            f'<rect x="{_f(a * 10)}" y="{_f(fr.y0 * 10)}" width="{_f((b - a) * 10)}" '
            f'height="{_f((fr.y1 - fr.y0) * 10)}" fill="{it.color}"{op}/>'
        )
    if isinstance(it, Rule):
        if not math.isfinite(it.value):
            return ""
        if it.axis == "x":
            v = float(fr.x(it.value))
            xy = (v, fr.y0, v, fr.y1)
        else:
            v = float(fr.y(it.value))
            xy = (fr.x0, v, fr.x1, v)
        x1, y1, x2, y2 = (round(c * 10) for c in xy)
        return f'<path d="M{x1} {y1}L{x2} {y2}" {_stroke(it.color, it.width, it.dash)}/>'
    return ""


def _legend(ax: Axes, fr: _Frame, W: float) -> str:
    entries = ax.legend
    if not entries:
        return ""
    fs = _px(ax.legend_size)
    row_h = 1.45 * fs
    handle = 2.0 * fs
    ncols, widths = legend_columns(ax, W)
    nrows = math.ceil(len(entries) / ncols)
    starts = np.concatenate(([0.0], np.cumsum(widths)))
    title_h = row_h if ax.legend_title else 0.0
    width = float(starts[-1]) + LEGEND_PAD * fs
    height = nrows * row_h + title_h + LEGEND_PAD * fs
    if ax.legend_at == "right":
        left, top = fr.x1 + 0.01 * (fr.x1 - fr.x0), fr.y0
    else:
        left = min(max(2.0, 0.5 * (fr.x0 + fr.x1) - width / 2), W - width - 2.0)
        top = fr.y1 + _px(ax.tick_size) * 1.6 + _px(ax.label_size) * 1.5 + 0.5 * fs
    out = [
        f'<rect x="{_f(left)}" y="{_f(top)}" width="{_f(width)}" height="{_f(height)}" '
        'fill="#fff" fill-opacity="0.8" stroke="#ccc" stroke-width="0.8" rx="2"/>'
    ]
    if ax.legend_title:
        out.append(
            _text(
                left + width / 2,
                top + 0.3 * fs + row_h / 2,
                ax.legend_title,
                ax.legend_size,
                anchor="middle",
                baseline="central",
            )
        )
    for k, e in enumerate(entries):
        # filled column by column on the right (as Matplotlib's), row by row below
        c, r = (k // nrows, k % nrows) if ax.legend_at == "right" else (k % ncols, k // ncols)
        x = left + 0.3 * fs + float(starts[c])
        y = top + 0.3 * fs + title_h + (r + 0.5) * row_h
        out.append(_handle(e, x, y, handle))
        out.append(_text(x + handle + 0.5 * fs, y, e.label, ax.legend_size, baseline="central"))
    return "".join(out)


def _handle(e: Entry, x: float, y: float, length: float) -> str:
    if e.marker in ("o", "."):
        edge = f' stroke="#000" stroke-width="{_f(_PT)}"' if e.marker == "o" else ""
        return (
            f'<circle cx="{_f(x + length / 2)}" cy="{_f(y)}" r="{_f(_px(3.5))}" '
            f'fill="{e.color}"{edge}/>'
        )
    dash = ""
    if e.dash in _DASH:
        on, off = _DASH[e.dash]
        dash = f' stroke-dasharray="{_f(on * 2)} {_f(off * 2)}"'
    return f'<path d="M{_f(x)} {_f(y)}h{_f(length)}" stroke="{e.color}" stroke-width="2"{dash}/>'


def _panel(ax: Axes, k: int, W: float, H: float) -> str:
    fr = _Frame(ax, W, H)
    out = [
        f'<clipPath id="c{k}"><rect x="{_f(fr.x0 * 10)}" y="{_f(fr.y0 * 10)}" '
        f'width="{_f((fr.x1 - fr.x0) * 10)}" height="{_f((fr.y1 - fr.y0) * 10)}"/></clipPath>',
        f'<g transform="scale(0.1)" clip-path="url(#c{k})">',
    ]
    if ax.grid:  # light lines at the ticks, under everything
        xt = [round(float(fr.x(v)) * 10) for v, _ in ax.ticks(fr.xlim, "x")]
        yt = [round(float(fr.y(v)) * 10) for v, _ in ax.ticks(fr.ylim, "y")]
        h, w = round((fr.y1 - fr.y0) * 10), round((fr.x1 - fr.x0) * 10)
        d = "".join(f"M{x} {round(fr.y0 * 10)}v{h}" for x in xt)
        d += "".join(f"M{round(fr.x0 * 10)} {y}h{w}" for y in yt)
        if d:
            out.append(f'<path d="{d}" stroke="#000" stroke-opacity="0.15" stroke-width="8"/>')
    order = (Span, Band, Line, Rule)  # shading under data, rules over it
    for kind in order:
        out += [_item(it, fr) for it in ax.items if isinstance(it, kind)]
    out.append("</g>")
    out.append(
        f'<rect x="{_f(fr.x0)}" y="{_f(fr.y0)}" width="{_f(fr.x1 - fr.x0)}" '
        f'height="{_f(fr.y1 - fr.y0)}" fill="none" stroke="#000" stroke-width="0.8"/>'
    )
    tick = 3.5 * _PT
    ts = ax.tick_size
    marks = []
    for v, s in ax.ticks(fr.xlim, "x"):
        x = float(fr.x(v))
        marks.append(f"M{_f(x)} {_f(fr.y1)}v{_f(tick)}")
        out.append(_text(x, fr.y1 + tick + 1.05 * _px(ts), s, ts, anchor="middle"))
    widest = 0.0
    for v, s in ax.ticks(fr.ylim, "y"):
        y = float(fr.y(v))
        marks.append(f"M{_f(fr.x0)} {_f(y)}h{_f(-tick)}")
        out.append(_text(fr.x0 - tick - 2, y, s, ts, anchor="end", baseline="central"))
        widest = max(widest, text_width(s, ts))
    if marks:
        out.append(f'<path d="{"".join(marks)}" stroke="#000" stroke-width="0.8"/>')
    for it in ax.items:
        if isinstance(it, Text):
            x = float(fr.x(it.x))
            y = fr.y1 - it.y * (fr.y1 - fr.y0) if it.y_axes else float(fr.y(it.y))
            anchor = {"left": "start", "center": "middle", "right": "end"}[it.ha]
            base = {"bottom": "text-after-edge", "center": "central", "top": "hanging"}[it.va]
            out.append(
                _text(
                    x,
                    y - (2 if it.va == "bottom" else 0),
                    it.text,
                    it.size,
                    anchor=anchor,
                    baseline=base,
                )
            )
    if ax.title:
        gap = _title_gap(ax)
        out.append(
            _text(
                0.5 * (fr.x0 + fr.x1),
                fr.y0 - gap,
                ax.title,
                ax.title_size,
                anchor="middle",
                baseline="text-after-edge",
            )
        )
    if ax.xlabel:
        out.append(
            _text(
                0.5 * (fr.x0 + fr.x1),
                fr.y1 + tick + 1.3 * _px(ts) + 1.2 * _px(ax.label_size),
                ax.xlabel,
                ax.label_size,
                anchor="middle",
            )
        )
    if ax.ylabel:
        x = fr.x0 - tick - 6 - widest - 0.4 * _px(ax.label_size)
        out.append(
            _text(x, 0.5 * (fr.y0 + fr.y1), ax.ylabel, ax.label_size, anchor="middle", rotate=True)
        )
    out.append(_legend(ax, fr, W))
    return "".join(out)


def _title_gap(ax: Axes) -> float:
    """Pixels between a panel's top and its title's last line: more above text at its top."""
    above = max(
        (it.size for it in ax.items if isinstance(it, Text) and it.y_axes and it.y >= 1.0),
        default=0.0,
    )
    return 6 + (1.3 * _px(above) if above else 0)


def to_svg(fig: Figure) -> str:
    """The SVG document of ``fig`` (module docstring)."""
    W, H = fig.width * DPI, fig.height * DPI
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{round(W)}" height="{round(H)}" '
        f'viewBox="0 0 {_f(W)} {_f(H)}" font-family="{FONT}">',
        f'<rect width="{_f(W)}" height="{_f(H)}" fill="#fff"/>',
    ]
    if fig.title:  # above the highest panel title (a title of several lines reaches up)
        y = 0.02 * H + _px(fig.title_size)
        for ax in fig.axes:
            if ax.title:
                lines = ax.title.count("\n") + 1
                top = (1 - ax.box[3]) * H - _title_gap(ax) - lines * 1.2 * _px(ax.title_size)
                y = min(y, top - 2)
        out.append(
            _text(
                W / 2,
                max(y, 1.05 * _px(fig.title_size)),
                fig.title,
                fig.title_size,
                anchor="middle",
            )
        )
    for k, ax in enumerate(fig.axes):
        out.append(_panel(ax, k, W, H))
    for x, y, s, size in fig.notes:
        out.append(_text(x * W, (1 - y) * H, s, size, anchor="middle", color="#4d4d4d"))
    out.append("</svg>\n")
    return "".join(out)


def svg_size(text: str | bytes) -> tuple[int, int] | None:
    """(width, height) in pixels of an SVG document (its root element's width and height,
    px or pt); None if ``text`` holds no ``<svg`` element near its start or no size."""
    head = text[:2000].decode("utf-8", "replace") if isinstance(text, bytes) else text[:2000]
    tag = re.search(r"<svg\b[^>]*>", head)
    if tag is None:
        return None
    size = []
    for key in ("width", "height"):
        m = re.search(rf'\s{key}="([0-9.]+)(px|pt)?"', tag.group(0))
        if m is None:
            return None
        size.append(round(float(m.group(1)) * (DPI / 72.0 if m.group(2) == "pt" else 1.0)))
    return size[0], size[1]
