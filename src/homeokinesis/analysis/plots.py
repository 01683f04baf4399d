"""Figures of a run, drawn from its logs on disk (paper Figs. 6-8, plus sensors and motors).

Each figure is described as data (:mod:`homeokinesis.analysis.figure`) and written as SVG
by our own writer (no Matplotlib in a run), or as PNG or PDF through Matplotlib on demand
(``make_plots(run_dir, fmt="png")``, ``homeokinesis plot DIR --format png``).
"""

from __future__ import annotations

import json
import math
import re
import warnings
from pathlib import Path

import numpy as np

from homeokinesis.analysis.cache import read_columns
from homeokinesis.analysis.figure import (
    DPI,
    FORMATS,
    LEGEND_ROWS,
    Axes,
    Entry,
    Figure,
    Rule,
    Span,
    Text,
    colour,
    nice_ticks,
    right_legend_width,
    save,
    sub,
)
from homeokinesis.analysis.logs import (
    agent_matrix,
    agent_vectors,
    has_stream,
    read_meta,
    stream_columns,
)
from homeokinesis.analysis.metrics import (
    JUMP_THRESHOLD,
    SNAKE_OBSERVABLES,
    agent_shape,
    joint_speed,
    motion_onset_step,
    speed_scale,
)

#: Figure 6 spans the first FIG6_STEPS steps, or onset + FIG6_AFTER_ONSET if that is later,
#: at most FIG6_MAX_STEPS.
FIG6_STEPS = 5_000
FIG6_AFTER_ONSET = 2_000
FIG6_MAX_STEPS = 20_000
#: Figure 7 spans the last FIG7_STEPS steps, plotting every FIG7_EVERY-th step's value.
FIG7_STEPS = 50_000
FIG7_EVERY = 100
#: Figure 8 (right) shows altitudes over FIG8_WINDOW steps from FIG8_START (paper: 60000).
FIG8_START = 60_000
FIG8_WINDOW = 5_000
#: Most points drawn per line of a long 2-D track (every k-th row).
MAX_POINTS = 20_000
#: Most points per line of a long time series, drawn as a min/max envelope: 2 bins per pixel
#: column of a 10-inch axis at 100 pixels an inch, which looks the same as every point.
ENVELOPE_POINTS = 4_000
#: sensors_motors.png: each window shows WINDOW_STEPS control steps at full resolution,
#: at the run's start ("early"), around the motion onset ("onset"; the middle of the run
#: where none is known) and at its end ("late").
WINDOW_STEPS = 300
#: Bins of the parameter panels (a matrix entry's mean, a vector entry's min and max per
#: bin): a bin is 2-3 pixel columns.
ENVELOPE_BINS = 400
#: Bins of the whole-run rows of sensors_motors.png: a bin spans more than a period of
#: the snake's oscillation (about 100 steps) in a run of 20 000 steps, so that its min and
#: max trace the amplitude, not the phase.
RUN_BINS = 150
#: A parameter panel's y range leaves out the first START_FRACTION of its rows when they
#: reach beyond the rest of the run by more than OUTLIER_SPANS of the rest's range (DEP's
#: normmot is 1.5e12 at step 0, then about 1).
START_FRACTION = 0.01
OUTLIER_SPANS = 2.0


def make_plots(run_dir: str | Path, fmt: str | tuple[str, ...] = "svg") -> list[Path]:
    """Write the run's figures into ``run_dir/plots/`` as ``fmt`` files (one of
    :data:`~homeokinesis.analysis.figure.FORMATS`, or several; "svg" by default, drawn
    without Matplotlib).

    Figures 6 and 7 need the params stream; figure 8 needs the snake observables
    (``center_x``, ``center_y``, ``altitude_max``, ``altitude_min``). A figure whose data
    are missing is skipped.

    Returns:
        Paths of the files written.
    """
    formats = (fmt,) if isinstance(fmt, str) else tuple(fmt)
    for f in formats:
        if f not in FORMATS:
            raise ValueError(f"figure format {f!r}: choose one of {', '.join(FORMATS)}")
    run_dir = Path(run_dir)
    meta = read_meta(run_dir)
    agents = meta.get("agents") or []
    if not agents:
        return []
    out_dir = run_dir / "plots"
    out_dir.mkdir(exist_ok=True)
    names = set(stream_columns(run_dir, "signals"))
    log_every = int(meta.get("log_every", 1) or 1)
    first = agents[0]
    p, (ns, nm) = first["prefix"], agent_shape(first, sorted(names))

    track_agents = [
        a["prefix"]
        for a in agents
        if all(f"{a['prefix']}/{o}" in names for o in ("center_x", "center_y"))
    ]
    alt = [f"{p}/{o}" for o in SNAKE_OBSERVABLES]
    wanted = [f"{p}/x{i}" for i in range(ns)] + [f"{p}/y{i}" for i in range(nm)]
    wanted += [c for c in alt if c in names]
    wanted += [f"{q}/center_{c}" for q in track_agents for c in "xy"]
    sig = read_columns(run_dir, "signals", wanted)
    steps = sig["step"]
    x, y = agent_vectors(sig, p, "x", ns), agent_vectors(sig, p, "y", nm)
    snake = all(c in sig for c in alt)
    speed = joint_speed(x, speed_scale(run_dir, log_every)) if snake else None
    onset = motion_onset_step(steps, speed, log_every) if snake else None

    if onset is None:
        onset = _metrics_onset(run_dir, p)
    sensors, motors = (
        _names(first, "sensor_names", "x", ns),
        _names(first, "channel_names", "y", nm),
    )
    figures = {"sensors_motors": _sensors_motors(p, steps, x, y, sensors, motors, onset)}
    par = read_columns(run_dir, "params") if has_stream(run_dir, "params") else None
    if par is not None:
        figures["parameters"] = _parameters(p, par)
    if par is not None and set(_param_columns(p, ns, nm)) <= set(par):
        C, A = agent_matrix(par, p, "C", nm, ns), agent_matrix(par, p, "A", ns, nm)
        figures["figure6"] = _figure6(p, par["step"], C, A, onset, sensors, motors)
        figures["figure7"] = _figure7(p, par["step"], C, A, meta, sensors, motors)
    if snake and track_agents:
        figures["figure8"] = _figure8(p, steps, sig, track_agents)
    from homeokinesis.analysis.metrics.run import _entry

    entry = _entry(first)
    if entry is not None and entry.plots is not None:
        figures.update(entry.resolve("plots")(first, run_dir, meta))
    return [save(fig, out_dir / f"{name}.{f}", f) for f in formats for name, fig in figures.items()]


def _names(agent: dict, key: str, symbol: str, n: int) -> list[str]:
    """The agent's ``n`` channel names from meta.json (``sensor_names``, ``channel_names``),
    else ``x₀``, ``x₁``, ... (``symbol`` with subscripts)."""
    names = agent.get(key)
    if isinstance(names, list) and len(names) == n:
        return [str(v) for v in names]
    return [sub(symbol, i) for i in range(n)]


def _metrics_onset(run_dir: Path, p: str) -> int | None:
    """The onset step metrics.json gives the agent ``p`` (``motion_onset_step``, or any
    ``*onset_step`` such as the stamper's ``oscillation_onset_step``), if any."""
    try:
        metrics = json.loads((run_dir / "metrics.json").read_text())
    except (OSError, ValueError):
        return None
    agent = (metrics.get("agents") or {}).get(p, metrics)
    if not isinstance(agent, dict):
        return None
    keys = ["motion_onset_step", *sorted(k for k in agent if k.endswith("onset_step"))]
    for k in keys:
        v = agent.get(k)
        if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
            return int(v)
    return None


_PARAM = re.compile(r"(?P<name>.+?)(?P<i>\d+)(?:_(?P<j>\d+))?")


def _parameters(p: str, par: dict[str, np.ndarray]) -> Figure:
    """Every matrix and vector the controller logged (its params(), whatever the rule),
    one panel each: a matrix's entries' means per bin (its diagonal in colour, the rest
    grey), a vector's entries' min and max per bin, and a y range that leaves out a
    start-up outlier (see :func:`_robust_limits`)."""
    groups: dict[str, list[tuple[str, int, int | None]]] = {}
    for col in par:
        if col.startswith(f"{p}/") and (m := _PARAM.fullmatch(col[len(p) + 1 :])):
            j = m.group("j")
            groups.setdefault(m.group("name"), []).append(
                (col, int(m.group("i")), None if j is None else int(j))
            )
    ps = par["step"]
    ncols = 2
    nrows = max(1, math.ceil(len(groups) / ncols))
    height = 3.0 * nrows + 0.8
    fig = Figure(
        12.5,
        height,
        title=f"{p}: the controller's parameters (params()) per bin of {_bin_steps(ps)} "
        "control steps: a matrix's entries' means, a vector's entries' min and max",
        title_size=11,
    )
    panels = fig.grid(
        nrows,
        ncols,
        top=1 - 0.75 / height,
        bottom=0.55 / height,
        left=0.07,
        right=0.885,
        wspace=0.45,
        hspace=0.8,
    )
    fig.axes = panels[: len(groups)]
    for ax, (name, cols) in zip(panels, groups.items()):
        values = np.column_stack([par[c] for c, _, _ in cols]).astype(np.float64)
        lims, note = _robust_limits(ps, values)
        matrix = any(j is not None for _, _, j in cols)
        if matrix:  # many entries: each one's mean per bin, the diagonal's in colour
            t, mean = _bin_reduce(ps, values, np.nanmean)
            n_diag = sum(i == j for _, i, j in cols)
            off = [k for k, (_c, i, j) in enumerate(cols) if i != j]
            if off:  # one line broken by NaNs: a body of 40 motors has 1560 such entries
                gaps = np.full((1, len(off)), np.nan)
                ys = np.concatenate((mean[:, off], gaps)).T.ravel()
                xs = np.tile(np.append(t, np.nan), len(off))
                ax.line(xs, ys, "#8c8c8c", width=0.5)
            for k, (_c, i, j) in enumerate(cols):
                if i == j:
                    ax.line(t, mean[:, k], colour(i, n_diag), width=0.9)
            what = "diagonal in colour"
        else:  # a vector: each entry's min and max per bin, which a mean would hide (DEP's
            # h follows the motors from step to step)
            t, lo = _bin_reduce(ps, values, np.nanmin)
            _, hi = _bin_reduce(ps, values, np.nanmax)
            for k, (_c, i, _j) in enumerate(cols):
                c = colour(k, len(cols))
                ax.line(t, hi[:, k], c, width=0.7, label=sub(name, i))
                ax.line(t, lo[:, k], c, width=0.7)
            what = "min, max per bin"
            if len(ax.legend) > 2 * LEGEND_ROWS:
                ax.legend = []
        ax.ylim = lims
        title = f"{name} ({len(cols)} entries; {what})"
        ax.title = f"{title}\n{note}" if note else title
        ax.xlabel, ax.ylabel = "control step", f"{name} entries"
    return fig


def _bin_steps(t: np.ndarray, bins: int = ENVELOPE_BINS) -> int:
    """Control steps per bin of :func:`_bin_reduce` into ``bins`` over the steps ``t``."""
    if len(t) < 2:
        return 1
    k = math.ceil(len(t) / bins)
    return max(1, round(float(t[-1] - t[0]) / (len(t) - 1) * k))


def _bin_reduce(t: np.ndarray, v: np.ndarray, fn=np.nanmin, bins: int = ENVELOPE_BINS):
    """``fn`` (np.nanmin, np.nanmax, np.nanmean) of each bin of consecutive rows of ``v``,
    (T,) or (T, k), at the bin's first step; at most ``bins`` bins, the rows themselves
    where there are fewer. A bin of only non-finite values gives NaN.

    Returns:
        (t of each bin (B,), the reduced values (B,) or (B, k)).
    """
    n = len(v)
    finite = np.isfinite(v)
    if not finite.all():
        v = np.where(finite, v, np.nan)
    if n <= bins:
        return t, v
    k = math.ceil(n / bins)
    whole = n // k  # bins of k rows; the rest (fewer rows) is the last bin
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN bin is NaN: fine
        out = fn(v[: whole * k].reshape(whole, k, *v.shape[1:]), axis=1)
        if whole * k < n:
            out = np.concatenate((out, fn(v[whole * k :], axis=0, keepdims=True)))
    return t[::k], out


def _robust_limits(t: np.ndarray, v: np.ndarray) -> tuple[tuple[float, float] | None, str]:
    """A y range for the values ``v`` (T, k) over steps ``t`` and a note for the panel.

    The range spans every finite value, with a 5% margin, unless the first
    START_FRACTION of the rows reaches beyond the rest by more than OUTLIER_SPANS of the
    rest's range: then it spans the rest, and the note gives the largest value left out
    and its step. A constant panel gets a range around its value and says so.
    """
    finite = np.isfinite(v)
    if not finite.any():
        return None, "no finite value"
    head = max(1, math.ceil(len(v) * START_FRACTION)) if len(v) > 10 else 0
    rest = v[head:][finite[head:]]
    allv = v[finite]
    lo, hi = float(allv.min()), float(allv.max())
    note = ""
    if rest.size:
        rlo, rhi = float(rest.min()), float(rest.max())
        span = max(rhi - rlo, 1e-12 * max(abs(rlo), abs(rhi), 1.0))
        if lo < rlo - OUTLIER_SPANS * span or hi > rhi + OUTLIER_SPANS * span:
            headv = np.where(finite[:head], v[:head], 0.0)
            row, col = np.unravel_index(np.argmax(np.abs(headv)), headv.shape)
            note = f"off scale: {v[row, col]:.3g} at step {int(t[row])}"
            lo, hi = rlo, rhi
    if hi == lo:
        pad = max(abs(lo) * 0.1, 0.05)
        every = "every entry" if v.shape[1] > 1 else "the entry"
        const = f"{every} {lo:.4g} throughout" if np.ptp(allv) == 0 else ""
        return (lo - pad, hi + pad), "; ".join(x for x in (note, const) if x)
    if np.all(np.ptp(np.where(finite, v, v[0]), axis=0) == 0):
        note = "; ".join(x for x in (note, "every entry constant") if x)
    margin = 0.05 * (hi - lo)
    return (lo - margin, hi + margin), note


#: Most entries of a legend below an axes (two rows of LEGEND_BELOW_COLUMNS); an axes
#: with more lines says in its title how its colours run instead.
LEGEND_BELOW_COLUMNS = 7


def _legend_below(ax: Axes, ncols: int | None = None, extra: tuple[Entry, ...] = ()) -> None:
    """Put ``ax``'s legend under it (below its x label), outside the data, then the
    ``extra`` entries (an onset line, say); with more channel entries than fit in two rows,
    the first and the last channel and how the colours run between them (from blue to red
    with the index, see :func:`~homeokinesis.analysis.figure.colour`)."""
    n = len(ax.legend)
    ax.legend_at = "below"
    if n > 2 * LEGEND_BELOW_COLUMNS:
        first, last = ax.legend[0], ax.legend[-1]
        between = Entry(f"... {n - 2} more (blue to red) ...", "none")
        ax.legend = [first, between, last, *extra]
        ax.legend_cols = len(ax.legend)
        return
    ax.legend += extra
    ax.legend_cols = max(1, ncols or min(LEGEND_BELOW_COLUMNS, len(ax.legend)))


def _param_columns(p: str, ns: int, nm: int) -> list[str]:
    cols = [f"{p}/C{i}_{j}" for i in range(nm) for j in range(ns)]
    return cols + [f"{p}/A{i}_{j}" for i in range(ns) for j in range(nm)]


def _stride(n: int, most: int = MAX_POINTS) -> int:
    return max(1, math.ceil(n / most))


def _envelope(t: np.ndarray, v: np.ndarray, most: int = ENVELOPE_POINTS):
    """At most ``most`` points that keep the look of a long series: the min and max of each
    bin of consecutive rows, at the bin's first step. Plain striding would alias a signal
    that flips sign every step into a constant."""
    n = len(v)
    if n <= most:
        return t, v
    k = math.ceil(n / (most // 2))
    bins = math.ceil(n / k)
    padded = np.concatenate((v, np.full(bins * k - n, v[-1]))).reshape(bins, k)
    lo, hi = np.nanmin(padded, axis=1), np.nanmax(padded, axis=1)
    return np.repeat(t[::k], 2), np.column_stack((lo, hi)).ravel()


def _series(ax: Axes, t: np.ndarray, v: np.ndarray, color: str, *, label: str, lw: float = 0.5):
    """Draw the series ``v`` over ``t``, both (T,), with its legend entry ``label``; a long
    one as the band between the min and the max of each bin of :func:`_envelope`."""
    tt, vv = _envelope(t, v)
    if vv is v:
        ax.line(t, v, color, width=lw, label=label)
        return
    ax.band(tt[::2], vv[::2], vv[1::2], color)
    ax.legend.append(Entry(label, color))


def windows(steps: np.ndarray, onset: int | None, width: int = WINDOW_STEPS):
    """The three windows of sensors_motors.png over the logged ``steps`` (T,):
    ``[(label, first step, end step)]`` for early, onset and late, each ``width`` control
    steps (the whole run, once, where it is shorter than three windows)."""
    if not len(steps):
        return []
    first, last = int(steps[0]), int(steps[-1]) + 1
    if last - first <= 3 * width:
        return [("whole run", first, last)]
    early, late = "early", "late"
    mid, label = (first + last) // 2, "middle (no onset found)"
    if onset is not None and first <= onset < last:
        if onset < first + width:  # the early window shows it: the middle one is free
            early, label = f"early (onset at step {onset})", "middle"
        elif onset >= last - width:
            late, label = f"late (onset at step {onset})", "middle"
        else:
            mid, label = onset, f"onset (step {onset})"
    a = min(max(first + width, mid - width // 2), last - 2 * width)
    return [(early, first, first + width), (label, a, a + width), (late, last - width, last)]


def _sensors_motors(
    p: str,
    steps: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    sensors: list[str],
    motors: list[str],
    onset: int | None,
) -> Figure:
    """Sensors ``x`` (T, ns) and motors ``y`` (T, nm): a row each of short windows at full
    resolution (:func:`windows`), then a row each of every channel's min and max per bin
    over the whole run, the windows shaded; legends right of the rows, with the channel
    names of meta.json."""
    wins = windows(steps, onset)
    # the figure as wide as its legends need (their columns' widths from the names)
    # inches, with the gap to the panel (1 % of its width)
    legend = (max(right_legend_width(sensors), right_legend_width(motors)) + 12.0) / DPI
    width = 11.5 + legend
    fig = Figure(
        width, 9.5, title=f"{p}: sensors and motors (above: three windows at full resolution)"
    )
    right = 1 - (0.25 + legend) / width
    rows = fig.grid(4, 1, left=0.65 / width, right=right, bottom=0.065, top=0.91, hspace=0.62)
    kinds = (
        ("sensors", x, sensors, "sensor value (robot units)"),
        ("motors", y, motors, "motor value, in [-1, 1]"),
    )
    # the windows side by side in one panel: window k drawn at x = step + shift[k], a gap
    # between them
    gap = 0.04 * sum(b - a for _, a, b in wins)
    shift, x0 = [], 0.0
    for _, a, b in wins:
        shift.append(x0 - a)
        x0 += b - a + gap
    for row, (what, v, names, ylabel) in enumerate(kinds):
        colours = [colour(i, len(names)) for i in range(len(names))]
        ax = rows[row]
        ticks = []
        for k, (label, a, b) in enumerate(wins):
            sel = slice(*np.searchsorted(steps, (a, b)))
            for i in range(v.shape[1]):
                ax.line(
                    steps[sel] + shift[k],
                    v[sel, i],
                    colours[i],
                    width=0.8,
                    label=names[i] if k == 0 else None,
                )
            if k:
                ax.add(Span(a + shift[k] - gap, a + shift[k], "#e0e0e0"))
            ax.add(
                Text((a + b - 1) / 2 + shift[k], 1.02, f"{label}: steps {a}-{b - 1}", 9, "center")
            )
            # round steps inside the window, two or three
            inside = [t for t, _ in nice_ticks(a, b - 1, 3) if a < t < b - 1]
            ticks += [(t + shift[k], f"{t:.0f}") for t in inside]
        ax.xticks = ticks
        ax.xlim = (0.0, x0 - gap)
        ax.ylabel, ax.xlabel = ylabel, "control step"
        ax.legend_title = what
        ax = rows[2 + row]
        t, lo = _bin_reduce(steps, v, np.nanmin, RUN_BINS)
        _, hi = _bin_reduce(steps, v, np.nanmax, RUN_BINS)
        # one line a channel: along its max, a break, back along its min
        xs = np.concatenate((t, [np.nan], t[::-1]))
        for i in range(v.shape[1]):
            ys = np.concatenate((hi[:, i], [np.nan], lo[::-1, i]))
            ax.line(xs, ys, colours[i], width=0.7)
        for _label, a, b in wins if len(wins) > 1 else ():
            ax.add(Span(a, b, "#999999", 0.3))
        ax.title = f"{what}, whole run: min and max per {_bin_steps(steps, RUN_BINS)} steps" + (
            " (shaded: the windows)" if len(wins) > 1 else ""
        )
        ax.ylabel, ax.xlabel = ylabel, "control step"
        ax.xbins = 6
        if len(steps):
            ax.xlim = (float(steps[0]), float(steps[-1]))
    return fig


def _figure6(p: str, ps, C, A, onset, sensors, motors) -> Figure:
    end = FIG6_STEPS if onset is None else max(FIG6_STEPS, onset + FIG6_AFTER_ONSET)
    end = min(end, FIG6_MAX_STEPS)
    rows = ps < ps[0] + end if len(ps) else ps.astype(bool)
    t = ps[rows]
    fig = Figure(11, 4.4, title="Fig. 6: parameters of joint 0 in the initial phase")
    left, right = fig.grid(1, 2, bottom=0.3, top=0.84, label_size=10, tick_size=10)
    for i in range(A.shape[1]):
        left.line(t, A[rows, i, 0], colour(i, A.shape[1]), label=sub("A", i, 0))
    for j in range(C.shape[2]):
        right.line(t, C[rows, 0, j], colour(j, C.shape[2]), label=sub("C", 0, j))
    left.title = f"{p}: world model, column of motor 0 ({motors[0]})"
    left.ylabel = "Aᵢ,₀ (dimensionless)"
    right.title = f"{p}: controller, row of motor 0 ({motors[0]})"
    right.ylabel = "C₀,ⱼ (dimensionless)"
    for ax in (left, right):
        ax.title_size = 12
        extra = ()
        if onset is not None:
            ax.add(Rule(onset, "x", "#808080", 1.0, "dotted"))
            extra = (Entry(f"onset (step {onset})", "#808080", "dotted"),)
        ax.xlabel = "control step"
        _legend_below(ax, extra=extra)
    fig.notes.append(
        (
            0.5,
            0.015,
            "i, j: sensors " + ", ".join(f"{i} {n}" for i, n in enumerate(sensors[:12])),
            8,
        )
    )
    return fig


def _figure7(p: str, ps, C, A, meta, sensors, motors) -> Figure:
    joints = sorted({min(j, C.shape[1] - 1) for j in (1, 2)})
    rows = ps >= ps[-1] - FIG7_STEPS if len(ps) else ps.astype(bool)
    every = max(1, FIG7_EVERY // int(meta.get("param_log_every", 1) or 1))
    idx = np.flatnonzero(rows)[::every]
    t = ps[idx]
    height = 3.6 * len(joints) + 0.6
    fig = Figure(
        11, height, title=f"Fig. 7: parameters late in the run (every {FIG7_EVERY}th step)"
    )
    panels = fig.grid(
        len(joints),
        2,
        top=1 - 0.75 / height,
        bottom=0.95 / height,
        hspace=0.62,
        label_size=10,
        tick_size=10,
        title_size=12,
    )
    for k, i in enumerate(joints):
        left, right = panels[2 * k], panels[2 * k + 1]
        a_row = min(i, A.shape[1] - 1)
        for j in range(A.shape[2]):
            left.line(t, A[idx, a_row, j], colour(j, A.shape[2]), label=sub("A", a_row, j))
        for j in range(C.shape[2]):
            right.line(t, C[idx, i, j], colour(j, C.shape[2]), label=sub("C", i, j))
        left.title = f"{p}: world model, row of sensor {a_row} ({sensors[a_row]})"
        left.ylabel = "Aᵢⱼ (dimensionless)"
        right.title = f"{p}: controller, row of motor {i} ({motors[i]})"
        right.ylabel = "Cᵢⱼ (dimensionless)"
        for ax in (left, right):
            ax.xlabel = "control step"
            _legend_below(ax)
    return fig


def _figure8(p: str, steps, sig, track_agents: list[str]) -> Figure:
    fig = Figure(11, 5.2, title="Fig. 8: motion of the snake")
    left, right = fig.grid(1, 2, bottom=0.25, top=0.87, label_size=10, tick_size=10, title_size=12)
    s = slice(None, None, _stride(len(steps)))
    for k, q in enumerate(track_agents):
        cx, cy = sig[f"{q}/center_x"], sig[f"{q}/center_y"]
        c = colour(k, 10)
        left.line(cx[s], cy[s], c, width=0.6, label=f"{q} centre")
        left.line(cx[:1], cy[:1], c, marker="o", label=f"{q} start")
    left.title = "centre projected on the plane"
    left.xlabel, left.ylabel = "x (m)", "y (m)"
    left.equal, left.xmargin = True, 0.05
    _legend_below(left, min(4, 2 * len(track_agents)))

    last = int(steps[-1])
    start = (
        FIG8_START
        if last >= FIG8_START + FIG8_WINDOW - 1
        else max(int(steps[0]), last - FIG8_WINDOW + 1)
    )
    rows = (steps >= start) & (steps < start + FIG8_WINDOW)
    right.line(
        steps[rows], sig[f"{p}/altitude_max"][rows], colour(0, 10), label="max (highest segment)"
    )
    right.line(
        steps[rows], sig[f"{p}/altitude_min"][rows], colour(1, 10), label="min (lowest segment)"
    )
    right.add(Rule(JUMP_THRESHOLD, "y", "#000000", 1.0, "dashed"))
    right.title = f"{p}: segment centre altitudes"
    right.xlabel, right.ylabel = "control step", "altitude (m)"
    _legend_below(right, 3, (Entry(f"{JUMP_THRESHOLD} m (jump)", "#000000", "dashed"),))
    return fig
