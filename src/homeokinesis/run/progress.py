"""Progress of a run or a video: a live tqdm bar in a terminal, plain lines in a pipe.

The runner calls the display with the current control step every 1000 steps (and with
the total at the end); closing it ends the bar's line. In a terminal (the stream is a
tty) tqdm redraws one line; elsewhere a carriage return would pile up in the log, so a
plain line is printed at most every ``interval`` seconds::

    step 12 000/200 000 (6 %), 15 000 steps/s, 12 s left

A run whose controller kernels are not in numba's on-disk cache (a fresh install, a
changed kernel; :func:`compile_estimate`) first compiles them, inside its first steps:
the display says so before the first step (``compiling the controller (once, about
15 s) ...``) and measures the rate and the time left from the first report after it,
so the compilation is counted in neither.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterable
from typing import Any, TextIO

#: what compiling a rule's kernels takes on an idle machine, s (the paper rule: 11 s on
#: this project's 2-core machine); :func:`compile_estimate` scales it by the load
#: (measured: 51 s at a load of 8 on those 2 cores, where it predicts 48 s)
COMPILE_SECONDS = 12.0


class ProgressBar:
    """Shows how far a run is; call it with the current step, then :meth:`close` it.

    Args:
        total: the step the run ends at.
        start: the step it starts (or resumes) at.
        stream: where to write (default: ``sys.stderr`` at construction).
        interval: least time between two plain lines, s (a terminal's bar redraws as
            often as tqdm likes).
        clock: seconds since some fixed moment (``time.perf_counter``; tests pass their
            own).
        unit: what is counted (``step``, ``frame``), in the singular.
        compiling: the kernels compile before the first report, in about this many
            seconds (:func:`compile_estimate`); None: nothing to compile.
    """

    def __init__(
        self,
        total: int,
        start: int = 0,
        *,
        stream: TextIO | None = None,
        interval: float = 5.0,
        clock: Callable[[], float] = time.perf_counter,
        unit: str = "step",
        compiling: float | None = None,
    ) -> None:
        self.total, self.start = int(total), int(start)
        self.stream = sys.stderr if stream is None else stream
        self.interval, self.clock, self.unit = interval, clock, unit
        self.step = self.start
        self.closed = False
        self._t0 = self._last = self._began = clock()
        self._s0 = self._shown = self.start
        #: seconds the compilation took, once it is over (None: none, or not yet over)
        self.compiled_in: float | None = None
        self._compiling = compiling is not None
        isatty = getattr(self.stream, "isatty", None)
        self.live = bool(isatty and isatty())
        self._bar: Any = None
        if self._compiling:
            self.stream.write(
                f"compiling the controller (once, about {_duration(compiling)}) ...\n"
            )
            self.stream.flush()
        elif self.live:
            self._open_bar(self.start)

    def _open_bar(self, initial: int) -> None:
        from tqdm import tqdm

        self._bar = tqdm(
            total=self.total,
            initial=initial,
            file=self.stream,
            unit=f" {self.unit}s",
            unit_scale=True,
            dynamic_ncols=True,
            smoothing=0.1,
        )

    def __call__(self, step: int) -> None:
        """Show that the run has reached ``step``; at ``total`` the display ends."""
        if self.closed:
            return
        self.step = int(step)
        if self._compiling:  # the first report after the compilation: measure from here
            self._compiling = False
            now = self.clock()
            self.compiled_in = now - self._began
            self._t0 = self._last = now
            self._s0 = self._shown = self.step
            self.stream.write(f"compiled in {_duration(self.compiled_in)}\n")
            self.stream.flush()
            if self.live:
                self._open_bar(self.step)
        elif self._bar is not None:
            self._bar.update(self.step - self._bar.n)
        else:
            now = self.clock()
            if now - self._last >= self.interval or self.step >= self.total:
                self._line(now)
        if self.step >= self.total:
            self.close()

    def close(self) -> None:
        """End the display (a final plain line if the last step was not shown); safe to
        call more than once."""
        if self.closed:
            return
        self.closed = True
        if self._bar is not None:
            self._bar.close()
        elif self.step != self._shown:
            self._line(self.clock())

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _line(self, now: float) -> None:
        elapsed = now - self._t0
        rate = (self.step - self._s0) / elapsed if elapsed > 0 else 0.0
        percent = 100.0 * self.step / self.total if self.total > 0 else 100.0
        if self.step >= self.total:
            tail = f"done in {_duration(now - self._began)}"
            if self.compiled_in is not None:
                tail += f" ({_duration(self.compiled_in)} of it compiling)"
        elif rate > 0:
            tail = f"{_duration((self.total - self.step) / rate)} left"
        else:
            tail = "time left unknown"
        self.stream.write(
            f"{self.unit} {_spaced(self.step)}/{_spaced(self.total)} ({percent:.0f} %), "
            f"{_rate(rate)} {self.unit}s/s, {tail}\n"
        )
        self.stream.flush()
        self._last, self._shown = now, self.step


def progress_bar(
    total: int,
    start: int = 0,
    *,
    stream: TextIO | None = None,
    interval: float = 5.0,
    controllers: Iterable[Any] = (),
) -> ProgressBar:
    """A progress display for a run from step ``start`` to ``total``: a
    ``Callable[[int], None]`` for ``Simulation.run(progress=...)``; ``close()`` it after
    the run (see :class:`ProgressBar` for the arguments). It says that ``controllers``
    compile first if they do (:func:`compile_estimate`)."""
    return ProgressBar(
        total,
        start,
        stream=stream,
        interval=interval,
        compiling=compile_estimate(controllers),
    )


def compile_estimate(controllers: Iterable[Any]) -> float | None:
    """About how long the compiled steps of ``controllers`` take to compile before they
    first run, s; None if none needs compiling (each was compiled in this process or
    is in numba's on-disk cache for this machine) or it cannot be told.

    The estimate is :data:`COMPILE_SECONDS` times the machine's load per core (its
    1-minute load average over its cores), if above 1."""
    seen = set()
    for ctrl in controllers:
        kernel = ctrl.kernel() if hasattr(ctrl, "kernel") else None
        if kernel is None:
            continue
        # the runner calls the fused step where the rule has one, else step_one
        dispatcher = kernel.wired if kernel.wired is not None else kernel.step_one
        if id(dispatcher) in seen:
            continue
        seen.add(id(dispatcher))
        if needs_compiling(dispatcher):
            # numba compiles in one thread: on a machine busier than its cores, that
            # thread gets about cores / load of one
            load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
            return COMPILE_SECONDS * max(1.0, load / (os.cpu_count() or 1))
    return None


def needs_compiling(dispatcher: Any) -> bool | None:
    """Whether calling the numba ``dispatcher`` first compiles it: False if it has been
    compiled in this process or numba's on-disk cache holds it for this machine's CPU
    (and the present source: numba keys its index by the source file's stamp), True if
    not, None if it cannot be told (not a numba dispatcher, numba's cache changed)."""
    if getattr(dispatcher, "signatures", None):
        return False
    cache = getattr(dispatcher, "_cache", None)
    if cache is None:
        return None
    if type(cache).__name__ == "NullCache":  # cache=False: compiled in every process
        return True
    try:
        index = cache._cache_file._load_index()
        magic = dispatcher.targetctx.codegen().magic_tuple()
    except Exception:  # numba's cache internals differ from 0.5x-0.6x: do not guess
        return None
    return not any(isinstance(k, tuple) and len(k) > 1 and k[1] == magic for k in index)


def _rate(rate: float) -> str:
    """15000.4 -> '15 000', 4.27 -> '4.3' (a decimal below 10 per s)."""
    return f"{rate:.1f}" if rate < 10 else _spaced(round(rate))


def _spaced(n: int) -> str:
    """12000 -> '12 000' (thin groups, as in SI style)."""
    return f"{n:,}".replace(",", " ")


def _duration(seconds: float) -> str:
    """A time span for people: '12 s', '3 min 20 s', '2 h 05 min'."""
    s = max(0, round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"
