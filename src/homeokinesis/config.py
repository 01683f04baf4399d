"""Frozen, validated configuration dataclasses: the single source of truth for settings.

Every setting is a dataclass field made with :func:`param`, which records a one-line
description and its valid range or choices. :func:`validate` checks an instance against
them; :func:`from_mapping` builds an instance from a plain mapping (a TOML table, or
``--set key=value`` pairs) and rejects unknown keys, naming the valid ones. Nothing is
ever silently ignored.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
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
    finite: bool = True,
) -> Any:
    """A dataclass field with a description and a valid range or set of choices.

    Args:
        finite: False lets a float setting, or the floats of a tuple setting, be +-inf;
            say so in ``help``. Every other float must be finite, and none may be NaN.
    """
    meta = {
        "help": help,
        "ge": ge,
        "gt": gt,
        "le": le,
        "lt": lt,
        "choices": choices,
        "finite": finite,
    }
    if default_factory is not _MISSING:
        return dataclasses.field(default_factory=default_factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    # cached: evaluating the string annotations is most of the cost of a validation
    return typing.get_type_hints(cls)


def _type_name(tp: Any) -> str:
    return getattr(tp, "__name__", None) or str(tp).replace("typing.", "")


def _show(value: Any, limit: int = 80) -> str:
    """``repr(value)`` for an error message: one line, at most ``limit`` characters."""
    try:
        text = repr(value)
    except (ValueError, RecursionError):  # an int too long to print; a nesting too deep
        return f"a {type(value).__name__} too large to show"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _number(value: Any, key: str, finite: bool) -> float:
    """``value`` (an int or a float) as a float that is not NaN, and finite if ``finite``."""
    try:
        number = float(value)
    except OverflowError:  # an integer beyond the range of a float
        raise ConfigError(
            f"{key} = {_show(value)}: too large for a float; it must be a finite number"
        ) from None
    if math.isnan(number):
        raise ConfigError(f"{key} = nan: it must be a finite number")
    if finite and math.isinf(number):
        raise ConfigError(
            f"{key} = {number!r}: it must be a finite number (TOML reads a number beyond "
            "+-1.8e308 as inf)"
        )
    return number


def _coerce(value: Any, tp: Any, key: str, *, finite: bool = True) -> Any:
    """Convert ``value`` to type ``tp`` where that is lossless, else raise ConfigError.

    A dataclass instance is validated (:func:`validate`) and returned as it is. A float,
    also inside a tuple or an optional, must be finite unless ``finite`` is False.
    """
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType) and tagged_union(tp):
        return _coerce_tagged(value, tp, key)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None and len(args) < len(typing.get_args(tp)):
            return None
        if len(args) == 1:  # an optional setting: the error of its type says most
            return _coerce(value, args[0], key, finite=finite)
        for arg in args:
            try:
                return _coerce(value, arg, key, finite=finite)
            except ConfigError:
                pass
        raise ConfigError(f"{key}: {_show(value)} is not a valid {_type_name(tp)}")
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{key}: expected a list, got {_show(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            args = (args[0],) * len(value)
        elif len(args) != len(value):
            raise ConfigError(f"{key}: expected {len(args)} values, got {len(value)}")
        return tuple(
            _coerce(v, a, f"{key}[{i}]", finite=finite)
            for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            validate(value, context=key)
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(
                f"{key}: expected a table of {tp.__name__} settings, got {_show(value)}"
            )
        return from_mapping(tp, value, context=key)
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"{key}: expected true or false, got {_show(value)}")
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an integer, got {_show(value)}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key}: expected a number, got {_show(value)}")
        return _number(value, key, finite)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {_show(value)}")
        return value
    if tp is Any:
        return value
    raise ConfigError(f"{key}: unsupported setting type {_type_name(tp)}")


TAG = "rule"
"""The field that picks the member of the controller's tagged union of settings."""
TAGS = (TAG, "robot")
"""The fields that can pick the member of a tagged union (the controller's ``rule``, the
body's ``robot``): each member has that field with its own name as the one choice."""


@functools.cache
def union_tag(tp: Any) -> str | None:
    """The name of the field that picks the member of the tagged union ``tp``, else None."""
    if typing.get_origin(tp) not in (typing.Union, types.UnionType):
        return None
    names = set()
    for arg in typing.get_args(tp):
        if not dataclasses.is_dataclass(arg):
            return None
        fields = {f.name: f for f in dataclasses.fields(arg)}
        found = [t for t in TAGS if t in fields and fields[t].metadata.get("choices")]
        if len(found) != 1:
            return None
        names.add(found[0])
    return names.pop() if len(names) == 1 else None


@functools.cache
def tagged_union(tp: Any) -> dict[str, type] | None:
    """For a union of dataclasses that each have the same tag field (one of ``TAGS``)
    with one choice: {tag: class}; otherwise None."""
    tag = union_tag(tp)
    if tag is None:
        return None
    return {
        {f.name: f for f in dataclasses.fields(arg)}[tag].default: arg
        for arg in typing.get_args(tp)
    }


def _coerce_tagged(value: Any, tp: Any, key: str) -> Any:
    members = tagged_union(tp)
    name = union_tag(tp)
    if isinstance(value, tuple(members.values())):
        validate(value, context=key)
        return value
    if not isinstance(value, Mapping):
        raise ConfigError(f"{key}: expected a table of settings, got {_show(value)}")
    tag = value.get(name, next(iter(members)))
    _check_tag(tag, members, f"{key}.{name}")
    return from_mapping(members[tag], value, context=key)


def _check_tag(tag: Any, members: dict[str, type], key: str) -> None:
    # a tag read from TOML may be a list or a table, which a dict cannot look up
    if not isinstance(tag, str) or tag not in members:
        raise ConfigError(
            f"{key} = {_show(tag)} is not valid; choose one of: "
            + ", ".join(repr(t) for t in members)
        )


def validate(obj: Any, *, context: str = "") -> None:
    """Check every field of the dataclass instance ``obj`` against its type and range.

    Floats, also those in tuples, must be finite unless the field says ``finite=False``
    (:func:`param`); NaN is never valid. Nested settings (dataclass fields) are validated
    too, so a config is checked whole even where a nested class does not validate itself.

    Raises:
        ConfigError: naming the field, the offending value and what is valid.
    """
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        key = f"{context}.{f.name}" if context else f.name
        value = getattr(obj, f.name)
        coerced = _coerce(value, hints[f.name], key, finite=f.metadata.get("finite", True))
        if coerced is not value and not (isinstance(value, int | float) and coerced == value):
            object.__setattr__(obj, f.name, coerced)
        value = coerced
        meta = f.metadata
        choices = meta.get("choices")
        if choices is not None and value not in choices:
            valid = ", ".join(repr(c) for c in choices)
            raise ConfigError(f"{key} = {_show(value)} is not valid; choose one of: {valid}")
        if isinstance(value, int | float) and not isinstance(value, bool):
            for op, bound, ok in (
                (">=", meta.get("ge"), lambda v, b: v >= b),
                (">", meta.get("gt"), lambda v, b: v > b),
                ("<=", meta.get("le"), lambda v, b: v <= b),
                ("<", meta.get("lt"), lambda v, b: v < b),
            ):
                if bound is not None and not ok(value, bound):
                    raise ConfigError(
                        f"{key} = {_show(value)} is out of range; it must be {op} {bound}"
                    )


def field_names(cls: type) -> list[str]:
    """Names of the fields of the dataclass ``cls``, in order."""
    return [f.name for f in dataclasses.fields(cls)]


def _unknown(key: str, cls: type, context: str) -> ConfigError:
    where = f" in [{context}]" if context else ""
    valid = ", ".join(field_names(cls))
    return ConfigError(f"unknown setting {key!r}{where} of {cls.__name__}; valid keys: {valid}")


# A message that starts with a setting's name ("clip_c = -1 is out of range",
# "timestep must be > 0 s") gets the path in front of that name; any other gets "path: ".
_NAMES_A_SETTING = re.compile(r"[A-Za-z_]\w*(\.|\[|:| = | must | is )")


def _within(context: str, message: str) -> str:
    """The error ``message`` of a nested setting, with the path ``context`` to it."""
    if not context or message.startswith(tuple(context + c for c in ".[: ")):
        return message
    if _NAMES_A_SETTING.match(message):
        return f"{context}.{message}"
    return f"{context}: {message}"


def from_mapping(cls: type[T], mapping: Mapping[str, Any], *, context: str = "") -> T:
    """Build a ``cls`` instance from a mapping, rejecting unknown keys and bad values.

    Missing keys take their defaults. Nested dataclass fields take nested mappings.

    Raises:
        ConfigError: an unknown key, a missing required one or a bad value; the message
            names the setting by its path below ``context``.
    """
    if not isinstance(mapping, Mapping):
        where = context or cls.__name__
        raise ConfigError(f"{where}: expected a table of settings, got {_show(mapping)}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = _hints(cls)
    kwargs = {}
    for key, value in mapping.items():
        if key not in fields:
            raise _unknown(key, cls, context)
        path = f"{context}.{key}" if context else key
        kwargs[key] = _coerce(
            value, hints[key], path, finite=fields[key].metadata.get("finite", True)
        )
    missing = [
        name
        for name, f in fields.items()
        if f.init and name not in kwargs and f.default is _MISSING and f.default_factory is _MISSING
    ]
    if missing:
        where = f"{context}: " if context else ""
        raise ConfigError(
            f"{where}{cls.__name__} needs the setting(s) {', '.join(missing)}; "
            f"valid keys: {', '.join(fields)}"
        )
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(_within(context, str(exc))) from None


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
    """Parse a ``--set`` value as a TOML literal (``0.1``, ``true``, ``[1, 2]``), else a string.

    Text that holds more than that one value (a newline, then another key) is a string too.
    """
    try:
        doc = tomllib.loads(f"v = {text}")
    except (ValueError, RecursionError):
        # TOMLDecodeError is a ValueError, as is an integer of more than 4300 digits;
        # the parser recurses once per level of nested arrays
        return text
    return doc["v"] if doc.keys() == {"v"} else text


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
        name = head if head.isidentifier() else _show(head)  # '' or a newline: quoted
        raise ConfigError(f"{name}: unknown setting of {cls.__name__}; valid keys: {valid}")
    current = getattr(obj, head)
    hint = _hints(cls)[head]
    if rest and _is_settings_tuple(hint):
        # a tuple of settings (agents, events, obstacles): the next part is an index
        index, _, tail = rest.partition(".")
        if not current:
            raise ConfigError(
                f"{head}.{_show(index)[1:-1]}: {head} has no entries; set the whole list "
                f"instead ({head} = [{{...}}, ...])"
            )
        # isdigit() alone takes '²', which int() refuses
        if not (index.isascii() and index.isdigit() and int(index) < len(current)):
            raise ConfigError(
                f"{head}.{_show(index)[1:-1]}: {head} has {len(current)} entries, valid "
                f"indices 0-{len(current) - 1}"
            )
        if not tail:
            raise ConfigError(f"{head}.{index}: name a setting of the entry after the index")
        i = int(index)
        try:
            item = replace_path(current[i], tail, value)
        except ConfigError as exc:
            raise ConfigError(_within(f"{head}.{i}", str(exc))) from None
        return dataclasses.replace(obj, **{head: (*current[:i], item, *current[i + 1 :])})
    members = tagged_union(hint)
    tag = union_tag(hint)
    if members and rest == tag:
        # a new rule (or body): its own settings, at their defaults
        _check_tag(value, members, f"{head}.{tag}")
        new = current if getattr(current, tag) == value else members[value]()
        return dataclasses.replace(obj, **{head: new})
    if rest:
        if not dataclasses.is_dataclass(current):
            raise ConfigError(f"{head!r} of {cls.__name__} has no sub-settings (got {path!r})")
        try:
            new = replace_path(current, rest, value)
        except ConfigError as exc:
            raise ConfigError(_within(head, str(exc))) from None
    else:
        field = next(f for f in dataclasses.fields(cls) if f.name == head)
        new = _coerce(value, hint, head, finite=field.metadata.get("finite", True))
    return dataclasses.replace(obj, **{head: new})


def _is_settings_tuple(tp: Any) -> bool:
    """True for ``tuple[SomeSettings, ...]`` (agents, events, obstacles)."""
    args = typing.get_args(tp)
    return typing.get_origin(tp) is tuple and bool(args) and dataclasses.is_dataclass(args[0])


def describe(cls: type) -> list[tuple[str, str, Any, str]]:
    """(name, type, default, description) of every field of ``cls``, for help texts."""
    hints = _hints(cls)
    rows = []
    for f in dataclasses.fields(cls):
        default = f.default if f.default is not _MISSING else "(computed)"
        rows.append((f.name, _type_name(hints[f.name]), default, f.metadata.get("help", "")))
    return rows
