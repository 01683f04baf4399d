"""Which logged column goes to which Rerun entity: the agents' columns, and the layout of
the series, vectors and matrices of a run's logs."""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from homeokinesis.errors import HomeokinesisError
from homeokinesis.watch.live.sdk import _rerun

#: the row and column names of the heat maps of the rules' matrices (others: row, column)
MATRIX_DIMS = {
    "C": ("motor", "sensor"),
    "C_update": ("motor", "sensor"),
    "A": ("sensor", "motor"),
    "S": ("sensor", "sensor"),
}


@dataclass(frozen=True)
class AgentColumns:
    """What the logs hold of one agent (meta.json ``agents`` or a live agent)."""

    prefix: str
    n_sensors: int
    n_motors: int
    observable_names: tuple[str, ...] = ()
    channel_names: tuple[str, ...] = ()  # the motors'
    sensor_names: tuple[str, ...] = ()


@dataclass
class Layout:
    """The entity of each logged column.

    Attributes:
        scalars: (entity path, signals column) of each scalar series.
        vectors: (entity path, params columns) of each vector of the rules' params.
        matrices: (entity path, params columns, (rows, cols), dim names) of each matrix.
        qpos: the signals columns ``qpos0..`` in order (empty: no 3-D bodies).
        names: entity path -> the series names shown in the viewer.
    """

    scalars: list[tuple[str, int]] = field(default_factory=list)
    vectors: list[tuple[str, np.ndarray]] = field(default_factory=list)
    matrices: list[tuple[str, np.ndarray, tuple[int, int], tuple[str, str]]] = field(
        default_factory=list
    )
    qpos: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    names: dict[str, list[str]] = field(default_factory=dict)


def column_layout(
    signal_columns: Sequence[str], param_columns: Sequence[str], agents: Sequence[AgentColumns]
) -> Layout:
    """Map the logs' columns (docs/run-directory.md) to the stream's entities.

    The observables are left out: the derived ones (e.g. the snake's centre) are only
    computed when a chunk is written, after the live view has seen its rows.
    """
    out = Layout()
    index = {c: k for k, c in enumerate(signal_columns)}
    for a in agents:
        p = a.prefix
        for kind, letter, n, names in (
            ("sensors", "x", a.n_sensors, a.sensor_names),
            ("motors", "y", a.n_motors, a.channel_names),
        ):
            for i in range(n):
                path = f"{p}/{kind}/{letter}{i}"
                out.scalars.append((path, index[f"{p}/{letter}{i}"]))
                if len(names) == n:
                    out.names[path] = [f"{letter}{i} {names[i]}"]
        own = {f"{p}/x{i}" for i in range(a.n_sensors)} | {f"{p}/y{i}" for i in range(a.n_motors)}
        own |= {f"{p}/{o}" for o in a.observable_names}
        for c in signal_columns:
            if c.startswith(f"{p}/") and c not in own:
                out.scalars.append((f"{p}/stats/{_part(c[len(p) + 1 :])}", index[c]))
    for c in signal_columns:
        if c.startswith("contacts/"):
            out.scalars.append((f"contacts/{_part(c[len('contacts/') :])}", index[c]))
    out.qpos = np.array(
        [index[c] for c in sorted((c for c in index if re.fullmatch(r"qpos\d+", c)), key=_num)],
        dtype=np.int64,
    )
    for a in agents:
        _param_layout(out, a.prefix, param_columns)
    return out


def _param_layout(out: Layout, prefix: str, param_columns: Sequence[str]) -> None:
    """The vectors ``{name}{i}`` and matrices ``{name}{i}_{j}`` of one agent's params."""
    groups: dict[str, list[tuple[int, tuple[int, ...]]]] = {}
    for k, c in enumerate(param_columns):
        if not c.startswith(f"{prefix}/"):
            continue
        rest = c[len(prefix) + 1 :]
        m = re.fullmatch(r"(.+?)(\d+)_(\d+)", rest) or re.fullmatch(r"(.+?)(\d+)", rest)
        if m is None:
            continue
        groups.setdefault(m.group(1), []).append((k, tuple(int(g) for g in m.groups()[1:])))
    for name, cols in groups.items():
        idx = np.array([k for k, _ in cols], dtype=np.int64)
        path = f"{prefix}/params/{_part(name)}"
        if len(cols[0][1]) == 1:
            out.vectors.append((path, idx))
            out.names[path] = [f"{name}{i}" for (_, (i,)) in cols]
        else:
            rows = 1 + max(i for _, (i, _j) in cols)
            ncols = 1 + max(j for _, (_i, j) in cols)
            expected = [(i, j) for i in range(rows) for j in range(ncols)]
            if [ij for _, ij in cols] != expected:
                raise HomeokinesisError(
                    f"params columns of {prefix}/{name} are not a whole matrix in row order"
                )
            dims = MATRIX_DIMS.get(name, ("row", "column"))
            out.matrices.append((path, idx, (rows, ncols), dims))


def _num(column: str) -> int:
    return int(re.search(r"\d+$", column).group())


def _part(name: str) -> str:
    """A name as entity path parts: ``/`` nests, anything else is escaped."""
    return "/".join(_escape(p) for p in name.split("/") if p)


def _escape(part: str) -> str:
    return _rerun().escape_entity_path_part(part)
