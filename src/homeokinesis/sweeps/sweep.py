"""Sweeps: a grid of settings times seeds, each a run directory, with a results table.

Self-organisation is studied statistically: a behaviour holds for most seeds, or appears
in a region of the parameters. A sweep runs one scenario at every point of the Cartesian
product of its grids, once per seed::

    homeokinesis sweep snake --seeds 0-99 \\
        --grid controller.eps_c=0.05,0.1,0.2 --grid snake.max_speed=4,6,8 \\
        --set controller.eps_a=0.1 --steps 50000 --out runs/eps-speed

``--grid KEY=V1,V2,...`` takes the keys and values of ``--set`` (a value is a TOML
literal; commas inside ``[...]``, ``{...}`` or quotes do not split), ``--set`` and
``--config FILE`` the settings every run shares. Every grid point is built and validated
before the first run starts, so a bad key or value stops the sweep before it begins.
The same options fit in a TOML file given with ``--config`` (the rest of the file is
run settings, as for ``homeokinesis run --config``; ``--seeds`` and ``--grid`` on the
command line replace the file's)::

    steps = 50000
    [sweep]
    seeds = "0-99"             # or a list: [0, 1, 2]
    [sweep.grid]
    "controller.eps_c" = [0.05, 0.1, 0.2]
    "snake.max_speed" = [4, 6, 8]

The sweep folder (``--out``, default ``runs/sweep-SCENARIO-TIME``)::

    OUT/
      controller.eps_c=0.05,snake.max_speed=4.0,seed0/  a run directory per run
      ...                                   (docs/run-directory.md), named KEY=VALUE,...
      seed3/                                ,seedS by its grid values (as the setting
                                            holds them: 4 is 4.0 for a float) and seed,
                                            or seedS without a grid; a value with other
                                            characters than [A-Za-z0-9._+-] is cleaned
                                            and given a hash of its text
      sweep.parquet    one row per run (below), rewritten atomically as each run ends
      report.html      the sweep's page: a row per run, metric-against-setting figures

Each run directory also holds ``error.txt`` (the traceback) when the run failed and
``output.txt`` with what the run printed (the sweep keeps the terminal for its progress
display), report.html and plots/ (its figures, about 1-2 s a run; the command's
``--no-plots``, or ``plots=False`` here, skips them and the run's report says how to draw
them).

``sweep.parquet`` (readable by pandas, polars, duckdb or pyarrow), one row per run:

=============== ===========================================================================
column          meaning
=============== ===========================================================================
run             the run directory's name (str)
KEY             one column per grid key, as written on the command line: the effective
                value of that setting in the run (its config.toml's)
seed            the seed (int64)
status          ``ok``, ``failed`` (an exception, e.g. SensorError on a NaN blow-up, a
                MuJoCo error) or ``interrupted`` (stopped by Ctrl-C)
wall_time_s     seconds the run took where it ran: build, run, metrics, report (float64)
steps_done      control steps the run completed (int64)
error           ``Type: message`` of a failed run, else null
traceback       the full traceback of a failed run (also in RUN/error.txt), else null
mujoco_warnings the sum of MuJoCo's warning counters (RUN/mujoco_warnings.json)
METRIC          every scalar of metrics.json, by its dotted path (``motion_onset_step``,
                ``c_diag_mean.end``, ``run.rows``; an extra agent's ``agents.P.NAME``);
                null where a run has none (a failed run has no metrics); a name that
                is taken by a column above gets ``metrics.`` in front
=============== ===========================================================================

Numbers are int64 or float64, text is str, a list setting is a list column; a column
whose values share no type is written as their TOML text.

Rows are in the sweep's order (grid points, first key slowest, then seeds), followed by
rows of runs from earlier sweeps into the same folder; a grid key an earlier run did not
sweep gets that run's value from its config.toml.

**Resume.** Running a sweep again into the same ``--out`` reuses every run that has a
row with status ``ok`` (or ``failed``: a run is deterministic, so it would fail again;
``--retry-failed`` redoes those) and whose config.toml is exactly the config this point
would run, and runs the rest from the start (an interrupted run's folder is replaced).
A changed grid therefore runs only its new points; a run of an earlier grid stays in
the folder and the table. A point whose folder holds a run of *other* settings (another
``--steps``, ``--set`` or package version) stops the sweep before it begins, naming the
differences. Adding a grid key renames the points (their names hold every key), but a
point whose config equals a finished run's (the key at that run's value) reuses it.

**Failures and Ctrl-C.** A run that raises is recorded as ``failed`` (traceback in its
``error.txt`` and row) and the sweep goes on; the exit status is then 1. A worker process
that dies (a crash in native code) fails its runs after one retry. Ctrl-C (or SIGTERM)
stops the sweep cleanly: no new run starts, every running run stops after its current
step with its logs and a checkpoint written and gets an ``interrupted`` row, the table
and report are written, and the exit status is 130; a second Ctrl-C kills the workers
(local) or force-cancels the tasks (Ray). Exit status 2: the sweep did not start (a bad
setting, grid or folder; one line says what).

**Progress.** On a terminal a tqdm bar (runs done, failed, running, time left) on
stderr; in a pipe or a file, a plain line every 5 s; ``--quiet`` shows none. The summary
on stdout: without a grid a line per seed, then the mean and standard deviation; with
one a line per grid point with ``mean ± sd`` over its ok seeds of the robot's summary
metrics (its registry entry's ``summary``: onset, jumps, coverage for the snake; onset,
frequency ratio, calm phases for the stamper; generic ones otherwise); report.html has
the figures of each metric against each swept setting.

**Local backend** (``--backend local``, the default): a pool of ``--workers`` processes
(default: the CPUs this process may use), each forked ready to run from a process that
has imported what a run needs and loaded the sweep's compiled kernels: the sweep's own
process on Linux when no other Python thread runs in it (the usual case; a worker then
starts in milliseconds instead of about 2 s), else a fork server (a fresh process that
warms up once). Each worker has ``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS``,
``MKL_NUM_THREADS`` and ``NUMBA_NUM_THREADS`` set to 1 in its environment and its BLAS
libraries set to one thread (threadpoolctl), so that N workers use N cores and do not
fight over them. ``--workers 1`` (or a single run to do) runs in this process (handy for
a debugger).
The rules' compiled kernels, and each rule's fused sensor-to-motor step
(``wired_step`` beside its kernel), use numba's ``cache=True``: they are compiled once
into ``__pycache__`` next to their source (or numba's user cache where that is
read-only) and every worker loads them from there, so workers do not recompile them.

**Ray backend** (``--backend ray``, ``pip install 'homeokinesis[ray]'``): every run is a
Ray task of 1 CPU, single-threaded as a local worker (the task sets its BLAS libraries to
one thread and :data:`THREAD_ENV` first; no runtime_env, which would keep the task off the
workers Ray has already started).
Without ``--address`` a local Ray instance is started with ``--workers`` CPUs (default:
all) and stopped at the end; ``--address auto`` joins the cluster this machine is part
of (``ray start`` was run on it), ``--address ray://HOST:10001`` connects to a remote
cluster's Ray Client server; ``--workers`` then caps the runs in flight (default: the
cluster's CPUs). Every node needs homeokinesis installed in the same version as the
driver (e.g. in the cluster's image, or ``pip install homeokinesis[ray]`` on each node).
Each task returns its results row to the driver, which writes sweep.parquet. Ctrl-C
cancels the tasks: Ray calls a running task's SIGINT handler, so it stops as a local run
does. Each node compiles the numba kernels once into its own cache.

Where run directories go: the driver writes a token file ``OUT/.sweep-token``; a task
that finds it at the same path (a shared filesystem: NFS, a mounted bucket, or one
machine) writes its run directory straight into ``OUT``, as the local backend does. A
task that does not (no shared filesystem) writes its run directory into a temporary
folder on its node, returns every file of it (logs, checkpoints, metrics.json,
config.toml, error.txt) with its row, and deletes it; the driver writes them into
``OUT/NAME``. The folder then ends up the same either way, but every run's logs cross
the network to the driver (about 10 MB per 20 000 snake steps), so give a cluster a
shared filesystem for long runs and mount it at the same path on every node.

Both backends give the same run directories and the same rows apart from wall times
(a run depends only on its config and seed; tested).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
import uuid
from collections import deque
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from homeokinesis.errors import ConfigError, HomeokinesisError

# every public name of the sweep's modules is importable from here, where it was before
# (``X as X``: one this module does not use itself)
from homeokinesis.sweeps.backends import _Inline, _Pool, _Ray, default_workers
from homeokinesis.sweeps.grid import (
    Point,
    parse_grid_arg,
    parse_seeds,
    plan,
    run_name,
    setting_value,
    sweep_options,
)
from homeokinesis.sweeps.grid import canonical_key as canonical_key
from homeokinesis.sweeps.grid import parse_set_arg as parse_set_arg
from homeokinesis.sweeps.grid import split_values as split_values
from homeokinesis.sweeps.grid import toml_literal as toml_literal
from homeokinesis.sweeps.job import THREAD_ENV, TOKEN_NAME, Job, flat_metrics, run_point
from homeokinesis.sweeps.job import run_into as run_into
from homeokinesis.sweeps.job import run_single_threaded as run_single_threaded
from homeokinesis.sweeps.table import FIXED_COLUMNS, TABLE_NAME, _row, read_table, write_table
from homeokinesis.sweeps.table import STATUSES as STATUSES

# --- progress --------------------------------------------------------------------------


class Progress:
    """Runs done, failed, running and the time left, on stderr: a tqdm bar on a
    terminal, a plain line every ``every`` seconds in a pipe or a file."""

    def __init__(self, total: int, *, reused: int = 0, enabled: bool = True, every: float = 5.0):
        self.total, self.every, self.enabled = total, every, enabled
        self.done = self.failed = self.running = 0
        self._t0 = self._last = time.monotonic()
        self._bar = None
        note = f" ({reused} done before)" if reused else ""
        if enabled and sys.stderr.isatty():
            from tqdm import tqdm

            self._bar = tqdm(total=total, unit="run", desc=f"sweep{note}", file=sys.stderr)
        elif enabled:
            print(f"sweep: {total} runs to do{note}", file=sys.stderr, flush=True)

    def update(self, *, done: int = 0, failed: int = 0, running: int) -> None:
        """Count ``done`` more finished runs, ``failed`` of them failed; ``running`` now."""
        self.done += done
        self.failed += failed
        self.running = running
        if self._bar is not None:
            self._bar.set_postfix_str(f"failed {self.failed}, running {running}", refresh=False)
            self._bar.update(done)
        elif self.enabled and time.monotonic() - self._last >= self.every:
            self._print()

    def _print(self) -> None:
        self._last = time.monotonic()
        elapsed = self._last - self._t0
        left = elapsed / self.done * (self.total - self.done) if self.done else float("nan")
        print(
            f"sweep: {self.done}/{self.total} runs done, {self.failed} failed, "
            f"{self.running} running, {_duration(left)} left",
            file=sys.stderr,
            flush=True,
        )

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
        elif self.enabled:
            self._print()


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    m, s = divmod(round(seconds), 60)
    h, m = divmod(m, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{s:02d}s" if m else f"{s}s"


# --- the driver ------------------------------------------------------------------------


@dataclass
class SweepResult:
    """What a sweep did."""

    out: Path
    keys: list[str]  # the grid keys
    points: list[Point]
    rows: list[dict[str, Any] | None]  # the row of each point (None: not run)
    table: list[dict[str, Any]]  # every row of sweep.parquet
    ran: int  # runs started this time
    reused: int  # runs of an earlier sweep reused
    interrupted: bool

    @property
    def failed(self) -> list[dict[str, Any]]:
        """The rows of the points that failed."""
        return [r for r in self.rows if r is not None and r["status"] == "failed"]


def _resolve(
    points: list[Point], out: Path, table: list[dict[str, Any]], *, retry_failed: bool
) -> tuple[list[dict | None], list[dict[str, Any]]]:
    """For each point, the row of a finished run it can reuse (else None), and the rows
    of other runs in the folder. Also checks that no folder a point needs holds a run of
    other settings.

    Raises:
        ConfigError: a point's folder holds a run of other settings.
    """
    final = {"ok", "failed"} - ({"failed"} if retry_failed else set())
    finished: dict[str, dict[str, Any]] = {}  # config text -> row
    present: list[dict[str, Any]] = []
    for row in table:
        d = out / str(row.get("run"))
        if not (d / "config.toml").is_file():
            continue  # its folder was deleted: the row goes too
        present.append(row)
        if row.get("status") in final and (row["status"] != "ok" or (d / "metrics.json").is_file()):
            finished.setdefault((d / "config.toml").read_text(), row)
    reused: list[dict | None] = []
    used: set[str] = set()
    for p in points:
        row = finished.get(p.config_text)
        if row is None:
            _check_folder(out / p.name, p)
        else:
            used.add(row["run"])
            row = {**row, **dict(p.values)}
        reused.append(row)
    names = {p.name for p in points}
    others = [r for r in present if r["run"] not in used and r["run"] not in names]
    keys = [k for k, _ in points[0].values] if points else []
    for r in others:
        if any(k not in r for k in keys):
            r.update(_settings_of(out / r["run"], [k for k in keys if k not in r]))
    return reused, others


def _settings_of(run_dir: Path, keys: Sequence[str]) -> dict[str, Any]:
    """The values of ``keys`` in a run directory's config (None where unreadable)."""
    from homeokinesis.run.config import read_config

    try:
        cfg = read_config(run_dir)
    except HomeokinesisError:
        return dict.fromkeys(keys)
    values = {}
    for k in keys:
        try:
            values[k] = setting_value(cfg, k)
        except (AttributeError, KeyError, IndexError, ValueError):
            values[k] = None
    return values


def _check_folder(d: Path, p: Point) -> None:
    path = d / "config.toml"
    if not path.is_file() or path.read_text() == p.config_text:
        return
    import tomllib

    from homeokinesis.analysis.report import flatten_config

    try:
        old = flatten_config(tomllib.loads(path.read_text()))
    except ValueError:
        old = {}
    new = flatten_config(tomllib.loads(p.config_text))
    diff = [k for k in dict.fromkeys([*new, *old]) if old.get(k) != new.get(k)]
    shown = ", ".join(f"{k}: {old.get(k)!r} -> {new.get(k)!r}" for k in diff[:4])
    more = f" and {len(diff) - 4} more" if len(diff) > 4 else ""
    raise ConfigError(
        f"{d} holds a run with other settings than this sweep's ({shown or 'its config.toml'}"
        f"{more}); sweep into another --out, or delete that folder"
    )


def _clear(d: Path) -> None:
    if d.is_symlink() or d.is_file():
        d.unlink()
    elif d.exists():
        shutil.rmtree(d)


def _place_files(out: Path, name: str, files: Mapping[str, bytes]) -> None:
    """Write a run directory returned by a task into ``out/name`` (via a temp folder)."""
    tmp = Path(tempfile.mkdtemp(prefix=f".{name[:50]}.", dir=out))
    for rel, data in files.items():
        path = tmp / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    _clear(out / name)
    os.replace(tmp, out / name)


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM to the driver stops the sweep like Ctrl-C (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def run_sweep(
    scenario: str,
    out: str | Path,
    *,
    seeds: Sequence[int],
    grid: Mapping[str, Sequence[str]] | None = None,
    settings: Sequence[tuple[str, str]] = (),
    file: Mapping[str, Any] | None = None,
    steps: int | None = None,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    plots: bool = False,
    retry_failed: bool = False,
    progress: bool = True,
    report: bool = True,
    shared_fs: bool | None = None,
) -> SweepResult:
    """Run a sweep into the folder ``out``: every grid point times every seed.

    See the module's documentation for the folder, the table, resume and the backends.

    Args:
        scenario: scenario name, or a model file's path, as for ``homeokinesis run``.
        out: the sweep folder (made if missing; an earlier sweep's runs are reused).
        seeds: the seeds of every grid point.
        grid: {setting key: value texts}, as ``--grid``.
        settings: (key, value text) pairs every run shares, as ``--set``.
        file: a TOML config file's mapping, without its ``[sweep]`` (see :func:`sweep_options`).
        steps: control steps of every run (default: the scenario's).
        backend: ``local`` or ``ray``.
        workers: runs at a time (local: default the CPUs; ray: default the cluster's CPUs).
        address: a Ray cluster to join (``auto``, ``ray://HOST:PORT``); None starts a
            local instance (unless Ray is already initialised in this process).
        plots: also draw each run's plots.
        retry_failed: redo runs that failed in an earlier sweep into ``out``.
        progress: show the progress display on stderr.
        report: write ``out/report.html`` at the end.
        shared_fs: Ray only: True, tasks write into ``out``; False, they return their
            files; None (default), each task checks ``out/.sweep-token``.

    Raises:
        ConfigError: a bad grid, setting or seed, or ``out`` holds a run of other
            settings at a point's folder; nothing has run then.
    """
    if backend not in ("local", "ray"):
        raise ConfigError(f"--backend must be local or ray, got {backend!r}")
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be at least 1, got {workers}")
    if address and backend != "ray":
        raise ConfigError("--address is for --backend ray")
    out = Path(out).absolute()
    keys = list(grid or {})
    points = plan(scenario, seeds=seeds, grid=grid, settings=settings, file=file, steps=steps)
    if out.exists() and not out.is_dir():
        raise HomeokinesisError(f"--out {out} is a file, not a folder")
    if (out / "config.toml").exists():
        raise HomeokinesisError(f"--out {out} is a run directory, not a sweep folder")
    table = read_table(out)
    rows, others = _resolve(points, out, table, retry_failed=retry_failed)
    todo = [i for i, r in enumerate(rows) if r is None]
    out.mkdir(parents=True, exist_ok=True)
    token = uuid.uuid4().hex
    if backend == "ray" and todo:
        (out / TOKEN_NAME).write_text(token)
        runner: Any = _Ray(workers, address)
    elif backend == "ray" or (workers or default_workers()) == 1 or len(todo) <= 1:
        runner = _Inline()
    else:
        rules = {points[i].cfg.controller.rule for i in todo}
        runner = _Pool(min(workers or default_workers(), len(todo)), rules=rules, plots=plots)
    command = tuple(sys.argv)

    def job(i: int) -> Job:
        shared = True if backend == "local" else shared_fs
        return Job(points[i].cfg, points[i].name, str(out), shared, token, plots, command)

    def save() -> None:
        write_table(out, [*(r for r in rows if r is not None), *others], keys)

    bar = Progress(len(todo), reused=len(points) - len(todo), enabled=progress)
    pending = deque(todo)
    running: dict[Any, int] = {}
    attempts: dict[int, int] = {}
    interrupted = False

    def collect(timeout: float) -> None:
        nonlocal interrupted
        for handle, result in runner.wait(list(running), timeout):
            i = running.pop(handle)
            status = result.get("status")
            if result.get("crashed") and not attempts.get(i) and not interrupted:
                attempts[i] = 1
                pending.appendleft(i)
                continue
            if status is None:  # never started (cancelled)
                continue
            if result.get("files") is not None:
                _place_files(out, points[i].name, result["files"])
            rows[i] = _row(points[i], result)
            save()
            bar.update(
                done=status != "interrupted", failed=status == "failed", running=len(running)
            )
            if status == "interrupted" and not interrupted:
                stop()  # a signal reached a worker: the user wants out

    def stop() -> None:
        nonlocal interrupted
        interrupted = True
        pending.clear()
        runner.interrupt(list(running))

    try:
        with _sigterm_as_interrupt():
            try:
                while pending or running:
                    while pending and len(running) < runner.capacity:
                        i = pending.popleft()
                        _clear(out / points[i].name)
                        running[runner.submit(job(i))] = i
                    collect(1.0)
                    bar.update(running=len(running))
            except KeyboardInterrupt:
                stop()
                try:
                    while running:
                        collect(1.0)
                except KeyboardInterrupt:  # a second Ctrl-C: do not wait any longer
                    runner.kill(list(running))
                    running.clear()
    finally:
        bar.close()
        if running:  # an error of the driver's own (e.g. its disk is full)
            runner.interrupt(list(running))
        runner.close()
        with contextlib.suppress(OSError):
            (out / TOKEN_NAME).unlink()
    save()
    if report:
        _write_report(out)
    return SweepResult(
        out=out,
        keys=keys,
        points=points,
        rows=rows,
        table=[*(r for r in rows if r is not None), *others],
        ran=len(todo),
        reused=len(points) - len(todo),
        interrupted=interrupted,
    )


def _write_report(out: Path) -> Path | None:
    """The sweep's report.html (each run's own page first, where a run has none)."""
    from homeokinesis.analysis.report import is_sweep_dir, write_report, write_sweep_report

    if not is_sweep_dir(out):
        return None  # no run has started yet
    for d in sorted(out.iterdir()):
        if (d / "config.toml").is_file() and not (d / "report.html").exists():
            write_report(d)
    return write_sweep_report(out, run_reports=False)


def run_seeds(
    name: str,
    seeds: list[int],
    out: Path,
    *,
    steps: int | None = None,
    settings: list[tuple[str, str]] = (),
    workers: int = 2,
    plots: bool = False,
) -> list[dict[str, Any]]:
    """Run scenario ``name`` once per seed, ``workers`` at a time; metrics in seed order.

    A sweep without a grid (:func:`run_sweep`); each metrics dict is the run's
    metrics.json with ``mujoco_warnings`` (its counters) added.

    Args:
        name: scenario name.
        seeds: the seeds.
        out: parent folder; run s goes to ``out/seed{s}``.
        steps: control steps (default: the scenario's).
        settings: (dotted key, value text) pairs applied like ``--set``.
        workers: processes in parallel.
        plots: also draw each run's plots.

    Raises:
        HomeokinesisError: a run failed (its error and where its traceback is).
    """
    result = run_sweep(
        name,
        out,
        seeds=seeds,
        settings=list(settings),
        steps=steps,
        workers=workers,
        plots=plots,
        progress=False,
        report=False,
    )
    if result.interrupted:
        raise KeyboardInterrupt
    metrics = []
    for row in result.rows:
        run_dir = result.out / row["run"]
        if row["status"] != "ok":
            raise HomeokinesisError(f"run {run_dir} failed: {row['error']} (see error.txt)")
        m = json.loads((run_dir / "metrics.json").read_text())
        m["mujoco_warnings"] = json.loads((run_dir / "mujoco_warnings.json").read_text())
        metrics.append(m)
    return metrics


__all__ = [
    "FIXED_COLUMNS",
    "TABLE_NAME",
    "THREAD_ENV",
    "Job",
    "Point",
    "Progress",
    "SweepResult",
    "flat_metrics",
    "parse_grid_arg",
    "parse_seeds",
    "plan",
    "read_table",
    "run_name",
    "run_point",
    "run_seeds",
    "run_sweep",
    "setting_value",
    "sweep_options",
    "write_table",
]
