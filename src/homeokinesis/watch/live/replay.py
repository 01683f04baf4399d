"""The replay of a run directory into Rerun from its Parquet logs (:func:`view_run`)."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import numpy as np

from homeokinesis.watch.live.entities import AgentColumns, column_layout
from homeokinesis.watch.live.stream import _MODEL_EVENTS, MATRIX_EVERY, REPLAY_POSE_RATE, _stream
from homeokinesis.watch.live.viewer import GRPC_PORT, WEB_PORT


def view_run(
    run_dir: str | Path,
    target: str | None = None,
    *,
    pose_rate: float = REPLAY_POSE_RATE,
    matrix_every: int = MATRIX_EVERY,
    ports: tuple[int, int] = (GRPC_PORT, WEB_PORT),
    wait: bool = True,
) -> Path | None:
    """Replay a finished (or interrupted) run directory into Rerun from its Parquet logs.

    The same entities as :func:`attach_live`, sent columnar one log chunk at a time
    (bounded memory); the model is rebuilt from the run's config, and its obstacle
    events are replayed at their steps.

    Args:
        run_dir: the run directory.
        target: "spawn", "serve" or a ``.rrd`` path; default ``run_dir/run.rrd``.
        pose_rate, matrix_every, ports: as for :func:`attach_live`.
        wait: with "serve", keep serving until Ctrl-C.

    Returns:
        The recording's path (a file target), else None.
    """

    from homeokinesis.run.config import read_config
    from homeokinesis.run.runner import Simulation
    from homeokinesis.storage.reading import chunk_files, has_stream, read_chunk, read_meta

    run_dir = Path(run_dir)
    target = str(run_dir / "run.rrd") if target is None else str(target)
    meta = read_meta(run_dir)
    cfg = read_config(run_dir)
    agents = [
        AgentColumns(
            prefix=a["prefix"],
            n_sensors=int(a["n_sensors"]),
            n_motors=int(a["n_motors"]),
            observable_names=tuple(a.get("observable_names", ())),
            channel_names=tuple(a.get("channel_names", ())),
            sensor_names=tuple(a.get("sensor_names", ())),  # none in runs before 2026-12
        )
        for a in meta.get("agents", [])
    ]
    signal_columns, param_columns = meta["signal_columns"], meta["param_columns"]
    layout = column_layout(signal_columns, param_columns, agents)
    world = Simulation(cfg, None).world
    stream = _stream(
        cfg, world, layout, agents, target, run_dir.name, pose_rate, matrix_every, ports
    )
    sender = stream.sender
    events = sorted((e for e in cfg.events if e.kind in _MODEL_EVENTS), key=lambda e: e.step)
    wanted = sorted({0, *(c for _, c in layout.scalars), *layout.qpos.tolist()})
    started = False
    for path in chunk_files(run_dir, "signals"):
        table = read_chunk(path, [signal_columns[k] for k in wanted])
        rows = np.zeros((len(table[signal_columns[0]]), len(signal_columns)))
        for k in wanted:
            rows[:, k] = table[signal_columns[k]]
        steps = rows[:, 0].astype(np.int64)
        if not started and len(steps):
            _apply_events(world, events, int(steps[0]))
            sender.log_static(int(steps[0]))
            started = True
        # pieces end before each model event: the scenery changes at the event's step
        cuts = np.searchsorted(steps, [e.step for e in events])
        for a, b in itertools.pairwise(sorted({0, len(steps), *cuts.tolist()})):
            if a < b:
                _apply_events(world, events, int(steps[a]))
                sender.update_scenery(int(steps[a]), int(steps[b - 1]))
                sender.send_signals(rows[a:b])
    if has_stream(run_dir, "params"):
        for path in chunk_files(run_dir, "params"):
            table = read_chunk(path, param_columns)
            sender.send_params(np.stack([table[c] for c in param_columns], axis=1))
    stream.close()
    world.close()
    if target in ("spawn", "serve"):
        if wait:
            stream.hold()
        return None
    return Path(target)


def _apply_events(world: Any, events: list[Any], step: int) -> None:
    """Apply (and drop from ``events``) the model events up to control ``step``."""
    while events and events[0].step <= step:
        world.apply_model_event(events.pop(0))
