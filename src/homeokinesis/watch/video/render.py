"""Rendering a run to an mp4: :func:`render_video`, with its frames rendered in this
process or in worker processes (fresh interpreters, each with its own OpenGL context)
and encoded here in order.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from homeokinesis.errors import HomeokinesisError
from homeokinesis.watch.clips import CLIP_SECONDS, check_video_settings, write_video
from homeokinesis.watch.video.frames import CHUNK_FRAMES, VideoFrames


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
    package_root = str(Path(__file__).resolve().parents[3])  # the folder of the package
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


_WORKER_CODE = "from homeokinesis.watch.video.render import _worker_main; _worker_main()"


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
