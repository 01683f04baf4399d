"""One writer per run directory: the claim file ``run.lock`` and the lock on it.

``homeokinesis run`` claims a directory by creating ``run.lock`` with ``O_CREAT |
O_EXCL``, so of two runs started into one directory at the same moment exactly one
wins. The writer (run or resume) holds an exclusive ``flock`` on the file while it
writes, with its pid, host and command line in it; a second writer is refused with a
message naming the holder. The operating system releases the lock when the holder
dies, so a run killed with SIGKILL leaves no stale lock.

The writer removes ``run.lock`` when it lets go (a run that ended, finished or not): a run
directory is still one of ours by its config.toml, meta.json, manifest and logs. It
unlinks the file while it still holds the lock on it, and whoever takes the lock checks,
once it has it, that the path still names the file it locked, else opens the path again:
a writer that waited on the file just removed must not hold the lock of a file no one
else can find, while another creates a new one. Only a file left by a writer that was
killed (or a start that never got to its first checkpoint) stays.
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
#: How often :meth:`RunLock.acquire` opens ``run.lock`` again when the file it locked was
#: removed meanwhile (each time by a writer that held it and ended).
_REOPENS = 50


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
            fd = None
        if fd is None or not self._lock(fd, fresh=True):
            info = {}
            for _ in range(20):  # the winner writes its name right after its claim
                info = read_holder(self.run_dir)
                if info:
                    break
                time.sleep(0.025)
            raise InUseError(
                f"{self.run_dir} was claimed by another run at the same moment: "
                f"{_holder_text(info)}; choose another --out"
            )

    def acquire(self) -> None:
        """Lock the existing (or a new) ``run.lock``; no-op if this object holds it.

        Raises:
            InUseError: another process (or another object in this one) holds it.
        """
        if self.held:
            return
        for _ in range(_REOPENS):
            try:
                fd = os.open(self.path, os.O_RDWR)
                created = False
            except FileNotFoundError:  # an ended run's writer removed it (or an old run)
                try:
                    fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_RDWR, 0o644)
                except FileExistsError:
                    continue  # another writer made it just now: open that one
                created = True
            self._created = created
            if self._lock(fd, fresh=False):
                return
        raise InUseError(
            f"{self.run_dir} is in use: its {LOCK_NAME} was replaced {_REOPENS} times while "
            "this process waited for it; wait until the other writers end, then try again"
        )

    def _same_file(self, fd: int) -> bool:
        """Whether ``run.lock`` still names the file open at ``fd`` (not removed or replaced)."""
        try:
            here, there = os.fstat(fd), os.stat(self.path)
        except FileNotFoundError:
            return False
        return (here.st_dev, here.st_ino) == (there.st_dev, there.st_ino)

    def _lock(self, fd: int, *, fresh: bool) -> bool:
        """Lock the file open at ``fd``; False (``fd`` closed) if, once locked, the path no
        longer names it: its writer removed it as it ended, open the path again.

        Raises:
            InUseError: another process holds the lock for longer than a moment.
        """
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
        if not self._same_file(fd):
            os.close(fd)
            return False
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
        return True

    def _write(self, data: bytes) -> None:
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, data, 0)

    def release(self, *, restore: bool = False) -> None:
        """Remove ``run.lock`` and unlock: the writer is done. With ``restore``, leave the
        file as it was found instead (a refused resume leaves the directory as it found
        it: a file that was there keeps what it said, one made here goes). No-op if not
        held."""
        fd, self._fd = self._fd, None
        if fd is None:
            return
        try:
            if restore and not self._created and self._before is not None:
                os.ftruncate(fd, 0)
                os.pwrite(fd, self._before, 0)
            elif self._same_file(fd):  # while locked: no one else holds this file
                self.path.unlink()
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
