"""One writer per run directory: the claim file ``run.lock`` and the lock on it.

``homeokinesis run`` claims a directory by creating ``run.lock`` with ``O_CREAT |
O_EXCL``, so of two runs started into one directory at the same moment exactly one
wins. The writer (run or resume) holds an exclusive ``flock`` on the file while it
writes, with its pid, host and command line in it; a second writer is refused with a
message naming the holder. The operating system releases the lock when the holder
dies, so a run killed with SIGKILL leaves no stale lock. The file stays after the run
as the mark of a run directory of ours.
"""

from __future__ import annotations

import datetime as _dt
import errno
import fcntl
import json
import os
import socket
import sys
import time
from pathlib import Path

from homeokinesis.errors import HomeokinesisError

LOCK_NAME = "run.lock"


class InUseError(HomeokinesisError):
    """The run directory is being written by another process (or object)."""


def _holder_text(info: dict) -> str:
    if not info:
        return "another process"
    command = info.get("command") or "?"
    return (
        f"pid {info.get('pid', '?')} on {info.get('host', '?')} "
        f"(`{command}`, {info.get('action', 'writing')} since {info.get('since', '?')})"
    )


def command_line() -> str:
    """This process's command line, as the user typed it (``homeokinesis run ...``)."""
    argv = list(sys.argv) or ["python"]
    name = Path(argv[0]).name
    argv[0] = "homeokinesis" if name in ("cli.py", "__main__.py") else name
    return " ".join(argv)


def read_holder(run_dir: Path) -> dict:
    """What ``run.lock`` says about its last holder ({} if nothing readable)."""
    try:
        info = json.loads((Path(run_dir) / LOCK_NAME).read_text() or "{}")
    except (OSError, ValueError):
        return {}
    return info if isinstance(info, dict) else {}


class RunLock:
    """The exclusive lock on a run directory's ``run.lock``.

    Args:
        run_dir: the run directory.
        action: what the holder does there (``run``, ``resume``), for the message.
    """

    def __init__(self, run_dir: Path, action: str) -> None:
        self.run_dir = Path(run_dir)
        self.action = action
        self._fd: int | None = None
        self._before: bytes | None = None
        self._created = False

    @property
    def path(self) -> Path:
        return self.run_dir / LOCK_NAME

    @property
    def held(self) -> bool:
        return self._fd is not None

    def claim(self) -> None:
        """Create ``run.lock`` (it must not exist) and lock it: the atomic claim of a new run.

        Raises:
            InUseError: another run claimed the directory first (naming it).
        """
        try:
            fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_RDWR, 0o644)
        except FileExistsError:
            info = {}
            for _ in range(20):  # the winner writes its name right after its claim
                info = read_holder(self.run_dir)
                if info:
                    break
                time.sleep(0.025)
            raise InUseError(
                f"{self.run_dir} was claimed by another run at the same moment: "
                f"{_holder_text(info)}; choose another --out"
            ) from None
        self._lock(fd, fresh=True)

    def acquire(self) -> None:
        """Lock the existing (or a new) ``run.lock``; no-op if this object holds it.

        Raises:
            InUseError: another process (or another object in this one) holds it.
        """
        if self.held:
            return
        try:
            fd = os.open(self.path, os.O_RDWR)
            self._created = False
        except FileNotFoundError:  # a run directory of an older version has none
            fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_RDWR, 0o644)
            self._created = True
        self._lock(fd, fresh=False)

    def _lock(self, fd: int, *, fresh: bool) -> None:
        # a moment's patience: `homeokinesis set` probes the lock by taking it briefly
        deadline = time.monotonic() + (1.0 if fresh else 0.2)
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError as exc:
                if exc.errno not in (errno.EAGAIN, errno.EACCES) or time.monotonic() > deadline:
                    os.close(fd)
                    if exc.errno not in (errno.EAGAIN, errno.EACCES):
                        raise
                    raise InUseError(
                        f"{self.run_dir} is in use: {_holder_text(read_holder(self.run_dir))} "
                        "is writing it; wait until it ends, or stop it, then try again"
                    ) from None
                time.sleep(0.02)
        self._fd = fd
        try:
            self._before = None if fresh else os.pread(fd, 1 << 16, 0)
            info = {
                "pid": os.getpid(),
                "host": socket.gethostname(),
                "command": command_line(),
                "action": self.action,
                "since": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            }
            self._write(json.dumps(info).encode() + b"\n")
        except BaseException:
            self.release()
            raise

    def _write(self, data: bytes) -> None:
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, data, 0)

    def release(self, *, restore: bool = False) -> None:
        """Unlock; with ``restore``, first put back what the file said before (a refused
        resume leaves the directory as it found it). No-op if not held."""
        fd, self._fd = self._fd, None
        if fd is None:
            return
        try:
            if restore and self._created:
                self.path.unlink(missing_ok=True)
            elif restore and self._before is not None:
                os.ftruncate(fd, 0)
                os.pwrite(fd, self._before, 0)
        except OSError:
            pass
        finally:
            os.close(fd)  # closing the last descriptor releases the flock

    def __del__(self) -> None:
        fd = getattr(self, "_fd", None)
        if fd is not None:
            try:
                os.close(fd)
            except OSError:
                pass
