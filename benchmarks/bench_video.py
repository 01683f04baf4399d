"""Wall time of ``homeokinesis video DIR`` for two source trees, side by side.

Run: .venv/bin/python benchmarks/bench_video.py RUN_DIR --old OTHER/src [--repeats 3]
     [--new src] [--new-args "--workers 1"]

Makes a run directory first with e.g. ``homeokinesis run snake --out /tmp/snake`` (the
Quickstart's 200 000 steps). Each tree renders its default video of a copy of RUN_DIR
(without videos) in a fresh process (``PYTHONPATH=TREE``, ``MUJOCO_GL=egl`` unless set),
old and new alternating ``--repeats`` times, so that a machine shared with other work
slows both alike; it prints each time, the medians, their ratio, the CPU seconds of
each (the process and its children) and the frames and size of the last video.
"""

from __future__ import annotations

import argparse
import os
import resource
import shlex
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def render(tree: str, run_dir: Path, extra: list[str]) -> tuple[float, float]:
    """(wall s, CPU s) of one ``video`` command of ``tree`` on ``run_dir``."""
    for old in run_dir.glob("video*.mp4*"):
        old.unlink()
    env = {**os.environ, "PYTHONPATH": tree}
    env.setdefault("MUJOCO_GL", "egl")
    cmd = [sys.executable, "-m", "homeokinesis.cli", "video", str(run_dir), *extra]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def frames(path: Path) -> int:
    import imageio.v2 as imageio

    with imageio.get_reader(path) as r:
        return sum(1 for _ in r)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--old", required=True, help="the other tree's src folder")
    ap.add_argument("--new", default=str(Path(__file__).resolve().parents[1] / "src"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--old-args", default="", help="extra arguments of the old command")
    ap.add_argument("--new-args", default="", help="extra arguments of the new command")
    args = ap.parse_args()
    trees = {
        "old": (args.old, shlex.split(args.old_args)),
        "new": (args.new, shlex.split(args.new_args)),
    }
    with tempfile.TemporaryDirectory() as tmp:
        dirs = {}
        for name in trees:
            dirs[name] = Path(tmp) / name
            shutil.copytree(args.run_dir, dirs[name], ignore=shutil.ignore_patterns("*.mp4*"))
        times: dict[str, list[tuple[float, float]]] = {name: [] for name in trees}
        for k in range(args.repeats):
            for name, (tree, extra) in trees.items():
                wall, cpu = render(tree, dirs[name], extra)
                times[name].append((wall, cpu))
                print(f"{k + 1}: {name} {wall:6.1f} s wall, {cpu:6.1f} s CPU", flush=True)
        med = {n: statistics.median(w for w, _ in ts) for n, ts in times.items()}
        for name in trees:
            video = dirs[name] / "video.mp4"
            cpu = statistics.median(c for _, c in times[name])
            print(
                f"{name}: median {med[name]:.1f} s wall, {cpu:.1f} s CPU; "
                f"{frames(video)} frames, {video.stat().st_size / 1e6:.2f} MB"
            )
        print(f"speed-up (old / new median wall): {med['old'] / med['new']:.2f}x")


if __name__ == "__main__":
    main()
