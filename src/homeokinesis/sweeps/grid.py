"""What a sweep is: its options, its grid points and their folder names.

``--seeds``, ``--grid`` and ``--set`` parsed, a config file's ``[sweep]`` table, the dotted
settings of a config, and :func:`plan`: every run of a sweep as a :class:`Point`, each
config built and validated before the first run starts.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from homeokinesis.config import to_mapping
from homeokinesis.errors import ConfigError
from homeokinesis.run.config import RunConfig, build_config, canonical_key, setting_value

_SAFE = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789._+-")


def parse_seeds(spec: str | int | Sequence[int]) -> list[int]:
    """Seeds from ``0-4``, ``0,3,7``, ``0-2,9`` or a list of ints (a TOML file's).

    Raises:
        ConfigError: not of that form, or a seed given twice.
    """
    if isinstance(spec, int) and not isinstance(spec, bool):
        seeds = [spec]
    elif isinstance(spec, str):
        seeds = []
        for part in spec.split(","):
            a, sep, b = part.partition("-")
            if not a.strip().isdigit() or (sep and not b.strip().isdigit()):
                raise ConfigError(f"seeds take e.g. 0-4 or 0,2,5; got {spec!r}")
            seeds += list(range(int(a), int(b) + 1)) if sep else [int(a)]
    elif isinstance(spec, Sequence) and all(
        isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in spec
    ):
        seeds = list(spec)
    else:
        raise ConfigError(f'seeds take e.g. "0-4", "0,2,5" or [0, 2, 5]; got {spec!r}')
    if not seeds:
        raise ConfigError(f"seeds {spec!r} name no seed")
    twice = sorted({s for s in seeds if seeds.count(s) > 1})
    if twice:
        raise ConfigError(f"seeds {spec!r} name seed {twice[0]} twice")
    return seeds


def split_values(text: str) -> list[str]:
    """The values of ``V1,V2,...``: split at commas outside brackets, braces and quotes."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            if ch == quote and text[i - 1] != "\\":
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:i].strip())
            start = i + 1
    parts.append(text[start:].strip())
    return parts


def parse_grid_arg(item: str) -> tuple[str, list[str]]:
    """``KEY=V1,V2,...`` (a ``--grid`` argument) as (key, value texts).

    Raises:
        ConfigError: no ``=``, no key or an empty value.
    """
    key, sep, values = item.partition("=")
    texts = split_values(values)
    if not sep or not key.strip() or not all(texts):
        raise ConfigError(
            f"--grid takes KEY=V1,V2,... (e.g. controller.eps_c=0.1,0.2); got {item!r}"
        )
    return key.strip(), texts


def parse_set_arg(item: str) -> tuple[str, str]:
    """``KEY=VALUE`` (a ``--set`` argument) as (key, value text)."""
    key, sep, value = item.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"--set takes KEY=VALUE; got {item!r}")
    return key.strip(), value.strip()


def toml_literal(value: Any) -> str:
    """``value`` (as TOML parses it) written back as a TOML literal, for ``--set``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return ("-inf" if value < 0 else "inf") if math.isinf(value) else repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, Mapping):
        return (
            "{"
            + ", ".join(f"{json.dumps(str(k))} = {toml_literal(v)}" for k, v in value.items())
            + "}"
        )
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_literal(v) for v in value) + "]"
    return str(value)


def sweep_options(
    file: Mapping[str, Any] | None,
) -> tuple[dict[str, Any] | None, list[int] | None, dict[str, list[str]]]:
    """Split a config file's mapping into (run settings, seeds, grid) by its ``[sweep]``.

    ``[sweep]`` takes ``seeds`` (``"0-9"`` or a list) and ``grid``, a table of lists
    (``"controller.eps_c" = [0.1, 0.2]``, or nested tables with dotted keys).

    Raises:
        ConfigError: another key in ``[sweep]``, or a grid entry that is not a list.
    """
    if not file:
        return (dict(file) if file is not None else None), None, {}
    rest = dict(file)
    table = rest.pop("sweep", None)
    if table is None:
        return rest, None, {}
    if not isinstance(table, Mapping) or set(table) - {"seeds", "grid"}:
        extra = sorted(set(table) - {"seeds", "grid"}) if isinstance(table, Mapping) else table
        raise ConfigError(f"[sweep] takes the keys seeds and grid; got {extra!r}")
    seeds = parse_seeds(table["seeds"]) if "seeds" in table else None
    grid: dict[str, list[str]] = {}

    def walk(node: Any, prefix: str) -> None:
        if not isinstance(node, Mapping):
            raise ConfigError(f"[sweep.grid]: expected a table of lists, got {node!r}")
        for key, values in node.items():
            name = f"{prefix}{key}"
            if isinstance(values, Mapping):
                walk(values, f"{name}.")
            elif isinstance(values, list) and values:
                grid[name] = [toml_literal(v) for v in values]
            else:
                raise ConfigError(
                    f"[sweep.grid] {name} needs a non-empty list of values, got {values!r}"
                )

    walk(table.get("grid", {}), "")
    return rest, seeds, grid


def _name_part(value: Any) -> str:
    """A setting value as a piece of a folder name: itself if it is made of safe
    characters, else its unsafe runs as ``_`` and a hash of the exact text."""
    text = value if isinstance(value, str) else toml_literal(value)
    if text and set(text) <= _SAFE:
        return text
    cleaned = "".join(c if c in _SAFE else "_" for c in text)
    cleaned = "_".join(p for p in cleaned.split("_") if p)[:40]
    return f"{cleaned}_{hashlib.sha1(text.encode()).hexdigest()[:6]}"


def run_name(values: Sequence[tuple[str, Any]], seed: int) -> str:
    """The folder name of a run: ``KEY=VALUE,...,seedS`` (``seedS`` without a grid)."""
    name = ",".join([*(f"{k}={_name_part(v)}" for k, v in values), f"seed{seed}"])
    if len(name) > 200:  # file names stop at 255 bytes
        digest = hashlib.sha1(name.encode()).hexdigest()[:10]
        name = f"{name[:180]}~{digest},seed{seed}"
    return name


@dataclass(frozen=True)
class Point:
    """One run of a sweep: its grid values, seed, folder name and config."""

    name: str
    values: tuple[tuple[str, Any], ...]  # (grid key, effective value)
    seed: int
    cfg: RunConfig
    config_text: str  # its config.toml, exactly as rundir.create writes it


def plan(
    scenario: str,
    *,
    seeds: Sequence[int],
    grid: Mapping[str, Sequence[str]] | None = None,
    settings: Sequence[tuple[str, str]] = (),
    file: Mapping[str, Any] | None = None,
    steps: int | None = None,
) -> list[Point]:
    """Every run of a sweep, each config built and validated, in the sweep's order.

    Args:
        scenario: scenario name (or what a robot parses, e.g. a model file's path).
        seeds: the seeds of every grid point.
        grid: {setting key: value texts}; the Cartesian product, first key slowest.
        settings: (key, value text) pairs every run shares, as ``--set``.
        file: a TOML config file's mapping (without its ``[sweep]``).
        steps: control steps of every run (default: the scenario's).

    Raises:
        ConfigError: a bad key or value (naming the grid point), a key both fixed and
            swept or given twice, ``seed`` swept (use the seeds), two values of a key
            that make the same config.
    """
    from homeokinesis.storage.tomlfile import to_toml

    grid = dict(grid or {})
    seeds = list(seeds)
    if not seeds:
        raise ConfigError("a sweep needs at least one seed")
    canon = [canonical_key(k) for k in grid]
    fixed = {canonical_key(k) for k, _ in settings}
    for key, c in zip(grid, canon):
        if canon.count(c) > 1:
            raise ConfigError(f"--grid {key}: that setting is swept twice")
        if c in fixed:
            raise ConfigError(f"--grid {key}: that setting is also fixed with --set; give it once")
        if c == "seed":
            raise ConfigError(f"--grid {key}: give the seeds with --seeds")
        if c == "steps" and steps is not None:
            raise ConfigError(
                f"--grid {key}: the steps are also given with --steps; give them once"
            )
        if not grid[key]:
            raise ConfigError(f"--grid {key} has no values")
    points: list[Point] = []
    names: dict[str, str] = {}
    for combo in itertools.product(*grid.values()):
        pairs = list(zip(grid, combo))
        where = ",".join(f"{k}={v}" for k, v in pairs)
        try:
            base = build_config(scenario, file=file, settings=[*settings, *pairs], steps=steps)
        except ConfigError as exc:
            raise ConfigError(f"grid point {where}: {exc}" if pairs else str(exc)) from None
        values = tuple((k, setting_value(base, k)) for k in grid)
        for seed in seeds:
            try:
                cfg = dataclasses.replace(base, seed=seed)
            except ConfigError as exc:
                raise ConfigError(f"seed {seed}: {exc}") from None
            name = run_name(values, seed)
            if name in names:
                raise ConfigError(
                    f"grid points {names[name]} and {where} give the same run {name!r}; "
                    "list each value once"
                )
            names[name] = where
            points.append(Point(name, values, seed, cfg, to_toml(to_mapping(cfg))))
    return points
