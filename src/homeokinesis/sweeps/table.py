"""The results table of a sweep: ``sweep.parquet``, one row per run.

Its fixed columns, reading it, writing it atomically (a column of plain values built from
buffers, not by ``pa.array``), and the row of one run.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from homeokinesis.errors import HomeokinesisError
from homeokinesis.sweeps.grid import Point, toml_literal

TABLE_NAME = "sweep.parquet"
STATUSES = ("ok", "failed", "interrupted")
# the fixed columns of sweep.parquet, after `run` and the grid keys
FIXED_COLUMNS = (
    "seed",
    "status",
    "wall_time_s",
    "steps_done",
    "error",
    "traceback",
    "mujoco_warnings",
)


def read_table(out: Path) -> list[dict[str, Any]]:
    """The rows of ``out/sweep.parquet`` (none if there is no table).

    Raises:
        HomeokinesisError: the file cannot be read.
    """
    import pyarrow.parquet as pq

    path = Path(out) / TABLE_NAME
    if not path.exists():
        return []
    try:
        # not pq.read_table: it goes through pyarrow.dataset (0.4 s to import)
        return pq.ParquetFile(path).read().to_pylist()
    except Exception as exc:
        raise HomeokinesisError(f"cannot read the sweep table {path}: {exc}") from None


def write_table(out: Path, rows: Sequence[Mapping[str, Any]], keys: Sequence[str]) -> Path:
    """Write ``rows`` to ``out/sweep.parquet`` atomically (a temporary file, renamed).

    Columns: ``run``, the grid ``keys``, :data:`FIXED_COLUMNS`, then every other column
    in the order the rows first have it. A column whose values have no common Arrow
    type (e.g. a setting that is a number in one run and a string in another) is
    written as their TOML text.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = list(dict.fromkeys(["run", *keys, *FIXED_COLUMNS, *(k for r in rows for k in r)]))
    arrays = []
    for c in columns:
        values = [r.get(c) for r in rows]
        array = _plain_array(values)
        if array is None:
            try:
                array = pa.array(values)
            except (pa.ArrowException, TypeError, ValueError, OverflowError):
                texts = [None if v is None else _text(v) for v in values]
                array = _plain_array(texts)
                if array is None:
                    array = pa.array(texts, pa.string())
        arrays.append(array)
    path = Path(out) / TABLE_NAME
    tmp = path.with_name(f".{TABLE_NAME}.tmp")
    pq.write_table(pa.table(arrays, names=columns), tmp)
    os.replace(tmp, path)
    return path


def _plain_array(values: Sequence[Any]) -> Any:
    """``pa.array(values)`` for a column of None and one plain Python type (bool, int,
    float, or int and float, or str), built from buffers; None for any other column.

    Not ``pa.array`` itself: its first call imports pandas where pandas is installed
    (0.3-0.5 s of CPU, measured) in the sweep's process, whose runs (``--workers 1``)
    wait for it, and nothing of pandas is needed here. Any column this does not take
    (lists, numpy scalars, ints out of range, bools mixed with numbers) goes to
    ``pa.array`` as before, so the table's types are those ``pa.array`` gives.
    """
    import pyarrow as pa

    n = len(values)
    values = list(values)
    kinds = set(map(type, values))
    has_none = type(None) in kinds
    kinds.discard(type(None))
    if not kinds <= {bool, int, float, str}:
        return None
    # counted by ==, safe for these types (not for e.g. a numpy array)
    nulls = values.count(None) if has_none else 0
    present = [v for v in values if v is not None] if nulls else values
    valid = np.fromiter((v is not None for v in values), bool, n) if nulls else None
    bitmap = pa.py_buffer(np.packbits(valid, bitorder="little")) if nulls else None

    def dense(dtype: Any) -> np.ndarray:
        packed = np.array(present, dtype)  # OverflowError for an int out of range
        if not nulls:
            return packed
        out = np.zeros(n, dtype)
        out[valid] = packed
        return out

    if not kinds:
        return pa.nulls(n)
    if kinds == {bool}:
        data = pa.py_buffer(np.packbits(dense(bool), bitorder="little"))
        return pa.Array.from_buffers(pa.bool_(), n, [bitmap, data], null_count=nulls)
    if kinds == {int}:
        try:
            data = pa.py_buffer(dense(np.int64))
        except OverflowError:  # pa.array says what it makes of it
            return None
        return pa.Array.from_buffers(pa.int64(), n, [bitmap, data], null_count=nulls)
    # pa.array refuses an int a double cannot hold exactly: such a column goes there
    if kinds == {float} or (
        kinds == {int, float} and all(abs(v) <= 2**53 for v in present if type(v) is int)
    ):
        data = pa.py_buffer(dense(np.float64))
        return pa.Array.from_buffers(pa.float64(), n, [bitmap, data], null_count=nulls)
    if kinds == {str}:
        try:
            encoded = [v.encode() for v in present]
        except UnicodeEncodeError:  # a lone surrogate: pa.array says what it makes of it
            return None
        lengths = np.zeros(n + 1, np.int64)
        lengths[1:][valid if nulls else slice(None)] = np.fromiter(
            map(len, encoded), np.int64, len(encoded)
        )
        offsets = np.cumsum(lengths)
        if offsets[-1] >= 2**31:
            return None
        data = pa.py_buffer(b"".join(encoded))
        offsets32 = pa.py_buffer(offsets.astype(np.int32))
        return pa.Array.from_buffers(pa.string(), n, [bitmap, offsets32, data], null_count=nulls)
    return None


def _text(value: Any) -> str:
    """A value as the TOML text a column of mixed types holds; a str as it is, but for
    what UTF-8 cannot hold (a lone surrogate, e.g. from a file name that is not UTF-8 in
    an error message), written as its escape."""
    text = value if isinstance(value, str) else toml_literal(value)
    return text.encode("utf-8", "backslashreplace").decode("utf-8")


def _row(point: Point, result: Mapping[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = {"run": point.name, **dict(point.values), "seed": point.seed}
    row.update({k: result.get(k) for k in FIXED_COLUMNS if k != "seed"})
    for key, value in result.get("metrics", {}).items():
        row[key if key not in row else f"metrics.{key}"] = value
    return row
