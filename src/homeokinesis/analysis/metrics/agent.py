"""The generic metrics of one agent, computed for every agent of a run: energy,
saturation, flips and chatter, the parameter checks, and, for an agent with the snake
observables, the motion onset, the C/A statistics around it, sit-ups, jumps and the
centre's track.
"""

from __future__ import annotations

import math
import re

import numpy as np

from homeokinesis.analysis import behaviour as B
from homeokinesis.analysis.logs import agent_matrix, agent_vectors
from homeokinesis.analysis.metrics.arrays import (
    diag_mean,
    episodes,
    flip_fraction,
    hull_area_growth,
    joint_speed,
    offdiag_mean_abs,
    onset_windows,
    path_length,
    phase_means,
    saturation_fraction,
    self_coupling_dominant_fraction,
)
from homeokinesis.analysis.metrics.thresholds import (
    AREA_GROWTH_STEPS,
    JUMP_THRESHOLD,
    MIN_JUMP_STEPS,
    MIN_SIT_UP_STEPS,
    SIT_UP_THRESHOLD,
    SNAKE_OBSERVABLES,
)


def agent_shape(agent: dict, names: list[str]) -> tuple[int, int]:
    """(n_sensors, n_motors) of a meta.json agent entry, else counted from the signal columns."""
    p = re.escape(agent["prefix"])

    def count(letter: str) -> int:
        return sum(1 for c in names if re.fullmatch(rf"{p}/{letter}\d+", c))

    ns, nm = agent.get("n_sensors"), agent.get("n_motors")
    return (int(ns) if ns is not None else count("x"), int(nm) if nm is not None else count("y"))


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


def _has_matrix(cols: dict, prefix: str, name: str, n_rows: int, n_cols: int) -> bool:
    return all(f"{prefix}/{name}{i}_{j}" in cols for i in range(n_rows) for j in range(n_cols))


def _nanmedian(v: np.ndarray) -> float:
    v = v[np.isfinite(v)]
    return float(np.median(v)) if len(v) else math.nan


def _nanmax(v: np.ndarray) -> float:
    v = v[np.isfinite(v)]
    return float(v.max()) if len(v) else math.nan


def _absmax(M: np.ndarray) -> float:
    return _nanmax(np.abs(M).ravel())
