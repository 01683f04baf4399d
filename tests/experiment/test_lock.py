"""run.lock: removed when its writer ends, with the directory still a run and one writer.

The file is unlinked by its holder while it holds the lock; a process that waited on the
removed file must find that out once it has the lock, and open the path again.
"""

from __future__ import annotations

import threading
import time

import pytest

from homeokinesis.cli import main
from homeokinesis.storage.layout import is_run_dir
from homeokinesis.storage.lock import LOCK_NAME, InUseError, RunLock


def test_a_finished_run_keeps_no_lock_and_is_still_a_run(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "snake", "--steps", "200", "--out", str(out), "--quiet"]) == 0
    assert not (out / LOCK_NAME).exists() and is_run_dir(out)
    before = sorted(p.name for p in out.iterdir())
    capsys.readouterr()
    assert main(["run", "snake", "--steps", "200", "--out", str(out), "--quiet"]) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == before  # not even a run.lock made


def test_a_writer_that_waited_on_the_removed_file_takes_the_new_one(tmp_path):
    first = RunLock(tmp_path, "run")
    first.claim()
    second = RunLock(tmp_path, "resume")
    done: list[BaseException | None] = []

    def wait_for_it() -> None:
        try:
            second.acquire()  # opens the first's file, then waits (its 0.2 s of patience)
            done.append(None)
        except BaseException as exc:
            done.append(exc)

    waiter = threading.Thread(target=wait_for_it)
    waiter.start()
    time.sleep(0.08)
    first.release()  # the first writer ends: its file goes while the second waits on it
    waiter.join(5)
    assert done == [None] and second.held
    # the second holds the file that is at the path now, not the removed one
    assert (tmp_path / LOCK_NAME).exists() and second._same_file(second._fd)
    third = RunLock(tmp_path, "resume")
    with pytest.raises(InUseError, match="is in use"):
        third.acquire()
    second.release()
    assert not (tmp_path / LOCK_NAME).exists()


def test_a_refused_acquire_leaves_a_killed_writers_file_as_it_was(tmp_path):
    (tmp_path / LOCK_NAME).write_text('{"pid": 1}\n')  # a writer killed with SIGKILL
    lock = RunLock(tmp_path, "run")
    lock.acquire()  # no stale lock: the dead process holds none
    assert '"action": "run"' in (tmp_path / LOCK_NAME).read_text()
    lock.release(restore=True)
    assert (tmp_path / LOCK_NAME).read_text() == '{"pid": 1}\n'
    lock.acquire()
    lock.release(restore=True)
    made = RunLock(tmp_path / "new", "run")
    (tmp_path / "new").mkdir()
    made.acquire()  # made here: a restore removes it again
    made.release(restore=True)
    assert not (tmp_path / "new" / LOCK_NAME).exists()
