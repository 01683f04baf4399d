"""Chunked Parquet logging into preallocated buffers.

A stream (``signals``, ``params``) has fixed columns. Each logged step fills one row
of a preallocated (chunk_rows, n_columns) float64 buffer; a full or closed chunk is
written as one Parquet file, atomically (temporary file, then rename), so a run killed
at any moment leaves only complete, readable chunk files.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

INT_COLUMNS_PREFIXES = ("step", "contacts/")


def chunk_name(stream: str, first_step: int) -> str:
    """File name of the chunk whose first row is control step ``first_step``."""
    return f"{stream}-{first_step:010d}.parquet"


class ChunkWriter:
    """Buffers rows of one stream and writes them as Parquet chunk files.

    Writing (column conversion, compression, fsync) runs on a background thread, so
    the hot loop only fills rows: a full buffer is handed over and the loop goes on
    with the second buffer. :meth:`wait` blocks until every handed-over chunk is on
    disk (before a checkpoint, and at the end).

    Args:
        directory: the run's ``timeseries/`` folder.
        stream: stream name, the prefix of its files.
        columns: column names; ``step`` first.
        chunk_rows: rows per full chunk.
        prepare: called on each chunk's rows, (rows, n_columns), in place, before it is
            written (e.g. to derive columns), on the writer thread.
    """

    def __init__(
        self,
        directory: Path,
        stream: str,
        columns: list[str],
        chunk_rows: int,
        prepare: Callable[[np.ndarray], None] | None = None,
    ) -> None:
        if columns[0] != "step":
            raise ValueError("the first column of a stream is 'step'")
        self.directory = Path(directory)
        self.stream = stream
        self.columns = columns
        self.buffer = np.zeros((chunk_rows, len(columns)))
        self._spare = np.zeros_like(self.buffer)
        self.rows = 0
        self._prepare = prepare
        self._int_cols = [i for i, c in enumerate(columns) if c.startswith(INT_COLUMNS_PREFIXES)]
        # one short-lived thread per chunk (one per chunk_rows steps): nothing to shut down
        self._pending: threading.Thread | None = None
        self._error: BaseException | None = None

    def next_row(self) -> np.ndarray:
        """The next row to fill, (n_columns,), a view into the buffer."""
        row = self.buffer[self.rows]
        self.rows += 1
        return row

    def flush(self) -> None:
        """Hand the buffered rows to the writer thread (one chunk file); no-op if empty."""
        if self.rows == 0:
            return
        self.wait()  # the spare buffer is free again once the previous chunk is written
        filled, rows = self.buffer, self.rows
        self.buffer, self._spare = self._spare, filled
        self.rows = 0
        self._pending = threading.Thread(
            target=self._write_catching, args=(filled, rows), name=f"log-{self.stream}"
        )
        self._pending.start()

    def wait(self) -> None:
        """Block until every handed-over chunk is written; re-raise a writer error."""
        if self._pending is not None:
            pending, self._pending = self._pending, None
            pending.join()
        if self._error is not None:
            error, self._error = self._error, None
            raise error

    def _write_catching(self, buffer: np.ndarray, rows: int) -> None:
        try:
            self._write(buffer, rows)
        except BaseException as exc:  # handed to the loop's thread by wait()
            self._error = exc

    def _write(self, buffer: np.ndarray, rows: int) -> Path:
        data = buffer[:rows]
        if self._prepare is not None:
            self._prepare(data)
        arrays = []
        for i in range(len(self.columns)):
            col = data[:, i]
            arrays.append(pa.array(col.astype(np.int64) if i in self._int_cols else col.copy()))
        table = pa.Table.from_arrays(arrays, names=self.columns)
        path = self.directory / chunk_name(self.stream, int(data[0, 0]))
        tmp = path.with_suffix(".parquet.tmp")
        pq.write_table(table, tmp, compression="zstd")
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        return path

    def discard_from(self, first_step: int) -> None:
        """Remove chunk files starting at or after ``first_step`` (before a resume)."""
        self.wait()
        for f in self.directory.glob(f"{self.stream}-*.parquet*"):
            stem = f.name.split("-", 1)[1].split(".", 1)[0]
            if not stem.isdigit() or int(stem) >= first_step or f.name.endswith(".tmp"):
                f.unlink()
