"""What a video of a run shows, and how a video file is written; no MuJoCo here.

What a video shows (:func:`plan_clips`): by default the whole run, in clips of
``CLIP_SECONDS`` simulated seconds at documented moments: the **start** (from step 0),
the motion **onset** (the robot's ``onset`` metric in metrics.json, a quarter of the clip
before it), the **middle** of the run (centred), every scripted **event** (a quarter
before it) and the **end** (up to the last logged step). Clips that overlap are joined;
the video lasts at most ``MAX_VIDEO_SECONDS`` (the clips shrink, then events are thinned
evenly). Each frame carries the step, the simulated time and the moment it belongs to.
With ``start`` or ``seconds`` given, one stretch from ``start`` instead. What was shown
is recorded beside the video in ``NAME.mp4.json`` (:func:`video_record`), which the
report reads.

A video is written to a hidden temporary folder beside its target and renamed over it
only once complete (:func:`write_video`): a render stopped by Ctrl-C, SIGTERM or an
error leaves whatever was there before, and no temporary file. :func:`video_path`
never picks an existing video unless asked. Both renderers (ours,
:mod:`homeokinesis.watch.video`, and Gymnasium's, :mod:`homeokinesis.watch.gym_video`)
use this module.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import re
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from homeokinesis.errors import HomeokinesisError

#: simulated time of one clip of the default video, s
CLIP_SECONDS = 10.0
#: the longest default video, s of video
MAX_VIDEO_SECONDS = 60.0
#: the shortest clip the default video shrinks its clips to before it drops events, s
MIN_CLIP_SECONDS = 2.0


@dataclasses.dataclass(frozen=True)
class Clip:
    """A stretch of a run a video shows.

    Attributes:
        moments: what it was chosen for (``start``, ``onset``, ``middle``, an event,
            ``end``); empty for a stretch asked for by ``start``/``seconds``.
        first: its first control step.
        last: the control step it ends at (its frames lie in ``[first, last)``).
    """

    moments: tuple[str, ...]
    first: int
    last: int


def plan_clips(
    moments: Sequence[tuple[str, int, float]],
    *,
    last_step: int,
    clip_steps: int,
    max_steps: int,
    min_clip_steps: int = 1,
) -> list[Clip]:
    """The clips of a video showing ``moments`` of a run, joined where they overlap.

    Args:
        moments: (name, control step, lead) per moment: its clip starts ``lead *
            clip_steps`` before the step (0: from it, 0.5: centred, 1: up to it).
            The first four (start, onset, middle, end where present) are always kept;
            later ones (events) are thinned evenly when they do not fit.
        last_step: the run's last logged step; clips are moved inside ``[0, last_step]``.
        clip_steps: control steps of one clip.
        max_steps: control steps all clips together may show.
        min_clip_steps: clips shrink down to this before moments are dropped.

    Returns:
        The clips in step order, none overlapping.
    """
    kept = list(moments)
    keep_always = min(4, len(kept))
    while len(kept) > keep_always and len(kept) * min_clip_steps > max_steps:
        extra = kept[keep_always:]
        n = max(0, max_steps // max(1, min_clip_steps) - keep_always)
        idx = np.unique(np.linspace(0, len(extra) - 1, n).round().astype(int)) if n else []
        kept = kept[:keep_always] + [extra[i] for i in idx]
    length = max(1, min(clip_steps, max_steps // max(1, len(kept)), last_step + 1))
    spans = []
    for name, step, lead in kept:
        first = round(step - lead * length)
        first = min(max(0, first), max(0, last_step + 1 - length))
        spans.append((first, first + length, name))
    spans.sort(key=lambda s: s[0])  # stable: joined moments keep their order
    clips: list[list[Any]] = []
    for first, last, name in spans:
        if clips and first <= clips[-1][1]:
            clips[-1][1] = max(clips[-1][1], last)
            if name not in clips[-1][2]:
                clips[-1][2].append(name)
        else:
            clips.append([first, last, [name]])
    return [Clip(tuple(names), first, last) for first, last, names in clips]


def run_moments(run_dir: Path, cfg: Any, last_step: int) -> list[tuple[str, int, float]]:
    """The moments the default video shows (see the module docstring), as
    :func:`plan_clips` takes them: start, onset (if metrics.json has it), middle, end,
    then the scripted events within the log."""
    from homeokinesis.worlds.registry import robot_entry

    moments: list[tuple[str, int, float]] = [("start", 0, 0.0)]
    onset_key = dict(robot_entry(cfg.robot).summary).get("onset")
    metrics_path = Path(run_dir) / "metrics.json"
    if onset_key and metrics_path.is_file():
        value: Any = json.loads(metrics_path.read_text())
        for part in onset_key.split("."):
            value = value.get(part) if isinstance(value, dict) else None
        if isinstance(value, (int, float)) and 0 <= value <= last_step:
            moments.append(("onset", int(value), 0.25))
    moments += [("middle", (last_step + 1) // 2, 0.5), ("end", last_step + 1, 1.0)]
    for e in sorted(cfg.events, key=lambda e: e.step):
        if 0 < e.step <= last_step:
            what = f"{e.kind} {e.target}".strip()
            moments.append((f"{what} at step {e.step}", e.step, 0.25))
    return moments


def shown_clips(
    run_dir: Path,
    cfg: Any,
    last_step: int,
    *,
    start: int | None,
    seconds: float | None,
    clip_seconds: float,
    speed: float,
) -> list[Clip]:
    """What a video of the run shows: with ``start`` and ``seconds`` both None the
    default clips (:func:`run_moments`, :func:`plan_clips`, at most
    ``MAX_VIDEO_SECONDS`` of video at ``speed``), else ``seconds`` (default 60) of
    simulated time from step ``start`` (default 0), cut at the log's ``last_step``."""
    dt = cfg.control_interval
    if start is None and seconds is None:
        return plan_clips(
            run_moments(run_dir, cfg, last_step),
            last_step=last_step,
            clip_steps=max(1, round(clip_seconds / dt)),
            max_steps=max(1, round(MAX_VIDEO_SECONDS * speed / dt)),
            min_clip_steps=max(1, round(MIN_CLIP_SECONDS / dt)),
        )
    first = int(start or 0)
    span = 60.0 if seconds is None else seconds
    return [Clip((), first, min(first + max(1, round(span / dt)), last_step + 1))]


def check_video_settings(**settings: float | None) -> None:
    """Refuse a video setting out of range (None: not given), naming it.

    ``start`` >= 0; ``fps``, ``workers`` >= 1; ``width``, ``height`` >= 16 pixels; the
    others (``seconds``, ``clip_seconds``, ``speed``, ``trace_window``) > 0.

    Raises:
        HomeokinesisError: the first setting out of range.
    """
    least = {"start": 0, "fps": 1, "workers": 1, "width": 16, "height": 16}
    for name, value in settings.items():
        if value is None:
            continue
        if name in least and value < least[name]:
            raise HomeokinesisError(f"video {name} must be at least {least[name]}, got {value}")
        if name not in least and not value > 0:
            raise HomeokinesisError(f"video {name} must be positive, got {value}")


def frame_rows(
    steps: np.ndarray, clips: Sequence[Clip], *, step_seconds: float, speed: float, fps: float
) -> tuple[np.ndarray, np.ndarray]:
    """The log rows the frames show: both video paths (ours and Gymnasium's) use this.

    Frame ``k`` of a clip shows simulated time ``k * speed / fps`` after its first
    step; a clip of ``last - first`` steps gets ``round((last - first) * step_seconds /
    speed * fps)`` frames (at least one), none beyond the log's last step.

    Args:
        steps: (T,) the logged control steps, increasing.
        clips: what is shown (:func:`plan_clips`).
        step_seconds: simulated time of one control step, s.
        speed: simulated seconds per video second.
        fps: video frames per second.

    Returns:
        rows (n_frames,) into the log and, per frame, the index of its clip (n_frames,).

    Raises:
        HomeokinesisError: no frame falls inside the log.
    """
    rows, which = [], []
    for c, clip in enumerate(clips):
        n = max(1, round((clip.last - clip.first) * step_seconds / speed * fps))
        wanted = clip.first + np.arange(n) * (speed / fps) / step_seconds
        wanted = wanted[wanted <= steps[-1]]
        r = np.minimum(np.searchsorted(steps, wanted.astype(np.int64)), len(steps) - 1)
        rows.append(r)
        which.append(np.full(len(r), c))
    out = np.concatenate(rows) if rows else np.zeros(0, np.int64)
    if len(out) == 0:
        first = clips[0].first if clips else 0
        raise HomeokinesisError(
            f"no logged steps from step {first} on (the log ends at {int(steps[-1])})"
        )
    return out.astype(np.int64), np.concatenate(which).astype(np.int64)


def video_path(run_dir: Path, out: Path | str | None = None, *, overwrite: bool = False) -> Path:
    """Where a new video of ``run_dir`` goes, never over an existing one unless asked.

    Args:
        run_dir: the run directory.
        out: the file asked for (``--out``); an existing one is refused without
            ``overwrite``.
        overwrite: replace ``out`` (or ``video.mp4``) if it exists.

    Returns:
        ``out``; else ``run_dir/video.mp4`` if it is free (or ``overwrite``), else the
        first free ``video-2.mp4``, ``video-3.mp4``, ... (the report shows them all).

    Raises:
        HomeokinesisError: ``out`` exists and ``overwrite`` is not set, or is no .mp4.
    """
    if out is not None:
        out = Path(out)
        if out.suffix.lower() != ".mp4":
            raise HomeokinesisError(f"--out {out}: a video is an .mp4 file; name one")
        if out.exists() and not overwrite:
            raise HomeokinesisError(
                f"{out} exists; --overwrite replaces it, or --out names another file"
            )
        return out
    default = Path(run_dir) / "video.mp4"
    if overwrite or not default.exists():
        return default
    for k in itertools.count(2):
        candidate = Path(run_dir) / f"video-{k}.mp4"
        if not candidate.exists():
            return candidate
    raise AssertionError("unreachable")  # itertools.count never ends


def video_record(
    clips: Sequence[Clip], *, step_seconds: float, speed: float, fps: float, frames: int
) -> dict[str, Any]:
    """What a video shows, as written beside it (``NAME.mp4.json``): speed, fps, frames,
    length (s of video) and per clip its moments, steps and simulated times (s)."""
    length = frames / fps

    def span(c: Clip) -> str:
        return (
            f"steps {_spaced(c.first)}-{_spaced(c.last)}, "
            f"{_seconds(c.first * step_seconds)}-{_seconds(c.last * step_seconds)} s"
        )

    if len(clips) == 1 and not clips[0].moments:
        shows = f"It shows {span(clips[0])} of the run"
    else:
        parts = [f"{_listed(c.moments)} ({span(c)})" for c in clips]
        n = f"{len(clips)} clips" if len(clips) > 1 else "one clip"
        shows = f"It shows the run in {n}: " + "; ".join(parts)
    shows += f", at {speed:g}x speed ({_seconds(length)} s of video)."
    return {
        "shows": shows,
        "speed": speed,
        "fps": fps,
        "frames": int(frames),
        "seconds": round(length, 3),
        "clips": [
            {
                "moments": list(c.moments),
                "first_step": c.first,
                "last_step": c.last,
                "from_s": round(c.first * step_seconds, 3),
                "to_s": round(c.last * step_seconds, 3),
            }
            for c in clips
        ],
    }


def write_video(
    out: Path,
    frames: Iterable[np.ndarray],
    *,
    fps: float,
    record: dict[str, Any] | None = None,
) -> Path:
    """Encode ``frames`` (each (h, w, 3) uint8) to the mp4 ``out``, atomically.

    The video goes to a hidden folder ``.NAME.PID.part`` beside ``out`` and is renamed
    over it once complete, then ``record`` goes to ``NAME.mp4.json`` the same way: an
    interrupt or error (raised while ``frames`` is consumed, or by the encoder) leaves
    what was at ``out`` and removes the folder. Stale folders of ``out`` (their process
    is gone, e.g. killed with SIGKILL) are removed first.
    """
    import shutil

    import imageio.v2 as imageio

    out = Path(out)
    for stale in out.parent.glob(f".{glob_escape(out.name)}.*.part"):
        pid = stale.name[len(out.name) + 2 : -len(".part")]
        # one of this process's own pid is from a killed process before it (pids repeat)
        if pid.isdigit() and (int(pid) == os.getpid() or not _alive(int(pid))):
            shutil.rmtree(stale, ignore_errors=True)
    # a folder of its own: the report and the tests look for *.mp4 in the run directory
    work = out.with_name(f".{out.name}.{os.getpid()}.part")
    work.mkdir()
    tmp, side = work / out.name, out.with_name(out.name + ".json")
    try:
        with imageio.get_writer(tmp, fps=fps, codec="libx264", quality=7, macro_block_size=8) as w:
            for frame in frames:
                w.append_data(frame)
        if record is not None:
            (work / side.name).write_text(
                json.dumps({"video": out.name, **record}, indent=1) + "\n"
            )
        os.replace(tmp, out)
        if record is not None:
            os.replace(work / side.name, side)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return out


def _listed(names: Sequence[str]) -> str:
    """('start', 'onset', 'end') -> 'start, onset and end'."""
    return ", ".join(names[:-1]) + " and " + names[-1] if len(names) > 1 else "".join(names)


def _spaced(n: int) -> str:
    return f"{int(n):,}".replace(",", " ")


def _seconds(t: float) -> str:
    """Simulated seconds for people: 13.4, 995, 2 000."""
    return _spaced(round(t)) if t >= 100 or t == round(t) else f"{t:.1f}"


def glob_escape(name: str) -> str:
    """``name`` with glob's special characters taken literally."""
    return re.sub(r"([*?\[])", r"[\1]", name)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
