"""Wall time of a sweep with 1 and 2 workers, on the local and the Ray backend.

Run: .venv/bin/python benchmarks/bench_sweep.py [--runs 8] [--steps 20000] [--backend B]
[--repeat 3] [--ideal] [--spin] [--outside] [--cli]

Each measurement is one :func:`homeokinesis.sweeps.sweep.run_sweep` of the default
snake over ``--runs`` seeds into a fresh folder, as ``homeokinesis sweep snake --seeds
0-7 --steps 20000 --workers W [--backend ray]`` runs it, without the sweep's report
page (the same for every measurement), in this process, after one untimed sweep of one
short run has loaded what a run needs (as the first run of a sweep does). Local: the
time includes starting the worker processes (``--workers 1`` runs in this process).
Ray: a fresh local instance with 2 CPUs is started before each measurement and not
timed, as a cluster is there before a sweep; its worker processes start, import the
package and load the kernels within the timed part. The issue's target: 2 workers at
least 1.8 times faster than 1 on a 2-core machine.

``--ideal`` adds what no pool can beat on this machine: the same runs split in halves
between two processes that have imported everything and finished a warm-up run before
the clock starts (a 1-worker sweep each, in-process), timed from a common start to the
later one's end. The sweep's 2-worker time against it is the pool's own cost.

``--spin`` adds what this machine gives two processes that share nothing: a loop of
pure-Python integer arithmetic (it stays in the core's caches, does no I/O and uses
nothing of this package) alone, twice at once, then alone again, each repeat. 2 x alone
/ at once is the machine's own 2-process scaling at that moment: no sweep's ratio can
be expected above it.

``--outside`` also prints, for each 1-worker measurement, its time outside the runs
(the sum of the rows' ``wall_time_s`` taken from the whole) and how much longer its first
run took than the others' median: a Ray worker's start, imports and first loads.

``--cli`` times the whole command instead, ``homeokinesis sweep ... --quiet`` in a new
process (local backend only): Python's start, the imports, the sweep's report page.

With ``--repeat R`` the 1- and 2-worker measurements alternate R times (1, 2, then 2, 1,
and so on), so both see the same machine, and the medians and the median of the
per-repeat ratios are printed. The
load average is printed before and after, since other processes on the machine slow the
workers down.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from homeokinesis.sweeps.sweep import run_sweep


def measure(
    backend: str, workers: int, runs: int, steps: int, out: Path, *, outside: bool = False
) -> float:
    """Seconds for ``runs`` snake runs of ``steps`` steps with ``workers`` at a time;
    with ``outside``, print the time outside the runs (see ``--outside``)."""
    ray = None
    if backend == "ray":
        import ray

        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        t0 = time.perf_counter()
        result = run_sweep(
            "snake",
            out,
            seeds=list(range(runs)),
            steps=steps,
            backend=backend,
            workers=workers,
            progress=False,
            report=False,
        )
        seconds = time.perf_counter() - t0
    finally:
        if ray is not None:
            ray.shutdown()
    statuses = {r["status"] for r in result.rows}
    if statuses != {"ok"}:
        raise SystemExit(f"{backend} with {workers} workers: runs ended {statuses}")
    if workers == 1 and outside:
        # a sweep's own cost beside its runs: starting workers, imports, first loads
        inside = sum(r["wall_time_s"] for r in result.rows)
        first = result.rows[0]["wall_time_s"]
        rest = statistics.median(r["wall_time_s"] for r in result.rows[1:])
        print(
            f"{backend:>5}    1 worker: {seconds - inside:.2f} s outside the runs, first run "
            f"{first - rest:+.2f} s against the others' median",
            flush=True,
        )
    return seconds


def measure_cli(workers: int, runs: int, steps: int, out: Path) -> float:
    """Seconds of ``homeokinesis sweep snake`` in a new process, start to exit."""
    command = [
        *(str(Path(sys.executable).with_name("homeokinesis")), "sweep", "snake"),
        *("--seeds", f"0-{runs - 1}", "--steps", str(steps), "--workers", str(workers)),
        *("--out", str(out), "--quiet"),
    ]
    t0 = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def ideal_child(runs: str, steps: int, start: float, out: Path) -> None:
    """One half of ``--ideal``: warm up, wait for ``start`` (time.time()), run, print
    the time.time() of the end."""
    run_sweep("snake", out / "warm", seeds=[0], steps=100, progress=False, report=False)
    while time.time() < start:
        time.sleep(0.005)
    seeds = [int(s) for s in runs.split(",")]
    run_sweep("snake", out / "runs", seeds=seeds, steps=steps, progress=False, report=False)
    print(time.time())


def measure_ideal(runs: int, steps: int, out: Path) -> float:
    """Seconds for two warm processes to do half of the runs each (see ``--ideal``)."""
    start = time.time() + 8.0  # both are warm by then (about 3 s on this machine)
    halves = [list(range(runs))[k::2] for k in (0, 1)]
    children = [
        subprocess.Popen(
            [
                *(sys.executable, __file__, "--ideal-child", ",".join(map(str, half))),
                *("--steps", str(steps), "--start", repr(start), "--out", str(out / str(k))),
            ],
            stdout=subprocess.PIPE,
            text=True,
        )
        for k, half in enumerate(halves)
    ]
    ends = [float(c.communicate()[0].split()[-1]) for c in children]
    if any(c.returncode for c in children):
        raise SystemExit("an --ideal half failed")
    return max(ends) - start


SPIN = """import time
t = time.perf_counter()
x = 0
for i in range({n}):
    x += i * i
print(time.perf_counter() - t)
"""


def measure_spin(iterations: int = 20_000_000) -> tuple[float, float]:
    """Seconds of the ``--spin`` loop alone (the mean of one before and one after), and
    of the later of two run at once between them."""

    def start() -> subprocess.Popen:
        code = SPIN.format(n=iterations)
        return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)

    before = float(start().communicate()[0])
    both = [start(), start()]
    at_once = max(float(c.communicate()[0]) for c in both)
    after = float(start().communicate()[0])
    return (before + after) / 2, at_once


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--backend", action="append", choices=("local", "ray"))
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--cli", action="store_true", help="time the whole command")
    parser.add_argument("--ideal", action="store_true", help="also two warm processes")
    parser.add_argument("--spin", action="store_true", help="also the machine's own scaling")
    parser.add_argument(
        "--outside", action="store_true", help="also the 1-worker sweep's time outside its runs"
    )
    parser.add_argument("--ideal-child", help=argparse.SUPPRESS)
    parser.add_argument("--start", type=float, help=argparse.SUPPRESS)
    parser.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.ideal_child:
        ideal_child(args.ideal_child, args.steps, args.start, args.out)
        return
    backends = ["local"] if args.cli else args.backend or ["local", "ray"]
    print(f"{os.cpu_count()} CPUs; load average before: {os.getloadavg()}")
    what = "whole commands" if args.cli else "run_sweep in this process"
    print(f"{args.runs} snake runs x {args.steps} steps, {args.repeat} repeat(s), {what}")
    with tempfile.TemporaryDirectory() as tmp:
        if not args.cli:
            run_sweep("snake", Path(tmp) / "warm", seeds=[0], steps=100, progress=False)
        for backend in backends:
            times: dict[int, list[float]] = {1: [], 2: []}
            ideal: list[float] = []
            spin: list[float] = []
            for k in range(args.repeat):
                if args.spin and backend == backends[0]:
                    alone, both = measure_spin()
                    spin.append(2 * alone / both)
                    print(
                        f"machine #{k}: a pure-Python loop alone {alone:.2f} s, two at once "
                        f"{both:.2f} s: 2-process scaling {spin[-1]:.2f}",
                        flush=True,
                    )
                if args.ideal and backend == backends[0]:
                    ideal.append(measure_ideal(args.runs, args.steps, Path(tmp) / f"ideal{k}"))
                # 1, 2 then 2, 1: a machine that slows down or speeds up over the repeats
                # favours neither
                for w in (1, 2) if k % 2 == 0 else (2, 1):
                    out = Path(tmp) / f"{backend}-w{w}-{k}"
                    seconds = (
                        measure_cli(w, args.runs, args.steps, out)
                        if args.cli
                        else measure(backend, w, args.runs, args.steps, out, outside=args.outside)
                    )
                    times[w].append(seconds)
                one, two = times[1][-1], times[2][-1]
                line = f"{backend:>5} #{k}: 1 worker {one:6.1f} s, 2 workers {two:6.1f} s"
                line += f", ratio {one / two:.2f}"
                if len(ideal) > k:
                    line += f"; 2 warm processes {ideal[-1]:6.1f} s, ratio {one / ideal[-1]:.2f}"
                print(line, flush=True)
            ratios = [a / b for a, b in zip(times[1], times[2], strict=True)]
            one, two = statistics.median(times[1]), statistics.median(times[2])
            print(
                f"{backend:>5} median: 1 worker {one:6.1f} s, 2 workers {two:6.1f} s, "
                f"ratio of medians {one / two:.2f}, median ratio {statistics.median(ratios):.2f}"
            )
            if ideal:
                best = [a / b for a, b in zip(times[1], ideal, strict=True)]
                print(
                    f"{'':>5}         2 warm processes {statistics.median(ideal):6.1f} s, "
                    f"median ratio to 1 worker {statistics.median(best):.2f}"
                )
            if spin:
                print(f"machine: median 2-process scaling {statistics.median(spin):.2f}")
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
