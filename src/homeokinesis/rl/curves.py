"""The learning curves' Parquet files: their columns, and reading and writing them whole."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from homeokinesis.storage.files import write_atomic

#: curves/train.parquet, one row per finished training episode (step: env steps of the
#: run, all envs, when it ended; test: a test episode run by the policy alone (a test
#: episode in the warm-up, where the explorer acts, is not); explorer_steps: steps in
#: it on which the explorer acted; nonfinite: ended by the non-finite truncation)
TRAIN = {
    "step": pa.int64(),
    "env": pa.int64(),
    "return": pa.float64(),
    "length": pa.int64(),
    "test": pa.bool_(),
    "explorer_steps": pa.int64(),
    "nonfinite": pa.bool_(),
}
#: curves/eval.parquet, one row per evaluation episode (deterministic policy alone)
EVAL = {"step": pa.int64(), "episode": pa.int64(), "return": pa.float64(), "length": pa.int64()}


def write(path: Path, rows: list[dict[str, Any]], schema: dict[str, pa.DataType]) -> int:
    """Write ``rows`` as a Parquet table of ``schema``'s columns (atomically); return the count."""
    table = pa.table(
        {k: pa.array([r[k] for r in rows], type=t) for k, t in schema.items()},
    )
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    write_atomic(Path(path), sink.getvalue().to_pybytes())
    return len(rows)


def read(path: Path) -> list[dict[str, Any]]:
    """The rows of a curves file (an empty list if there is none yet)."""
    if not Path(path).is_file():
        return []
    return pq.read_table(path).to_pylist()
