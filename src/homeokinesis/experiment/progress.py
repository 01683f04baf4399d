"""Progress of a run: a live tqdm bar in a terminal, plain lines in a log file or pipe.

The runner calls the display with the current control step every 1000 steps (and with
the total at the end); closing it ends the bar's line. In a terminal (the stream is a
tty) tqdm redraws one line; elsewhere a carriage return would pile up in the log, so a
plain line is printed at most every ``interval`` seconds::

    step 12 000/200 000 (6 %), 15 000 steps/s, 12 s left
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO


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
    """

    def __init__(
        self,
        total: int,
        start: int = 0,
        *,
        stream: TextIO | None = None,
        interval: float = 5.0,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        self.total, self.start = int(total), int(start)
        self.stream = sys.stderr if stream is None else stream
        self.interval, self.clock = interval, clock
        self.step = self.start
        self.closed = False
        self._t0 = self._last = clock()
        self._shown = self.start
        isatty = getattr(self.stream, "isatty", None)
        self.live = bool(isatty and isatty())
        self._bar = None
        if self.live:
            from tqdm import tqdm

            self._bar = tqdm(
                total=self.total,
                initial=self.start,
                file=self.stream,
                unit=" steps",
                unit_scale=True,
                dynamic_ncols=True,
                smoothing=0.1,
            )

    def __call__(self, step: int) -> None:
        """Show that the run has reached control ``step``; at ``total`` the display ends."""
        if self.closed:
            return
        self.step = int(step)
        if self._bar is not None:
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
        done = self.step - self.start
        rate = done / elapsed if elapsed > 0 else 0.0
        percent = 100.0 * self.step / self.total if self.total > 0 else 100.0
        if self.step >= self.total:
            tail = f"done in {_duration(elapsed)}"
        elif rate > 0:
            tail = f"{_duration((self.total - self.step) / rate)} left"
        else:
            tail = "time left unknown"
        self.stream.write(
            f"step {_spaced(self.step)}/{_spaced(self.total)} ({percent:.0f} %), "
            f"{_spaced(round(rate))} steps/s, {tail}\n"
        )
        self.stream.flush()
        self._last, self._shown = now, self.step


def progress_bar(
    total: int, start: int = 0, *, stream: TextIO | None = None, interval: float = 5.0
) -> ProgressBar:
    """A progress display for a run from step ``start`` to ``total``: a
    ``Callable[[int], None]`` for ``Simulation.run(progress=...)``; ``close()`` it after
    the run (see :class:`ProgressBar` for the arguments)."""
    return ProgressBar(total, start, stream=stream, interval=interval)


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
