"""The metrics of any body, for an agent whose body is a model file
(:mod:`homeokinesis.robots.model_file`, whose registry entry names
:func:`model_run_metrics` and :func:`model_metric_columns`): activity from the actuated
joints' speed, liveness from their range of motion, the root body's track and posture,
the joint ranges visited and MuJoCo's warnings.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from homeokinesis.analysis import behaviour as B
from homeokinesis.analysis.logs import agent_vectors
from homeokinesis.analysis.metrics.agent import _activity
from homeokinesis.analysis.metrics.arrays import (
    hull_area,
    onset_windows,
    path_length,
    position_speed,
)
from homeokinesis.analysis.metrics.thresholds import MODEL_OBSERVABLES, RANGE_BINS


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
