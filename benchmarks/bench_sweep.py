"""Wall time of a sweep with 1 and 2 workers, on the local and the Ray backend.

Run: .venv/bin/python benchmarks/bench_sweep.py [--runs 8] [--steps 20000] [--backend B]

Each measurement is one :func:`homeokinesis.experiment.sweep.run_sweep` of the default
snake over ``--runs`` seeds into a fresh folder, as ``homeokinesis sweep snake --seeds
0-7 --steps 20000 --workers W [--backend ray]`` runs it, without the sweep's report
page (the same for every measurement). Local: the time includes starting the worker
processes (``--workers 1`` runs in this process). Ray: a fresh local instance with 2
CPUs is started before each measurement and not timed, as a cluster is there before a
sweep; its worker processes start within the timed part. The issue's target: 2 workers
at least 1.8 times faster than 1 on a 2-core machine. The load average is printed before
and after, since other processes on the machine slow the workers down.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from homeokinesis.experiment.sweep import run_sweep


def measure(backend: str, workers: int, runs: int, steps: int, root: Path) -> float:
    """Seconds for ``runs`` snake runs of ``steps`` steps with ``workers`` at a time."""
    out = root / f"{backend}-w{workers}"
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
    return seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--backend", action="append", choices=("local", "ray"))
    args = parser.parse_args()
    print(f"{os.cpu_count()} CPUs; load average before: {os.getloadavg()}")
    print(f"{args.runs} snake runs x {args.steps} steps")
    with tempfile.TemporaryDirectory() as tmp:
        for backend in args.backend or ["local", "ray"]:
            times = {w: measure(backend, w, args.runs, args.steps, Path(tmp)) for w in (1, 2)}
            print(
                f"{backend:>5}: 1 worker {times[1]:6.1f} s, 2 workers {times[2]:6.1f} s, "
                f"ratio {times[1] / times[2]:.2f}"
            )
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
