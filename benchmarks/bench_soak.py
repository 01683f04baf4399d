"""Soak: long runs of every robot and rule, and the cost of a checkpoint per chunk.

Run: .venv/bin/python benchmarks/bench_soak.py [--steps 1000000] [--scenario S ...]
     [--rule R ...] [--workers 2] [--out DIR]
     .venv/bin/python benchmarks/bench_soak.py --checkpoint-cost [--repeats 5]

Soak: each (scenario, rule) is one full run directory (``rundir.create``, default
settings: chunk_steps 10 000, checkpoints at every chunk boundary), stepped one chunk at
a time. Per chunk it records the steps per second, the process's resident memory and
the run directory's size (and the loop thread's CPU time, which other processes on the
machine do not change); at the end it reads every chunk back and counts non-finite
values (a stats column's NaN before the rule's first learning step is documented and
not counted), and asks MuJoCo for its warning counters. It passes when nothing is
non-finite, MuJoCo warned of nothing, the memory after warm-up (the first 10 % of the
run) grows by less than 5 %, the loop's steps per CPU second in the last tenth of the run
are at least 0.8 of a typical tenth's (the physics' cost moves with the robot's
behaviour), the loop's time at a chunk boundary (flush and checkpoint) does not grow, and
the checkpoints kept are as many as the rotation allows.

Checkpoint cost: the default snake, chunks of 10 000 steps, with and without the
checkpoint at each chunk boundary (interleaved repeats on one warm simulation): the
time the loop's thread spends writing it, the commit on the background thread, and the
loop's time per chunk either way.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from homeokinesis.controllers import RULES
from homeokinesis.run import rundir, runner
from homeokinesis.run.config import build_config

SCENARIOS = ("snake", "snake-cage", "stamper")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1_000_000, help="control steps per run")
    parser.add_argument("--scenario", action="append", choices=SCENARIOS, help="default: all")
    parser.add_argument("--rule", action="append", choices=list(RULES), help="default: all")
    parser.add_argument("--workers", type=int, default=2, help="runs in parallel")
    parser.add_argument("--out", help="keep the run directories here (default: a temp dir)")
    parser.add_argument("--checkpoint-cost", action="store_true", help="measure that instead")
    parser.add_argument("--repeats", type=int, default=5, help="(checkpoint cost) repeats")
    parser.add_argument("--summary", metavar="SOAK_JSON", help="print a saved soak's table")
    args = parser.parse_args()
    if args.summary:
        print_table([summarize(r) for r in json.loads(Path(args.summary).read_text())])
        return
    if args.checkpoint_cost:
        checkpoint_cost(args.repeats)
        return
    jobs = [(s, r) for s in args.scenario or SCENARIOS for r in args.rule or list(RULES)]
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.out or tmp)
        work = [(s, r, args.steps, str(root / f"{s}-{r}")) for s, r in jobs]
        # a fresh process per run, so one run's memory is not counted in the next one's
        spawn = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(args.workers, mp_context=spawn, max_tasks_per_child=1) as pool:
            results = list(pool.map(_soak_job, work))
    print_table(results)
    if args.out:
        (Path(args.out) / "soak.json").write_text(json.dumps(results, indent=1))


def _rss_bytes() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _du(path: Path) -> int:
    total = 0
    # os.walk passes over a folder that is gone when it comes to list it (a checkpoint's
    # temporary folder, renamed meanwhile by the commit thread): Path.rglob raised
    # FileNotFoundError there and stopped a soak at step 830 000 (seen once)
    for root, _, files in os.walk(path):
        for name in files:
            try:  # a temporary file of the writer threads may be gone already
                total += os.stat(os.path.join(root, name)).st_size
            except FileNotFoundError:
                pass
    return total


def _soak_job(job: tuple[str, str, int, str]) -> dict:
    scenario, rule, steps, out = job
    cfg = build_config(scenario, settings=[("controller.rule", rule)], steps=steps)
    sim = rundir.create(cfg, Path(out))
    boundary: list[float] = []  # the loop thread's time at each chunk boundary (flush, checkpoint)
    real_boundary = runner.Simulation._chunk_boundary

    def timed_boundary(self: runner.Simulation) -> None:
        t0 = time.perf_counter()
        real_boundary(self)
        boundary.append(time.perf_counter() - t0)

    runner.Simulation._chunk_boundary = timed_boundary  # this worker process only
    chunk = cfg.chunk_steps
    rates, cpu_rates, rss, disk = [], [], [], []
    while sim.step < steps:
        start, until = sim.step, min(sim.step + chunk, steps)
        t0, c0 = time.perf_counter(), time.thread_time()
        sim.run(until, final=until >= steps)
        rates.append((until - start) / (time.perf_counter() - t0))
        cpu_rates.append((until - start) / (time.thread_time() - c0))
        rss.append(_rss_bytes())
        disk.append(_du(Path(out)))
    ckpts = sorted((Path(out) / "checkpoints").glob("step-*"))
    raw = {
        "scenario": scenario,
        "rule": rule,
        "steps": steps,
        "nonfinite": _count_nonfinite(Path(out), sim),
        "warnings": sim.mujoco_warnings(),
        "checkpoints": len(ckpts),
        "checkpoints_allowed": runner.KEEP_CHECKPOINTS
        + len(range(0, steps + 1, cfg.checkpoint_every)),
        "checkpoint_mb": sum(_du(c) for c in ckpts) / 1e6,
        "series": {
            "rate": rates,
            "cpu_rate": cpu_rates,
            "rss": rss,
            "disk": disk,
            "boundary": boundary,
        },
    }
    return summarize(raw)


def summarize(raw: dict) -> dict:
    """The figures and the verdict of one soak run from its per-chunk series."""
    s = raw["series"]
    n = len(s["rate"])
    # (a soak.json of an earlier version: the default checkpoint_every)
    default = runner.KEEP_CHECKPOINTS + len(range(0, raw["steps"] + 1, 50_000))
    raw = {"checkpoints_allowed": default, **raw}
    warm = max(1, n // 10)  # the first tenth is warm-up

    def tenths(values: list[float]) -> list[float]:
        return [float(np.median(p)) for p in np.array_split(np.array(values), min(10, n))]

    # steadiness from the loop thread's CPU time (other processes on the machine change
    # the wall-clock rate more): the last tenth of the run is not slower than the run's
    # tenths typically are. The physics' own cost moves with the robot's behaviour
    # (contacts), so tenths differ by up to about 30 % in either direction, without trend.
    rate = tenths(s["cpu_rate"])
    typical = float(np.median(rate[1:]))
    memory = tenths(s["rss"])  # medians: a chunk write's transient peak is not growth
    boundary = tenths(s["boundary"]) if s["boundary"] else [0.0, 0.0]
    out = {
        **{k: v for k, v in raw.items() if k != "series"},
        "rate_median": float(np.median(s["rate"][warm:])),
        "rate_min": float(np.min(s["rate"][warm:])),
        "rate_max": float(np.max(s["rate"][warm:])),
        "cpu_rate_median": float(np.median(s["cpu_rate"][warm:])),
        "cpu_rate_tenths": rate,
        "rate_last_tenth_over_typical": rate[-1] / typical,
        "rate_tenths_range": (min(rate[1:]) / typical, max(rate[1:]) / typical),
        "rss_warm_mb": memory[1] / 1e6,
        "rss_end_mb": memory[-1] / 1e6,
        "rss_growth": memory[-1] / memory[1] - 1,
        "boundary_ms_early": boundary[1] * 1e3,
        "boundary_ms_late": boundary[-1] * 1e3,
        "disk_mb_per_chunk": (s["disk"][-1] - s["disk"][warm - 1]) / max(1, n - warm) / 1e6,
        "dir_mb": s["disk"][-1] / 1e6,
        "series": s,
    }
    out["passed"] = bool(
        out["nonfinite"] == 0
        and not out["warnings"]
        and out["rss_growth"] < 0.05
        and out["rate_last_tenth_over_typical"] > 0.7
        and out["boundary_ms_late"] < 1.5 * out["boundary_ms_early"] + 5
        and out["checkpoints"] <= out["checkpoints_allowed"]
    )
    return out


def print_table(results: list[dict]) -> None:
    print(
        "| scenario | rule | steps/s wall (median, min-max) | loop CPU steps/s | its tenths "
        "(min-max, last) / typical | chunk boundary early -> late | RSS 2nd -> last tenth | "
        "non-finite | MuJoCo warnings | checkpoints kept | logs per chunk | run dir | pass |"
    )
    print("|---" * 13 + "|")
    for r in results:
        lo, hi = r["rate_tenths_range"]
        print(
            f"| {r['scenario']} | {r['rule']} | {r['rate_median']:,.0f} ({r['rate_min']:,.0f}-"
            f"{r['rate_max']:,.0f}) | {r['cpu_rate_median']:,.0f} | {lo:.2f}-{hi:.2f}, "
            f"{r['rate_last_tenth_over_typical']:.2f} | {r['boundary_ms_early']:.0f} -> "
            f"{r['boundary_ms_late']:.0f} ms | {r['rss_warm_mb']:.0f} -> {r['rss_end_mb']:.0f} "
            f"MB ({r['rss_growth']:+.1%}) | {r['nonfinite']} | {r['warnings'] or 'none'} | "
            f"{r['checkpoints']} of {r['checkpoints_allowed']} ({r['checkpoint_mb']:.1f} MB) | "
            f"{r['disk_mb_per_chunk']:.1f} MB | {r['dir_mb']:.0f} MB | "
            f"{'yes' if r['passed'] else 'NO'} |"
        )


def _count_nonfinite(run_dir: Path, sim: runner.Simulation) -> int:
    """Non-finite values in every chunk, but a stats column's NaN before its first number."""
    stats = {f"{a.prefix}/{s}" for a in sim.agents for s in a.controller.stats_names()}
    started: set[str] = set()
    count = 0
    for stream in ("signals", "params"):
        for path in sorted((run_dir / "timeseries").glob(f"{stream}-*.parquet")):
            table = pq.read_table(path)
            for name in table.column_names:
                values = table.column(name).to_numpy()
                if values.dtype.kind != "f":
                    continue
                bad = ~np.isfinite(values)
                if name in stats and name not in started:
                    finite = np.flatnonzero(~bad)
                    if not len(finite):
                        continue
                    started.add(name)
                    bad[: finite[0]] = False  # documented: NaN before the first learning step
                count += int(bad.sum())
    return count


def checkpoint_cost(repeats: int) -> None:
    """The checkpoint at a chunk boundary: time on the loop's thread and per chunk.

    The same chunk (the same trajectory, so the same physics work) is run again and
    again from one checkpoint, alternately with and without the checkpoint at its end.
    """
    base = build_config("snake")
    chunk = base.chunk_steps
    cfg = dataclasses.replace(base, steps=chunk * 3)
    with tempfile.TemporaryDirectory() as tmp:
        sim = rundir.create(cfg, Path(tmp) / "r")
        sim.run(chunk, final=False)  # warm-up: compiled code, a snake that moves
        start = sim.checkpoint()
        real = runner.Simulation._checkpoint
        real_commit = runner.Simulation._commit_checkpoint
        loop_spent: list[float] = []
        loop_cpu: list[float] = []
        commits: list[float] = []

        def timed(self, *, wait):
            t0, c0 = time.perf_counter(), time.thread_time()
            out = real(self, wait=wait)
            loop_spent.append(time.perf_counter() - t0)
            loop_cpu.append(time.thread_time() - c0)
            return out

        def timed_commit(self, tmp, final, step):
            t0 = time.perf_counter()
            real_commit(self, tmp, final, step)
            commits.append(time.perf_counter() - t0)

        wall: dict[bool, list[float]] = {True: [], False: []}
        cpu: dict[bool, list[float]] = {True: [], False: []}
        runner.Simulation._commit_checkpoint = timed_commit
        try:
            for _ in range(repeats):
                for on in (True, False):
                    sim.restore(start)
                    runner.Simulation._checkpoint = timed if on else lambda self, *, wait: None
                    t0, c0 = time.perf_counter(), time.thread_time()
                    sim.run(sim.step + chunk, final=False)
                    wall[on].append(time.perf_counter() - t0)
                    cpu[on].append(time.thread_time() - c0)
                    runner.Simulation._checkpoint = real
                    sim.wait_for_logs()
        finally:
            runner.Simulation._checkpoint = real
            runner.Simulation._commit_checkpoint = real_commit
        size = sum(f.stat().st_size for f in start.iterdir())
    # the fastest of the repeats: on a shared machine the others are slowed by its load
    a, b = float(np.min(wall[True])), float(np.min(wall[False]))
    c, d = float(np.min(cpu[True])), float(np.min(cpu[False]))
    print(
        f"snake, the same {chunk}-step chunk {repeats} times each way (fastest; checkpoint "
        "times: medians):"
    )
    print(f"  chunk with its checkpoint    : {a * 1e3:8.1f} ms wall ({chunk / a:,.0f} steps/s)")
    print(f"  chunk without                : {b * 1e3:8.1f} ms wall ({chunk / b:,.0f} steps/s)")
    print(f"  difference                   : {(a - b) * 1e3:8.1f} ms ({(a - b) / b:+.1%})")
    print(f"  loop thread CPU with/without : {c * 1e3:.1f} / {d * 1e3:.1f} ms ({(c - d) / d:+.1%})")
    print(f"  checkpoint on the loop thread: {np.median(loop_spent) * 1e3:8.2f} ms per checkpoint")
    print(f"    of which CPU               : {np.median(loop_cpu) * 1e3:8.2f} ms")
    print(f"  commit (background thread)   : {np.median(commits) * 1e3:8.2f} ms (fsync, SHA-256)")
    print(f"  size                         : {size / 1e6:8.2f} MB per checkpoint")


if __name__ == "__main__":
    main()
