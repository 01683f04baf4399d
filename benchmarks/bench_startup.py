"""Seconds to the first compiled step in a fresh process, and Batched's own step against
the closure fused.batch_step builds for rules without one.

Run: .venv/bin/python benchmarks/bench_startup.py [--repeats 3] [--speed | --run]

For each rule: a new Python process imports homeokinesis, builds a controller (or a
``Batched`` of 8 members at n = 3, serial or ``threads=2``) and times its first step,
which loads the compiled kernels from numba's on-disk cache (or compiles them, when the
cache is cold: run twice to see both). Medians of ``--repeats`` processes. ``--speed``
also times 200 batched steps of 256 members at n = 5 with the rule's own cached
``batch_step`` and with the closure, alternating 7 times in this process, and checks that
both give the same bits.

``--run`` times instead what a fresh worker of a sweep pays that a warm one does not (a
Ray task's worker, a fork server): a new process imports the sweep module, then does
two runs of a sweep (2 000 snake steps each, with metrics and the run's page, as
``homeokinesis sweep`` runs each); it prints the import, the first and the second run,
and whether pandas or pyarrow.dataset got imported. Compare trees side by side with
``PYTHONPATH=OTHER/src``.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

RULES = ("homeokinetic", "sox", "dep")

_CHILD = """
import sys, time
import numpy as np
from homeokinesis import Batched, make_controller
rule, kind = sys.argv[1], sys.argv[2]
if kind == "single":
    c, x = make_controller(rule, 3, 3, seed=1), np.zeros(3)
else:
    c, x = Batched(rule, 8, 3, 3, seed=1, threads=2 if kind == "threads" else 1), np.zeros((8, 3))
t = time.perf_counter()
c.step(x)
print(time.perf_counter() - t)
"""


_RUN_CHILD = """
import sys, tempfile, time
t0 = time.perf_counter()
from homeokinesis.sweeps.sweep import Job, plan, run_point
t1 = time.perf_counter()
times = []
with tempfile.TemporaryDirectory() as tmp:
    for p in plan("snake", seeds=[0, 1], steps=2000):
        t = time.perf_counter()
        assert run_point(Job(p.cfg, p.name, tmp, True, "", False, ()))["status"] == "ok"
        times.append(time.perf_counter() - t)
heavy = int("pandas" in sys.modules), int("pyarrow.dataset" in sys.modules)
print(t1 - t0, *times, *heavy)
"""


def fresh_runs(repeats: int) -> None:
    """Import, first and second run of a sweep in fresh processes, medians."""
    rows = []
    for _ in range(repeats):
        out = subprocess.run(
            [sys.executable, "-c", _RUN_CHILD], check=True, capture_output=True, text=True
        )
        rows.append([float(v) for v in out.stdout.split()[-5:]])
    imp, first, second = (statistics.median(r[k] for r in rows) for k in range(3))
    print(
        f"fresh process, median of {repeats}: import {imp:.2f} s, first run {first:.2f} s, "
        f"second run {second:.2f} s (2 000 snake steps each); first run's extra "
        f"{first - second:.2f} s; pandas imported: {bool(rows[0][3])}, pyarrow.dataset: "
        f"{bool(rows[0][4])}"
    )


def first_step(rule: str, kind: str) -> float:
    """Seconds of the first step of a ``kind`` controller of ``rule``, in a new process."""
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, rule, kind], check=True, capture_output=True, text=True
    )
    return float(out.stdout.split()[-1])


def speed() -> None:
    """Microseconds per member of the rule's own batch step and of the closure."""
    import numpy as np

    from homeokinesis import Batched
    from homeokinesis.controllers.fused import batch_step

    for rule in RULES:
        own, closure = Batched(rule, 256, 5, 5, seed=1), Batched(rule, 256, 5, 5, seed=1)
        closure._run_kernel = batch_step(type(closure.member(0)).step_one, False)
        X = np.random.default_rng(0).uniform(-1, 1, (256, 5))
        times: dict[str, list[float]] = {"own": [], "closure": []}
        for b in (own, closure):
            b.step(X)
        for _ in range(7):
            for name, b in (("own", own), ("closure", closure)):
                t0 = time.perf_counter()
                for _ in range(200):
                    b.step(X)
                times[name].append((time.perf_counter() - t0) / 200 / 256 * 1e6)
        same = np.array_equal(own.step(X), closure.step(X))
        med = {k: statistics.median(v) for k, v in times.items()}
        print(
            f"{rule:>12}: own {med['own']:.3f} us, closure {med['closure']:.3f} us per member"
            f" (ratio {med['closure'] / med['own']:.2f}), same bits: {same}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--speed", action="store_true")
    parser.add_argument("--run", action="store_true", help="a fresh sweep worker's runs")
    args = parser.parse_args()
    if args.run:
        fresh_runs(args.repeats)
        return
    print("first step in a fresh process, median of", args.repeats)
    for rule in RULES:
        cells = []
        for kind in ("single", "batched", "threads"):
            t = statistics.median(first_step(rule, kind) for _ in range(args.repeats))
            cells.append(f"{kind} {t:5.2f} s")
        print(f"{rule:>12}: " + ", ".join(cells))
    if args.speed:
        speed()


if __name__ == "__main__":
    main()
