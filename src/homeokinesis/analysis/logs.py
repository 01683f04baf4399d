"""A run's logs as analysis reads them: the readers of :mod:`homeokinesis.storage.reading`
(every file of a run directory is read through the storage layer), and the stacking of an
agent's columns into vectors and matrices."""

from __future__ import annotations

import numpy as np

from homeokinesis.errors import HomeokinesisError
from homeokinesis.storage.reading import (
    CHUNK_DIGITS,
    chunk_files,
    has_stream,
    read_chunk,
    read_meta,
    read_stream,
    stream_columns,
)

__all__ = [
    "CHUNK_DIGITS",
    "agent_matrix",
    "agent_vectors",
    "chunk_files",
    "has_stream",
    "read_chunk",
    "read_meta",
    "read_stream",
    "stream_columns",
]


def agent_matrix(
    cols: dict[str, np.ndarray], prefix: str, name: str, n_rows: int, n_cols: int
) -> np.ndarray:
    """Stack the columns ``{prefix}/{name}{i}_{j}`` into a matrix time series.

    Args:
        cols: columns from :func:`read_stream` (the params stream).
        prefix: the agent's prefix, e.g. ``"snake0"``.
        name: ``"C"`` (n_motors, n_sensors) or ``"A"`` (n_sensors, n_motors).

    Returns:
        (T, n_rows, n_cols) float64.
    """
    keys = [f"{prefix}/{name}{i}_{j}" for i in range(n_rows) for j in range(n_cols)]
    return _stack(cols, keys).reshape(-1, n_rows, n_cols)


def agent_vectors(cols: dict[str, np.ndarray], prefix: str, name: str, n: int) -> np.ndarray:
    """Stack the columns ``{prefix}/{name}{i}`` (``x``, ``y``, ``h``, ``b``) into (T, n) float64."""
    return _stack(cols, [f"{prefix}/{name}{i}" for i in range(n)])


def _stack(cols: dict[str, np.ndarray], keys: list[str]) -> np.ndarray:
    missing = [k for k in keys if k not in cols]
    if missing:
        raise HomeokinesisError(
            f"missing column(s) {missing[:5]}{' ...' if len(missing) > 5 else ''}; "
            f"read them with read_stream(..., columns=[...])"
        )
    n = len(cols["step"]) if "step" in cols else len(cols[keys[0]]) if keys else 0
    if not keys:
        return np.zeros((n, 0))
    return np.column_stack([np.asarray(cols[k], dtype=np.float64) for k in keys])
