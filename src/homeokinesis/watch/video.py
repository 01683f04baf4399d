"""Videos rendered offscreen from a run's logged states, never from the hot loop.

The model is rebuilt exactly from the run's config; each frame sets ``qpos`` from the
``qpos{k}`` columns of the signals log (and replays the scenario's obstacle events),
computes the kinematics and renders. Headless machines use ``MUJOCO_GL=egl``.

What a video shows and how it is written: :mod:`homeokinesis.watch.clips`.
Frames are rendered in worker processes (each with its own OpenGL context; the parent
encodes them in order), and every frame is a function of the run's files alone, so the
video is the same whatever the worker count.

The camera follows the agents' own bodies: it looks at the midpoint of the agents'
centres of mass (each agent's root bodies, found by its prefix) from the world config's
distance, elevation and azimuth, and backs away when the agents spread out of view. Its
path is computed per clip for all its frames first and smoothed forwards and backwards,
so it neither jitters nor lags. The floor planes and the world's lights move with the
camera in the rendered scene only (the floor by whole periods of its texture, so the
checker stays put): floor and shadows are drawn wherever the robots go, and the physics
model is untouched.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from homeokinesis.errors import HomeokinesisError
from homeokinesis.watch.clips import (
    CLIP_SECONDS,
    check_video_settings,
    frame_rows,
    shown_clips,
    video_record,
    write_video,
)

#: time constant of the camera path's smoothing, simulated s
SMOOTHING_S = 0.5
#: the agents fill at most 1 / FIT_MARGIN of the picture's half-width and half-height
FIT_MARGIN = 1.2
#: largest shadow map, texels a side: MuJoCo's default 4096 costs a software renderer
#: (EGL on llvmpipe) a third of each frame and looks the same at 640 x 480 (measured)
SHADOW_SIZE = 2048
#: frames a worker renders per task
CHUNK_FRAMES = 10
_TAB10 = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)


def render_video(
    run_dir: Path,
    *,
    out: Path | None = None,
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
    workers: int | None = None,
    progress: bool = False,
) -> Path:
    """Render a run to an mp4: by default the whole run in clips (module docstring).

    Args:
        run_dir: the run directory.
        out: the mp4 path (default run_dir/video.mp4); replaced once the new video is
            complete (choose it with :func:`homeokinesis.watch.clips.video_path` to
            keep an existing one).
        start: with ``seconds``: one stretch from this control step instead of clips.
        seconds: simulated time of that stretch, s (default 60 when ``start`` is given).
        clip_seconds: simulated time of one clip of the default video, s.
        speed: simulated seconds per video second.
        fps: video frames per second.
        width, height: size of the rendered picture, pixels.
        overlay: add a strip below the picture (:func:`strip_height` rows) with every
            agent's sensor values ``x``.
        label: write the step, the simulated time and the clip's moment on the picture.
        trace_window: simulated time the strip shows around the current step, s.
        workers: processes rendering frames (default: 2, or 1 on a one-core machine or
            for a video under 100 frames, rendered in this process).
        progress: show frames done and time left on stderr.

    Returns:
        The path of the video.

    Raises:
        HomeokinesisError: a setting out of range, or nothing logged to show.
    """
    check_video_settings(
        start=start,
        seconds=seconds,
        clip_seconds=clip_seconds,
        speed=speed,
        fps=fps,
        width=width,
        height=height,
        trace_window=trace_window,
        workers=workers,
    )
    run_dir = Path(run_dir)
    options = {
        "start": start,
        "seconds": seconds,
        "clip_seconds": clip_seconds,
        "speed": speed,
        "fps": fps,
        "width": width,
        "height": height,
        "overlay": overlay,
        "label": label,
        "trace_window": trace_window,
    }
    frames = VideoFrames(run_dir, **options)
    n = frames.count
    if workers is None:
        workers = min(2, os.cpu_count() or 1) if n >= 100 else 1
    workers = max(1, min(int(workers), math.ceil(n / CHUNK_FRAMES)))
    out = Path(out) if out is not None else run_dir / "video.mp4"
    show = None
    if progress:
        from homeokinesis.run.progress import ProgressBar

        show = ProgressBar(n, unit="frame")

    def counted(it: Iterable[np.ndarray]) -> Iterator[np.ndarray]:
        for k, frame in enumerate(it, 1):
            yield frame
            if show is not None:
                show(k)

    try:
        with contextlib.ExitStack() as stack:
            if workers == 1:
                stack.enter_context(frames)
                it: Iterable[np.ndarray] = frames.iter_frames()
            else:
                frames.close()  # the workers build their own
                it = stack.enter_context(_frames_from_workers(run_dir, options, frames, workers))
            write_video(out, counted(it), fps=fps, record=frames.record())
    finally:
        if show is not None:
            show.close()
    return out


@contextlib.contextmanager
def _frames_from_workers(
    run_dir: Path, options: dict[str, Any], frames: VideoFrames, workers: int
) -> Iterator[Iterator[np.ndarray]]:
    """The frames, in order, rendered by ``workers`` fresh interpreters.

    Worker ``w`` renders chunks ``w, w + workers, ...`` of ``CHUNK_FRAMES`` frames and
    writes them, raw, to its stdout; the frames are read back chunk by chunk in order
    (a worker waits while its pipe is full). Fresh interpreters, not forked ones: a
    fork would inherit the parent's threads and OpenGL state, and multiprocessing's
    spawn would re-run an unguarded ``__main__`` script of the caller.
    """
    import subprocess
    import sys
    import tempfile

    env = dict(os.environ)
    package_root = str(Path(__file__).resolve().parents[2])  # the folder of the package
    env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, env.get("PYTHONPATH")) if p)
    env.setdefault("LP_NUM_THREADS", "1")  # one renderer thread each: they share the cores
    spec = json.dumps({"run_dir": str(run_dir), "options": options, "workers": workers})
    procs, logs = [], []
    try:
        for w in range(workers):
            log = tempfile.TemporaryFile()
            logs.append(log)
            procs.append(
                subprocess.Popen(
                    [sys.executable, "-c", _WORKER_CODE, spec, str(w)],
                    stdout=subprocess.PIPE,
                    stderr=log,
                    stdin=subprocess.DEVNULL,
                    env=env,
                )
            )
        yield _read_chunks(frames, procs, logs)
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()  # an interrupt or an error here: stop the workers now
            proc.wait()
            if proc.stdout is not None:
                proc.stdout.close()
        for log in logs:
            log.close()


def _read_chunks(frames: VideoFrames, procs: list[Any], logs: list[Any]) -> Iterator[np.ndarray]:
    shape = (frames.height + frames.strip, frames.width, 3)
    size = int(np.prod(shape))
    for c, k in enumerate(range(0, frames.count, CHUNK_FRAMES)):
        n = min(frames.count, k + CHUNK_FRAMES) - k
        proc = procs[c % len(procs)]
        data = proc.stdout.read(n * size)
        if len(data) != n * size:
            proc.wait()
            log = logs[c % len(procs)]
            log.seek(0)
            lines = log.read().decode(errors="replace").strip().splitlines()
            raise HomeokinesisError(
                f"a video worker stopped at frame {k} (exit status {proc.returncode}): "
                + (lines[-1] if lines else "no message")
            )
        yield from np.frombuffer(data, np.uint8).reshape(n, *shape)


_WORKER_CODE = "from homeokinesis.watch.video import _worker_main; _worker_main()"


def _worker_main() -> None:
    """A render worker (see :func:`_frames_from_workers`): argv is the job's JSON and
    this worker's index."""
    import signal
    import sys

    # Ctrl-C reaches the whole process group: the parent alone handles it (and stops
    # the workers)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    spec, w = json.loads(sys.argv[1]), int(sys.argv[2])
    frames = VideoFrames(Path(spec["run_dir"]), **spec["options"])
    out = sys.stdout.buffer
    with frames:
        step = CHUNK_FRAMES * spec["workers"]
        for k in range(w * CHUNK_FRAMES, frames.count, step):
            block = frames.render(k, min(frames.count, k + CHUNK_FRAMES))
            try:
                out.write(block.tobytes())
                out.flush()
            except BrokenPipeError:  # the parent has gone: nothing more to do
                os._exit(0)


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


def strip_height(height: int) -> int:
    """Rows of the sensor strip that ``overlay=True`` adds below a picture ``height`` high
    (a multiple of 8, as video codecs want)."""
    return max(32, 8 * round(height * 0.3 / 8))


def agent_roots(model: mujoco.MjModel, prefixes: Sequence[str] = ()) -> list[np.ndarray]:
    """The root bodies (children of the world body) of each agent.

    Args:
        model: the world.
        prefixes: the agents' prefixes (meta.json ``agents[*].prefix``); the robots name
            their bodies ``{prefix}/...``.

    Returns:
        Per agent, the ids of its root bodies. Without prefixes, or when a prefix names
        no body, each massive child of the world body counts as one agent.
    """
    top = [b for b in range(1, model.nbody) if model.body_parentid[b] == 0]
    found = [
        np.array([b for b in top if model.body(b).name.startswith(f"{p}/")], dtype=np.int64)
        for p in prefixes
    ]
    if found and all(len(f) for f in found):
        return found
    massive = [np.array([b]) for b in top if model.body_subtreemass[b] > 0]
    return massive or [np.array(top or [0])]


class FollowCamera:
    """A free camera that keeps the agents in the middle of the picture.

    It looks at the midpoint of the agents' centres of mass (the mass-weighted subtree
    centres of each agent's root bodies) from ``distance``, farther where the agents'
    geoms would leave the middle ``1 / FIT_MARGIN`` of the picture.

    Args:
        model: the world.
        roots: per agent, its root bodies (:func:`agent_roots`).
        distance: the least camera distance, m.
        elevation, azimuth: view direction, degrees (MuJoCo's convention: elevation < 0
            looks down, azimuth 90 looks along +y).
        aspect: picture width / height.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        roots: Sequence[np.ndarray],
        *,
        distance: float,
        elevation: float,
        azimuth: float,
        aspect: float,
    ) -> None:
        self.model = model
        self.distance, self.elevation, self.azimuth = distance, elevation, azimuth
        self._roots = [np.asarray(r, dtype=np.int64) for r in roots]
        self._mass = [model.body_subtreemass[r] for r in self._roots]
        mine = np.isin(model.body_rootid, np.concatenate(self._roots))
        mine[0] = False  # never the world's own scenery
        self._geoms = np.flatnonzero(mine[model.geom_bodyid])
        self._rbound = model.geom_rbound[self._geoms]
        el, az = math.radians(elevation), math.radians(azimuth)
        self.forward = np.array(
            [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
        )
        self.right = np.array([math.sin(az), -math.cos(az), 0.0])
        self.up = np.cross(self.right, self.forward)
        half_y = math.radians(model.vis.global_.fovy) / 2
        self.tan_half = (aspect * math.tan(half_y), math.tan(half_y))  # (x, y)
        #: the largest horizontal reach of the agents' geoms from a lookat point seen, m
        self.radius = 0.0

    def target(self, data: mujoco.MjData) -> tuple[np.ndarray, float]:
        """Unsmoothed lookat ``(3,)`` and distance (m) for ``data``, whose kinematics and
        ``subtree_com`` (``mj_comPos``) are current."""
        centres = np.array(
            [
                (m @ data.subtree_com[r]) / m.sum() if m.sum() > 0 else data.xpos[r].mean(0)
                for r, m in zip(self._roots, self._mass)
            ]
        )
        lookat = (centres.min(0) + centres.max(0)) / 2
        need = self.distance
        if len(self._geoms):
            rel = data.geom_xpos[self._geoms] - lookat
            radius = float(np.max(np.hypot(rel[:, 0], rel[:, 1]) + self._rbound))
            self.radius = max(self.radius, radius)
            depth = rel @ self.forward
            for axis, tan_half in zip((self.right, self.up), self.tan_half):
                extent = np.abs(rel @ axis) + self._rbound
                need = max(need, float(np.max(FIT_MARGIN * extent / tan_half - depth)))
        return lookat, need

    def path(
        self, data: mujoco.MjData, qpos: np.ndarray, *, frame_dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The smoothed camera path through the states ``qpos``.

        Args:
            data: scratch data of ``model`` (its qpos and kinematics are overwritten).
            qpos: (n_frames, nq) the states shown.
            frame_dt: simulated time between frames, s.

        Returns:
            lookat (n_frames, 3), m, and distance (n_frames,), m.
        """
        model = self.model
        targets = np.empty((len(qpos), 4))
        for k, q in enumerate(qpos):
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            look, dist = self.target(data)
            targets[k, :3], targets[k, 3] = look, dist
        # smoothing would shave the peaks of the distance (an agent would leave the
        # picture for a moment): smooth the distance's running maximum over +-2 time
        # constants instead
        reach = math.ceil(2 * SMOOTHING_S / frame_dt)
        padded = np.pad(targets[:, 3], reach, mode="edge")
        targets[:, 3] = np.lib.stride_tricks.sliding_window_view(padded, 2 * reach + 1).max(1)
        smooth = smooth_both_ways(targets, alpha=1.0 - math.exp(-frame_dt / SMOOTHING_S))
        return smooth[:, :3], smooth[:, 3]


def smooth_both_ways(x: np.ndarray, *, alpha: float) -> np.ndarray:
    """First-order low-pass filter run forwards, then backwards (zero phase: no lag).

    Args:
        x: (n, k) samples.
        alpha: weight of each new sample, in (0, 1]; 1 leaves ``x`` unchanged.

    Returns:
        (n, k) the smoothed samples.
    """
    y = np.array(x, dtype=float)
    for i in range(1, len(y)):
        y[i] = y[i - 1] + alpha * (y[i] - y[i - 1])
    for i in range(len(y) - 2, -1, -1):
        y[i] = y[i + 1] + alpha * (y[i] - y[i + 1])
    return y


class FrameRenderer:
    """Offscreen pictures of a world from a :class:`FollowCamera`'s path.

    The floor planes of the world body move under the camera by whole periods of their
    texture, and the fixed lights of the world body move with them (so shadows are cast
    wherever the agents are); both only in the rendered scene, never in the model.

    Args:
        model, data: the world; ``data.qpos`` is overwritten per frame.
        width, height: picture size, pixels.
        view: the camera's direction.

    Raises:
        HomeokinesisError: no OpenGL context (headless without ``MUJOCO_GL=egl``).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        *,
        width: int,
        height: int,
        view: FollowCamera,
    ) -> None:
        self.model, self.data, self.view = model, data, view
        self.width, self.height = width, height
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.elevation, self.camera.azimuth = view.elevation, view.azimuth
        self._planes = _floor_planes(model, data)
        self._lights = {
            i: data.light_xpos[i].copy()
            for i in range(model.nlight)
            if model.light_bodyid[i] == 0
            and model.light_mode[i] == mujoco.mjtCamLight.mjCAMLIGHT_FIXED
        }
        self.renderer: Any = None

    def fit_scenery(self, distance: np.ndarray, lookat: np.ndarray) -> None:
        """Grow the drawn floor and the shadowed area to what a camera path sees.

        Changes drawing parameters of ``model`` (the floor planes' drawn size, the shadow
        map's extent; a video's model is a copy that is never stepped); call after
        :meth:`FollowCamera.path` and before the first :meth:`render`.

        Args:
            distance: (n,) camera distances, m.
            lookat: (n, 3) lookat points, m.
        """
        model = self.model
        far = model.vis.map.zfar * model.stat.extent
        d = float(np.max(distance))
        height = float(np.max(lookat[:, 2])) if len(lookat) else 0.0
        for g, (origin, _, period) in self._planes.items():
            size = model.geom_size[g, :2]
            matid = model.geom_matid[g]
            scales_texture = matid >= 0 and not model.mat_texuniform[matid]
            if np.all(size > 0) and not scales_texture:
                reach = _view_reach(self.view, d, height - origin[2], far)
                model.geom_size[g, :2] = np.maximum(size, reach + period)
        # A directional light shadows a square of +-shadowclip * extent about its position
        # (which follows the lookat point), and MuJoCo draws dark dashes along the square's
        # edges: reach the picture's edges where that keeps the shadow map sharp enough.
        reach = _view_reach(self.view, d, height, far)
        clip = max(self.view.radius + 2.0, min(reach, 3.0 * d))
        model.vis.map.shadowclip = max(model.vis.map.shadowclip, clip / model.stat.extent)

    def render(
        self, qpos: np.ndarray, lookat: np.ndarray, distance: float, *, out: np.ndarray
    ) -> np.ndarray:
        """Render the state ``qpos`` (nq,) seen from ``lookat`` (3,) at ``distance`` (m)
        into ``out`` (height, width, 3) uint8."""
        if self.renderer is None:
            self.open()
        model, data = self.model, self.data
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_camlight(model, data)
        self.camera.lookat[:] = lookat
        self.camera.distance = distance
        self.renderer.update_scene(data, camera=self.camera)
        self.follow(self.renderer.scene, lookat)
        return self.renderer.render(out=out)

    def follow(self, scene: mujoco.MjvScene, lookat: np.ndarray) -> None:
        """Move the floor planes and the world's lights of ``scene`` under ``lookat``.

        The lights move with the first floor, by whole texture periods too: shadows and
        floor then meet exactly as at the world's origin (MuJoCo's shadow map shows its
        texel grid as faint dashes, which would crawl with a light moved smoothly).
        """
        shift = None
        for i in range(scene.ngeom):
            geom = scene.geoms[i]
            if geom.objtype == mujoco.mjtObj.mjOBJ_GEOM and geom.objid in self._planes:
                origin, axes, period = self._planes[geom.objid]
                whole = np.round(((lookat - origin) @ axes[:, :2]) / period) * period
                moved = axes[:, :2] @ whole
                geom.pos[:] = origin + moved
                if shift is None:
                    shift = moved
        if shift is None:
            shift = lookat
        for i in range(scene.nlight):
            light = scene.lights[i]
            if light.id in self._lights:
                light.pos[:2] = self._lights[light.id][:2] + shift[:2]

    def open(self) -> None:
        """Make the OpenGL context (done by the first :meth:`render`)."""
        model = self.model
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        try:
            self.renderer = mujoco.Renderer(model, self.height, self.width)
        except Exception as exc:
            raise HomeokinesisError(
                f"offscreen rendering failed ({exc}); on a headless machine set MUJOCO_GL=egl "
                "(or osmesa) before mujoco is first imported"
            ) from exc

    def close(self) -> None:
        """Free the OpenGL context; safe to call more than once."""
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _floor_planes(
    model: mujoco.MjModel, data: mujoco.MjData
) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """geom id -> (position (3,), axes (3, 3) as columns, texture period along x and y
    (2,), m) of each upward plane of the world body: moving a plane by whole periods
    leaves its checker where it was."""
    out = {}
    for g in range(model.ngeom):
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE or model.geom_bodyid[g] != 0:
            continue
        axes = data.geom_xmat[g].reshape(3, 3).copy()
        if axes[2, 2] < 0.999:  # a wall, not a floor
            continue
        size = model.geom_size[g, :2]
        matid = model.geom_matid[g]
        period = np.full(2, 2.0 * model.geom_size[g, 2] if model.geom_size[g, 2] > 0 else 1.0)
        if matid >= 0:
            # MuJoCo maps 2 / texrepeat m per texture (texuniform or infinite planes),
            # else 2 * size / texrepeat
            rep = model.mat_texrepeat[matid]
            for k in range(2):
                if rep[k] > 0:
                    uniform = model.mat_texuniform[matid] or size[k] <= 0
                    period[k] = 2.0 / rep[k] if uniform else 2.0 * size[k] / rep[k]
        out[g] = (data.geom_xpos[g].copy(), axes, period)
    return out


def _view_reach(view: FollowCamera, distance: float, height: float, far: float) -> float:
    """How far from the lookat point the picture's corners meet the floor ``height`` m
    below it (at most ``far``, m)."""
    camera = -distance * view.forward
    reach = 0.0
    for sx in (-1, 1):
        for sy in (-1, 1):
            ray = (
                view.forward + sx * view.tan_half[0] * view.right + sy * view.tan_half[1] * view.up
            )
            ray /= np.linalg.norm(ray)
            t = (-height - camera[2]) / ray[2] if ray[2] < -1e-9 else far
            hit = camera + min(t, far) * ray
            reach = max(reach, float(np.hypot(hit[0], hit[1])))
    return min(reach, far)


class TraceOverlay:
    """The agents' sensor traces in a strip below the picture.

    The traces are drawn with Pillow (a dependency of imageio and matplotlib) straight
    into the frame: about a millisecond per frame, where a matplotlib figure takes tens.

    Args:
        steps: (T,) the logged steps.
        traces: per agent, (T, n) its sensor values.
        names: per agent, its prefix (drawn at its band).
        step_seconds: simulated time of one control step, s.
        window_steps: steps shown in the strip, centred on the current step.
        width: frame width, pixels.
        strip: strip height, pixels.
        span: first and last step shown in the video (fixes the traces' scale).
    """

    def __init__(
        self,
        steps: np.ndarray,
        traces: Sequence[np.ndarray],
        names: Sequence[str],
        *,
        step_seconds: float,
        window_steps: int,
        width: int,
        strip: int,
        span: tuple[int, int],
    ) -> None:
        from PIL import Image, ImageDraw, ImageFont  # Pillow: a dependency of imageio

        self.steps, self.traces, self.names = steps, list(traces), list(names)
        self.step_seconds, self.window = step_seconds, window_steps
        self.width, self.strip = width, strip
        lo, hi = np.searchsorted(steps, [span[0] - window_steps, span[1] + window_steps])
        self.ranges = []
        for x in self.traces:
            shown = x[lo:hi]
            shown = shown[np.isfinite(shown)]
            a, b = (float(shown.min()), float(shown.max())) if shown.size else (-1.0, 1.0)
            self.ranges.append((a, b) if b - a > 1e-9 else (a - 1.0, b + 1.0))
        self._Image, self._ImageDraw = Image, ImageDraw
        self._strip = Image.new("RGB", (width, max(strip, 1)))
        self._draw = ImageDraw.Draw(self._strip)
        self._font = _font(ImageFont, max(9, strip // 9))

    def draw(self, frame: np.ndarray, step: int, picture_height: int) -> None:
        """Draw the strip of ``frame`` (picture_height + strip, width, 3) at control
        ``step``."""
        if self.strip <= 0:
            return
        d = self._draw
        w, h = self.width, self.strip
        d.rectangle((0, 0, w, h), fill=(18, 18, 22))
        half = self.window / 2
        i0, i1 = np.searchsorted(self.steps, [step - half, step + half + 1])
        bands = max(1, len(self.traces))
        band = h / bands
        for a, (x, (lo, hi), name) in enumerate(zip(self.traces, self.ranges, self.names)):
            top = a * band
            if a:
                d.line((0, top, w, top), fill=(70, 70, 80))
            if lo < 0 < hi:
                z = top + 2 + (hi / (hi - lo)) * (band - 4)
                d.line((0, z, w, z), fill=(50, 50, 58))
            n = i1 - i0
            if n >= 2:
                idx = np.unique(np.linspace(i0, i1 - 1, min(n, 2 * w)).astype(np.int64))
                px = (self.steps[idx] - (step - half)) * (w / self.window)
                for c in range(x.shape[1]):
                    py = top + 2 + (hi - x[idx, c]) / (hi - lo) * (band - 4)
                    ok = np.isfinite(py)
                    pts = np.column_stack((px[ok], py[ok])).ravel().tolist()
                    if len(pts) >= 4:
                        d.line(pts, fill=_TAB10[c % len(_TAB10)], width=1)
            d.text((3, top + 1), f"{name} x", fill=(200, 200, 210), font=self._font)
        d.line((w / 2, 0, w / 2, h), fill=(235, 235, 235))
        frame[picture_height:] = np.asarray(self._strip)


class StepLabel:
    """The step, the simulated time and a note, white with a dark outline, at the top
    left of a picture (Pillow's own font, ``width / 40`` pixels high).

    Args:
        width: picture width, pixels.
        step_seconds: simulated time of one control step, s.
    """

    def __init__(self, width: int, *, step_seconds: float) -> None:
        from PIL import Image, ImageDraw, ImageFont

        self._Image, self._ImageDraw = Image, ImageDraw
        self.step_seconds = step_seconds
        self._font = _font(ImageFont, max(10, int(width / 40)))

    def draw(self, picture: np.ndarray, step: int, note: str = "") -> None:
        """Write control ``step``, its time and ``note`` onto ``picture`` (h, w, 3)."""
        steps = f"{step:,}".replace(",", " ")
        text = f"step {steps}   t = {step * self.step_seconds:.2f} s"
        if note:
            text += f"   {note}"
        font = self._font
        _, _, x1, y1 = font.getbbox(text, stroke_width=2)
        w, h = min(picture.shape[1], x1 + 8), min(picture.shape[0], y1 + 6)
        patch = self._Image.fromarray(picture[:h, :w])
        self._ImageDraw.Draw(patch).text(
            (4, 3), text, fill=(255, 255, 255), font=font, stroke_width=2, stroke_fill=(0, 0, 0)
        )
        picture[:h, :w] = np.asarray(patch)


def _font(image_font: Any, size: int) -> Any:
    """Pillow's own font at ``size`` pixels (a bitmap font on Pillow < 10.1)."""
    try:
        return image_font.load_default(size=size)
    except TypeError:
        return image_font.load_default()
