"""Chunked Parquet logging into preallocated buffers.

A stream (``signals``, ``params``) has fixed columns. Each logged step fills one row
of a preallocated (chunk_rows, n_columns) float64 buffer; a full or closed chunk is
written as one Parquet file, atomically (temporary file, fsync, rename), so a run killed
at any moment leaves only complete, readable chunk files. Each written chunk is reported
(``on_written``) with the range of steps it covers, for the run's manifest.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from homeokinesis.storage.files import WriteError, remove_quietly

INT_COLUMNS_PREFIXES = ("step", "contacts/", "mujoco_resets")


def _column(values: np.ndarray) -> pa.Array:
    """A contiguous 1-D float64 or int64 array as a pyarrow array without nulls, sharing
    its memory. Not ``pa.array``: its first call imports pandas, where pandas is
    installed, on the writer thread of every process's first chunk (0.5-0.7 s of CPU
    on this machine, measured), and the chunk needs nothing of it."""
    kind = pa.from_numpy_dtype(values.dtype)
    return pa.Array.from_buffers(kind, len(values), [None, pa.py_buffer(values)], null_count=0)


def chunk_name(stream: str, first_step: int) -> str:
    """File name of the chunk whose first row is control step ``first_step``."""
    return f"{stream}-{first_step:010d}.parquet"


class _Write(threading.Thread):
    """One chunk's write on its own thread; ``error`` holds what it raised, if anything."""

    def __init__(self, write: Callable[..., Path], *args: object, name: str) -> None:
        super().__init__(name=name)
        self._call = (write, args)
        self.error: BaseException | None = None

    def run(self) -> None:
        write, args = self._call
        try:
            write(*args)
        except BaseException as exc:  # handed to the loop's thread by ChunkWriter.wait()
            self.error = exc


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
        on_written: called on the writer thread with each chunk's path and its facts
            ``{"stream", "steps": [first, end), "rows", "logged": [first row, last row]}``
            once the file is in place (e.g. to list it in the manifest).
        start_step: the first control step of the first chunk's range.
    """

    def __init__(
        self,
        directory: Path,
        stream: str,
        columns: list[str],
        chunk_rows: int,
        prepare: Callable[[np.ndarray], None] | None = None,
        on_written: Callable[[Path, dict], None] | None = None,
        start_step: int = 0,
    ) -> None:
        if columns[0] != "step":
            raise ValueError("the first column of a stream is 'step'")
        self.directory = Path(directory)
        self.stream = stream
        self.columns = columns
        self.buffer = np.zeros((chunk_rows, len(columns)))
        self._spare = np.zeros_like(self.buffer)
        self.rows = 0
        self.start_step = start_step
        self._prepare = prepare
        self._on_written = on_written
        self._int_cols = [i for i, c in enumerate(columns) if c.startswith(INT_COLUMNS_PREFIXES)]
        self._float_names = [c for i, c in enumerate(columns) if i not in self._int_cols]
        # one short-lived thread per chunk (one per chunk_rows steps): nothing to shut down
        self._pending: _Write | None = None

    def next_row(self) -> np.ndarray:
        """The next row to fill, (n_columns,), a view into the buffer."""
        row = self.buffer[self.rows]
        self.rows += 1
        return row

    def reserve(self, rows: int) -> None:
        """Make room for ``rows`` rows per chunk (the rows already buffered are kept)."""
        if rows <= self.buffer.shape[0]:
            return
        self.wait()
        grown = np.zeros((rows, len(self.columns)))
        grown[: self.rows] = self.buffer[: self.rows]
        self.buffer, self._spare = grown, np.zeros_like(grown)

    def flush(self, end_step: int | None = None) -> None:
        """Hand the buffered rows to the writer thread (one chunk file); no-op if empty.

        Args:
            end_step: the end of the chunk's range [start_step, end_step) of control
                steps (default: one past the last row's step); the next chunk starts there.
        """
        if self.rows == 0:
            return
        self.wait()  # the spare buffer is free again once the previous chunk is written
        filled, rows = self.buffer, self.rows
        if end_step is None:
            end_step = int(filled[rows - 1, 0]) + 1
        self.buffer, self._spare = self._spare, filled
        self.rows = 0
        steps = (self.start_step, end_step)
        self.start_step = end_step
        self._pending = _Write(self._write, filled, rows, steps, name=f"log-{self.stream}")
        self._pending.start()

    @property
    def in_flight(self) -> _Write | None:
        """The write of the last handed-over chunk (its ``error`` is set if it failed)."""
        return self._pending

    def abandon(self) -> None:
        """After a failure: await the write in flight, forget its error and the buffered
        rows (nothing more is written)."""
        pending, self._pending = self._pending, None
        if pending is not None:
            pending.join()
        self.rows = 0

    def wait(self) -> None:
        """Block until every handed-over chunk is written; re-raise a writer error once."""
        if self._pending is not None:
            pending, self._pending = self._pending, None
            pending.join()
            if pending.error is not None:
                raise pending.error

    def _write(self, buffer: np.ndarray, rows: int, steps: tuple[int, int]) -> Path:
        data = buffer[:rows]
        if self._prepare is not None:
            self._prepare(data)
        arrays = []
        for i in range(len(self.columns)):
            col = data[:, i]
            arrays.append(_column(col.astype(np.int64) if i in self._int_cols else col.copy()))
        table = pa.Table.from_arrays(arrays, names=self.columns)
        first, last = int(data[0, 0]), int(data[-1, 0])
        path = self.directory / chunk_name(self.stream, first)
        tmp = path.with_suffix(".parquet.tmp")
        try:
            # no dictionaries (float signals never repeat: the writer tried and gave up for
            # every column) and floats split by byte before zstd: a 10 000-step snake chunk
            # takes 17 ms of CPU instead of 57, is 3.2 MB instead of 4.6, reads in 8 ms
            # instead of 16 (measured; the values are the same)
            pq.write_table(
                table,
                tmp,
                compression="zstd",
                use_dictionary=False,
                use_byte_stream_split=self._float_names or False,
            )
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        except OSError as exc:  # pyarrow's I/O errors are OSErrors, not always with errno
            remove_quietly(tmp)
            raise WriteError(path, exc) from None
        if self._on_written is not None:
            facts = {"stream": self.stream, "steps": list(steps), "rows": rows}
            self._on_written(path, {**facts, "logged": [first, last]})
        return path

    def discard_from(self, first_step: int) -> None:
        """Remove chunk files starting at or after ``first_step`` (before a resume) and
        temporary files of interrupted writes; the next chunk starts at ``first_step``."""
        self.wait()
        for f in self.directory.glob(f"{self.stream}-*.parquet*"):
            stem = f.name.split("-", 1)[1].split(".", 1)[0]
            if not stem.isdigit() or int(stem) >= first_step or f.name.endswith(".tmp"):
                f.unlink()
        self.start_step = first_step
