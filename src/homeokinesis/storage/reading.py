"""Read a run directory's logs back from disk: ``meta.json`` and the Parquet chunk streams.

A stream (``signals``, ``params``) is a set of files ``timeseries/{stream}-NNNNNNNNNN.parquet``,
each named after the first control step it holds (see docs/run-directory.md). Chunks are
read in step order and concatenated column by column into numpy arrays; anything else in
the folder (temporary ``.tmp`` files of an interrupted write) is ignored.

Where the run has a ``manifest.json`` (:mod:`homeokinesis.storage.manifest`), every
chunk it lists must be there with its recorded size (one stat each), and by default its
SHA-256 too (each file hashed once per process); a chunk missing, truncated or altered,
a gap in the listed step ranges, or a chunk file it does not list in between, is an
error naming the file and the steps it covers.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from homeokinesis.errors import HomeokinesisError
from homeokinesis.storage import manifest

#: Digits of the step number in a chunk file name.
CHUNK_DIGITS = 10


def read_meta(run_dir: str | Path) -> dict:
    """The run's ``meta.json`` as a dict.

    Raises:
        HomeokinesisError: the run directory or its meta.json is missing or not valid JSON.
    """
    run_dir = _existing_dir(run_dir)
    path = run_dir / "meta.json"
    if not path.is_file():
        raise HomeokinesisError(f"no meta.json in run directory {run_dir}")
    entry = (_manifest(run_dir) or {}).get("meta.json")
    problem = entry and manifest.problem(run_dir, "meta.json", entry)
    if problem:
        raise HomeokinesisError(f"run {run_dir}: {problem}")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise HomeokinesisError(f"{path} cannot be read: {exc}") from None
    if not text.strip():
        raise HomeokinesisError(f"{path} is empty ({len(text)} bytes): it is damaged")
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as exc:
        raise HomeokinesisError(f"{path} is damaged: not valid JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise HomeokinesisError(f"{path} is damaged: not a JSON object")
    return meta


def chunk_files(run_dir: str | Path, stream: str, *, sha256: bool = False) -> list[Path]:
    """The chunk files of ``stream``, in step order (by the number in the name, not the listing).

    Args:
        run_dir: the run directory.
        stream: ``"signals"`` or ``"params"``.
        sha256: also compare each listed chunk's SHA-256 with the manifest (sizes always).

    Raises:
        HomeokinesisError: the run directory, its ``timeseries/`` folder or the stream is
            missing; or a chunk disagrees with the manifest (naming it and its steps).
    """
    return [path for path, _ in _chunks(run_dir, stream, sha256=sha256)]


def _chunks(
    run_dir: str | Path, stream: str, *, sha256: bool
) -> list[tuple[Path, manifest.Entry | None]]:
    """(path, manifest entry or None) of each chunk of ``stream``, in step order, checked."""
    run_dir = _existing_dir(run_dir)
    ts = run_dir / "timeseries"
    if not ts.is_dir():
        raise HomeokinesisError(f"no timeseries/ folder in run directory {ts.parent}")
    pattern = re.compile(rf"{re.escape(stream)}-(\d{{{CHUNK_DIGITS}}})\.parquet")
    found = []
    for path in ts.iterdir():
        match = pattern.fullmatch(path.name)
        if match and path.is_file():
            found.append((int(match.group(1)), path))
    files = _manifest(run_dir)
    listed = manifest.chunks(files, stream) if files is not None else []
    if not found and not listed:
        raise HomeokinesisError(
            f"no chunk files of stream {stream!r} in {ts} (expected {stream}-"
            f"{'N' * CHUNK_DIGITS}.parquet)"
        )
    if files is None:
        return [(path, None) for _, path in sorted(found)]
    out: list[tuple[Path, manifest.Entry | None]] = []
    expected = 0
    for rel, entry in listed:
        first, end = entry["steps"]
        if first != expected:
            raise _damaged(run_dir, f"the {stream} of steps {expected}-{first - 1} are missing")
        problem = manifest.problem(run_dir, rel, entry, sha256=sha256)
        if problem:
            raise _damaged(run_dir, problem)
        out.append((run_dir / rel, entry))
        expected = end
    names = {run_dir / rel for rel, _ in listed}
    last = listed[-1][1]["logged"][1] if listed and "logged" in listed[-1][1] else -1
    for step, path in sorted(found):
        if path in names:
            continue
        if step <= last:
            raise HomeokinesisError(
                f"run {run_dir}: {path.relative_to(run_dir)} is not in the manifest: it was "
                f"not written by this run (steps up to {last} are listed); move it away"
            )
        out.append((path, None))  # written just before the run was killed, not yet listed
    return out


def _damaged(run_dir: Path, problem: str) -> HomeokinesisError:
    return HomeokinesisError(
        f"run {run_dir}: {problem}; `homeokinesis resume {run_dir}` writes the logs again "
        "from the newest checkpoint before the damage"
    )


def _manifest(run_dir: Path) -> dict[str, manifest.Entry] | None:
    try:
        return manifest.load(run_dir)
    except manifest.ManifestError as exc:
        raise HomeokinesisError(str(exc)) from None


def _unreadable(path: Path, entry: manifest.Entry | None, exc: Exception) -> HomeokinesisError:
    what = manifest.covers(str(path), entry) if entry else str(path)
    reason = " ".join(str(exc).split()) or type(exc).__name__
    return HomeokinesisError(f"chunk {what} cannot be read, it is damaged: {reason}")


def read_chunk(path: str | Path, columns: list[str] | None = None) -> dict[str, np.ndarray]:
    """One Parquet file's ``columns`` (None: all), name -> (rows,) array, read-only.

    Neither ``pq.read_table`` nor ``to_numpy``: the first goes through pyarrow.dataset,
    whose import takes 0.4 s, and both import pandas where it is installed (0.3-0.7 s
    more; measured on this machine) in every process that reads a log, e.g. each sweep
    run's metrics. A log's columns are numbers without nulls: their buffers are viewed.

    Raises:
        pyarrow.ArrowInvalid: the file lacks one of ``columns`` (which
            ``ParquetFile.read`` alone would leave out without a word).
    """
    with pq.ParquetFile(path) as f:
        if columns is not None:
            names = set(f.schema_arrow.names)  # schema_arrow is rebuilt at each access
            missing = [c for c in columns if c not in names]
            if missing:
                raise pa.ArrowInvalid(f"no column(s) {missing} in {path}")
        table = f.read(columns=columns)
    return {name: _numbers(col) for name, col in zip(table.column_names, table.columns)}


def _numbers(col: pa.ChunkedArray) -> np.ndarray:
    """A numeric column as one numpy array (see :func:`read_chunk`)."""
    parts = []
    for chunk in col.chunks:
        numeric = pa.types.is_floating(chunk.type) or pa.types.is_integer(chunk.type)
        if not numeric or chunk.null_count:
            parts.append(chunk.to_numpy(zero_copy_only=False))  # not a log's: the general way
            continue
        dtype = np.dtype(chunk.type.to_pandas_dtype())
        data = chunk.buffers()[1]
        parts.append(np.frombuffer(data, dtype, len(chunk), chunk.offset * dtype.itemsize))
    if len(parts) == 1:
        return parts[0]
    return np.concatenate(parts) if parts else np.zeros(0, np.dtype(col.type.to_pandas_dtype()))


def stream_columns(run_dir: str | Path, stream: str) -> list[str]:
    """Column names of ``stream``, from the schema of its first chunk (no data is read)."""
    path, entry = _chunks(run_dir, stream, sha256=False)[0]
    try:
        return list(pq.read_schema(path).names)
    except (OSError, pa.ArrowException) as exc:
        raise _unreadable(path, entry, exc) from None


def has_stream(run_dir: str | Path, stream: str) -> bool:
    """Whether the run directory holds (or its manifest lists) a chunk of ``stream``.

    Raises:
        HomeokinesisError: a listed chunk is missing or damaged (not a stream that is
            absent: the caller would silently leave it out).
    """
    try:
        chunk_files(run_dir, stream)
    except HomeokinesisError:
        run_dir = Path(run_dir)
        if run_dir.is_dir() and manifest.chunks(_manifest(run_dir) or {}, stream):
            raise
        return False
    return True


def read_stream(
    run_dir: str | Path,
    stream: str,
    columns: list[str] | None = None,
    *,
    verify: bool = True,
) -> dict[str, np.ndarray]:
    """All rows of a stream, chunks concatenated in step order.

    Args:
        run_dir: the run directory.
        stream: ``"signals"`` or ``"params"``.
        columns: the columns to read; None reads all. ``step`` is always read and returned.
        verify: compare each chunk's SHA-256 with the run's manifest (once per process and
            file; about 1.5 GB/s); False checks only the sizes.

    Returns:
        Column name -> array, (T,) each; ``step`` is int64, strictly increasing.

    Raises:
        HomeokinesisError: the stream is missing, a chunk is missing, truncated, altered
            or unreadable (naming it and its steps), a chunk lacks a requested column, or
            the steps are not strictly increasing (the message names the offending file).
    """
    files = _chunks(run_dir, stream, sha256=verify)
    wanted = (
        None if columns is None else ["step", *dict.fromkeys(c for c in columns if c != "step")]
    )
    parts: dict[str, list[np.ndarray]] = {}
    last_step = None
    for path, entry in files:
        try:
            names = pq.read_schema(path).names
        except (OSError, pa.ArrowException) as exc:
            raise _unreadable(path, entry, exc) from None
        if wanted is not None:
            missing = [c for c in wanted if c not in names]
            if missing:
                raise HomeokinesisError(
                    f"chunk {path} has no column(s) {missing}; it has {len(names)} columns, "
                    f"e.g. {names[:8]}"
                )
        elif "step" not in names:
            raise HomeokinesisError(f"chunk {path} has no 'step' column")
        try:
            table = read_chunk(path, wanted)
        except (OSError, pa.ArrowException) as exc:
            raise _unreadable(path, entry, exc) from None
        if parts and set(table) != set(parts):
            raise HomeokinesisError(
                f"chunk {path} has different columns from the chunks before it; "
                f"pass columns=[...] to read a common subset"
            )
        steps = table["step"].astype(np.int64)
        if len(steps) and (
            np.any(np.diff(steps) <= 0) or (last_step is not None and steps[0] <= last_step)
        ):
            raise HomeokinesisError(
                f"steps are not strictly increasing in or at the start of chunk {path} "
                f"(previous chunk ended at step {last_step}, this one starts at "
                f"{int(steps[0])}); remove duplicated or overlapping chunk files"
            )
        if len(steps):
            last_step = int(steps[-1])
        for name, values in table.items():
            parts.setdefault(name, []).append(steps if name == "step" else values)
    return {name: np.concatenate(arrs) for name, arrs in parts.items()}


def _existing_dir(run_dir: str | Path) -> Path:
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise HomeokinesisError(f"run directory {run_dir} does not exist")
    return run_dir
