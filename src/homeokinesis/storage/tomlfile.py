"""Settings files: a mapping written as TOML that reads back exactly, and a TOML file read
with one clear line for every way it can be wrong."""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import tomli_w

from homeokinesis.errors import ConfigError


def to_toml(mapping: dict[str, Any]) -> str:
    """Nested dicts (tables), lists of dicts (arrays of tables) and scalars as TOML.

    TOML has no null: a None value is left out of its table and reads back as its
    default, which is None for every optional setting. Written by tomli-w, which writes a
    float as its shortest repr, so every float and int reads back exactly.
    """
    return tomli_w.dumps(_toml_value(mapping))


def _toml_value(v: Any) -> Any:
    """``v`` with None left out of its tables and tuples made lists, for tomli-w."""
    if _is_table(v):
        return {k: _toml_value(x) for k, x in v.items() if x is not None}
    if isinstance(v, list | tuple):
        if any(x is None for x in v):
            raise TypeError(f"cannot write None inside an array to TOML: {v!r}")
        return [_toml_value(x) for x in v]
    return v


def _is_table(v: Any) -> bool:
    return isinstance(v, Mapping)


def load_config_file(path: Path) -> dict[str, Any]:
    """A TOML config file as a mapping (validated later by RunConfig).

    Raises:
        ConfigError: one line naming the file: it does not exist, is a directory, cannot
            be read, is binary or not UTF-8 text, or is not valid TOML.
    """
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"config file {path} does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"config file {path} is a directory, not a TOML file") from None
    except PermissionError:
        raise ConfigError(f"config file {path} cannot be read: permission denied") from None
    except OSError as exc:
        raise ConfigError(f"config file {path} cannot be read: {exc.strerror or exc}") from None
    if b"\0" in data:
        raise ConfigError(
            f"config file {path} is a binary file (a NUL byte at offset {data.index(0)}), "
            "not a TOML text file"
        )
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"config file {path} is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset "
            f"{exc.start}); TOML files are UTF-8"
        ) from None
    try:
        return tomllib.loads(text)
    except (ValueError, RecursionError) as exc:
        # TOMLDecodeError is a ValueError, as is an integer of more than 4300 digits;
        # the parser recurses once per level of nested arrays
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise ConfigError(f"config file {path} is not valid TOML: {reason}") from None
