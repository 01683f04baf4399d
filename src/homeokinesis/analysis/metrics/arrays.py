"""The metrics' building blocks on arrays: motion onset and its windows, episodes, the
convex hull and its area, path length, saturation, flips, the C/A statistics per params
row and the joint speed from positions. Functions of arrays only, no files.
"""

from __future__ import annotations

import math

import numpy as np

from homeokinesis.analysis import behaviour as B
from homeokinesis.analysis.metrics.thresholds import (
    AFTER_WINDOW_STEPS,
    END_FRACTION,
    FLIP_MAJORITY,
    ONSET_THRESHOLD,
    ONSET_WINDOW_STEPS,
    SATURATION_LEVEL,
)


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
