"""The manifest: every file a run has written, with its step range, size and SHA-256.

``manifest.json`` in the run directory is rewritten atomically after each log chunk and
each checkpoint (see :mod:`.storage`)::

    {"format": 1,
     "files": {
       "config.toml": {"size": 812, "sha256": "..."},
       "timeseries/signals-0000000000.parquet":
           {"size": 4561234, "sha256": "...", "stream": "signals", "steps": [0, 10000],
            "rows": 10000},
       "checkpoints/step-0000010000/state.json":
           {"size": 2345, "sha256": "...", "checkpoint": 10000}}}

A chunk's ``steps`` is the half-open range [first, end) of control steps it covers (its
rows are the logged steps in it); consecutive chunks of a stream are contiguous. A
checkpoint is listed once it is complete, with every file in its folder. Readers
(:mod:`homeokinesis.storage.reading`, ``resume``) compare each file with its entry and name
the file and the steps it covers when it is missing, truncated or altered.

Only the standard library is used here, so the analysis layer can read manifests too.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from homeokinesis.errors import HomeokinesisError

MANIFEST_NAME = "manifest.json"
FORMAT = 1

Entry = dict[str, Any]


class ManifestError(HomeokinesisError):
    """manifest.json is damaged, or a file disagrees with it (the message names which)."""


def sha256_file(path: Path) -> str:
    """The SHA-256 of a file's bytes, as 64 hex digits."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(1 << 20):
            h.update(block)
    return h.hexdigest()


# (absolute path, size, mtime_ns, ctime_ns, inode) -> SHA-256: each file is hashed once per
# process while it is unchanged on disk (metrics, plots and report read the same chunks
# several times, and a run's finish reads the chunks its own writer has just hashed). The
# ctime too: a rewrite that restores the mtime (touch -r, cp -p) cannot restore it.
_HASHED: dict[tuple[str, int, int, int, int], str] = {}


def _key(path: Path, st: os.stat_result) -> tuple[str, int, int, int, int]:
    return (os.path.abspath(path), st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino)


def _sha256_cached(path: Path, st: os.stat_result) -> str:
    key = _key(path, st)
    digest = _HASHED.get(key)
    if digest is None:
        digest = _HASHED[key] = sha256_file(path)
    return digest


def facts(path: Path) -> Entry:
    """Size and SHA-256 of a file, as a manifest entry."""
    before = os.stat(path)
    digest = sha256_file(path)
    after = os.stat(path)
    if _key(path, before) == _key(path, after):  # unchanged while read: the digest holds
        _HASHED[_key(path, after)] = digest
    return {"size": after.st_size, "sha256": digest}


def load(run_dir: Path) -> dict[str, Entry] | None:
    """The ``files`` of a run's manifest; None if the run has no manifest.json.

    Raises:
        ManifestError: manifest.json cannot be read or is not a manifest.
    """
    path = Path(run_dir) / MANIFEST_NAME
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        raise ManifestError(f"{path} cannot be read: {exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ManifestError(
            f"{path} is damaged (not valid JSON: {exc}); the run's files cannot be checked "
            "against it"
        ) from None
    files = data.get("files") if isinstance(data, dict) else None
    if not isinstance(files, dict) or data.get("format") != FORMAT:
        raise ManifestError(f"{path} is not a manifest of format {FORMAT}")
    for rel, entry in files.items():
        if not (
            isinstance(entry, dict)
            and isinstance(entry.get("size"), int)
            and isinstance(entry.get("sha256"), str)
        ):
            raise ManifestError(f"{path} is damaged: its entry for {rel!r} has no size or SHA-256")
    return files


def covers(rel: str, entry: Entry) -> str:
    """What a listed file holds, for messages: ``'... (steps 10000-19999)'``."""
    if "steps" in entry:
        first, end = entry["steps"]
        return f"{rel} (steps {first}-{end - 1})" if end > first else f"{rel} (no steps)"
    if "checkpoint" in entry:
        return f"{rel} (of the checkpoint at step {entry['checkpoint']})"
    return rel


def problem(run_dir: Path, rel: str, entry: Entry, *, sha256: bool = True) -> str | None:
    """What is wrong with listed file ``rel`` (missing, truncated, altered), or None.

    Args:
        run_dir: the run directory.
        rel: the file's path relative to it, as listed.
        entry: its manifest entry.
        sha256: also compare the SHA-256 (else only the size, which costs one stat).
    """
    path = Path(run_dir) / rel
    try:
        st = path.stat()
    except FileNotFoundError:
        return f"{covers(rel, entry)} is missing (the manifest lists it, {entry['size']} bytes)"
    except OSError as exc:
        return f"{covers(rel, entry)} cannot be read: {exc.strerror or exc}"
    if st.st_size != entry["size"]:
        how = "truncated" if st.st_size < entry["size"] else "longer than it was written"
        return (
            f"{covers(rel, entry)} is {how}: {st.st_size} bytes, the manifest records "
            f"{entry['size']}"
        )
    if sha256:
        try:
            digest = _sha256_cached(path, st)
        except OSError as exc:
            return f"{covers(rel, entry)} cannot be read: {exc.strerror or exc}"
        if digest != entry["sha256"]:
            return (
                f"{covers(rel, entry)} has been altered: its SHA-256 differs from the one "
                "recorded when it was written"
            )
    return None


def chunks(files: dict[str, Entry], stream: str) -> list[tuple[str, Entry]]:
    """The listed chunks of ``stream`` as (path, entry), in step order."""
    found = [(rel, e) for rel, e in files.items() if e.get("stream") == stream and "steps" in e]
    return sorted(found, key=lambda item: item[1]["steps"][0])


def checkpoints(files: dict[str, Entry]) -> dict[int, dict[str, Entry]]:
    """The listed checkpoints: step -> {path: entry} of its files."""
    out: dict[int, dict[str, Entry]] = {}
    for rel, e in files.items():
        if "checkpoint" in e:
            out.setdefault(int(e["checkpoint"]), {})[rel] = e
    return out


class Manifest:
    """The writer's side: the entries in memory, saved atomically on every change.

    Thread-safe: the log writer threads and the checkpoint commit record their files
    through the same object.

    Args:
        run_dir: the run directory.
        files: the entries to start from (e.g. :func:`load`'s); None: none.
    """

    def __init__(self, run_dir: Path, files: dict[str, Entry] | None = None) -> None:
        self.run_dir = Path(run_dir)
        self._files: dict[str, Entry] = dict(files or {})
        self._lock = threading.Lock()

    @property
    def path(self) -> Path:
        return self.run_dir / MANIFEST_NAME

    def files(self) -> dict[str, Entry]:
        """A copy of the entries."""
        with self._lock:
            return {k: dict(v) for k, v in self._files.items()}

    def add(self, paths: dict[Path, Entry]) -> None:
        """List files (absolute paths) with extra facts; size and SHA-256 are measured."""
        measured = {self._rel(p): {**facts(p), **extra} for p, extra in paths.items()}
        with self._lock:
            self._files.update(measured)
            self._save()

    def remove(self, keep: Callable[[str, Entry], bool]) -> list[str]:
        """Drop the entries for which ``keep(path, entry)`` is False; return their paths."""
        with self._lock:
            gone = [rel for rel, e in self._files.items() if not keep(rel, e)]
            if gone:
                for rel in gone:
                    del self._files[rel]
                self._save()
        return gone

    def save(self) -> None:
        """Write manifest.json (atomically)."""
        with self._lock:
            self._save()

    def _save(self) -> None:
        from homeokinesis.storage.files import write_atomic

        text = json.dumps({"format": FORMAT, "files": self._files}, indent=1, sort_keys=True)
        write_atomic(self.path, text + "\n")

    def _rel(self, path: Path) -> str:
        return Path(path).relative_to(self.run_dir).as_posix()
