"""Columns of a run's log streams, read from disk once for the metrics and the plots.

A finish (metrics.json, then the plots, a robot's own plots) reads mostly the same
columns of the same Parquet chunks several times; :func:`read_columns` keeps what it
read, so each column is read once. An entry is used only while the stream's chunk files
are unchanged (the same names, sizes, inodes and modification times); otherwise the
stream is read again. Columns of the most recent run directory only are kept, as
read-only arrays shared between the callers.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np

from homeokinesis.analysis.logs import chunk_files, read_stream

_LOCK = threading.Lock()
#: (run directory, stream) -> (signature of the chunk files, columns read, all read).
_ENTRIES: dict[tuple[Path, str], tuple[tuple, dict[str, np.ndarray], bool]] = {}


def read_columns(
    run_dir: str | Path, stream: str, columns: list[str] | None = None
) -> dict[str, np.ndarray]:
    """:func:`~homeokinesis.analysis.logs.read_stream`, from memory where it can be.

    Args:
        run_dir: the run directory.
        stream: ``"signals"`` or ``"params"``.
        columns: the columns to read; None reads all. ``step`` is always returned.

    Returns:
        A new dict, column name -> read-only array, (T,) each, as read_stream returns it.

    Raises:
        HomeokinesisError: as read_stream does.
    """
    files = chunk_files(run_dir, stream)
    signature = tuple((f.name, *_stat(f)) for f in files)
    key = (Path(run_dir).resolve(), stream)
    with _LOCK:
        sig, cols, complete = _ENTRIES.get(key, (None, {}, False))
        if sig != signature:
            if any(k[0] != key[0] for k in _ENTRIES):
                _ENTRIES.clear()  # another run directory: let the old columns go
            cols, complete = {}, False
        if columns is None:
            if not complete:
                cols = _frozen(read_stream(run_dir, stream))
                complete = True
            _ENTRIES[key] = (signature, cols, complete)
            return dict(cols)
        wanted = list(dict.fromkeys(c for c in columns if c != "step"))
        missing = [c for c in wanted if c not in cols]
        if missing or "step" not in cols:
            # all read already and still missing: read_stream raises the error it names
            cols = {**_frozen(read_stream(run_dir, stream, missing)), **cols}
        _ENTRIES[key] = (signature, cols, complete)
        return {"step": cols["step"], **{c: cols[c] for c in wanted}}


def clear() -> None:
    """Forget every column read (a benchmark's cold read; memory back)."""
    with _LOCK:
        _ENTRIES.clear()


def _stat(path: Path) -> tuple[int, int, int, int]:
    st = path.stat()
    return st.st_size, st.st_ino, st.st_mtime_ns, st.st_ctime_ns


def _frozen(cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    for arr in cols.values():
        arr.flags.writeable = False
    return cols
