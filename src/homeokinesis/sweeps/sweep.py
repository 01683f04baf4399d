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
import dataclasses
import hashlib
import io
import itertools
import json
import math
import multiprocessing
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
import traceback
import uuid
from collections import deque
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, CancelledError, ProcessPoolExecutor
from concurrent.futures import wait as wait_futures
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from homeokinesis.config import to_mapping
from homeokinesis.errors import ConfigError, HomeokinesisError
from homeokinesis.run.config import RunConfig, build_config

TABLE_NAME = "sweep.parquet"
TOKEN_NAME = ".sweep-token"
STATUSES = ("ok", "failed", "interrupted")
# the fixed columns of sweep.parquet, after `run` and the grid keys
FIXED_COLUMNS = (
    "seed",
    "status",
    "wall_time_s",
    "steps_done",
    "error",
    "traceback",
    "mujoco_warnings",
)
# set in every worker before numpy and numba load, so N workers use N cores
THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
}
_SAFE = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._+-")


# --- what a sweep is: options, grid points, folder names --------------------------------


def parse_seeds(spec: str | int | Sequence[int]) -> list[int]:
    """Seeds from ``0-4``, ``0,3,7``, ``0-2,9`` or a list of ints (a TOML file's).

    Raises:
        ConfigError: not of that form, or a seed given twice.
    """
    if isinstance(spec, int) and not isinstance(spec, bool):
        seeds = [spec]
    elif isinstance(spec, str):
        seeds = []
        for part in spec.split(","):
            a, sep, b = part.partition("-")
            if not a.strip().isdigit() or (sep and not b.strip().isdigit()):
                raise ConfigError(f"seeds take e.g. 0-4 or 0,2,5; got {spec!r}")
            seeds += list(range(int(a), int(b) + 1)) if sep else [int(a)]
    elif isinstance(spec, Sequence) and all(
        isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in spec
    ):
        seeds = list(spec)
    else:
        raise ConfigError(f'seeds take e.g. "0-4", "0,2,5" or [0, 2, 5]; got {spec!r}')
    if not seeds:
        raise ConfigError(f"seeds {spec!r} name no seed")
    twice = sorted({s for s in seeds if seeds.count(s) > 1})
    if twice:
        raise ConfigError(f"seeds {spec!r} name seed {twice[0]} twice")
    return seeds


def split_values(text: str) -> list[str]:
    """The values of ``V1,V2,...``: split at commas outside brackets, braces and quotes."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            if ch == quote and text[i - 1] != "\\":
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:i].strip())
            start = i + 1
    parts.append(text[start:].strip())
    return parts


def parse_grid_arg(item: str) -> tuple[str, list[str]]:
    """``KEY=V1,V2,...`` (a ``--grid`` argument) as (key, value texts).

    Raises:
        ConfigError: no ``=``, no key or an empty value.
    """
    key, sep, values = item.partition("=")
    texts = split_values(values)
    if not sep or not key.strip() or not all(texts):
        raise ConfigError(
            f"--grid takes KEY=V1,V2,... (e.g. controller.eps_c=0.1,0.2); got {item!r}"
        )
    return key.strip(), texts


def parse_set_arg(item: str) -> tuple[str, str]:
    """``KEY=VALUE`` (a ``--set`` argument) as (key, value text)."""
    key, sep, value = item.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"--set takes KEY=VALUE; got {item!r}")
    return key.strip(), value.strip()


def toml_literal(value: Any) -> str:
    """``value`` (as TOML parses it) written back as a TOML literal, for ``--set``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return ("-inf" if value < 0 else "inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, Mapping):
        return (
            "{"
            + ", ".join(f"{json.dumps(str(k))} = {toml_literal(v)}" for k, v in value.items())
            + "}"
        )
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_literal(v) for v in value) + "]"
    return str(value)


def sweep_options(
    file: Mapping[str, Any] | None,
) -> tuple[dict[str, Any] | None, list[int] | None, dict[str, list[str]]]:
    """Split a config file's mapping into (run settings, seeds, grid) by its ``[sweep]``.

    ``[sweep]`` takes ``seeds`` (``"0-9"`` or a list) and ``grid``, a table of lists
    (``"controller.eps_c" = [0.1, 0.2]``, or nested tables with dotted keys).

    Raises:
        ConfigError: another key in ``[sweep]``, or a grid entry that is not a list.
    """
    if not file:
        return (dict(file) if file is not None else None), None, {}
    rest = dict(file)
    table = rest.pop("sweep", None)
    if table is None:
        return rest, None, {}
    if not isinstance(table, Mapping) or set(table) - {"seeds", "grid"}:
        extra = sorted(set(table) - {"seeds", "grid"}) if isinstance(table, Mapping) else table
        raise ConfigError(f"[sweep] takes the keys seeds and grid; got {extra!r}")
    seeds = parse_seeds(table["seeds"]) if "seeds" in table else None
    grid: dict[str, list[str]] = {}

    def walk(node: Any, prefix: str) -> None:
        if not isinstance(node, Mapping):
            raise ConfigError(f"[sweep.grid]: expected a table of lists, got {node!r}")
        for key, values in node.items():
            name = f"{prefix}{key}"
            if isinstance(values, Mapping):
                walk(values, f"{name}.")
            elif isinstance(values, list) and values:
                grid[name] = [toml_literal(v) for v in values]
            else:
                raise ConfigError(
                    f"[sweep.grid] {name} needs a non-empty list of values, got {values!r}"
                )

    walk(table.get("grid", {}), "")
    return rest, seeds, grid


def canonical_key(key: str) -> str:
    """A setting's path with the robot's alias resolved (``snake.x`` is ``body.x``)."""
    from homeokinesis.worlds.registry import robots

    head, _, rest = key.partition(".")
    return f"body.{rest}" if rest and head != "body" and head in robots() else key


def setting_value(cfg: RunConfig, key: str) -> Any:
    """The effective value of the dotted setting ``key`` in ``cfg`` (tuples as lists)."""
    value: Any = cfg
    for part in canonical_key(key).split("."):
        if dataclasses.is_dataclass(value):
            value = getattr(value, part)
        elif isinstance(value, Mapping):
            value = value[part]
        else:
            value = value[int(part)]
    return to_mapping(value) if dataclasses.is_dataclass(value) else _plain(value)


def _plain(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def _name_part(value: Any) -> str:
    """A setting value as a piece of a folder name: itself if it is made of safe
    characters, else its unsafe runs as ``_`` and a hash of the exact text."""
    text = value if isinstance(value, str) else toml_literal(value)
    if text and set(text) <= _SAFE:
        return text
    cleaned = "".join(c if c in _SAFE else "_" for c in text)
    cleaned = "_".join(p for p in cleaned.split("_") if p)[:40]
    return f"{cleaned}_{hashlib.sha1(text.encode()).hexdigest()[:6]}"


def run_name(values: Sequence[tuple[str, Any]], seed: int) -> str:
    """The folder name of a run: ``KEY=VALUE,...,seedS`` (``seedS`` without a grid)."""
    name = ",".join([*(f"{k}={_name_part(v)}" for k, v in values), f"seed{seed}"])
    if len(name) > 200:  # file names stop at 255 bytes
        digest = hashlib.sha1(name.encode()).hexdigest()[:10]
        name = f"{name[:180]}~{digest},seed{seed}"
    return name


@dataclass(frozen=True)
class Point:
    """One run of a sweep: its grid values, seed, folder name and config."""

    name: str
    values: tuple[tuple[str, Any], ...]  # (grid key, effective value)
    seed: int
    cfg: RunConfig
    config_text: str  # its config.toml, exactly as rundir.create writes it


def plan(
    scenario: str,
    *,
    seeds: Sequence[int],
    grid: Mapping[str, Sequence[str]] | None = None,
    settings: Sequence[tuple[str, str]] = (),
    file: Mapping[str, Any] | None = None,
    steps: int | None = None,
) -> list[Point]:
    """Every run of a sweep, each config built and validated, in the sweep's order.

    Args:
        scenario: scenario name (or what a robot parses, e.g. a model file's path).
        seeds: the seeds of every grid point.
        grid: {setting key: value texts}; the Cartesian product, first key slowest.
        settings: (key, value text) pairs every run shares, as ``--set``.
        file: a TOML config file's mapping (without its ``[sweep]``).
        steps: control steps of every run (default: the scenario's).

    Raises:
        ConfigError: a bad key or value (naming the grid point), a key both fixed and
            swept or given twice, ``seed`` swept (use the seeds), two values of a key
            that make the same config.
    """
    from homeokinesis.storage.tomlfile import to_toml

    grid = dict(grid or {})
    seeds = list(seeds)
    if not seeds:
        raise ConfigError("a sweep needs at least one seed")
    canon = [canonical_key(k) for k in grid]
    fixed = {canonical_key(k) for k, _ in settings}
    for key, c in zip(grid, canon):
        if canon.count(c) > 1:
            raise ConfigError(f"--grid {key}: that setting is swept twice")
        if c in fixed:
            raise ConfigError(f"--grid {key}: that setting is also fixed with --set; give it once")
        if c == "seed":
            raise ConfigError(f"--grid {key}: give the seeds with --seeds")
        if c == "steps" and steps is not None:
            raise ConfigError(
                f"--grid {key}: the steps are also given with --steps; give them once"
            )
        if not grid[key]:
            raise ConfigError(f"--grid {key} has no values")
    points: list[Point] = []
    names: dict[str, str] = {}
    for combo in itertools.product(*grid.values()):
        pairs = list(zip(grid, combo))
        where = ",".join(f"{k}={v}" for k, v in pairs)
        try:
            base = build_config(scenario, file=file, settings=[*settings, *pairs], steps=steps)
        except ConfigError as exc:
            raise ConfigError(f"grid point {where}: {exc}" if pairs else str(exc)) from None
        values = tuple((k, setting_value(base, k)) for k in grid)
        for seed in seeds:
            try:
                cfg = dataclasses.replace(base, seed=seed)
            except ConfigError as exc:
                raise ConfigError(f"seed {seed}: {exc}") from None
            name = run_name(values, seed)
            if name in names:
                raise ConfigError(
                    f"grid points {names[name]} and {where} give the same run {name!r}; "
                    "list each value once"
                )
            names[name] = where
            points.append(Point(name, values, seed, cfg, to_toml(to_mapping(cfg))))
    return points


# --- one run, where it runs ----------------------------------------------------------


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


def _can_fork() -> bool:
    """Whether the workers may be forked from this process: on Linux, while no other
    Python thread runs in it (none holds a lock the children would inherit held). The
    native thread pools this process may hold (OpenBLAS's, Arrow's) are idle between
    runs and stop or re-create themselves across a fork."""
    return sys.platform.startswith("linux") and threading.active_count() == 1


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
                    config = rundir.to_toml(to_mapping(job.cfg))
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


# --- the results table -----------------------------------------------------------------


def read_table(out: Path) -> list[dict[str, Any]]:
    """The rows of ``out/sweep.parquet`` (none if there is no table).

    Raises:
        HomeokinesisError: the file cannot be read.
    """
    import pyarrow.parquet as pq

    path = Path(out) / TABLE_NAME
    if not path.exists():
        return []
    try:
        # not pq.read_table: it goes through pyarrow.dataset (0.4 s to import)
        return pq.ParquetFile(path).read().to_pylist()
    except Exception as exc:
        raise HomeokinesisError(f"cannot read the sweep table {path}: {exc}") from None


def write_table(out: Path, rows: Sequence[Mapping[str, Any]], keys: Sequence[str]) -> Path:
    """Write ``rows`` to ``out/sweep.parquet`` atomically (a temporary file, renamed).

    Columns: ``run``, the grid ``keys``, :data:`FIXED_COLUMNS`, then every other column
    in the order the rows first have it. A column whose values have no common Arrow
    type (e.g. a setting that is a number in one run and a string in another) is
    written as their TOML text.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = list(dict.fromkeys(["run", *keys, *FIXED_COLUMNS, *(k for r in rows for k in r)]))
    arrays = []
    for c in columns:
        values = [r.get(c) for r in rows]
        array = _plain_array(values)
        if array is None:
            try:
                array = pa.array(values)
            except (pa.ArrowException, TypeError, ValueError, OverflowError):
                texts = [None if v is None else _text(v) for v in values]
                array = _plain_array(texts)
                if array is None:
                    array = pa.array(texts, pa.string())
        arrays.append(array)
    path = Path(out) / TABLE_NAME
    tmp = path.with_name(f".{TABLE_NAME}.tmp")
    pq.write_table(pa.table(arrays, names=columns), tmp)
    os.replace(tmp, path)
    return path


def _plain_array(values: Sequence[Any]) -> Any:
    """``pa.array(values)`` for a column of None and one plain Python type (bool, int,
    float, or int and float, or str), built from buffers; None for any other column.

    Not ``pa.array`` itself: its first call imports pandas where pandas is installed
    (0.3-0.5 s of CPU, measured) in the sweep's process, whose runs (``--workers 1``)
    wait for it, and nothing of pandas is needed here. Any column this does not take
    (lists, numpy scalars, ints out of range, bools mixed with numbers) goes to
    ``pa.array`` as before, so the table's types are those ``pa.array`` gives.
    """
    import pyarrow as pa

    n = len(values)
    values = list(values)
    kinds = set(map(type, values))
    has_none = type(None) in kinds
    kinds.discard(type(None))
    if not kinds <= {bool, int, float, str}:
        return None
    # counted by ==, safe for these types (not for e.g. a numpy array)
    nulls = values.count(None) if has_none else 0
    present = [v for v in values if v is not None] if nulls else values
    valid = np.fromiter((v is not None for v in values), bool, n) if nulls else None
    bitmap = pa.py_buffer(np.packbits(valid, bitorder="little")) if nulls else None

    def dense(dtype: Any) -> np.ndarray:
        packed = np.array(present, dtype)  # OverflowError for an int out of range
        if not nulls:
            return packed
        out = np.zeros(n, dtype)
        out[valid] = packed
        return out

    if not kinds:
        return pa.nulls(n)
    if kinds == {bool}:
        data = pa.py_buffer(np.packbits(dense(bool), bitorder="little"))
        return pa.Array.from_buffers(pa.bool_(), n, [bitmap, data], null_count=nulls)
    if kinds == {int}:
        try:
            data = pa.py_buffer(dense(np.int64))
        except OverflowError:  # pa.array says what it makes of it
            return None
        return pa.Array.from_buffers(pa.int64(), n, [bitmap, data], null_count=nulls)
    # pa.array refuses an int a double cannot hold exactly: such a column goes there
    if kinds == {float} or (
        kinds == {int, float} and all(abs(v) <= 2**53 for v in present if type(v) is int)
    ):
        data = pa.py_buffer(dense(np.float64))
        return pa.Array.from_buffers(pa.float64(), n, [bitmap, data], null_count=nulls)
    if kinds == {str}:
        try:
            encoded = [v.encode() for v in present]
        except UnicodeEncodeError:  # a lone surrogate: pa.array says what it makes of it
            return None
        lengths = np.zeros(n + 1, np.int64)
        lengths[1:][valid if nulls else slice(None)] = np.fromiter(
            map(len, encoded), np.int64, len(encoded)
        )
        offsets = np.cumsum(lengths)
        if offsets[-1] >= 2**31:
            return None
        data = pa.py_buffer(b"".join(encoded))
        offsets32 = pa.py_buffer(offsets.astype(np.int32))
        return pa.Array.from_buffers(pa.string(), n, [bitmap, offsets32, data], null_count=nulls)
    return None


def _text(value: Any) -> str:
    """A value as the TOML text a column of mixed types holds; a str as it is, but for
    what UTF-8 cannot hold (a lone surrogate, e.g. from a file name that is not UTF-8 in
    an error message), written as its escape."""
    text = value if isinstance(value, str) else toml_literal(value)
    return text.encode("utf-8", "backslashreplace").decode("utf-8")


def _row(point: Point, result: Mapping[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = {"run": point.name, **dict(point.values), "seed": point.seed}
    row.update({k: result.get(k) for k in FIXED_COLUMNS if k != "seed"})
    for key, value in result.get("metrics", {}).items():
        row[key if key not in row else f"metrics.{key}"] = value
    return row


# --- where the runs run ----------------------------------------------------------------


class _Inline:
    """``--workers 1`` on this machine: each run in this process, one at a time."""

    def __init__(self) -> None:
        self.capacity = 1
        self._queue: dict[int, Job] = {}
        self._count = itertools.count()

    def submit(self, job: Job) -> int:
        handle = next(self._count)
        self._queue[handle] = job
        return handle

    def wait(self, handles: Sequence[int], timeout: float) -> list[tuple[int, dict]]:
        job = self._queue.pop(handles[0], None)
        # a run that Ctrl-C cut short outside the Simulation's loop returns nothing
        return [(handles[0], {"status": None} if job is None else run_point(job))]

    def interrupt(self, handles: Sequence[int]) -> None:
        for h in handles:
            self._queue.pop(h, None)

    def kill(self, handles: Sequence[int]) -> None:
        pass

    def close(self) -> None:
        pass


@contextlib.contextmanager
def _environment(values: Mapping[str, str]) -> Iterator[None]:
    """``os.environ`` with ``values`` set, restored afterwards (children inherit it)."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class _Pool:
    """A process pool on this machine, single-threaded workers, forked ready to run.

    The workers are forked from a process that has imported what a run needs and loaded
    the sweep's compiled kernels (:func:`homeokinesis.sweeps.warm.warm_up`): this
    process, where :func:`_can_fork` says it is safe, so a worker starts in milliseconds;
    else a fork server (a fresh process, started with :data:`THREAD_ENV`, that warms up
    once). Each worker runs its BLAS libraries on one thread and has :data:`THREAD_ENV`.
    """

    def __init__(self, workers: int, *, rules: Sequence[str] = (), plots: bool = False) -> None:
        from homeokinesis.sweeps import warm

        self.capacity = workers
        self._rules, self._plots = tuple(rules), plots
        # a fork server started now or later (after a worker died) warms up as told
        self._env = _environment({**THREAD_ENV, warm.ENV: warm.env_value(rules, plots=plots)})
        self._env.__enter__()
        self._before = {p.pid for p in multiprocessing.active_children()}
        self._pool = self._new_pool()
        self._killed = False

    def _new_pool(self) -> ProcessPoolExecutor:
        from homeokinesis.sweeps import warm

        if _can_fork():
            warm.warm_up(self._rules, plots=self._plots)
            ctx = multiprocessing.get_context("fork")
        else:
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(["homeokinesis.sweeps.warm"])
        pool = ProcessPoolExecutor(self.capacity, mp_context=ctx, initializer=_worker_init)
        # start every worker now (a forking pool starts them all at its first job), while
        # this process runs no thread of its own yet (the progress display starts one)
        pool.submit(os.getpid).result()
        return pool

    def submit(self, job: Job) -> Any:
        try:
            return self._pool.submit(run_point, job)
        except BrokenProcessPool:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = self._new_pool()
            return self._pool.submit(run_point, job)

    def wait(self, handles: Sequence[Any], timeout: float) -> list[tuple[Any, dict]]:
        done, _ = wait_futures(handles, timeout=timeout, return_when=FIRST_COMPLETED)
        out = []
        for f in done:
            try:
                out.append((f, f.result()))
            except CancelledError:
                out.append((f, {"status": None}))
            except BrokenProcessPool as exc:
                out.append((f, _crashed(exc)))
            except Exception as exc:  # e.g. a job that cannot be pickled
                out.append((f, _failed(exc)))
        return out

    def _children(self) -> list[multiprocessing.process.BaseProcess]:
        return [p for p in multiprocessing.active_children() if p.pid not in self._before]

    def interrupt(self, handles: Sequence[Any]) -> None:
        for f in handles:
            f.cancel()
        for p in self._children():  # harmless if the terminal's Ctrl-C reached them too
            with contextlib.suppress(OSError):
                os.kill(p.pid, signal.SIGINT)

    def kill(self, handles: Sequence[Any]) -> None:
        self._killed = True
        for p in self._children():
            p.kill()

    def close(self) -> None:
        try:
            self._pool.shutdown(wait=not self._killed, cancel_futures=True)
        finally:
            self._env.__exit__(None, None, None)


class _Ray:
    """Every run a Ray task of 1 CPU, on a local instance or a cluster."""

    def __init__(self, workers: int | None, address: str | None) -> None:
        try:
            import ray
        except ImportError:
            raise HomeokinesisError(
                "--backend ray needs Ray: pip install 'homeokinesis[ray]'"
            ) from None
        self._ray = ray
        self._connected = False
        if not ray.is_initialized():
            if address:
                ray.init(address=address)
            else:
                ray.init(num_cpus=workers, include_dashboard=False)
            self._connected = True
        cpus = int(ray.cluster_resources().get("CPU", 1))
        # a given number is kept even above today's CPUs: an autoscaler may add nodes
        self.capacity = workers or max(1, cpus)
        # no runtime_env: a task with one runs only on workers started for it, and the
        # workers Ray has already started for this sweep would stay idle
        self._remote = ray.remote(num_cpus=1, max_retries=0)(run_single_threaded)

    def submit(self, job: Job) -> Any:
        return self._remote.remote(job)

    def wait(self, handles: Sequence[Any], timeout: float) -> list[tuple[Any, dict]]:
        ray = self._ray
        done, _ = ray.wait(list(handles), num_returns=1, timeout=timeout)
        out = []
        for ref in done:
            try:
                out.append((ref, ray.get(ref)))
            except ray.exceptions.TaskCancelledError:
                out.append((ref, {"status": None}))
            except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError) as exc:
                out.append((ref, _crashed(exc)))
            except Exception as exc:
                out.append((ref, _failed(exc)))
        return out

    def interrupt(self, handles: Sequence[Any]) -> None:
        # a running task gets SIGINT's handler called: the Simulation stops cleanly
        for ref in handles:
            self._ray.cancel(ref)

    def kill(self, handles: Sequence[Any]) -> None:
        for ref in handles:
            self._ray.cancel(ref, force=True)

    def close(self) -> None:
        if self._connected:
            self._ray.shutdown()


def _failed(exc: BaseException) -> dict[str, Any]:
    tb = "".join(traceback.format_exception(exc))
    return {"status": "failed", "error": f"{type(exc).__name__}: {exc}", "traceback": tb}


def _crashed(exc: BaseException) -> dict[str, Any]:
    out = _failed(exc)
    out["error"] = (
        f"the worker process running it died (e.g. a crash in native code): {out['error']}"
    )
    return {**out, "crashed": True}


def default_workers() -> int:
    """The CPUs this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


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
