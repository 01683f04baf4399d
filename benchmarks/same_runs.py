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
and checks that every column holds the same bits (NaNs in the same places), that
metrics.json holds the same values, config.toml, physics_events.jsonl and
mujoco_warnings.json the same bytes, and a sweep's sweep.parquet the same rows but for
their wall time; both recordings must hold the same runs; it prints one line per run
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
#: files compared byte for byte besides the Parquet tables (where a run has them)
TEXTS = ("config.toml", "physics_events.jsonl", "mujoco_warnings.json")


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


#: sweep.parquet's one column that measures time, not behaviour
SWEEP_TIMING = ("wall_time_s",)


def _sweep_rows(path: Path) -> list[dict]:
    rows = pq.read_table(path).to_pylist()
    return sorted(
        ({k: v for k, v in r.items() if k not in SWEEP_TIMING} for r in rows),
        key=lambda r: str(r.get("run")),
    )


def compare(a: Path, b: Path) -> int:
    bad = 0
    names_a = sorted(p.name for p in a.iterdir() if p.is_dir())
    names_b = sorted(p.name for p in b.iterdir() if p.is_dir())
    if not names_a or names_a != names_b:
        print(f"different runs: {names_a} against {names_b}")
        return 1
    for name in names_a:
        run_a, run_b = a / name, b / name
        for rel in sorted({*TEXTS, "sweep.parquet"}):
            fa, fb = list(run_a.rglob(rel)), list(run_b.rglob(rel))
            if [f.relative_to(run_a) for f in fa] != [f.relative_to(run_b) for f in fb]:
                print(f"{name}: different {rel} files")
                bad += 1
            else:
                for x, y in zip(fa, fb):
                    same = (
                        _sweep_rows(x) == _sweep_rows(y)
                        if rel == "sweep.parquet"
                        else x.read_bytes() == y.read_bytes()
                    )
                    if not same:
                        print(f"{name}: {x.relative_to(run_a)} differs")
                        bad += 1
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
            if ma != mb:
                diff = sorted(k for k in {*ma, *mb} if ma.get(k) != mb.get(k))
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
