"""Seconds a run's finish takes: metrics.json, the plots and report.html, from its logs.

Run: .venv/bin/python benchmarks/bench_finish.py [RUN_DIR ...] [--repeats 5] [--full-run]
     [--save FILE.json] [--compare BASE.json]

For each run directory, in one process: a first finish (cold: imports, font and text
caches), then ``--repeats`` finishes, each timing ``write_metrics``, ``make_plots`` and
``write_report`` one after the other as ``analysis.finish.finish`` calls them, with the
analysis's read cache (and the SHA-256 cache of a run with a manifest) emptied before each
repeat, so every repeat reads the logs from disk, as a run's one finish does. Medians of
wall and CPU seconds (this process's, with its reading threads); CPU seconds are the
steadier number on a loaded machine. The run directory's metrics.json, plots/ and
report.html are rewritten in place.

``--full-run`` also times a whole ``homeokinesis run SCENARIO --quiet`` in a subprocess
(default: snake, its default 200 000 steps), split into the finish (timed inside that
process around ``analysis.finish.finish``), the loop (around ``Simulation.run``, with its
checkpoints and log writes) and the rest (start-up).

To compare with an older tree, run this script with ``PYTHONPATH=OLD/src`` and
``--save base.json``, then with the current tree and ``--compare base.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

PARTS = ("write_metrics", "make_plots", "write_report")

#: Run in the subprocess of --full-run: times analysis.finish.finish inside the run's own process.
_DRIVER = """
import sys, time
from homeokinesis import cli
from homeokinesis.analysis import finish as finishing
from homeokinesis.run.runner import Simulation
inner, run = finishing.finish, Simulation.run
def finish(run_dir):
    t = time.perf_counter()
    try:
        return inner(run_dir)
    finally:
        print(f"FINISH_S {time.perf_counter() - t:.4f}", file=sys.stderr)
def timed_run(self, *args, **kwargs):
    t = time.perf_counter()
    try:
        return run(self, *args, **kwargs)
    finally:
        print(f"LOOP_S {time.perf_counter() - t:.4f}", file=sys.stderr)
finishing.finish, Simulation.run = finish, timed_run
sys.exit(cli.main(sys.argv[1:]))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", nargs="*", type=Path, help="run directories to finish")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--full-run", action="store_true", help="also time a whole run")
    parser.add_argument("--scenario", default="snake", help="scenario of --full-run")
    parser.add_argument("--steps", type=int, default=None, help="steps of --full-run")
    parser.add_argument("--save", type=Path, help="write the results to this JSON file")
    parser.add_argument("--compare", type=Path, help="results of --save to show beside")
    args = parser.parse_args()

    import homeokinesis

    results: dict = {"source": str(Path(homeokinesis.__file__).parent), "load": _load()}
    print(f"package: {results['source']}; load average {results['load']}")
    for run_dir in args.run_dirs:
        results[str(run_dir)] = time_finish(run_dir, args.repeats)
    if args.full_run:
        results["full_run"] = time_full_run(args.scenario, args.steps)
    base = json.loads(args.compare.read_text()) if args.compare else None
    print_table(results, base)
    if args.save:
        args.save.write_text(json.dumps(results, indent=2) + "\n")


def time_finish(run_dir: Path, repeats: int) -> dict:
    """Cold and median (wall, CPU) seconds of each part of the finish, and of all three."""
    from homeokinesis.analysis import metrics, plots, report

    funcs = {
        "write_metrics": metrics.write_metrics,
        "make_plots": plots.make_plots,
        "write_report": report.write_report,
    }
    runs = [_one_finish(run_dir, funcs) for _ in range(repeats + 1)]
    out = {}
    for name in (*PARTS, "total"):
        out[name] = {
            "cold_wall": runs[0][name][0],
            "wall": statistics.median(r[name][0] for r in runs[1:]),
            "cpu": statistics.median(r[name][1] for r in runs[1:]),
        }
    return out


def _one_finish(run_dir: Path, funcs: dict) -> dict[str, tuple[float, float]]:
    _clear_cache()
    times = {}
    for name in PARTS:
        w, c = time.perf_counter(), time.process_time()
        funcs[name](run_dir)
        times[name] = (time.perf_counter() - w, time.process_time() - c)
    times["total"] = tuple(sum(times[n][k] for n in PARTS) for k in (0, 1))
    return times


def _clear_cache() -> None:
    """Empty the analysis's read cache and the manifest's SHA-256 cache, where the tree
    under test has them: a run's finish reads and checks its chunks once, cold."""
    try:
        from homeokinesis.analysis import cache
    except ImportError:
        pass
    else:
        cache.clear()
    try:
        from homeokinesis.storage import manifest
    except ImportError:
        return
    getattr(manifest, "_HASHED", {}).clear()


def time_full_run(scenario: str, steps: int | None) -> dict:
    """Wall seconds of a whole ``homeokinesis run`` in a subprocess, and of its finish."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-c", _DRIVER, "run", scenario, "--out", f"{tmp}/run", "--quiet"]
        if steps is not None:
            cmd += ["--steps", str(steps)]
        start = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ))
        wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f"the run failed ({proc.returncode}):\n{proc.stderr[-2000:]}")

    def seconds(key: str) -> float:  # summed: a run with --view calls run() in slices
        return sum(float(ln.split()[1]) for ln in proc.stderr.splitlines() if ln.startswith(key))

    return {
        "scenario": scenario,
        "steps": steps,
        "wall": wall,
        "finish": seconds("FINISH_S"),
        "loop": seconds("LOOP_S"),
    }


def print_table(results: dict, base: dict | None) -> None:
    """The results as a table, with the columns of ``base`` beside them if given."""
    head = f"{'run directory':<24} {'part':<14} {'cold':>7} {'wall':>7} {'cpu':>7}"
    if base is not None:
        head += f"   | base: {'cold':>7} {'wall':>7} {'cpu':>7}  wall x"
    print(head)
    for key, parts in results.items():
        if not isinstance(parts, dict) or "total" not in parts:
            continue
        for name in (*PARTS, "total"):
            r = parts[name]
            line = f"{Path(key).name:<24} {name:<14} {r['cold_wall']:7.3f} {r['wall']:7.3f} "
            line += f"{r['cpu']:7.3f}"
            b = (base or {}).get(key, {}).get(name)
            if b is not None:
                line += f"   |       {b['cold_wall']:7.3f} {b['wall']:7.3f} {b['cpu']:7.3f}"
                line += f"  {b['wall'] / r['wall']:5.1f}"
            print(line)
    for label, res in (("", results), ("base: ", base or {})):
        full = res.get("full_run")
        if full:
            print(
                f"{label}full `homeokinesis run {full['scenario']}` "
                f"({full['steps'] or 'default'} steps): {full['wall']:.2f} s wall, of which "
                f"finish {full['finish']:.2f} s, loop and start-up "
                f"{full['wall'] - full['finish']:.2f} s"
                + (
                    f" (the loop {full['loop']:.2f} s: finish/loop "
                    f"{full['finish'] / full['loop']:.3f})"
                    if full.get("loop")
                    else ""
                )
            )
    if base is not None:
        print(f"base package: {base.get('source')}; load average then {base.get('load')}")


def _load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


if __name__ == "__main__":
    main()
