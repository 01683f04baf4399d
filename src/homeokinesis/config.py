"""Frozen, validated configuration dataclasses: the single source of truth for settings.

Every setting is a dataclass field made with :func:`param`, which records a one-line
description and its valid range or choices. :func:`validate` checks an instance against
them; :func:`from_mapping` builds an instance from a plain mapping (a TOML table, or
``--set key=value`` pairs) and rejects unknown keys, naming the valid ones. Nothing is
ever silently ignored.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

from homeokinesis.errors import ConfigError

T = TypeVar("T")

_MISSING = dataclasses.MISSING


def param(
    default: Any = _MISSING,
    help: str = "",
    *,
    default_factory: Any = _MISSING,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    choices: tuple[Any, ...] | None = None,
) -> Any:
    """A dataclass field with a description and a valid range or set of choices."""
    meta = {"help": help, "ge": ge, "gt": gt, "le": le, "lt": lt, "choices": choices}
    if default_factory is not _MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _coerce(value: Any, tp: Any, key: str) -> Any:
    """Convert ``value`` to type ``tp`` where that is lossless, else raise ConfigError."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType) and tagged_union(tp):
        return _coerce_tagged(value, tp, key)
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, key)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(f"{key}: {value!r} is not a valid {_type_name(tp)}")
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"{key}: expected {len(args)} values, got {len(value)}")
        return tuple(_coerce(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: expected a table of {tp.__name__} settings, got {value!r}")
        return from_mapping(tp, value, context=key)
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{key}: expected true or false, got {value!r}")
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key}: expected a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {value!r}")
        return value
    if tp is Any:
        return value
    raise ConfigError(f"{key}: unsupported setting type {_type_name(tp)}")


TAG = "rule"
"""The field that picks the member of a tagged union of settings (e.g. the controller's)."""


def tagged_union(tp: Any) -> dict[str, type] | None:
    """For a union of dataclasses that each have a ``rule`` field with one choice:
    {tag: class}; otherwise None."""
    if typing.get_origin(tp) not in (typing.Union, types.UnionType):
        return None
    out = {}
    for arg in typing.get_args(tp):
        if not dataclasses.is_dataclass(arg):
            return None
        tag = {f.name: f for f in dataclasses.fields(arg)}.get(TAG)
        if tag is None or not tag.metadata.get("choices"):
            return None
        out[tag.default] = arg
    return out


def _coerce_tagged(value: Any, tp: Any, key: str) -> Any:
    members = tagged_union(tp)
    if isinstance(value, tuple(members.values())):
        return value
    if not isinstance(value, Mapping):
        raise ConfigError(f"{key}: expected a table of settings, got {value!r}")
    tag = value.get(TAG, next(iter(members)))
    if tag not in members:
        raise ConfigError(
            f"{key}.{TAG} = {tag!r} is not valid; choose one of: "
            + ", ".join(repr(t) for t in members)
        )
    return from_mapping(members[tag], value, context=key)


def validate(obj: Any, *, context: str = "") -> None:
    """Check every field of the dataclass instance ``obj`` against its type and range.

    Raises:
        ConfigError: naming the field, the offending value and what is valid.
    """
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        key = f"{context}.{f.name}" if context else f.name
        value = getattr(obj, f.name)
        coerced = _coerce(value, hints[f.name], key)
        if coerced is not value and not (isinstance(value, int | float) and coerced == value):
            object.__setattr__(obj, f.name, coerced)
        value = coerced
        meta = f.metadata
        choices = meta.get("choices")
        if choices is not None and value not in choices:
            valid = ", ".join(repr(c) for c in choices)
            raise ConfigError(f"{key} = {value!r} is not valid; choose one of: {valid}")
        if isinstance(value, int | float) and not isinstance(value, bool):
            if isinstance(value, float) and math.isnan(value):
                raise ConfigError(f"{key} = nan is not a number")
            for op, bound, ok in (
                (">=", meta.get("ge"), lambda v, b: v >= b),
                (">", meta.get("gt"), lambda v, b: v > b),
                ("<=", meta.get("le"), lambda v, b: v <= b),
                ("<", meta.get("lt"), lambda v, b: v < b),
            ):
                if bound is not None and not ok(value, bound):
                    raise ConfigError(f"{key} = {value!r} is out of range; it must be {op} {bound}")


def field_names(cls: type) -> list[str]:
    """Names of the fields of the dataclass ``cls``, in order."""
    return [f.name for f in dataclasses.fields(cls)]


def _unknown(key: str, cls: type, context: str) -> ConfigError:
    where = f" in [{context}]" if context else ""
    valid = ", ".join(field_names(cls))
    return ConfigError(f"unknown setting {key!r}{where} of {cls.__name__}; valid keys: {valid}")


def from_mapping(cls: type[T], mapping: Mapping[str, Any], *, context: str = "") -> T:
    """Build a ``cls`` instance from a mapping, rejecting unknown keys and bad values.

    Missing keys take their defaults. Nested dataclass fields take nested mappings.
    """
    names = set(field_names(cls))
    hints = _hints(cls)
    kwargs = {}
    for key, value in mapping.items():
        if key not in names:
            raise _unknown(key, cls, context)
        path = f"{context}.{key}" if context else key
        kwargs[key] = _coerce(value, hints[key], path)
    return cls(**kwargs)


def to_mapping(obj: Any) -> dict[str, Any]:
    """The dataclass ``obj`` as nested plain dicts, lists and scalars (TOML-ready)."""

    def conv(v: Any) -> Any:
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, tuple | list):
            return [conv(x) for x in v]
        return v

    return conv(obj)


def parse_value(text: str) -> Any:
    """Parse a ``--set`` value as a TOML literal (``0.1``, ``true``, ``[1, 2]``), else a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def replace_path(obj: T, path: str, value: Any) -> T:
    """A copy of the nested dataclass ``obj`` with the dotted ``path`` set to ``value``.

    An integer part indexes a tuple of settings: ``events.1.step``, ``world.obstacles.0.pos``.

    Raises:
        ConfigError: if any part of ``path`` is not a field, naming the valid keys.
    """
    head, _, rest = path.partition(".")
    cls = type(obj)
    if head not in field_names(cls):
        # path first, so that nested errors read "controller.epsilon: unknown setting ..."
        valid = ", ".join(field_names(cls))
        raise ConfigError(f"{head}: unknown setting of {cls.__name__}; valid keys: {valid}")
    current = getattr(obj, head)
    if rest and isinstance(current, tuple) and current and dataclasses.is_dataclass(current[0]):
        # a tuple of settings (agents, events, obstacles): the next part is an index
        index, _, tail = rest.partition(".")
        if not (index.isdigit() and int(index) < len(current)):
            raise ConfigError(
                f"{head}.{index}: {head} has {len(current)} entries, valid indices "
                f"0-{len(current) - 1}"
            )
        if not tail:
            raise ConfigError(f"{head}.{index}: name a setting of the entry after the index")
        i = int(index)
        try:
            item = replace_path(current[i], tail, value)
        except ConfigError as exc:
            raise ConfigError(f"{head}.{i}.{exc}") from None
        return dataclasses.replace(obj, **{head: (*current[:i], item, *current[i + 1 :])})
    members = tagged_union(_hints(cls)[head])
    if members and rest == TAG:
        # a new rule: its own settings, at their defaults
        if value not in members:
            raise ConfigError(
                f"{head}.{TAG} = {value!r} is not valid; choose one of: "
                + ", ".join(repr(t) for t in members)
            )
        new = current if getattr(current, TAG) == value else members[value]()
        return dataclasses.replace(obj, **{head: new})
    if rest:
        if not dataclasses.is_dataclass(current):
            raise ConfigError(f"{head!r} of {cls.__name__} has no sub-settings (got {path!r})")
        try:
            new = replace_path(current, rest, value)
        except ConfigError as exc:
            raise ConfigError(f"{head}.{exc}") from None
    else:
        new = _coerce(value, _hints(cls)[head], head)
    return dataclasses.replace(obj, **{head: new})


def describe(cls: type) -> list[tuple[str, str, Any, str]]:
    """(name, type, default, description) of every field of ``cls``, for help texts."""
    hints = _hints(cls)
    rows = []
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not _MISSING else "(computed)"
        rows.append((f.name, _type_name(hints[f.name]), default, f.metadata.get("help", "")))
    return rows
