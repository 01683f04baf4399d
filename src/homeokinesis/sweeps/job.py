"""One run of a sweep, where it runs: the workers' own module.

A :class:`Job` is what a worker gets (pickled to a local worker or a Ray task);
:func:`run_point` makes its run directory (in the sweep folder, or in a temporary folder
whose files go back to the driver) and :func:`run_into` runs it and returns its results.
A local worker starts with :func:`_worker_init`, a Ray task runs
:func:`run_single_threaded`. :mod:`homeokinesis.sweeps.warm` imports this module before
the workers are forked.
"""

from __future__ import annotations

import contextlib
import io
import os
import signal
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from homeokinesis.config import to_mapping
from homeokinesis.run.config import RunConfig

TOKEN_NAME = ".sweep-token"
# set in every worker before numpy and numba load, so N workers use N cores
THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
}


@dataclass(frozen=True)
class Job:
    """What a worker needs for one run (pickled to a process or a Ray task)."""

    cfg: RunConfig
    name: str
    out: str  # the sweep folder, absolute, as the driver sees it
    shared: bool | None  # True: write into out; False: return the files; None: check token
    token: str
    plots: bool
    command: tuple[str, ...]  # the driver's command line, recorded in meta.json


# set by a local worker's SIGINT handler between runs: start no new run
_STOP = threading.Event()


def _worker_init() -> None:
    """Start of a local worker: Ctrl-C between runs means "start no new run" (during a
    run the Simulation's own handler stops it cleanly after its current step); SIGTERM
    ends it; its BLAS libraries use one thread (a worker forked from the sweep's own
    process has them as that process loaded them)."""
    signal.signal(signal.SIGINT, lambda signum, frame: _STOP.set())
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _single_threaded()


def _single_threaded() -> None:
    """This process's BLAS libraries on one thread, and :data:`THREAD_ENV` for what it
    starts or imports from now on."""
    from threadpoolctl import threadpool_limits

    os.environ.update(THREAD_ENV)
    threadpool_limits(limits=1)


def run_single_threaded(job: Job) -> dict[str, Any]:
    """:func:`run_point` in a process of its own (a Ray task): single-threaded first."""
    _single_threaded()
    return run_point(job)


def _on_shared_fs(job: Job) -> bool:
    if job.shared is not None:
        return job.shared
    try:
        return (Path(job.out) / TOKEN_NAME).read_text() == job.token
    except OSError:
        return False


def run_point(job: Job) -> dict[str, Any]:
    """Make one run directory and run it; its results (see :func:`run_into`), and with
    ``files`` every file of the run directory when it was written off the shared
    filesystem ({relative path: bytes}), else None. ``status`` None: not started."""
    if _STOP.is_set():
        return {"status": None}
    if _on_shared_fs(job):
        return {**run_into(job, Path(job.out) / job.name), "files": None}
    with tempfile.TemporaryDirectory(prefix="homeokinesis-sweep-") as tmp:
        run_dir = Path(tmp) / job.name
        result = run_into(job, run_dir)
        files = {
            str(p.relative_to(run_dir)): p.read_bytes()
            for p in sorted(run_dir.rglob("*"))
            if p.is_file()
        }
    return {**result, "files": files}


def run_into(job: Job, run_dir: Path) -> dict[str, Any]:
    """Run ``job`` into ``run_dir``, catching its failure; its results.

    Returns:
        ``{"status", "wall_time_s", "steps_done", "error", "traceback",
        "mujoco_warnings", "metrics"}``: status ok, failed (the traceback also in
        ``run_dir/error.txt``) or interrupted; metrics, metrics.json flattened (see
        :func:`flat_metrics`), empty unless ok.
    """
    from homeokinesis.analysis.metrics import write_metrics
    from homeokinesis.analysis.report import write_report
    from homeokinesis.run import rundir
    from homeokinesis.storage.tomlfile import to_toml

    t0 = time.perf_counter()
    output = io.StringIO()
    status, error, tb, metrics, sim = "ok", None, None, {}, None
    argv = sys.argv
    try:
        sys.argv = list(job.command)
        with contextlib.redirect_stdout(output), contextlib.redirect_stderr(output):
            try:
                sim = rundir.create(job.cfg, run_dir)
                if not _STOP.is_set():  # Ctrl-C came while it was built
                    sim.run(job.cfg.steps)
                if sim.interrupted or _STOP.is_set():
                    status = "interrupted"
                else:
                    metrics = flat_metrics(write_metrics(run_dir))
                    if job.plots:
                        from homeokinesis.analysis.plots import make_plots

                        make_plots(run_dir)
                    write_report(run_dir)
            except KeyboardInterrupt:
                if sim is None:
                    raise  # during start-up: create() kept nothing of the run
                status = "interrupted"  # e.g. a second Ctrl-C while the run was saved
            except Exception as exc:
                status, tb = "failed", traceback.format_exc()
                error = f"{type(exc).__name__}: {exc}".strip()
                run_dir.mkdir(parents=True, exist_ok=True)
                (run_dir / "error.txt").write_text(tb)
                if not (run_dir / "config.toml").exists():  # it failed while it was built
                    config = to_toml(to_mapping(job.cfg))
                    (run_dir / "config.toml").write_text(config)
                with contextlib.suppress(Exception):  # the page of a failed run is a bonus
                    write_report(run_dir)
    finally:
        sys.argv = argv
    if output.getvalue():
        (run_dir / "output.txt").write_text(output.getvalue())
    warnings = sim.mujoco_warnings() if sim is not None else {}
    return {
        "status": status,
        "wall_time_s": time.perf_counter() - t0,
        "steps_done": sim.step if sim is not None else 0,
        "error": error,
        "traceback": tb,
        "mujoco_warnings": int(sum(warnings.values())),
        "metrics": metrics,
    }


def flat_metrics(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """Every scalar (number, bool, str, null) of metrics.json by its dotted path.

    Lists are left out. ``agents.P.NAME`` is left out where the top level holds the
    same value under ``NAME`` (metrics.json copies the first agent's metrics there).
    """
    out: dict[str, Any] = {}

    def walk(node: Mapping[str, Any], prefix: str) -> None:
        for key, value in node.items():
            name = f"{prefix}{key}"
            if isinstance(value, Mapping):
                walk(value, f"{name}.")
            elif value is None or isinstance(value, bool | int | float | str):
                out[name] = value

    walk(metrics, "")
    for name in [n for n in out if n.startswith("agents.")]:
        rest = name.split(".", 2)[2] if name.count(".") >= 2 else None
        if rest is not None and rest in out and out[rest] == out[name]:
            del out[name]
    return out
