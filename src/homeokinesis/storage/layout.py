"""The files that mark a run directory of ours (docs/run-directory.md has its layout)."""

from __future__ import annotations

from pathlib import Path

from homeokinesis.storage import manifest
from homeokinesis.storage.lock import LOCK_NAME

#: What a run directory of ours holds (besides analysis output): any of these marks one.
RUN_FILES = (LOCK_NAME, "config.toml", "meta.json", manifest.MANIFEST_NAME, "timeseries")


def is_run_dir(path: Path) -> bool:
    """Whether ``path`` is a directory holding a run of ours (any of :data:`RUN_FILES`)."""
    path = Path(path)
    return path.is_dir() and any((path / name).exists() for name in RUN_FILES)
