"""A run's video frames (:class:`VideoFrames`): the model rebuilt from the run's config,
the rows each frame shows, the camera path, the obstacle events replayed, the label and
the sensor strip; every frame a function of the run's files alone.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from homeokinesis.watch.clips import CLIP_SECONDS, frame_rows, shown_clips, video_record
from homeokinesis.watch.video.camera import FollowCamera, agent_roots
from homeokinesis.watch.video.offscreen import FrameRenderer
from homeokinesis.watch.video.overlay import StepLabel, TraceOverlay, strip_height

#: largest shadow map, texels a side: MuJoCo's default 4096 costs a software renderer
#: (EGL on llvmpipe) a third of each frame and looks the same at 640 x 480 (measured)
SHADOW_SIZE = 2048
#: frames a worker renders per task
CHUNK_FRAMES = 10


class VideoFrames:
    """A run's video frames, each a function of the run's files alone.

    Everything (the clips, the log rows, the camera path) is computed at construction
    from the run directory, so any process makes the same frames; :meth:`render`
    renders any range of them. Takes the arguments of :func:`render_video` (less
    ``out``, ``workers`` and ``progress``).
    """

    def __init__(
        self,
        run_dir: Path,
        *,
        start: int | None = None,
        seconds: float | None = None,
        clip_seconds: float = CLIP_SECONDS,
        speed: float = 2.0,
        fps: int = 25,
        width: int = 640,
        height: int = 480,
        overlay: bool = False,
        label: bool = True,
        trace_window: float = 10.0,
    ) -> None:
        from homeokinesis.run.config import read_config
        from homeokinesis.storage.reading import read_meta, read_stream

        self.run_dir = Path(run_dir)
        cfg = self.cfg = read_config(self.run_dir)
        meta = read_meta(self.run_dir)
        prefixes = [a["prefix"] for a in meta.get("agents", [])]
        self.nq_cols = [c for c in meta["signal_columns"] if c.startswith("qpos")]
        x_cols = {
            p: [c for c in meta["signal_columns"] if re.fullmatch(rf"{re.escape(p)}/x\d+", c)]
            for p in prefixes
        }
        wanted_cols = (
            [*self.nq_cols, *(c for cs in x_cols.values() for c in cs)] if overlay else self.nq_cols
        )
        cols = read_stream(self.run_dir, "signals", ["step", *wanted_cols])
        steps = self.steps = cols["step"]
        self.qpos = np.stack([cols[c] for c in self.nq_cols], axis=1)
        dt = self.step_seconds = cfg.control_interval
        self.speed, self.fps = speed, fps
        self.width, self.height = width, height
        self.clips = shown_clips(
            self.run_dir,
            cfg,
            int(steps[-1]),
            start=start,
            seconds=seconds,
            clip_seconds=clip_seconds,
            speed=speed,
        )
        self.rows, self.clip_of = frame_rows(
            steps, self.clips, step_seconds=dt, speed=speed, fps=fps
        )
        self.count = len(self.rows)
        self._prefixes = prefixes
        self._build_scene()
        self.strip = strip_height(height) if overlay else 0
        self.painter = (
            TraceOverlay(
                steps,
                [np.stack([cols[c] for c in x_cols[p]], axis=1) for p in prefixes if x_cols[p]],
                [p for p in prefixes if x_cols[p]],
                step_seconds=dt,
                window_steps=max(2, round(trace_window / dt)),
                width=width,
                strip=self.strip,
                span=(int(steps[self.rows[0]]), int(steps[self.rows[-1]])),
            )
            if overlay
            else None
        )
        self.label = StepLabel(width, step_seconds=dt) if label or overlay else None

    def _build_scene(self) -> None:
        """The world (its obstacles as at step 0), the camera path and the renderer."""
        from homeokinesis.run.runner import Simulation

        cfg = self.cfg
        sim = Simulation(cfg, None)
        self.world, model, data = sim.world, sim.model, sim.data
        model.vis.quality.shadowsize = min(model.vis.quality.shadowsize, SHADOW_SIZE)
        view = FollowCamera(
            model,
            agent_roots(model, self._prefixes),
            distance=cfg.world.camera_distance,
            elevation=cfg.world.camera_elevation,
            azimuth=cfg.world.camera_azimuth,
            aspect=self.width / self.height,
        )
        # one smoothed path per clip: the camera cuts between clips, as the video does
        looks, dists = [], []
        for c in range(len(self.clips)):
            shown = self.rows[self.clip_of == c]
            if len(shown):
                look, dist = view.path(data, self.qpos[shown], frame_dt=self.speed / self.fps)
                looks.append(look)
                dists.append(dist)
        self.lookat, self.distance = np.concatenate(looks), np.concatenate(dists)
        self.renderer = FrameRenderer(model, data, width=self.width, height=self.height, view=view)
        self.renderer.fit_scenery(self.distance, self.lookat)
        self._events = sorted(
            (e for e in cfg.events if e.kind.endswith("obstacle")), key=lambda e: e.step
        )
        self._applied = 0
        self._next = 0  # the frame after the last one rendered

    def render(self, first: int, last: int) -> np.ndarray:
        """Frames ``first`` to ``last`` (exclusive): (last - first, height + strip,
        width, 3) uint8."""
        if first < self._next:  # going back: the obstacles as they were, from step 0
            self.renderer.close()
            self._build_scene()
        out = np.zeros((last - first, self.height + self.strip, self.width, 3), np.uint8)
        for k in range(first, last):
            r = self.rows[k]
            step = int(self.steps[r])
            while self._applied < len(self._events) and self._events[self._applied].step <= step:
                self.world.apply_model_event(self._events[self._applied])
                self._applied += 1
            frame = out[k - first]
            self.renderer.render(
                self.qpos[r], self.lookat[k], self.distance[k], out=frame[: self.height]
            )
            if self.label is not None:
                moments = self.clips[self.clip_of[k]].moments
                self.label.draw(frame[: self.height], step, ", ".join(moments))
            if self.painter is not None:
                self.painter.draw(frame, step, self.height)
        self._next = last
        return out

    def iter_frames(self, chunk: int = CHUNK_FRAMES) -> Iterator[np.ndarray]:
        """Every frame in order, rendered here."""
        for k in range(0, self.count, chunk):
            yield from self.render(k, min(self.count, k + chunk))

    def record(self) -> dict[str, Any]:
        """What the video shows (:func:`video_record`)."""
        return video_record(
            self.clips,
            step_seconds=self.step_seconds,
            speed=self.speed,
            fps=self.fps,
            frames=self.count,
        )

    def close(self) -> None:
        """Free the OpenGL context (safe to call more than once)."""
        self.renderer.close()

    def __enter__(self) -> VideoFrames:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
