"""Where the runs of a sweep run: in this process, a local pool, or Ray tasks.

Each backend has ``capacity`` (runs at a time) and ``submit(job)``, ``wait(handles,
timeout)`` (finished handles with their results), ``interrupt``, ``kill`` and ``close``;
the driver (:func:`homeokinesis.sweeps.sweep.run_sweep`) uses nothing else.
:func:`default_workers` is the local pool's default size.
"""

from __future__ import annotations

import contextlib
import itertools
import multiprocessing
import os
import signal
import sys
import threading
import traceback
from collections.abc import Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, CancelledError, ProcessPoolExecutor
from concurrent.futures import wait as wait_futures
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from homeokinesis.errors import HomeokinesisError
from homeokinesis.sweeps.job import THREAD_ENV, Job, _worker_init, run_point, run_single_threaded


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


def _can_fork() -> bool:
    """Whether the workers may be forked from this process: on Linux, while no other
    Python thread runs in it (none holds a lock the children would inherit held). The
    native thread pools this process may hold (OpenBLAS's, Arrow's) are idle between
    runs and stop or re-create themselves across a fork."""
    return sys.platform.startswith("linux") and threading.active_count() == 1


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
