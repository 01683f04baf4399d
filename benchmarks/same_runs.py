"""Are two source trees the same program? Record a fixed set of runs with each, compare.

Run:
    PYTHONPATH=OLD/src .venv/bin/python benchmarks/same_runs.py record DIR_A
    PYTHONPATH=NEW/src .venv/bin/python benchmarks/same_runs.py record DIR_B
    .venv/bin/python benchmarks/same_runs.py compare DIR_A DIR_B

``record`` runs, each with ``homeokinesis`` of the tree on ``PYTHONPATH`` in a fresh
process: the snake under each rule, the stamper, snake-cage, two model files (gymnasium's
ant; Menagerie's go2 where ``../shared/models`` is there), a Gymnasium env
(``gym:InvertedPendulum-v5``) and a small sweep, a few thousand steps each. ``compare``
reads every Parquet file under each run's ``timeseries/`` (every chunk of every stream)
and checks that every column holds the same bits (NaNs in the same places), then that
metrics.json holds the same values except the timing ones; it prints one line per run
and each difference it finds (the first column of a table that differs), and exits 1 if
there was any. A refactoring that moves code must leave
every run the same.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "models"
#: name -> the arguments of ``homeokinesis`` that record it into OUT
RUNS: dict[str, list[str]] = {
    "snake-homeokinetic": ["run", "snake", "--steps", "3000"],
    "snake-sox": ["run", "snake", "--steps", "3000", "--set", "controller.rule=sox"],
    "snake-dep": ["run", "snake", "--steps", "3000", "--set", "controller.rule=dep"],
    "snake-deprl": [
        "run", "snake", "--steps", "2000", "--set", "controller.rule=dep",
        "--set", "controller.timedist=1", "--set", "controller.variant=deprl",
    ],
    "stamper": ["run", "stamper", "--steps", "3000"],
    "snake-cage": ["run", "snake-cage", "--steps", "2000"],
    "gym-ant-file": ["run", "@gym-ant", "--steps", "2000"],
    "go2": ["run", str(SHARED / "menagerie/unitree_go2/scene.xml"), "--steps", "2000"],
    "gym-env": ["run", "gym:InvertedPendulum-v5", "--steps", "2000"],
    "sweep": [
        "sweep", "snake", "--steps", "1000", "--seeds", "0,1",
        "--grid", "controller.eps_c=0.05,0.1", "--workers", "1", "--no-plots",
    ],
}  # fmt: skip
#: the CLI of the tree on PYTHONPATH, with its exit status
CLI = "import sys; from homeokinesis.cli import main; sys.exit(main())"
#: metrics.json keys that measure time, not behaviour
TIMING = ("seconds", "wall", "rate", "elapsed")


def _gym_ant() -> str:
    import gymnasium

    return str(Path(gymnasium.__file__).parent / "envs/mujoco/assets/ant.xml")


def record(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, MUJOCO_GL="egl")
    for name, args in RUNS.items():
        args = [_gym_ant() if a == "@gym-ant" else a for a in args]
        if name == "go2" and not Path(args[1]).is_file():
            print(f"{name}: skipped ({args[1]} is not there)")
            continue
        cmd = [sys.executable, "-c", CLI, *args]
        cmd += ["--out", str(out / name), "--quiet"]
        r = subprocess.run(cmd, env=env, capture_output=True, text=True)
        print(f"{name}: exit {r.returncode}")
        if r.returncode:
            sys.exit(r.stderr[-2000:])


def _tables(run: Path) -> dict[str, Path]:
    return {str(p.relative_to(run)): p for p in sorted(run.rglob("timeseries/**/*.parquet"))}


def _same_column(a: np.ndarray, b: np.ndarray) -> bool:
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.dtype.kind in "fc":
        return bool(np.array_equal(a.view(np.uint8), b.view(np.uint8)))
    return bool(np.array_equal(a, b))


def _numbers(metrics: dict) -> dict:
    return {
        k: v for k, v in metrics.items() if not any(t in k for t in TIMING) and k != "finished_at"
    }


def compare(a: Path, b: Path) -> int:
    bad = 0
    for run_a in sorted(p for p in a.iterdir() if p.is_dir()):
        run_b = b / run_a.name
        ta, tb = _tables(run_a), _tables(run_b)
        if not ta or set(ta) != set(tb):
            print(f"{run_a.name}: different files ({len(ta)} against {len(tb)})")
            bad += 1
            continue
        cells = 0
        for rel, pa in ta.items():
            x, y = pq.read_table(pa), pq.read_table(tb[rel])
            if x.column_names != y.column_names:
                print(f"{run_a.name}: {rel} has other columns")
                bad += 1
                break
            for col in x.column_names:
                cx = x.column(col).to_numpy(zero_copy_only=False)
                cy = y.column(col).to_numpy(zero_copy_only=False)
                if cx.dtype == object:
                    same = cx.tolist() == cy.tolist()
                else:
                    same = _same_column(cx, cy)
                if not same:
                    print(f"{run_a.name}: {rel} column {col} differs")
                    bad += 1
                    break
                cells += cx.size
        for m in sorted(run_a.rglob("metrics.json")):
            rel = m.relative_to(run_a)
            ma, mb = json.loads(m.read_text()), json.loads((run_b / rel).read_text())
            if _numbers(ma) != _numbers(mb):
                diff = sorted(k for k in _numbers(ma) if _numbers(ma)[k] != _numbers(mb).get(k))
                print(f"{run_a.name}: {rel} differs in {', '.join(diff[:6])}")
                bad += 1
        print(f"{run_a.name}: {len(ta)} tables, {cells} values compared")
    print("same" if not bad else f"{bad} differences")
    return 1 if bad else 0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    sub.add_parser("record").add_argument("dir", type=Path)
    c = sub.add_parser("compare")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    args = p.parse_args()
    if args.cmd == "record":
        record(args.dir)
    else:
        sys.exit(compare(args.a, args.b))


if __name__ == "__main__":
    main()
