"""Ctrl-C and SIGTERM: how a run stops, and the exit status it stops with.

Inside the hot loop both signals only raise a flag (``Simulation.run``), so a run
always stops between two steps with its logs and a checkpoint written. Outside it (at
start-up, while plotting) SIGINT raises :class:`KeyboardInterrupt` as usual and
SIGTERM, once :func:`install` has run, raises :class:`Interrupted`, so both end with a
one-line message instead of a traceback or a silent death. Exit status: 128 + signal
number (130 for Ctrl-C, 143 for SIGTERM), as a shell reports a killed process.
"""

from __future__ import annotations

import signal
import threading
from typing import Any


class Interrupted(KeyboardInterrupt):
    """A run or command was stopped by a signal.

    Attributes:
        signum: the signal (SIGINT or SIGTERM).
        message: what was saved and what to do next, for the one-line error.
    """

    def __init__(self, signum: int = signal.SIGINT, message: str = "") -> None:
        super().__init__(message)
        self.signum = signum
        self.message = message


def exit_status(exc: BaseException) -> int:
    """128 + the signal number of an interrupt (130 for a plain KeyboardInterrupt)."""
    return 128 + int(getattr(exc, "signum", signal.SIGINT))


def signal_name(signum: int) -> str:
    """``'Ctrl-C'`` for SIGINT, else the signal's name (``'SIGTERM'``)."""
    return "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name


def _raise_terminated(signum: int, frame: Any) -> None:
    raise Interrupted(signum)


def install() -> Any:
    """Make SIGTERM raise :class:`Interrupted` (in the main thread; no-op elsewhere);
    return the handler it replaces (for :func:`uninstall`), or None."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, _raise_terminated)


def uninstall(previous: Any) -> None:
    """Put back the SIGTERM handler :func:`install` replaced."""
    if previous is not None and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, previous)
