"""Metrics and figures of the rocking stamper (paper Section 3, Figures 2 and 3).

Computed from the files on disk. The run is split into phases at its scripted events
(``meta.json`` lists them): phase 0 is free space up to the first event, phase 1 runs
to the second event (the corner), phase 2 to the end (pulled back), and so on.

Rocking is measured on the two infrared sensors: the oscillation amplitude at step k
is half the peak-to-peak range of a sensor over the OSC_WINDOW_S window from step k,
the larger of the two sensors. The rays see the floor (and the walls) from the rocking
trunk, so the amplitude measures the body's motion, in [0, 1] whatever the wiring: the
stamper's activity and liveness are judged on it. Rows at which MuJoCo reset are left
out (compute_metrics), and a window across a reset is neither calm nor rocking.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from homeokinesis.analysis import behaviour as B
from homeokinesis.analysis.figure import Figure
from homeokinesis.analysis.logs import agent_matrix, agent_vectors

#: Window of the oscillation amplitude, s (100 control steps at 10 ms; about two periods
#: of the rocking).
OSC_WINDOW_S = 1.0
#: Amplitude (IR value units, values in [0, 1]) above which the body is said to rock.
OSC_THRESHOLD = 0.1

STAMPER_THRESHOLDS = {"OSC_WINDOW_S": OSC_WINDOW_S, "OSC_THRESHOLD": OSC_THRESHOLD}
#: Names of the phases in the metrics: before the first move, after it (the corner
#: scenario's corner), after the second (its pull back).
PHASE_LABELS = ("free", "corner", "back")


def window_amplitude(x: np.ndarray, window: int) -> np.ndarray:
    """Half the peak-to-peak range over each window start, max over channels: (T - w + 1,)."""
    if len(x) < window:
        return np.zeros(0)
    from numpy.lib.stride_tricks import sliding_window_view

    win = sliding_window_view(x, window, axis=0)  # (T - w + 1, n, w)
    return ((win.max(axis=-1) - win.min(axis=-1)) / 2).max(axis=-1)


def onset_in(amp: np.ndarray, start: int, stop: int, window: int) -> int | None:
    """The row after the phase's last calm window: from it every window inside the phase
    rocks (the last quiet row of the phase).

    Windows starting at r.. stop - window are considered (those wholly in the phase).
    None if the phase's last window is calm or the phase is shorter than a window.
    """
    last = stop - window
    if last < start:
        return None
    seg = amp[start : last + 1]
    calm = np.flatnonzero(seg <= OSC_THRESHOLD)
    if len(calm) == 0:
        return start
    if calm[-1] == len(seg) - 1:
        return None
    return start + int(calm[-1]) + 1


def sustained_onset_in(
    amp: np.ndarray, start: int, stop: int, window: int, stretch: int
) -> int | None:
    """First row r in [start, stop) from which every window inside the phase rocks for
    ``stretch`` windows (or up to the phase's last window, if fewer remain).

    None if there is none or the phase is shorter than a window.
    """
    last = stop - window
    if last < start:
        return None
    r = B.onset_row(np.nan_to_num(amp[start : last + 1], nan=-np.inf) > OSC_THRESHOLD, stretch)
    return None if r is None else start + r


def dominant_frequency(x: np.ndarray, dt: float) -> float | None:
    """Peak frequency (Hz) of the summed power spectra of the columns of x: (T, n)."""
    if len(x) < 16:
        return None
    xc = x - x.mean(axis=0)
    w = np.hanning(len(xc))[:, None]
    power = (np.abs(np.fft.rfft(xc * w, axis=0)) ** 2).sum(axis=1)
    freqs = np.fft.rfftfreq(len(xc), dt)
    power[0] = 0.0
    return float(freqs[int(np.argmax(power))])


def stamper_metric_columns(agent: dict, names: list[str]) -> list[str]:
    """The signal columns :func:`stamper_metrics` reads besides the generic ones."""
    return [f"{agent['prefix']}/{o}" for o in ("trunk_x", "trunk_y", "tilt_x", "tilt_y")]


def stamper_run_metrics(
    agent: dict, sig: dict, par: dict | None, meta: dict, run_dir: str | Path
) -> dict:
    """:func:`stamper_metrics` as the robot registry entry calls it."""
    return stamper_metrics(agent, sig, par, meta, int(meta.get("log_every", 1) or 1))


def stamper_metrics(agent: dict, sig: dict, par: dict | None, meta: dict, log_every: int) -> dict:
    """The stamper's metrics (see docs/stamper.md) for one agent of a run."""
    p = agent["prefix"]
    steps = sig["step"]
    dt = float(meta.get("control_interval") or 0.01) * log_every
    ns = int(agent["n_sensors"])
    x = agent_vectors(sig, p, "x", ns)
    window = max(1, round(OSC_WINDOW_S / dt))  # in logged rows
    amp = window_amplitude(x, window)
    segment = B.segments(sig)
    if segment is not None and len(amp):
        amp[segment[window - 1 :] != segment[: len(amp)]] = np.nan  # a window across a MuJoCo reset
    bounds = _phase_bounds(steps, meta)
    res: dict = {}
    onsets = []
    for a, b in bounds:
        r = onset_in(amp, a, b, window)
        onsets.append(None if r is None else int(steps[r]))
    stretch = B.stretch_windows(log_every)
    r_on = sustained_onset_in(amp, *bounds[0], window, stretch)
    res["oscillation_onset_step"] = None if r_on is None else int(steps[r_on])
    res["last_quiet_oscillation_step"] = onsets[0]
    res["phase_onsets"] = onsets
    rocking = np.nan_to_num(amp, nan=-np.inf) > OSC_THRESHOLD
    live = B.activity_metrics(steps, rocking, log_every)
    res["active_fraction"] = live["active_fraction"]
    res["end_active_fraction"] = live["end_active_fraction"]
    res["dead"] = live["dead"]
    event_steps = [int(steps[a]) for a, _ in bounds[1:]]
    for k, label in enumerate(PHASE_LABELS[1:], start=1):
        if k < len(bounds):
            a, b = bounds[k]
            r = onset_in(amp, a, b, window)
            stop = r if r is not None else min(b, len(amp))
            res[f"calm_steps_after_{label}"] = int(np.sum(amp[a:stop] <= OSC_THRESHOLD)) * log_every
            res[f"reonset_step_after_{label}"] = None if r is None else int(steps[r])
            res[f"reonset_delay_after_{label}"] = (
                None if r is None else int(steps[r]) - int(steps[a])
            )
    res["event_steps"] = event_steps
    tx, ty = sig.get(f"{p}/trunk_x"), sig.get(f"{p}/trunk_y")
    if tx is not None and ty is not None:
        # how far the robot travelled from where a move put it, by the end of that phase
        # (a robot that rocks itself out of the corner no longer sees the walls)
        for k, label in enumerate(PHASE_LABELS[1:], start=1):
            if k < len(bounds) and bounds[k][1] - bounds[k][0] > 1:
                a, b = bounds[k]
                res[f"distance_moved_after_{label}"] = float(
                    np.hypot(tx[b - 1] - tx[a], ty[b - 1] - ty[a])
                )

    # the rocking phase of free space: from the onset to the first event (or the end)
    a0, b0 = bounds[0]
    r0 = onset_in(amp, a0, b0, window)
    rock = slice(r0, b0) if r0 is not None else slice(0, 0)
    res["dominant_frequency"] = dominant_frequency(x[rock], dt) if r0 is not None else None
    res["rocking_amplitude"] = (
        float(np.median(amp[r0 : b0 - window + 1]))
        if r0 is not None and b0 - window + 1 > r0
        else None
    )
    for key in ("tilt_x", "tilt_y"):
        col = sig.get(f"{p}/{key}")
        if col is not None and r0 is not None:
            seg = col[rock]
            res[f"rocking_{key}_amplitude"] = float(
                (np.percentile(seg, 95) - np.percentile(seg, 5)) / 2
            )
    tx, ty = sig.get(f"{p}/trunk_x"), sig.get(f"{p}/trunk_y")
    if tx is not None and ty is not None and len(steps):
        xy = np.column_stack((tx, ty))
        res["displacement"] = float(np.hypot(*(xy[b0 - 1] - xy[a0])))
        res["displacement_whole_run"] = float(np.hypot(*(xy[-1] - xy[0])))
        # in free space only: the scripted moves are jumps of metres, not walking; a step
        # across a MuJoCo reset is none either
        d = np.hypot(*np.diff(xy[a0:b0], axis=0).T)
        if segment is not None:
            d = d[B.same_segment(segment[a0:b0], b0 - a0)]
        res["trunk_path_length"] = float(np.sum(d))
    char = agent.get("characterization") or {}
    res["eigenfrequency"] = char
    f = res["dominant_frequency"]
    eig = [v for k, v in char.items() if k.endswith("_hz") and v]
    res["frequency_ratio"] = (
        None
        if not f or not eig
        else float(min((f / e for e in eig), key=lambda r: abs(math.log(r))))
    )

    if par is not None and f"{p}/C0_0" in par and r0 is not None:
        nm = int(agent["n_motors"])
        ps = par["step"]
        C = agent_matrix(par, p, "C", nm, ns)
        h = agent_vectors(par, p, "h", nm)
        in_rock = (ps >= steps[r0]) & (ps < (steps[b0 - 1] + 1))
        if in_rock.any():
            Cm = C[in_rock].mean(axis=0)
            res["c_rocking_mean"] = Cm.tolist()
            if ns == 2:
                d = np.abs(Cm[:, 0] - Cm[:, 1])
                s = np.abs(Cm[:, 0] + Cm[:, 1])
                res["c_row_difference_share"] = (d / np.maximum(d + s, 1e-12)).tolist()
            rows = np.searchsorted(steps, ps[in_rock])
            xs = x[np.minimum(rows, len(x) - 1)]
            cx = np.einsum("tij,tj->ti", C[in_rock], xs)
            res["sensor_mean"] = xs.mean(axis=0).tolist()
            res["mean_Cx"] = cx.mean(axis=0).tolist()
            res["mean_h"] = h[in_rock].mean(axis=0).tolist()
            res["mean_z"] = (cx + h[in_rock]).mean(axis=0).tolist()
        early = ps < (steps[r0] if r0 is not None else ps[-1] + 1)
        res["c_abs_mean_first_100"] = float(np.abs(C[:10]).mean()) if len(C) else None
        res["c_abs_mean_at_onset"] = float(np.abs(C[early][-1]).mean()) if early.any() else None
    return res


def _phase_bounds(steps: np.ndarray, meta: dict) -> list[tuple[int, int]]:
    """Row ranges [a, b) of the phases between scripted events (move_body ones)."""
    events = sorted({int(e["step"]) for e in meta.get("events") or [] if e["kind"] == "move_body"})
    cuts = [int(np.searchsorted(steps, s)) for s in events if 0 < s <= int(steps[-1])]
    edges = [0, *cuts, len(steps)]
    return [(edges[i], edges[i + 1]) for i in range(len(edges) - 1)]


def stamper_plots(agent: dict, run_dir: Path, meta: dict) -> dict[str, Figure]:
    """Figures 2 and 3 of a run's stamper agent, read from the run's logs."""
    from homeokinesis.analysis.cache import read_columns
    from homeokinesis.analysis.logs import has_stream, stream_columns

    p = agent["prefix"]
    ns, nm = int(agent["n_sensors"]), int(agent["n_motors"])
    sig = read_columns(run_dir, "signals", [f"{p}/x{i}" for i in range(ns)])
    cols = [f"{p}/C{i}_{j}" for i in range(nm) for j in range(ns)]
    cols += [f"{p}/h{i}" for i in range(nm)]
    par = None
    if has_stream(run_dir, "params") and set(cols) <= set(stream_columns(run_dir, "params")):
        par = read_columns(run_dir, "params", cols)
    return plot_stamper(agent, sig, par, meta)


def plot_stamper(agent: dict, sig: dict, par: dict | None, meta: dict) -> dict[str, Figure]:
    """Figure 2 (free space, from a low initialisation) and Figure 3 (through the events)."""
    from homeokinesis.analysis.figure import Rule, Text, colour
    from homeokinesis.analysis.plots import _series

    p = agent["prefix"]
    ns, nm = int(agent["n_sensors"]), int(agent["n_motors"])
    steps = sig["step"]
    x = agent_vectors(sig, p, "x", ns)
    bounds = _phase_bounds(steps, meta)
    events = [int(steps[a]) for a, _ in bounds[1:]]
    figures = {}
    C = h = ps = None
    if par is not None and f"{p}/C0_0" in par:
        ps = par["step"]
        C = agent_matrix(par, p, "C", nm, ns)
        h = agent_vectors(par, p, "h", nm)
    for name, stop, title in (
        ("figure2", bounds[0][1], "Fig. 2: from a low initialisation, free space"),
        ("figure3", len(steps), "Fig. 3: environment-sensitive behaviour"),
    ):
        if name == "figure3" and not events:
            continue
        fig = Figure(11, 6.5, title=title)
        ax_s, ax_p = fig.grid(
            2, 1, left=0.08, right=0.83, top=0.88, bottom=0.08, label_size=10, tick_size=10
        )
        t = steps[:stop]
        for i in range(ns):
            side = "left" if i == 0 else "right"
            _series(ax_s, t, x[:stop, i], colour(i, 10), lw=0.6, label=f"IR {side} (x{i})")
        ax_s.ylabel = "sensor value"
        ax_s.title = f"{p}: infrared sensors"
        if C is not None:
            keep = ps <= (t[-1] if len(t) else 0)
            k = 0
            for i in range(nm):
                for j in range(ns):
                    ax_p.line(ps[keep], C[keep, i, j], colour(k, 10), label=f"C{i}{j}")
                    k += 1
            for i in range(nm):
                ax_p.line(ps[keep], h[keep, i], colour(k, 10), dash="dashed", label=f"H{i}")
                k += 1
        ax_p.ylabel = "controller parameter"
        ax_p.xlabel = "control step"
        ax_p.title = f"{p}: controller matrix C and bias H"
        for ax in (ax_s, ax_p):
            ax.title_size = 12
            if len(t):
                ax.xlim = (float(t[0]), float(t[-1]))
        for k, e in enumerate(events, start=1):
            if not (len(t) and e <= t[-1]):
                continue
            for ax in (ax_s, ax_p):
                ax.add(Rule(e, "x", "#000000", 1.0, "dotted"))
            label = PHASE_LABELS[k] if k < len(PHASE_LABELS) else f"move {k}"
            ax_s.add(Text(e, 1.0, f" {label} ({e})", 8))
        figures[name] = fig
    return figures
