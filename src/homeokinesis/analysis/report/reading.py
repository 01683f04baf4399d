"""What a report reads: a run directory's JSON and TOML files, and metrics.json as tables.

metrics.json nests its metrics by agent, agent pair and section; :func:`metric_sections`
flattens them to dotted names, the tables both report pages show.
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from homeokinesis.analysis.metric_docs import definition
from homeokinesis.errors import HomeokinesisError

# --- reading a run directory -----------------------------------------------------------


def _read_json(path: Path) -> dict | None:
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise HomeokinesisError(f"{path} is not valid JSON: {exc}") from exc


def _read_toml(path: Path) -> dict | None:
    if not path.is_file():
        return None
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise HomeokinesisError(f"{path} is not valid TOML: {exc}") from exc


def _run_dir(path: str | Path) -> Path:
    path = Path(path)
    if not path.is_dir():
        raise HomeokinesisError(f"run directory {path} does not exist (or is not a folder)")
    return path


# --- metrics ---------------------------------------------------------------------------


def flatten(obj: Any, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """(dotted name, value) of every leaf of nested dicts; lists and empty dicts are leaves."""
    for key, value in obj.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            yield from flatten(value, f"{name}.")
        else:
            yield name, value


def metric_sections(metrics: dict) -> dict[str, dict[str, dict[str, Any]]]:
    """The metrics of ``metrics.json`` as flat tables, by section.

    Returns:
        ``{"agents": {prefix: {name: value}}, "entanglement": {pair: {name: value}},
        "run": {"run.rows": ...}, "thresholds": {"thresholds.X": ...}, "other": {...}}``;
        names are dotted paths, agent metrics without their prefix. The top-level copy of
        the first agent's metrics is left out; any other top-level entry goes to "other".
    """
    agents = metrics.get("agents")
    if not isinstance(agents, dict):  # no agents section: the top level is one agent
        rest = {k: v for k, v in metrics.items() if k not in ("run", "thresholds")}
        agents = {"agent": rest} if rest else {}
    first = next(iter(agents.values()), {})
    out: dict[str, dict] = {
        "agents": {p: dict(flatten(m)) for p, m in agents.items()},
        "entanglement": {
            k: dict(flatten(v)) for k, v in (metrics.get("entanglement") or {}).items()
        },
        "run": dict(flatten(metrics.get("run") or {}, "run.")),
        "thresholds": dict(flatten(metrics.get("thresholds") or {}, "thresholds.")),
        "other": {},
    }
    known = {"agents", "entanglement", "run", "thresholds"}
    for key, value in metrics.items():
        if key in known or (key in first and first[key] == value):
            continue
        if isinstance(value, dict) and value:
            out["other"].update(flatten(value, f"{key}."))
        else:
            out["other"][key] = value
    return out


def undefined_metrics(metrics: dict) -> list[str]:
    """Dotted names in ``metrics`` (a metrics.json) that have no recorded definition.

    Agent metrics are named without their prefix, entanglement ones as
    ``entanglement.PAIR.name``; sorted, without repeats.
    """
    sec = metric_sections(metrics)
    names = {n for m in sec["agents"].values() for n in m}
    names |= {f"entanglement.{pair}.{n}" for pair, m in sec["entanglement"].items() for n in m}
    names |= set(sec["run"]) | set(sec["thresholds"]) | set(sec["other"])
    return sorted(n for n in names if definition(n) is None)
