"""The metrics of a run directory: :func:`compute_metrics` reads the columns the run's
agents need, computes every agent's metrics (the generic ones and its robot entry's own),
the entanglement of agent pairs and the run's extent, and :func:`write_metrics` writes
them to ``metrics.json``; :func:`speed_scale` finds the joint speed of angle sensors.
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
from homeokinesis.analysis.logs import has_stream, read_meta, stream_columns
from homeokinesis.analysis.metrics.agent import _agent_metrics, agent_shape
from homeokinesis.analysis.metrics.arrays import episodes
from homeokinesis.analysis.metrics.thresholds import (
    ENTANGLE_MAX_GAP_STEPS,
    ENTANGLE_MIN_STEPS,
    THRESHOLDS,
)
from homeokinesis.errors import ConfigError, HomeokinesisError

_CONTACTS = re.compile(r"contacts/(.+)")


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
