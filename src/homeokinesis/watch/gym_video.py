"""The video of a run of a MuJoCo-based Gymnasium environment (the gym body's video hook).

Frames come from the environment's own ``render()`` at the logged ``qpos``; which rows
are shown, and how the file is written, is :mod:`homeokinesis.watch.clips`' as for every
other video.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from homeokinesis.errors import HomeokinesisError
from homeokinesis.robots.gym.env import make_env


def render_gym_video(
    run_dir: Path,
    *,
    out: Path | None = None,
    start: int | None = None,
    seconds: float | None = None,
    clip_seconds: float | None = None,
    speed: float = 2.0,
    fps: int = 25,
    width: int = 640,
    height: int = 480,
    progress: bool = False,
    **_: Any,
) -> Path:
    """A video of a run of a MuJoCo-based environment, from the logged ``qpos``, each
    frame rendered by the environment's own ``render()`` (its camera, its scene).

    It shows what :func:`homeokinesis.watch.video.render_video` shows (by default
    clips of the whole run, else ``seconds`` from ``start``), written the same way (a
    temporary file renamed once complete, what it shows in ``NAME.mp4.json``)."""
    import mujoco

    from homeokinesis.run.config import read_config
    from homeokinesis.storage.reading import read_meta, read_stream
    from homeokinesis.watch.clips import (
        CLIP_SECONDS,
        check_video_settings,
        frame_rows,
        shown_clips,
        video_record,
        write_video,
    )

    check_video_settings(
        start=start,
        seconds=seconds,
        clip_seconds=clip_seconds,
        speed=speed,
        fps=fps,
        width=width,
        height=height,
    )
    run_dir = Path(run_dir)
    cfg = read_config(run_dir)
    meta = read_meta(run_dir)
    qcols = [c for c in meta["signal_columns"] if c.startswith("qpos")]
    if not qcols:
        raise HomeokinesisError(
            f"{run_dir}: {cfg.body.env_id} is not MuJoCo-based, so its states are not logged "
            "and no video can be rendered afterwards"
        )
    cols = read_stream(run_dir, "signals", ["step", *qcols])
    steps = cols["step"]
    qpos = np.stack([cols[c] for c in qcols], axis=1)
    dt = cfg.control_interval
    clips = shown_clips(
        run_dir,
        cfg,
        int(steps[-1]),
        start=start,
        seconds=seconds,
        clip_seconds=CLIP_SECONDS if clip_seconds is None else clip_seconds,
        speed=speed,
    )
    rows, _ = frame_rows(steps, clips, step_seconds=dt, speed=speed, fps=fps)
    try:
        env = make_env(cfg.body, render_mode="rgb_array", width=width, height=height)
    except Exception:
        env = make_env(cfg.body, render_mode="rgb_array")
    env.reset(seed=0)
    unwrapped = env.unwrapped
    out = Path(out) if out is not None else run_dir / "video.mp4"
    show = None
    if progress:
        from homeokinesis.run.progress import ProgressBar

        show = ProgressBar(len(rows), unit="frame")

    def frames() -> Any:
        for k, r in enumerate(rows, 1):
            unwrapped.data.qpos[:] = qpos[r]
            unwrapped.data.qvel[:] = 0.0
            mujoco.mj_forward(unwrapped.model, unwrapped.data)
            yield np.asarray(env.render())
            if show is not None:
                show(k)

    record = video_record(clips, step_seconds=dt, speed=speed, fps=fps, frames=len(rows))
    try:
        write_video(out, frames(), fps=fps, record=record)
    finally:
        env.close()
        if show is not None:
            show.close()
    return out
