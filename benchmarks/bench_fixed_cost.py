"""The fixed cost of every run, against its two targets, measured side by side.

Run: .venv/bin/python benchmarks/bench_fixed_cost.py [--repeats 5] [--steps 1000]
     [--base-src OLD/src] [--full-run [--full-steps 200000]] [--pycache DIR]
     [--save FILE.json]

1. Each repeat, one after the other (so both see the same load): the baseline, importing
   numpy, mujoco, numba and pyarrow in a fresh interpreter, and
   ``homeokinesis run snake --steps STEPS --quiet --out DIR`` in a subprocess, timed until
   it exits (warm cache: one unmeasured run first compiles or loads the kernels). After
   each run, metrics.json, report.html and the figures of plots/ must be on disk, else
   the benchmark stops. ``--base-src`` times the same run of another tree (its ``src``)
   in the same repeats. CPU seconds of each (with the processes it waited for) beside.
   Medians;
   target: the run at most 2.5x the baseline.
2. One more run of the tree under test, with marks: where its wall time goes (start-up,
   imports, the run directory, the loop, metrics, figures, report, exit).
3. ``--full-run``: the default 200 000-step snake run (``bench_finish.time_full_run``):
   its finish (metrics, figures, report) over its loop; target at most 0.15.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from bench_finish import _load, time_full_run

RUN_TARGET = 2.5
FINISH_TARGET = 0.15
BASELINE = "import numpy, mujoco, numba, pyarrow"
#: What a finished run directory holds (the figures: at least the five of a snake run).
RESULTS = ("metrics.json", "report.html")
FIGURES = ("sensors_motors", "parameters", "figure6", "figure7", "figure8")

#: The run with marks (time.time() when each part ends, printed to stderr as MARK name t),
#: started as the console script starts it (``cli.console_main()``, which ends the process).
_MARKED = """
import sys, time
def mark(name):
    print(f"MARK {name} {time.time():.6f}", file=sys.stderr)
mark("interpreter")
from homeokinesis import cli
mark("import cli")
from homeokinesis.run import rundir
mark("import rundir")
from homeokinesis.analysis import metrics, report
from homeokinesis.run.runner import Simulation
mark("import metrics, report")
def after(owner, name, label):
    inner = getattr(owner, name)
    def wrapped(*args, **kwargs):
        mark(label[0])
        try:
            return inner(*args, **kwargs)
        finally:
            mark(label[1])
    setattr(owner, name, wrapped)
after(rundir, "create", ("parse", "create run directory"))
after(Simulation, "run", ("attach", "loop"))
after(metrics, "write_metrics", ("end of run", "metrics"))
after(report, "write_report", ("figures", "report"))
import atexit
atexit.register(mark, "summary, atexit")  # registered first: runs last
sys.exit(cli.console_main())  # argv from sys.argv, as the console script calls it
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=1000, help="steps of the short run")
    parser.add_argument("--base-src", type=Path, help="another tree's src/, timed beside")
    parser.add_argument("--full-run", action="store_true", help="also the 200 000-step run")
    parser.add_argument("--full-steps", type=int, default=None)
    parser.add_argument(
        "--pycache", type=Path, help="cache every module's bytecode in this folder (see PYCACHE)"
    )
    parser.add_argument("--save", type=Path, help="write the results to this JSON file")
    args = parser.parse_args()
    if args.pycache:  # for every process started from here (the full run's too)
        PYCACHE["PYTHONPYCACHEPREFIX"] = str(args.pycache.resolve())
        os.environ.update(PYCACHE)
        os.environ.pop("PYTHONDONTWRITEBYTECODE", None)

    here = Path(__file__).resolve().parents[1] / "src"
    trees = {"this tree": here}
    if args.base_src:
        trees["base"] = args.base_src.resolve()
    if PYCACHE:
        bytecode = "cached in " + PYCACHE["PYTHONPYCACHEPREFIX"]
    elif os.environ.get("PYTHONDONTWRITEBYTECODE"):
        bytecode = "not written (PYTHONDONTWRITEBYTECODE)"
    else:
        bytecode = "cached as Python does"
    results: dict = {"load_before": _load(), "steps": args.steps, "trees": {}, "bytecode": bytecode}
    print(f"load average {results['load_before']}; bytecode {bytecode}; trees: {trees}")
    with tempfile.TemporaryDirectory() as tmp:
        for src in trees.values():  # warm: kernels compiled or loaded, files in the page cache
            _short_run(src, Path(tmp) / f"warm-{len(os.listdir(tmp))}", args.steps)
        times: dict[str, list[float]] = {"baseline": [], **{k: [] for k in trees}}
        for r in range(args.repeats):
            times["baseline"].append(
                _wall([sys.executable, "-c", BASELINE], here, ("baseline", ""))
            )
            for name, src in trees.items():
                times[name].append(
                    _short_run(src, Path(tmp) / f"{name}-{r}", args.steps, ("run", name))
                )
        phases = _phases(here, Path(tmp) / "marked", args.steps)
    base = statistics.median(times["baseline"])
    base_cpu = statistics.median(CPU[("baseline", "")])
    results["baseline"] = {"median": base, "all": times["baseline"], "cpu": base_cpu}
    print(f"\n{args.steps}-step snake run, wall until exit (medians of {args.repeats}):")
    print(f"  baseline `python -c '{BASELINE}'`: {base:.3f} s (CPU {base_cpu:.3f} s)")
    for name in trees:
        med, cpu = statistics.median(times[name]), statistics.median(CPU[("run", name)])
        results["trees"][name] = {
            "src": str(trees[name]),
            "median": med,
            "all": times[name],
            "cpu": cpu,
        }
        verdict = "meets" if med / base <= RUN_TARGET else "misses"
        print(
            f"  {name:<10} {med:.3f} s = {med / base:.2f}x ({verdict} the {RUN_TARGET}x "
            f"target); CPU {cpu:.3f} s = {cpu / base_cpu:.2f}x"
        )
    print(f"\nwhere one run of this tree goes (wall, {phases['total']:.3f} s in all):")
    for name, sec in phases["parts"]:
        print(f"  {name:<28} {sec * 1000:7.0f} ms")
    results["phases"] = phases
    if args.full_run:
        full = time_full_run("snake", args.full_steps)
        ratio = full["finish"] / full["loop"]
        verdict = "meets" if ratio <= FINISH_TARGET else "misses"
        print(
            f"\n{full['steps'] or 'default (200 000)'}-step snake run: loop {full['loop']:.2f} s, "
            f"finish {full['finish']:.2f} s = {ratio:.3f} of the loop ({verdict} the "
            f"{FINISH_TARGET} target); {full['wall']:.2f} s in all"
        )
        results["full_run"] = {**full, "finish_over_loop": ratio}
    results["load_after"] = _load()
    print(f"load average after: {results['load_after']}")
    if args.save:
        args.save.write_text(json.dumps(results, indent=2) + "\n")


#: Set by --pycache: the bytecode of every module cached under it, as an installed
#: package's is (this project's shell sets PYTHONDONTWRITEBYTECODE=1: its modules are
#: compiled anew by every process, 0.05-0.1 s of a short run).
PYCACHE: dict[str, str] = {}


def _env(src: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(src)}


#: CPU seconds (user + system) of each command timed by _wall, with its waited-for
#: children, in the order timed: steadier than wall on a busy machine.
CPU: dict[tuple[str, str], list[float]] = {}


def _wall(cmd: list[str], src: Path, key: tuple[str, str] | None = None) -> float:
    start, used = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run(cmd, capture_output=True, text=True, env=_env(src))
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f"{cmd} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    now = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = now.ru_utime - used.ru_utime + now.ru_stime - used.ru_stime
    CPU.setdefault(key or ("", str(src)), []).append(cpu)
    return wall


def _cmd(out: Path, steps: int, driver: str | None = None) -> list[str]:
    head = ["-c", driver] if driver else ["-m", "homeokinesis.cli"]
    return [
        sys.executable,
        *head,
        "run",
        "snake",
        "--steps",
        str(steps),
        "--quiet",
        "--out",
        str(out),
    ]


def _short_run(src: Path, out: Path, steps: int, key: tuple[str, str] | None = None) -> float:
    """Wall seconds of the run until its process exits; its results checked on disk."""
    wall = _wall(_cmd(out, steps), src, key)
    _check(out)
    return wall


def _check(out: Path) -> None:
    missing = [n for n in RESULTS if not (out / n).is_file()]
    # SVG since the figures' own writer, PNG in a tree from before it (--base-src)
    missing += [
        f"plots/{f}.svg"
        for f in FIGURES
        if not any((out / "plots" / f"{f}.{ext}").is_file() for ext in ("svg", "png"))
    ]
    if missing:
        raise SystemExit(f"{out} lacks {', '.join(missing)} when its run has exited")


def _phases(src: Path, out: Path, steps: int) -> dict:
    """One run with marks: wall seconds of each part, in order."""
    start = time.time()
    proc = subprocess.run(_cmd(out, steps, _MARKED), capture_output=True, text=True, env=_env(src))
    end = time.time()
    if proc.returncode != 0:
        raise SystemExit(f"the marked run failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    _check(out)
    marks = [ln.split() for ln in proc.stderr.splitlines() if ln.startswith("MARK ")]
    parts, last = [], start
    for line in marks:
        t = float(line[-1])
        parts.append((" ".join(line[1:-1]), t - last))
        last = t
    parts.append(("interpreter exit", end - last))
    return {"total": end - start, "parts": parts}


if __name__ == "__main__":
    main()
