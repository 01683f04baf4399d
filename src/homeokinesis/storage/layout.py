"""The files that mark a run directory of ours (docs/run-directory.md has its layout)."""

from __future__ import annotations

from pathlib import Path

from homeokinesis.storage import manifest
from homeokinesis.storage.files import remove_quietly
from homeokinesis.storage.lock import LOCK_NAME, RunLock

#: What a run directory of ours holds (besides analysis output): any of these marks one.
RUN_FILES = (LOCK_NAME, "config.toml", "meta.json", manifest.MANIFEST_NAME, "timeseries")


def is_run_dir(path: Path) -> bool:
    """Whether ``path`` is a directory holding a run of ours (any of :data:`RUN_FILES`)."""
    path = Path(path)
    return path.is_dir() and any((path / name).exists() for name in RUN_FILES)


def clear_but_lock(run_dir: Path) -> None:
    """Remove everything in ``run_dir`` but its ``run.lock`` (a claim replacing what was
    there, or undoing what it wrote)."""
    for path in list(Path(run_dir).iterdir()):
        if path.name != LOCK_NAME:
            remove_quietly(path)


def undo_claim(run_dir: Path, lock: RunLock, *, created: bool) -> None:
    """Remove everything a failed start wrote while it still holds the claim (all of it is
    its own), then release it; the folder too where the start made it."""
    clear_but_lock(run_dir)
    lock.release()
    if created:
        remove_quietly(run_dir)
