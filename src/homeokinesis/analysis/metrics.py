"""Behaviour metrics of a run, computed from its logs on disk (paper Sec. 4, Figs. 6-8).

Every threshold is a module-level constant below; docs/snake.md, docs/stamper.md and
docs/model-files.md define each metric from them, and ``metrics.json`` records their
values under ``"thresholds"``. Durations are in control steps: a logged row stands for
``log_every`` steps, so an episode of rows ``a..b`` lasts ``step[b] - step[a] +
log_every`` steps.

Generic metrics are computed for every agent; the snake metrics (motion onset, the C/A
statistics around it, altitudes, the centre's track) only for agents whose signals have
the snake observables ``altitude_max`` and ``altitude_min``, each only where its columns
exist. A robot's own metrics come from its registry entry (``metrics``, e.g. the
stamper's, or :func:`model_metrics` for a model file); robots no longer registered get
the generic metrics.

MuJoCo resets (the signals column ``mujoco_resets``, :mod:`homeokinesis.analysis.behaviour`)
are counted, and every behaviour metric leaves out the rows at which one happened and
every difference of two rows that spans one.
"""

from __future__ import annotations

import json
import math
import os
import re
import tomllib
from pathlib import Path

import numpy as np

from homeokinesis.analysis import behaviour as B
from homeokinesis.analysis.cache import read_columns
from homeokinesis.analysis.logs import (
    agent_matrix,
    agent_vectors,
    has_stream,
    read_meta,
    stream_columns,
)
from homeokinesis.errors import ConfigError, HomeokinesisError

#: Motion onset: a window counts as active when the windowed mean of |x| (mean over the
#: joint channels of the joint speed / top speed) is strictly above this; the onset is
#: the first step after which every window stays active for ONSET_STRETCH_STEPS
#: (analysis.behaviour).
ONSET_THRESHOLD = 0.15
#: Motion onset: length of the sliding window, control steps (ceil(100 / log_every) rows).
ONSET_WINDOW_STEPS = 100
#: C/A statistics "after onset" average the params rows with step in [onset, onset + this).
AFTER_WINDOW_STEPS = 10_000
#: C/A statistics "end" average the last ceil(this * rows) params rows.
END_FRACTION = 0.1
#: Sit-up: posture = altitude_max - altitude_min strictly above this, m (lying flat gives
#: about 0, one segment standing upright about 0.4).
SIT_UP_THRESHOLD = 0.3
#: Sit-up: an episode counts when it lasts at least this many control steps.
MIN_SIT_UP_STEPS = 10
#: Jump: altitude_min (the lowest segment centre) strictly above this, m (paper Sec. 4).
JUMP_THRESHOLD = 0.5
#: Jump: an episode counts when it lasts at least this many control steps.
MIN_JUMP_STEPS = 2
#: Saturation: a motor value counts as saturated when |y_i| is strictly above this.
SATURATION_LEVEL = 0.99
#: Saturation "most of the time": the share of saturated (row, motor) pairs above which a
#: run's summary warns.
SATURATION_MOST = 0.5
#: Chatter above this share of (step, motor) pairs: the summary warns (the target is less).
CHATTER_MAX = 0.05
#: Flip: a step pair counts when strictly more than this share of the motors change sign.
FLIP_MAJORITY = 0.5
#: Entanglement: an episode of contact counts when it lasts at least this many steps (2 s at
#: a 10 ms control interval).
ENTANGLE_MIN_STEPS = 200
#: Entanglement: contact-free gaps shorter than this many steps do not end an episode.
ENTANGLE_MAX_GAP_STEPS = 10
#: Steps at which the area covered by the centre's track is reported (those <= the last step,
#: plus the last step itself).
AREA_GROWTH_STEPS = (10_000, 20_000, 50_000, 100_000, 165_000, 200_000)
#: Observables that mark an agent as a snake.
SNAKE_OBSERVABLES = ("altitude_max", "altitude_min")

#: Joint range visited (model files): each joint's range is split into this many equal
#: bins; the share visited is the share of bins holding at least one logged position.
RANGE_BINS = 20
#: Observables of a model file's root body (robots.model_file).
MODEL_OBSERVABLES = ("root_x", "root_y", "root_z", "root_up")

MODEL_THRESHOLDS = {"RANGE_BINS": RANGE_BINS}

THRESHOLDS = {
    "ONSET_THRESHOLD": ONSET_THRESHOLD,
    "ONSET_WINDOW_STEPS": ONSET_WINDOW_STEPS,
    "AFTER_WINDOW_STEPS": AFTER_WINDOW_STEPS,
    "END_FRACTION": END_FRACTION,
    "SIT_UP_THRESHOLD": SIT_UP_THRESHOLD,
    "MIN_SIT_UP_STEPS": MIN_SIT_UP_STEPS,
    "JUMP_THRESHOLD": JUMP_THRESHOLD,
    "MIN_JUMP_STEPS": MIN_JUMP_STEPS,
    "SATURATION_LEVEL": SATURATION_LEVEL,
    "FLIP_MAJORITY": FLIP_MAJORITY,
    "ENTANGLE_MIN_STEPS": ENTANGLE_MIN_STEPS,
    "ENTANGLE_MAX_GAP_STEPS": ENTANGLE_MAX_GAP_STEPS,
    "AREA_GROWTH_STEPS": list(AREA_GROWTH_STEPS),
    "SATURATION_MOST": SATURATION_MOST,
    "CHATTER_MAX": CHATTER_MAX,
    **B.BEHAVIOUR_THRESHOLDS,
}

_CONTACTS = re.compile(r"contacts/(.+)")


# --- building blocks on arrays -------------------------------------------------------------


def activity(x: np.ndarray) -> np.ndarray:
    """Mean over channels of |x|, (T,) from x: (T, n); non-finite values count as 0."""
    return B.row_activity(x)


def onset_windows(
    x: np.ndarray, log_every: int = 1, segment: np.ndarray | None = None
) -> np.ndarray:
    """Whether each ONSET_WINDOW_STEPS window is active, (T - w + 1,) from x: (T, n).

    With a(t) = mean_i |x_i(t)| and m(k) the mean of a over the w = ceil(ONSET_WINDOW_STEPS
    / log_every) rows k .. k+w-1, window k is active when m(k) > ONSET_THRESHOLD; a window
    that spans a MuJoCo reset (two ``segment`` labels) is not.
    """
    w = math.ceil(ONSET_WINDOW_STEPS / max(1, int(log_every)))
    m = B.windowed_mean(activity(x), w, segment)
    return np.nan_to_num(m, nan=-np.inf) > ONSET_THRESHOLD


def motion_onset_step(
    steps: np.ndarray, x: np.ndarray, log_every: int = 1, segment: np.ndarray | None = None
) -> int | None:
    """First step after which the activity stays up for ONSET_STRETCH_STEPS.

    The step of the first window start k (:func:`onset_windows`) from which every window
    is active for ceil(ONSET_STRETCH_STEPS / log_every) windows, or up to the last window
    if fewer remain.

    Args:
        steps: (T,) control steps of the rows.
        x: (T, n) motion channels (joint speed / top speed).
        log_every: control steps per logged row.
        segment: (T,) segment labels (analysis.behaviour.segments), None without resets.

    Returns:
        The onset step, or None if there is no such stretch (or the run is shorter than
        one window).
    """
    k = B.onset_row(onset_windows(x, log_every, segment), B.stretch_windows(log_every))
    return None if k is None else int(steps[k])


def last_quiet_step(
    steps: np.ndarray, x: np.ndarray, log_every: int = 1, segment: np.ndarray | None = None
) -> int | None:
    """The step after the last quiet window: from it every window is active to the end of
    the run (the motion onset's meaning before the stretch rule).

    With the windows of :func:`onset_windows`, the step of row k* + 1, where k* is the last
    window start that is not active; the step of the first row if there is none.

    Returns:
        That step, or None if the last window is quiet (or the run is shorter than one
        window).
    """
    k = B.last_quiet_row(onset_windows(x, log_every, segment))
    return None if k is None else int(steps[k])


def episodes(
    mask: np.ndarray,
    steps: np.ndarray,
    *,
    min_steps: int,
    max_gap_steps: int = 0,
    log_every: int = 1,
) -> list[tuple[int, int]]:
    """Maximal runs of rows where ``mask`` holds, as (first_row, last_row) inclusive.

    Runs separated by fewer than ``max_gap_steps`` steps without ``mask`` are merged (0: any
    row without ``mask`` separates). A run is kept when it lasts at least ``min_steps``
    steps, i.e. ``steps[last] - steps[first] + log_every >= min_steps``.
    """
    m = np.concatenate(([0], np.asarray(mask, dtype=np.int8), [0]))
    d = np.diff(m)
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    if len(starts) > 1 and max_gap_steps > 0:
        gaps = steps[starts[1:]] - steps[ends[:-1]] - log_every
        breaks = np.flatnonzero(gaps >= max_gap_steps)
        starts = np.concatenate((starts[:1], starts[breaks + 1]))
        ends = np.concatenate((ends[breaks], ends[-1:]))
    if len(starts) == 0:
        return []
    keep = steps[ends] - steps[starts] + log_every >= min_steps
    return [(int(a), int(b)) for a, b in zip(starts[keep], ends[keep])]


#: Directions of the extreme points whose polygon filters a hull's points (see convex_hull).
HULL_DIRECTIONS = 64


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Convex hull vertices, counter-clockwise (Andrew's monotone chain), (K, 2).

    Non-finite points are dropped; collinear points on an edge are not vertices. Points
    strictly inside the polygon of the extreme points in 8, then in HULL_DIRECTIONS
    directions are discarded first (Akl-Toussaint), which leaves few points for the
    Python loop on a long track.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    p = p[np.isfinite(p).all(axis=1)]
    for k in (8, HULL_DIRECTIONS):
        if len(p) > 2 * k:
            p = p[~_inside_extremes(p, k)]
    p = np.unique(p, axis=0)  # sorted by x, then y
    if len(p) < 3:
        return p
    pts = p.tolist()

    def half(seq):
        chain: list[list[float]] = []
        for q in seq:
            while len(chain) >= 2:
                (ox, oy), (ax, ay) = chain[-2], chain[-1]
                if (ax - ox) * (q[1] - oy) - (ay - oy) * (q[0] - ox) > 0:
                    break
                chain.pop()
            chain.append(q)
        return chain

    lower, upper = half(pts), half(reversed(pts))
    return np.array(lower[:-1] + upper[:-1])


def _inside_extremes(p: np.ndarray, k: int) -> np.ndarray:
    """Mask of the points strictly inside the polygon of the points extreme in ``k``
    directions evenly spread over the circle. Those extreme points belong to the set, so
    the polygon lies in the hull and no point strictly inside it is a hull vertex."""
    angle = np.arange(k) * (2 * np.pi / k)
    x, y = p[:, 0], p[:, 1]
    order = [int(np.argmax(x * c + y * s)) for c, s in zip(np.cos(angle), np.sin(angle))]
    order = [i for j, i in enumerate(order) if i != order[j - 1]] or order[:1]
    inside = np.zeros(len(p), dtype=bool)
    if len(set(order)) < 3:
        return inside  # a point or a segment: nothing is strictly inside
    inside[:] = True
    poly = p[order]  # counter-clockwise
    for a, b in zip(poly, np.roll(poly, -1, axis=0)):
        cross = (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0])
        inside &= cross > 0
    return inside


def polygon_area(vertices: np.ndarray) -> float:
    """Area of a simple polygon from its vertices in order (shoelace formula)."""
    if len(vertices) < 3:
        return 0.0
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def hull_area(points: np.ndarray) -> float:
    """Area of the convex hull of (N, 2) points; 0 for fewer than 3 non-collinear points."""
    return polygon_area(convex_hull(points))


def hull_area_growth(steps: np.ndarray, xy: np.ndarray, at_steps: list[int]) -> list[dict]:
    """Hull area of the track up to each step in ``at_steps`` (ascending), incrementally.

    Returns:
        [{"step": s, "area": area of the hull of the rows with step <= s}, ...]
    """
    out, hull, start = [], np.zeros((0, 2)), 0
    for s in at_steps:
        stop = int(np.searchsorted(steps, s, side="right"))
        hull = convex_hull(np.vstack((hull, xy[start:stop])))
        start = stop
        out.append({"step": int(s), "area": polygon_area(hull)})
    return out


def path_length(xy: np.ndarray, segment: np.ndarray | None = None) -> float:
    """Sum of |Δ(x, y)| between consecutive finite rows of (T, 2) in one segment, m.

    Args:
        xy: (T, 2) positions, m.
        segment: (T,) segment labels; a step between two segments (a MuJoCo reset) is
            not counted. None: one segment.
    """
    fin = np.isfinite(xy).all(axis=1)
    p = xy[fin]
    if len(p) < 2:
        return 0.0
    d = np.hypot(*np.diff(p, axis=0).T)
    if segment is not None:
        d = d[B.same_segment(np.asarray(segment)[fin], len(p))]
    return float(d.sum())


def saturation_fraction(y: np.ndarray) -> np.ndarray:
    """Per motor, share of rows with |y_i| > SATURATION_LEVEL, (n,) from y: (T, n)."""
    return (np.abs(y) > SATURATION_LEVEL).mean(axis=0) if len(y) else np.full(y.shape[1], np.nan)


def flip_fraction(y: np.ndarray, segment: np.ndarray | None = None) -> float:
    """Share of consecutive row pairs in which more than FLIP_MAJORITY of the motors change
    sign (y_i(t) * y_i(t+1) < 0), from y: (T, n); pairs across a MuJoCo reset (two
    ``segment`` labels) are left out."""
    if len(y) < 2 or y.shape[1] == 0:
        return math.nan
    flips = (y[1:] * y[:-1] < 0).sum(axis=1)[B.same_segment(segment, len(y))]
    return float((flips > FLIP_MAJORITY * y.shape[1]).mean()) if len(flips) else math.nan


def phase_means(p_steps: np.ndarray, per_row: np.ndarray, onset: int | None) -> dict:
    """Means of a per-params-row statistic before onset, after onset, and at the end.

    ``before_onset``: rows with step < onset (all rows if onset is None); ``after_onset``:
    rows with onset <= step < onset + AFTER_WINDOW_STEPS (none if onset is None); ``end``:
    the last ceil(END_FRACTION * rows) rows. NaN rows (non-finite parameters) are skipped;
    an empty selection gives NaN.
    """
    n = len(per_row)
    before = np.ones(n, bool) if onset is None else p_steps < onset
    if onset is None:
        after = np.zeros(n, bool)
    else:
        after = (p_steps >= onset) & (p_steps < onset + AFTER_WINDOW_STEPS)
    end = np.zeros(n, bool)
    end[n - math.ceil(END_FRACTION * n) :] = True
    return {
        "before_onset": _mean(per_row[before]),
        "after_onset": _mean(per_row[after]),
        "end": _mean(per_row[end]),
    }


def _mean(v: np.ndarray) -> float:
    v = v[np.isfinite(v)]
    return float(v.mean()) if len(v) else math.nan


def _finite_rows(M: np.ndarray) -> np.ndarray:
    return np.isfinite(M.reshape(len(M), -1)).all(axis=1)


def diag_mean(M: np.ndarray) -> np.ndarray:
    """Per row of (T, r, c): mean of the diagonal entries; NaN for non-finite rows."""
    k = min(M.shape[1:])
    out = M[:, np.arange(k), np.arange(k)].mean(axis=1) if k else np.full(len(M), np.nan)
    return np.where(_finite_rows(M), out, np.nan)


def offdiag_mean_abs(M: np.ndarray) -> np.ndarray:
    """Per row of (T, r, c): mean |entry| off the diagonal; NaN for non-finite rows or 1x1."""
    off = ~np.eye(*M.shape[1:], dtype=bool)
    if not off.any():
        return np.full(len(M), np.nan)
    return np.where(_finite_rows(M), np.abs(M[:, off]).mean(axis=1), np.nan)


def self_coupling_dominant_fraction(C: np.ndarray) -> float:
    """Mean over rows i of C of the share of (finite) params rows in which |C_ii| is strictly
    the largest |entry| of row i (|C_ii| > max_{j != i} |C_ij|); rows i without a diagonal
    entry are left out. NaN without rows or without off-diagonal entries."""
    C = C[_finite_rows(C)]
    k = min(C.shape[1:])
    if len(C) == 0 or k == 0 or C.shape[2] < 2:
        return math.nan
    a = np.abs(C[:, :k, :])
    r = np.arange(k)
    diag = a[:, r, r].copy()
    a[:, r, r] = -np.inf
    return float((diag > a.max(axis=2)).mean())


# --- the run ---------------------------------------------------------------------------------


def compute_metrics(run_dir: str | Path) -> dict:
    """All metrics of a run, as plain JSON-ready Python values (NaN becomes None).

    Returns:
        {"run": ..., "thresholds": ..., "agents": {prefix: {...}}, "entanglement":
        {"P-Q": {...}} (worlds with contact columns), plus the first agent's metrics copied
        to the top level.}
    """
    meta = read_meta(run_dir)
    names = stream_columns(run_dir, "signals")
    log_every = int(meta.get("log_every", 1) or 1)
    agents = meta.get("agents") or []
    shapes = {a["prefix"]: agent_shape(a, names) for a in agents}

    wanted = [c for c in names if _CONTACTS.fullmatch(c)]
    for a in agents:
        p, (ns, nm) = a["prefix"], shapes[a["prefix"]]
        wanted += [f"{p}/x{i}" for i in range(ns)] + [f"{p}/y{i}" for i in range(nm)]
        wanted += [c for c in (f"{p}/E", *(f"{p}/{o}" for o in _OBSERVABLES)) if c in names]
        entry = _entry(a)
        if entry is not None and entry.metric_columns is not None:
            wanted += [c for c in entry.resolve("metric_columns")(a, names) if c in names]
    wanted += [B.RESET_COLUMN] if B.RESET_COLUMN in names else []
    sig = read_columns(run_dir, "signals", list(dict.fromkeys(wanted)))
    par = read_columns(run_dir, "params") if has_stream(run_dir, "params") else None
    resets = B.reset_metrics(sig)
    steps = sig["step"]  # every logged row: the run's extent

    out: dict = {
        "run": {
            "rows": len(steps),
            "first_step": int(steps[0]) if len(steps) else None,
            "last_step": int(steps[-1]) if len(steps) else None,
            "log_every": log_every,
            "param_log_every": meta.get("param_log_every"),
            "control_interval": meta.get("control_interval"),
        },
        "thresholds": THRESHOLDS,
        "agents": {},
    }
    scale = speed_scale(run_dir, log_every)
    # the behaviour metrics leave out the rows at which MuJoCo reset the simulation
    sig = B.without_resets(sig)
    for a in agents:
        res = {**resets, **_agent_metrics(a, shapes[a["prefix"]], sig, par, log_every, scale)}
        entry = _entry(a)
        if entry is not None and entry.metrics is not None:
            res.update(entry.resolve("metrics")(a, sig, par, meta, run_dir))
        if entry is not None and entry.thresholds is not None:
            out["thresholds"] = {**out["thresholds"], **entry.resolve("thresholds")}
        out["agents"][a["prefix"]] = res
    pairs = {m.group(1): sig[m.group(0)] for c in wanted if (m := _CONTACTS.fullmatch(c))}
    if pairs:
        kept = sig["step"]
        out["entanglement"] = {k: _entanglement(kept, v, log_every) for k, v in pairs.items()}
    out.update(resets)
    if agents:
        for key, value in out["agents"][agents[0]["prefix"]].items():
            out.setdefault(key, value)
    return _jsonable(out)


def _entry(agent: dict):
    """The registry entry of an agent's robot (meta.json), None for one not registered."""
    from homeokinesis.worlds.registry import robot_entry

    try:
        return robot_entry(str(agent.get("robot")))
    except ConfigError:
        return None


def write_metrics(run_dir: str | Path) -> dict:
    """Compute the metrics and write them to ``run_dir/metrics.json`` (atomically)."""
    metrics = compute_metrics(run_dir)
    path = Path(run_dir) / "metrics.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    os.replace(tmp, path)
    return metrics


_OBSERVABLES = (
    "altitude_max",
    "altitude_min",
    "center_x",
    "center_y",  # snake
    "trunk_x",
    "trunk_y",
    "tilt_x",
    "tilt_y",  # stamper
)


def agent_shape(agent: dict, names: list[str]) -> tuple[int, int]:
    """(n_sensors, n_motors) of a meta.json agent entry, else counted from the signal columns."""
    p = re.escape(agent["prefix"])

    def count(letter: str) -> int:
        return sum(1 for c in names if re.fullmatch(rf"{p}/{letter}\d+", c))

    ns, nm = agent.get("n_sensors"), agent.get("n_motors")
    return (int(ns) if ns is not None else count("x"), int(nm) if nm is not None else count("y"))


def joint_speed(
    x: np.ndarray, scale: float | None, segment: np.ndarray | None = None
) -> np.ndarray:
    """Joint speed / top speed, (T, n), from the sensors x: (T, n).

    Velocity sensors (``scale`` None) are that already. Angle sensors x = q / range give
    it from consecutive rows: |x_t - x_{t-1}| * scale, with scale = range / (control
    interval * top speed) (see :func:`speed_scale`); the first row, and the first row
    after a MuJoCo reset (a new ``segment`` label), is 0.
    """
    if scale is None:
        return x
    return position_speed(x, scale, segment)


def position_speed(q: np.ndarray, scale: float, segment: np.ndarray | None = None) -> np.ndarray:
    """|q_t - q_{t-1}| * scale, (T, n) from positions q: (T, n); 0 in the first row and in
    each row whose difference spans a MuJoCo reset (two ``segment`` labels)."""
    out = np.zeros_like(q, dtype=np.float64)
    out[1:] = np.abs(np.diff(q, axis=0)) * scale
    if segment is not None:
        out[1:][~B.same_segment(segment, len(q))] = 0.0
    return out


#: The names of :func:`behaviour.activity_metrics`'s results in an agent's metrics.
_ACTIVITY_NAMES = {
    "onset": "motion_onset_step",
    "last_quiet": "last_quiet_step",
    "active_fraction": "active_fraction",
    "end_active_fraction": "end_active_fraction",
    "dead": "dead",
}


def _activity(steps: np.ndarray, active: np.ndarray, log_every: int) -> dict:
    """Onset, last quiet step, active shares and liveness under the agent metrics' names."""
    got = B.activity_metrics(steps, active, log_every)
    return {_ACTIVITY_NAMES[k]: v for k, v in got.items()}


def _motor_name(agent: dict, i: int, n_motors: int) -> str:
    """Motor i's channel name from meta.json, else ``y{i}``."""
    names = agent.get("channel_names") or []
    return str(names[i]) if len(names) == n_motors else f"y{i}"


def speed_scale(run_dir: str | Path, log_every: int) -> float | None:
    """The ``scale`` of :func:`joint_speed` for a body whose sensors are angles (its
    registry entry's ``speed_scale``, e.g. the snake's with ``sensors = "angle"``), else
    None (the sensors are speeds already)."""
    path = Path(run_dir) / "config.toml"
    if not path.exists():
        return None
    with open(path, "rb") as fh:
        cfg = tomllib.load(fh)
    from homeokinesis.run.config import upgrade_mapping

    cfg = upgrade_mapping(cfg)
    entry = _entry({"robot": (cfg.get("body") or {}).get("robot")})
    if entry is None or entry.speed_scale is None:
        return None
    scale = entry.resolve("speed_scale")(cfg)
    if scale is not None and log_every != 1:
        raise HomeokinesisError(
            f"{run_dir}: the joint speed of angle sensors needs every step logged "
            f"(log_every = {log_every})"
        )
    return scale


def snake_speed_scale(cfg: dict) -> float | None:
    """The snake's: range / (control interval * top speed) with angle sensors, else None."""
    body = cfg.get("body") or {}
    if body.get("sensors", "velocity") != "angle":
        return None
    return body["joint_range"] / (cfg["control_interval"] * body["max_speed"])


def _agent_metrics(agent, shape, sig, par, log_every, scale=None) -> dict:
    p, (ns, nm) = agent["prefix"], shape
    steps = sig["step"]
    x, y = agent_vectors(sig, p, "x", ns), agent_vectors(sig, p, "y", nm)
    E = sig.get(f"{p}/E")
    seg = B.segments(sig)
    res: dict = {"robot": agent.get("robot"), "n_sensors": ns, "n_motors": nm}
    res["E_median"] = _nanmedian(E) if E is not None else None
    sat = saturation_fraction(y)
    res["saturation_fraction"] = sat
    res["saturation_fraction_max"] = float(np.max(sat)) if len(sat) else None
    res["saturation_fraction_mean"] = float(np.mean(sat)) if len(sat) else None
    if log_every == 1:
        res["flip_fraction"] = flip_fraction(y, seg)
        share, per_motor = B.chatter(y, seg)
        res["chatter_fraction"] = share
        worst = int(np.nanargmax(per_motor)) if np.isfinite(per_motor).any() else None
        res["chatter_fraction_max"] = None if worst is None else float(per_motor[worst])
        # no motor to name when none chatters
        chatters = worst is not None and per_motor[worst] > 0
        res["chatter_motor"] = _motor_name(agent, worst, nm) if chatters else None
    else:
        note = f"not computed: log_every = {log_every}, consecutive rows are not consecutive steps"
        res["flip_fraction"] = None
        res["flip_fraction_note"] = note
        res["chatter_fraction"] = res["chatter_fraction_max"] = res["chatter_motor"] = None
        res["chatter_fraction_note"] = note

    C = A = None
    if par is not None:
        bad = np.zeros(len(par["step"]), dtype=bool)
        for c in (c for c in par if c.startswith(f"{p}/")):
            bad |= ~np.isfinite(par[c])
        res["nonfinite_params"] = int(bad.sum())
        if _has_matrix(par, p, "C", nm, ns):
            C = agent_matrix(par, p, "C", nm, ns)
        if _has_matrix(par, p, "A", ns, nm):
            A = agent_matrix(par, p, "A", ns, nm)
        res["param_abs_max"] = {
            "C": None if C is None else _absmax(C),
            "A": None if A is None else _absmax(A),
        }
    else:
        res["nonfinite_params"] = None
        res["param_abs_max"] = None

    if not all(f"{p}/{o}" in sig for o in SNAKE_OBSERVABLES):
        return res
    speed = joint_speed(x, scale, seg)
    res.update(_activity(steps, onset_windows(speed, log_every, seg), log_every))
    onset = res["motion_onset_step"]
    if C is not None and A is not None:
        ps = par["step"]
        res["c_diag_mean"] = phase_means(ps, diag_mean(C), onset)
        res["c_offdiag_mean_abs"] = phase_means(ps, offdiag_mean_abs(C), onset)
        res["a_offdiag_mean_abs"] = phase_means(ps, offdiag_mean_abs(A), onset)
        res["c_self_coupling_dominant_fraction"] = (
            None if onset is None else self_coupling_dominant_fraction(C[ps >= onset])
        )
    hi, lo = sig[f"{p}/altitude_max"], sig[f"{p}/altitude_min"]
    res["highest_segment_altitude_max"] = _nanmax(hi)
    res["lowest_segment_altitude_max"] = _nanmax(lo)
    res["sit_up_count"] = len(
        episodes(hi - lo > SIT_UP_THRESHOLD, steps, min_steps=MIN_SIT_UP_STEPS, log_every=log_every)
    )
    res["jump_count"] = len(
        episodes(lo > JUMP_THRESHOLD, steps, min_steps=MIN_JUMP_STEPS, log_every=log_every)
    )
    if f"{p}/center_x" in sig and f"{p}/center_y" in sig and len(steps):
        xy = np.column_stack((sig[f"{p}/center_x"], sig[f"{p}/center_y"]))
        last = int(steps[-1])
        at = [s for s in AREA_GROWTH_STEPS if s <= last]
        at += [] if last in at else [last]
        growth = hull_area_growth(steps, xy, at)
        area_at = {g["step"]: g["area"] for g in growth}
        res["center_path_length"] = path_length(xy, seg)
        res["center_area_covered"] = growth[-1]["area"]
        res["center_area_growth"] = growth
        res["center_area_10000"] = area_at.get(10_000)
        res["center_area_165000"] = area_at.get(165_000)
    return res


# --- any body: a model file --------------------------------------------------------------


def model_joint_speed(
    agent: dict,
    sig: dict,
    x: np.ndarray,
    log_every: int,
    control_interval: float,
    segment: np.ndarray | None = None,
) -> np.ndarray | None:
    """Joint speed / nominal speed of a model file's actuated joints, (T, k).

    The physics, not the sensors: from the logged joint positions of consecutive rows,
    |q_t - q_{t-1}| / (control_interval * speed) (``model.speed``), 0 in the first row and
    in a row whose difference spans a MuJoCo reset. With ``log_every`` > 1 (consecutive
    rows are not consecutive steps) the ``joint_velocity`` sensors (x_i = qdot_i / speed)
    stand in; None with neither.
    """
    ch = agent.get("characterization") or {}
    cols = [j["qpos_column"] for j in ch.get("joints") or [] if j.get("qpos_column") in sig]
    if cols and log_every == 1:
        q = np.column_stack([sig[c] for c in cols])
        return position_speed(q, 1.0 / (control_interval * float(ch.get("speed", 10.0))), segment)
    if ch.get("sensors_choice") == "joint_velocity":
        return x
    return None


#: off_floor_fraction needs a start this much above the lying height, m: a body that
#: starts lying (or hanging) would cross the halfway line by its jitter alone
OFF_FLOOR_MARGIN = 0.01
#: a model's body is dead when none of its actuated joints moved more than this over the
#: last DEAD_WINDOW_STEPS, rad (hinges) or m (slides): 0.01 rad is 0.6 degrees
DEAD_MOTION = 0.01


def end_motion(agent: dict, sig: dict, steps: np.ndarray) -> float | None:
    """The largest range of motion (max - min of q) of an actuated joint over the rows of
    the last DEAD_WINDOW_STEPS steps, rad or m; None without joint columns."""
    ch = agent.get("characterization") or {}
    cols = [j["qpos_column"] for j in ch.get("joints") or [] if j.get("qpos_column") in sig]
    if not cols or not len(steps):
        return None
    late = steps >= steps[-1] - B.DEAD_WINDOW_STEPS + 1
    q = np.column_stack([sig[c][late] for c in cols])
    q = q[np.isfinite(q).all(axis=1)]
    return float((q.max(axis=0) - q.min(axis=0)).max()) if len(q) else None


def range_visited(q: np.ndarray, lo: float, hi: float, bins: int = RANGE_BINS) -> float:
    """Share of the range [lo, hi] visited by the positions ``q``: the range is split into
    ``bins`` equal bins, and the share is the number of bins holding at least one finite
    position, divided by ``bins`` (positions beyond a limit count in its end bin)."""
    q = q[np.isfinite(q)]
    if not hi > lo or len(q) == 0:
        return math.nan
    k = np.clip(np.floor((q - lo) / (hi - lo) * bins), 0, bins - 1).astype(np.int64)
    return float(len(np.unique(k)) / bins)


def model_metric_columns(agent: dict, names: list[str]) -> list[str]:
    """The signal columns :func:`model_metrics` reads: the root's observables and the
    actuated joints' positions."""
    p = agent["prefix"]
    joints = (agent.get("characterization") or {}).get("joints") or []
    return [f"{p}/{o}" for o in MODEL_OBSERVABLES] + [
        j["qpos_column"] for j in joints if j.get("qpos_column")
    ]


def model_run_metrics(
    agent: dict, sig: dict, par: dict | None, meta: dict, run_dir: str | Path
) -> dict:
    """:func:`model_metrics` as a robot registry entry calls it."""
    log_every = int(meta.get("log_every", 1) or 1)
    control_interval = float(meta.get("control_interval") or 0.01)
    return model_metrics(agent, sig, log_every, control_interval, run_dir)


def model_metrics(
    agent: dict, sig: dict, log_every: int, control_interval: float, run_dir: str | Path
) -> dict:
    """The metrics of any body, for an agent whose body is a model file.

    ``sig`` holds the rows without MuJoCo resets (compute_metrics), with the
    ``mujoco_resets`` column as their segment label where the run had any.

    - ``motion_onset_step``, ``last_quiet_step``, ``active_fraction``,
      ``end_active_fraction``, ``dead``: the snake's definitions (:func:`onset_windows`,
      :func:`behaviour.activity_metrics`) on the actuated joints' speed / ``model.speed``
      (:func:`model_joint_speed`): a 100-step window is active when the mean of
      a(t) = mean_i |qdot_i| / speed is above ONSET_THRESHOLD (0.15); the onset is the
      first step after which the windows stay active for ONSET_STRETCH_STEPS; dead: no
      active window in the last DEAD_WINDOW_STEPS.
    - ``root_displacement``: horizontal distance of the root body from its first to its
      last logged position, m; ``root_path_length``: the sum of its horizontal steps, m;
      ``root_area_covered``: area of the convex hull of its horizontal track, m^2;
      ``root_max_distance``: its largest horizontal distance from the start, m. Only for
      a root that can move (a free or a slide joint), else null.
    - posture, only for a root that can move (a fixed-base robot has none, null):
      ``root_height``: mean, min and max of the root body's height (``root_z``), m;
      ``upside_down_fraction``: share of rows in which the root body's z axis points
      down (``root_up`` < 0); ``off_floor_fraction``: share of rows with the root higher
      than halfway between its lying height and its start height (meta.json
      ``root_lying_height``: where the root comes to rest when the body falls from its
      start with its actuators off; ``root_start_height``; null where not recorded).
    - ``joint_range_visited``: per actuated joint with a range, the share of its range
      visited (:func:`range_visited`, RANGE_BINS bins), from the logged ``qpos``;
      ``joint_range_visited_mean`` and ``_min`` over those joints.
    - ``mujoco_warnings``: MuJoCo's warning counters of the run (mujoco_warnings.json, {}
      when none), ``mujoco_warnings_total`` their sum.

    Flips, chatter, saturation and the parameter checks are the generic metrics of every
    agent; ``mujoco_resets`` the run's.
    """
    p = agent["prefix"]
    ch = agent.get("characterization") or {}
    steps = sig["step"]
    seg = B.segments(sig)
    res: dict = {}
    ns = int(agent.get("n_sensors") or 0)
    x = agent_vectors(sig, p, "x", ns)
    speed = model_joint_speed(agent, sig, x, log_every, control_interval, seg)
    if speed is None:
        res.update(_activity(steps, np.zeros(0, dtype=bool), log_every))
        res["motion_onset_note"] = (
            "not computed: needs every step logged (log_every = 1) or joint_velocity sensors"
        )
    else:
        res.update(_activity(steps, onset_windows(speed, log_every, seg), log_every))
    motion = end_motion(agent, sig, steps)
    if motion is not None:
        # a real body is alive while its joints move at all, however slowly: a go2
        # walking 35 m under DEP moves its joints below the windows' 1.5 rad/s
        res["end_motion_max"] = motion
        res["dead"] = motion < DEAD_MOTION
    has = all(f"{p}/{o}" in sig for o in MODEL_OBSERVABLES)
    moves = bool(ch.get("root_moves", True))
    if has and len(steps) and moves:
        rx, ry, rz = (sig[f"{p}/root_{c}"] for c in "xyz")
        xy = np.column_stack((rx, ry))
        fin = xy[np.isfinite(xy).all(axis=1)]
        if len(fin):
            res["root_displacement"] = float(np.hypot(*(fin[-1] - fin[0])))
            res["root_path_length"] = path_length(xy, seg)
            res["root_area_covered"] = hull_area(xy)
            res["root_max_distance"] = float(np.hypot(*(fin - fin[0]).T).max())
        z = rz[np.isfinite(rz)]
        res["root_height"] = {
            "mean": float(z.mean()) if len(z) else None,
            "min": float(z.min()) if len(z) else None,
            "max": float(z.max()) if len(z) else None,
        }
        up = sig[f"{p}/root_up"]
        res["upside_down_fraction"] = float((up < 0).mean())
        lying, start = ch.get("root_lying_height"), ch.get("root_start_height")
        fz = rz[np.isfinite(rz)]
        res["off_floor_fraction"] = (
            None  # a body that starts lying has no height to be off the floor by
            if lying is None or start is None or float(start) - float(lying) < OFF_FLOOR_MARGIN
            else float((fz > 0.5 * (float(lying) + float(start))).mean())
            if len(fz)
            else None
        )
    for k in ("displacement", "path_length", "area_covered", "max_distance", "height"):
        res.setdefault(f"root_{k}", None)
    res.setdefault("upside_down_fraction", None)
    res.setdefault("off_floor_fraction", None)
    visited = {}
    for j in ch.get("joints") or []:
        col = j.get("qpos_column")
        if j.get("range") is None or col not in sig:
            continue
        visited[j["name"]] = range_visited(np.asarray(sig[col]), *j["range"])
    res["joint_range_visited"] = visited
    values = [v for v in visited.values() if math.isfinite(v)]
    res["joint_range_visited_mean"] = float(np.mean(values)) if values else None
    res["joint_range_visited_min"] = float(np.min(values)) if values else None
    path = Path(run_dir) / "mujoco_warnings.json"
    warnings = json.loads(path.read_text()) if path.exists() else {}
    res["mujoco_warnings"] = warnings
    res["mujoco_warnings_total"] = int(sum(warnings.values()))
    return res


def _has_matrix(cols: dict, prefix: str, name: str, n_rows: int, n_cols: int) -> bool:
    return all(f"{prefix}/{name}{i}_{j}" in cols for i in range(n_rows) for j in range(n_cols))


def _entanglement(steps: np.ndarray, contacts: np.ndarray, log_every: int) -> dict:
    touching = contacts > 0
    eps = episodes(
        touching,
        steps,
        min_steps=ENTANGLE_MIN_STEPS,
        max_gap_steps=ENTANGLE_MAX_GAP_STEPS,
        log_every=log_every,
    )
    lengths = [int(steps[b] - steps[a] + log_every) for a, b in eps]
    last = steps[-1] if len(steps) else 0
    # every meeting, however short (same gap rule), to show how quickly they separate
    meetings = episodes(
        touching, steps, min_steps=1, max_gap_steps=ENTANGLE_MAX_GAP_STEPS, log_every=log_every
    )
    meeting_lengths = [int(steps[b] - steps[a] + log_every) for a, b in meetings]
    return {
        "contact_episodes": len(meetings),
        "longest_contact_steps": max(meeting_lengths, default=0),
        "episodes": len(eps),
        "total_steps": int(sum(lengths)),
        "longest_steps": max(lengths, default=0),
        # ended: followed by at least a full gap of contact-free steps inside the log
        "freed": sum(1 for _, b in eps if last - steps[b] >= ENTANGLE_MAX_GAP_STEPS),
        "contact_fraction": float(touching.mean()) if len(touching) else math.nan,
    }


def _nanmedian(v: np.ndarray) -> float:
    v = v[np.isfinite(v)]
    return float(np.median(v)) if len(v) else math.nan


def _nanmax(v: np.ndarray) -> float:
    v = v[np.isfinite(v)]
    return float(v.max()) if len(v) else math.nan


def _absmax(M: np.ndarray) -> float:
    return _nanmax(np.abs(M).ravel())


def _jsonable(obj):
    """Plain JSON values: numpy scalars and arrays converted, NaN and Inf become None."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj
