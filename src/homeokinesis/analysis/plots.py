"""Figures of a run, drawn from its logs on disk (paper Figs. 6-8, plus sensors and motors).

Matplotlib is imported here only, and used through its object API on the Agg canvas, so
making plots never touches pyplot's global state or needs a display.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import matplotlib as mpl
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from homeokinesis.analysis.cache import read_columns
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
#: column of a 10-inch axis at DPI, which looks the same as every point and draws 5x faster.
ENVELOPE_POINTS = 4_000
DPI = 100
#: zlib level of the PNG files (1 fastest, 9 smallest).
PNG_COMPRESSION = 1
#: Agg draws long, dense paths in pieces of this many segments: one long zigzag path (a
#: motor flipping sign every step) is several times slower to rasterise in one piece.
AGG_CHUNKSIZE = 1_000


def make_plots(run_dir: str | Path) -> list[Path]:
    """Write the run's figures into ``run_dir/plots/``.

    Figures 6 and 7 need the params stream; figure 8 needs the snake observables
    (``center_x``, ``center_y``, ``altitude_max``, ``altitude_min``). A figure whose data
    are missing is skipped.

    Returns:
        Paths of the PNG files written.
    """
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

    written = [_sensors_motors(out_dir, p, steps, x, y)]
    par = read_columns(run_dir, "params") if has_stream(run_dir, "params") else None
    if par is not None:
        written.append(_parameters(out_dir, p, par))
    if par is not None and set(_param_columns(p, ns, nm)) <= set(par):
        C, A = agent_matrix(par, p, "C", nm, ns), agent_matrix(par, p, "A", ns, nm)
        written.append(_figure6(out_dir, p, par["step"], C, A, onset))
        written.append(_figure7(out_dir, p, par["step"], C, A, meta))
    if snake and track_agents:
        written.append(_figure8(out_dir, p, steps, sig, track_agents))
    from homeokinesis.analysis.metrics import _entry

    entry = _entry(first)
    if entry is not None and entry.plots is not None:
        written += entry.resolve("plots")(out_dir, first, run_dir, meta)
    return written


_PARAM = re.compile(r"(?P<name>.+?)(?P<i>\d+)(?:_(?P<j>\d+))?")


def _parameters(out_dir: Path, p: str, par: dict[str, np.ndarray]) -> Path:
    """Every matrix and vector the controller logged (its params(), whatever the rule),
    one panel each, every entry over the run."""
    groups: dict[str, list[str]] = {}
    for col in par:
        if col.startswith(f"{p}/") and (m := _PARAM.fullmatch(col[len(p) + 1 :])):
            groups.setdefault(m.group("name"), []).append(col)
    ps = par["step"]
    ncols = 2
    nrows = max(1, math.ceil(len(groups) / ncols))
    fig = _new(nrows, ncols, (12, 2.6 * nrows + 0.6), top=1 - 0.5 / (2.6 * nrows + 0.6))
    axes = fig.axes
    for ax, (name, cols) in zip(axes, groups.items()):
        k = _stride(len(ps), MAX_POINTS // max(1, len(cols)) or 1)
        for c in cols:
            ax.plot(ps[::k], par[c][::k], lw=0.6)
        ax.set_title(f"{name} ({len(cols)} entries)", fontsize=9)
        ax.set_xlabel("step", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes[len(groups) :]:
        ax.set_visible(False)
    fig.suptitle(f"{p}: the controller's parameters (params())", fontsize=10)
    return _save(fig, out_dir / "parameters.png")


def _param_columns(p: str, ns: int, nm: int) -> list[str]:
    cols = [f"{p}/C{i}_{j}" for i in range(nm) for j in range(ns)]
    return cols + [f"{p}/A{i}_{j}" for i in range(ns) for j in range(nm)]


def _new(nrows: int, ncols: int, size: tuple[float, float], **margins: float) -> Figure:
    # fixed margins: constrained layout measures every text and took half the drawing time
    fig = Figure(figsize=size, dpi=DPI)
    FigureCanvasAgg(fig)
    grid = {"left": 0.08, "right": 0.98, "bottom": 0.12, "top": 0.86, "wspace": 0.22}
    grid.update(hspace=0.45, **margins)
    fig.subplots(nrows, ncols, squeeze=False, gridspec_kw=grid)
    # at most 5 tick intervals along x and 4 along y (Matplotlib's default steps, so still
    # round numbers): ticks are most of the drawing time (see the README's Speed section)
    for ax in fig.axes:
        ax.locator_params(axis="x", nbins=5)
        ax.locator_params(axis="y", nbins=4)
    return fig


def _save(fig: Figure, path: Path) -> Path:
    """Draw ``fig`` on its Agg canvas and write it as an RGB PNG (what ``fig.savefig``
    draws, without the alpha channel of an opaque figure, compressed at PNG_COMPRESSION:
    zlib's level 6 took longer than drawing some figures, for files 5-10% smaller)."""
    from PIL import Image, PngImagePlugin

    with mpl.rc_context({"agg.path.chunksize": AGG_CHUNKSIZE}):
        fig.canvas.draw()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
    info = PngImagePlugin.PngInfo()
    info.add_text("Software", f"Matplotlib version{mpl.__version__}, https://matplotlib.org/")
    Image.fromarray(rgb).save(
        path, format="png", compress_level=PNG_COMPRESSION, dpi=(DPI, DPI), pnginfo=info
    )
    return path


_SUBSCRIPTS = str.maketrans("0123456789", "₀₁₂₃₄₅₆₇₈₉")


def _sub(name: str, *index: int) -> str:
    """A label with Unicode subscripts, ``_sub("A", 1, 0)`` = A₁,₀: mathtext ($A_{1,0}$)
    parses each label anew in every process, about 15 ms a label."""
    return name + ",".join(str(i) for i in index).translate(_SUBSCRIPTS)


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


def _series(ax, t: np.ndarray, v: np.ndarray, color: str, *, label: str, lw: float = 0.5):
    """Draw the series ``v`` over ``t``, both (T,); a long one as the band between the min
    and the max of each bin of :func:`_envelope`, filled and outlined with a ``lw`` line
    (it looks like the envelope's zigzag drawn as a line, which Agg strokes 4x slower).

    Returns:
        Its legend entry: the line drawn, or a line of the band's colour and ``label``.
    """
    tt, vv = _envelope(t, v)
    if vv is v:
        return ax.plot(t, v, color=color, lw=lw, label=label)[0]
    ax.fill_between(tt[::2], vv[::2], vv[1::2], color=color, lw=lw)
    return Line2D([], [], color=color, lw=lw, label=label)


def _sensors_motors(out_dir: Path, p: str, steps, x, y) -> Path:
    fig = _new(2, 1, (10, 6), bottom=0.09, top=0.94)
    top, bottom = fig.axes
    for ax, v, name in ((top, x, "x"), (bottom, y, "y")):
        handles = [
            _series(ax, steps, v[:, i], f"C{i}", label=_sub(name, i)) for i in range(v.shape[1])
        ]
        ncols = min(6, max(1, len(handles)))
        ax.legend(handles=handles, loc="upper right", fontsize="small", ncols=ncols)
    top.set(title=f"{p}: sensors", ylabel="sensor value (robot units)")
    bottom.set(title=f"{p}: motors", xlabel="control step", ylabel="motor value, in [-1, 1]")
    return _save(fig, out_dir / "sensors_motors.png")


def _figure6(out_dir: Path, p: str, ps, C, A, onset) -> Path:
    end = FIG6_STEPS if onset is None else max(FIG6_STEPS, onset + FIG6_AFTER_ONSET)
    end = min(end, FIG6_MAX_STEPS)
    rows = ps < ps[0] + end if len(ps) else ps.astype(bool)
    t = ps[rows]
    fig = _new(1, 2, (11, 4))
    left, right = fig.axes
    for i in range(A.shape[1]):
        left.plot(t, A[rows, i, 0], lw=0.8, label=_sub("A", i, 0))
    for j in range(C.shape[2]):
        right.plot(t, C[rows, 0, j], lw=0.8, label=_sub("C", 0, j))
    left.set(title=f"{p}: world model, column of motor 0", ylabel="Aᵢ,₀ (dimensionless)")
    right.set(title=f"{p}: controller, row of motor 0", ylabel="C₀,ⱼ (dimensionless)")
    for ax in fig.axes:
        if onset is not None:
            ax.axvline(onset, color="grey", ls=":", lw=1, label=f"motion onset ({onset})")
        ax.set_xlabel("control step")
        ax.legend(loc="upper left", fontsize="small")
    fig.suptitle("Fig. 6: parameters of joint 0 in the initial phase")
    return _save(fig, out_dir / "figure6.png")


def _figure7(out_dir: Path, p: str, ps, C, A, meta) -> Path:
    joints = sorted({min(j, C.shape[1] - 1) for j in (1, 2)})
    rows = ps >= ps[-1] - FIG7_STEPS if len(ps) else ps.astype(bool)
    every = max(1, FIG7_EVERY // int(meta.get("param_log_every", 1) or 1))
    idx = np.flatnonzero(rows)[::every]
    t = ps[idx]
    fig = _new(len(joints), 2, (11, 3.5 * len(joints)), top=0.9, bottom=0.08)
    axes = np.array(fig.axes).reshape(len(joints), 2)
    for (left, right), i in zip(axes, joints):
        a_row = min(i, A.shape[1] - 1)
        for j in range(A.shape[2]):
            left.plot(t, A[idx, a_row, j], lw=0.8, label=_sub("A", a_row, j))
        for j in range(C.shape[2]):
            right.plot(t, C[idx, i, j], lw=0.8, label=_sub("C", i, j))
        left.set(title=f"{p}: world model, row of joint {a_row}", ylabel="Aᵢⱼ (dimensionless)")
        right.set(title=f"{p}: controller, row of joint {i}", ylabel="Cᵢⱼ (dimensionless)")
        for ax in (left, right):
            ax.set_xlabel("control step")
            ax.legend(loc="upper right", fontsize="small", ncols=2)
    fig.suptitle(f"Fig. 7: parameters late in the run (every {FIG7_EVERY}th step)")
    return _save(fig, out_dir / "figure7.png")


def _figure8(out_dir: Path, p: str, steps, sig, track_agents: list[str]) -> Path:
    fig = _new(1, 2, (12, 5))
    left, right = fig.axes
    s = slice(None, None, _stride(len(steps)))
    for q in track_agents:
        cx, cy = sig[f"{q}/center_x"], sig[f"{q}/center_y"]
        (line,) = left.plot(cx[s], cy[s], lw=0.6, label=f"{q} centre")
        left.plot(cx[0], cy[0], "o", color=line.get_color(), ms=7, mec="k", label=f"{q} start")
    left.set(
        title="centre projected on the plane",
        xlabel="x (m)",
        ylabel="y (m)",
        aspect="equal",
        adjustable="datalim",
    )
    left.legend(loc="upper left", fontsize="small")

    last = int(steps[-1])
    start = (
        FIG8_START
        if last >= FIG8_START + FIG8_WINDOW - 1
        else max(int(steps[0]), last - FIG8_WINDOW + 1)
    )
    rows = (steps >= start) & (steps < start + FIG8_WINDOW)
    right.plot(steps[rows], sig[f"{p}/altitude_max"][rows], lw=0.8, label="max (highest segment)")
    right.plot(steps[rows], sig[f"{p}/altitude_min"][rows], lw=0.8, label="min (lowest segment)")
    right.axhline(JUMP_THRESHOLD, color="k", ls="--", lw=1, label=f"{JUMP_THRESHOLD} m (jump)")
    right.set(
        title=f"{p}: segment centre altitudes",
        xlabel="control step",
        ylabel="altitude (m)",
    )
    right.legend(loc="upper right", fontsize="small")
    fig.suptitle("Fig. 8: motion of the snake")
    return _save(fig, out_dir / "figure8.png")
