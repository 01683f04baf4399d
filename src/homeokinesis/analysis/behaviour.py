"""Measures that tell alive from dead and chatter from motion, for any body.

Everything here works on logged rows, after :func:`without_resets` has left out the rows
at which MuJoCo reset the simulation:

- a *segment* is a run of rows between two MuJoCo resets (the value of the cumulative
  ``mujoco_resets`` column); a difference of two rows (a speed, a step of a path, a sign
  change of a motor) is only taken inside one segment, and a sliding window only counts
  when it lies inside one segment;
- the *activity* of a row is a(t) = mean_i |s_i(t)| over a body's motion channels (the
  joint speed / top speed), its windowed mean m(k) the mean of a over the w rows from k;
  a window is *active* when m(k) > its threshold;
- the *motion onset* is the first window start after which every window stays active for
  ONSET_STRETCH_STEPS (or to the end of the run, if that comes sooner); the *last quiet
  step* is the onset's old meaning, the start of the final active stretch that lasts to
  the end of the run;
- *chatter* is a motor value that changes sign with a jump larger than CHATTER_JUMP from
  one step to the next.
"""

from __future__ import annotations

import math

import numpy as np

#: The signals column of the cumulative number of MuJoCo resets up to a logged row.
RESET_COLUMN = "mujoco_resets"
#: Motion onset: the activity must stay up (every window active) for this many control
#: steps from the onset on. 1 000 steps are 10 s at the usual 10 ms control interval:
#: 10 windows back to back and about 20 periods of the stamper's rocking (2.2-2.4 Hz),
#: longer than a noise burst, a kick or a fall's bounce (under a second), and short (5 %)
#: against a 20 000-step run, so a body that comes alive late still gets an onset.
ONSET_STRETCH_STEPS = 1000
#: Chatter: a motor's step counts when y changes sign with |y(t) - y(t-1)| strictly above
#: this (y in [-1, 1]: a jump over half the range).
CHATTER_JUMP = 1.0
#: Liveness: the window at the end of the run in which the body must still move, steps.
DEAD_WINDOW_STEPS = 5000

BEHAVIOUR_THRESHOLDS = {
    "ONSET_STRETCH_STEPS": ONSET_STRETCH_STEPS,
    "CHATTER_JUMP": CHATTER_JUMP,
    "DEAD_WINDOW_STEPS": DEAD_WINDOW_STEPS,
}


# --- MuJoCo resets ---------------------------------------------------------------------------


def reset_rows(sig: dict) -> np.ndarray:
    """Rows at which the cumulative reset count rose (a reset since the row before), (T,).

    The first row counts when its count is above 0. All False without the column.
    """
    count = sig.get(RESET_COLUMN)
    if count is None:
        return np.zeros(len(sig["step"]), dtype=bool)
    count = np.asarray(count, dtype=np.int64)
    return np.diff(count, prepend=0) > 0


def reset_metrics(sig: dict) -> dict:
    """``mujoco_resets`` (total, 0 without the column) and ``mujoco_reset_first_step``
    (the first logged row at which a reset had happened, None without one)."""
    count = sig.get(RESET_COLUMN)
    if count is None or len(count) == 0:
        return {"mujoco_resets": 0, "mujoco_reset_first_step": None}
    rows = np.flatnonzero(reset_rows(sig))
    return {
        "mujoco_resets": int(np.asarray(count)[-1]),
        "mujoco_reset_first_step": int(sig["step"][rows[0]]) if len(rows) else None,
    }


def without_resets(sig: dict) -> dict:
    """The signal columns without the rows at which MuJoCo reset (:func:`reset_rows`).

    The reset column stays in, as the segment label of the rows kept. Returns ``sig``
    itself when there is nothing to leave out.
    """
    drop = reset_rows(sig)
    if not drop.any():
        return sig
    keep = ~drop
    return {k: np.asarray(v)[keep] for k, v in sig.items()}


def segments(sig: dict) -> np.ndarray | None:
    """The segment label of each row (its cumulative reset count), None without resets."""
    count = sig.get(RESET_COLUMN)
    if count is None:
        return None
    count = np.asarray(count, dtype=np.int64)
    return count if len(count) and count[-1] != count[0] else None


def same_segment(segment: np.ndarray | None, n: int) -> np.ndarray:
    """Mask of the row pairs (t-1, t) inside one segment, (n - 1,) for n rows."""
    if segment is None:
        return np.ones(max(0, n - 1), dtype=bool)
    return segment[1:] == segment[:-1]


# --- activity and onset ----------------------------------------------------------------------


def row_activity(s: np.ndarray) -> np.ndarray:
    """a(t) = mean over channels of |s_i(t)|, (T,) from s: (T, n); non-finite values count
    as 0."""
    return np.nan_to_num(np.abs(s), nan=0.0, posinf=0.0, neginf=0.0).mean(axis=1)


def windowed_mean(a: np.ndarray, w: int, segment: np.ndarray | None = None) -> np.ndarray:
    """Mean of a over the w rows from each start k, (T - w + 1,) (empty for T < w); NaN for
    a window that spans two segments."""
    if len(a) < w:
        return np.zeros(0)
    c = np.concatenate(([0.0], np.cumsum(a)))
    m = (c[w:] - c[:-w]) / w
    if segment is not None:
        m[segment[w - 1 :] != segment[: len(segment) - w + 1]] = np.nan
    return m


def onset_row(active: np.ndarray, stretch: int) -> int | None:
    """First window start k with every window k .. k + stretch - 1 active (or every window
    from k to the last, if fewer remain); None if there is none.

    Args:
        active: (K,) whether each window is active.
        stretch: windows that must be active back to back.
    """
    starts, ends = _runs(active)
    ok = (ends - starts >= stretch) | (ends == len(active))
    return int(starts[ok][0]) if ok.any() else None


def last_quiet_row(active: np.ndarray) -> int | None:
    """Start of the final run of active windows, the one that reaches the last window;
    0 without a quiet window, None if the last window is quiet (or there is none)."""
    if len(active) == 0 or not active[-1]:
        return None
    quiet = np.flatnonzero(~active)
    return 0 if len(quiet) == 0 else int(quiet[-1]) + 1


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Starts and (exclusive) ends of the runs of True in a 1-d mask."""
    d = np.diff(np.concatenate(([0], np.asarray(mask, dtype=np.int8), [0])))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1)


def stretch_windows(log_every: int) -> int:
    """ONSET_STRETCH_STEPS in logged rows."""
    return math.ceil(ONSET_STRETCH_STEPS / max(1, int(log_every)))


def activity_metrics(
    steps: np.ndarray, active: np.ndarray, log_every: int, prefix: str = ""
) -> dict:
    """Onset, last quiet step, active shares and liveness from the windows' activity.

    Args:
        steps: (T,) control steps of the rows; window k starts at row k.
        active: (K,) whether each window is active (K = T - w + 1; NaN windows False).
        log_every: control steps per logged row.
        prefix: the names' stem: ``""`` gives ``motion_onset_step``, ``last_quiet_step``,
            ``active_fraction``, ``end_active_fraction``, ``dead``.

    Returns:
        ``onset`` and ``last_quiet`` (steps or None), ``active_fraction`` (share of the
        windows that are active), ``end_active_fraction`` (the same over the windows that
        start in the last DEAD_WINDOW_STEPS steps; the whole run if shorter) and ``dead``
        (no active window there); None for each without a window.
    """
    if len(active) == 0:
        return {
            "onset": None,
            "last_quiet": None,
            "active_fraction": None,
            "end_active_fraction": None,
            "dead": None,
        }
    k = onset_row(active, stretch_windows(log_every))
    q = last_quiet_row(active)
    ws = steps[: len(active)]
    end = active[ws > steps[-1] - DEAD_WINDOW_STEPS] if len(ws) else active
    end = end if len(end) else active[-1:]
    return {
        "onset": None if k is None else int(steps[k]),
        "last_quiet": None if q is None else int(steps[q]),
        "active_fraction": float(active.mean()),
        "end_active_fraction": float(end.mean()),
        "dead": not bool(end.any()),
    }


# --- motors ----------------------------------------------------------------------------------


def chatter(y: np.ndarray, segment: np.ndarray | None = None) -> tuple[float, np.ndarray]:
    """Chatter of the motors y: (T, n): a step pair (t-1, t) of motor i chatters when
    y_i(t) y_i(t-1) < 0 and |y_i(t) - y_i(t-1)| > CHATTER_JUMP.

    Only pairs inside one segment count.

    Returns:
        (share of the (pair, motor) entries that chatter, per motor share (n,)); NaN
        without a pair or a motor.
    """
    n = y.shape[1]
    if len(y) < 2 or n == 0:
        return math.nan, np.full(n, np.nan)
    pair = same_segment(segment, len(y))
    a, b = y[:-1][pair], y[1:][pair]
    if len(a) == 0:
        return math.nan, np.full(n, np.nan)
    hit = (a * b < 0) & (np.abs(b - a) > CHATTER_JUMP)
    return float(hit.mean()), hit.mean(axis=0)
