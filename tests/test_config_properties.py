"""Property tests of the settings (issue 12): whatever a config file or ``--set`` holds, the
answer is a valid RunConfig or a ConfigError, never another exception.

The documents are drawn from the real settings (every dotted path of RunConfig, its rules'
and bodies' settings) with values that are valid, near the valid ones or of any TOML type,
mixed with unknown keys; they are written with tomli-w and read with tomllib, so they are
real TOML documents.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
import tomllib
import traceback
import types
import typing
from pathlib import Path
from typing import Any

import pytest
import tomli_w
from hypothesis import HealthCheck, given, reject, settings
from hypothesis import strategies as st

from homeokinesis.config import field_names, from_mapping, tagged_union, to_mapping
from homeokinesis.errors import ConfigError
from homeokinesis.run.config import RunConfig, build_config
from homeokinesis.storage.tomlfile import load_config_file, to_toml

# each test well under 5 s; no example database in the source tree
FAST = settings(
    max_examples=100,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)

# Exceptions raised outside config.py by inputs that reach other modules, known and not
# yet fixed, as (exception type, file, function); empty: every one found was fixed, and
# its reproducer is among the tests at the end.
KNOWN_OUTSIDE: set[tuple[type, str, str]] = set()


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _members(tp: Any) -> dict[str, tuple[str, type]]:
    """{tag value: (tag field, class)} of a tagged union, else {}."""
    out = {}
    for value, cls in (tagged_union(tp) or {}).items():
        tag = next(f.name for f in dataclasses.fields(cls) if f.metadata.get("choices") == (value,))
        out[value] = (tag, cls)
    return out


def _settings_tuple(tp: Any) -> type | None:
    args = typing.get_args(tp)
    if typing.get_origin(tp) is tuple and args and dataclasses.is_dataclass(args[0]):
        return args[0]
    return None


def _optional(tp: Any) -> Any:
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if typing.get_origin(tp) in (typing.Union, types.UnionType) and len(args) == 1:
        return args[0]
    return tp


def dotted_paths(cls: type, prefix: str = "") -> list[str]:
    """Every dotted path to a setting of ``cls`` (an index 0 into tuples of settings)."""
    out = []
    for f in dataclasses.fields(cls):
        tp = _optional(_hints(cls)[f.name])
        path = f"{prefix}{f.name}"
        out.append(path)
        if dataclasses.is_dataclass(tp):
            out += dotted_paths(tp, f"{path}.")
        for tag, member in _members(tp).values():
            out += [p for p in dotted_paths(member, f"{path}.") if p != f"{path}.{tag}"]
        if (item := _settings_tuple(tp)) is not None:
            out += dotted_paths(item, f"{path}.0.")
    return sorted(set(out))


PATHS = dotted_paths(RunConfig)
JUNK_KEYS = st.sampled_from(["", "x", "Seed", "controller.eps_c", "0", "rule", "robot", "ü"])
KEYS = st.text(max_size=8) | JUNK_KEYS

NON_FINITE = st.sampled_from([math.inf, -math.inf, math.nan, 10**400, -(10**400)])
SPECIAL_NUMBERS = NON_FINITE | st.sampled_from(
    [0.0, -0.0, 1e-05, 1e308, -1e308, 5e-324, 1e-300, 0, -1, 2**63, 2**64]
)
SCALARS = st.one_of(
    st.booleans(),
    st.integers(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(),
    SPECIAL_NUMBERS,
    st.text(max_size=12),
    st.dates(),
    st.datetimes(),
    st.datetimes(timezones=st.sampled_from([dt.UTC])),
    st.times(),
)
TOML_VALUES = st.recursive(
    SCALARS,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(KEYS, inner, max_size=3),
    max_leaves=8,
)


def _number(f: dataclasses.Field, tp: Any) -> st.SearchStrategy:
    """Numbers in (or at the edges of) the field's range, of the field's type."""
    meta = f.metadata
    lo = meta.get("ge") if meta.get("ge") is not None else meta.get("gt")
    hi = meta.get("le") if meta.get("le") is not None else meta.get("lt")
    if tp is int:
        lo = -5 if lo is None else int(lo)
        return st.integers(lo, lo + 10_000 if hi is None else max(lo, int(hi)))
    lo = -1e3 if lo is None else lo
    hi = lo + 1e3 if hi is None else hi
    edges = [v for v in (meta.get("ge"), meta.get("gt"), meta.get("le"), meta.get("lt")) if v]
    return st.floats(lo, hi, allow_nan=False) | st.sampled_from([*edges, 0.0, 1.0])


def value_for(tp: Any, f: dataclasses.Field | None, depth: int) -> st.SearchStrategy:
    """A value for a setting of type ``tp``: mostly one of its type, else a near miss (an
    infinite float, a bad tag, ...) or any value."""
    tp = _optional(tp)
    meta = f.metadata if f is not None else {}
    near = TOML_VALUES
    if meta.get("choices"):
        own = st.sampled_from(meta["choices"])
    elif members := _members(tp):
        own = st.sampled_from(sorted(members)).flatmap(
            lambda v: table(members[v][1], depth + 1, fixed={members[v][0]: v})
        )
        tag = next(iter(members.values()))[0]
        near = st.fixed_dictionaries({tag: TOML_VALUES})
    elif dataclasses.is_dataclass(tp):
        own = table(tp, depth + 1)
    elif (item := _settings_tuple(tp)) is not None:
        own = st.lists(table(item, depth + 1), max_size=3)
        near = st.lists(TOML_VALUES, min_size=1, max_size=2)
    elif typing.get_origin(tp) is tuple:
        args = typing.get_args(tp)
        n = len(args) if args[-1] is not Ellipsis else 2
        own = st.lists(value_for(args[0], None, depth), min_size=n, max_size=n)
        near = st.lists(value_for(args[0], None, depth), max_size=n + 1)
    elif tp is bool:
        own = st.booleans()
        near = st.sampled_from([0, 1, "true"])
    elif tp is int:
        own = _number(f, tp) if f is not None else st.integers(-10, 10)
        near = st.sampled_from([1.0, 0.5, math.inf, 2**63, 10**400, -(10**400)])
    elif tp is float:
        own = _number(f, tp) if f is not None else st.floats(-10, 10) | st.integers(-10, 10)
        near = NON_FINITE
    elif tp is str:
        default = f.default if f is not None and isinstance(f.default, str) else "x"
        own = st.sampled_from([default, "", "snake0", "a/b"]) | st.text(max_size=10)
        near = st.sampled_from([0, 1.5, True, [], {}])
    else:
        own = TOML_VALUES
    # mostly values of the setting's own type, so that many documents are valid and the
    # checks of every nested class are reached
    return st.one_of(*[own] * 5, near, near, TOML_VALUES)


@st.composite
def table(draw, cls: type, depth: int = 0, fixed: dict[str, Any] | None = None) -> dict:
    """A table of ``cls``'s settings: a few real keys, now and then an unknown one."""
    fields = [f for f in dataclasses.fields(cls) if f.name not in (fixed or {})]
    chosen = draw(st.lists(st.sampled_from(fields), max_size=4 if depth == 0 else 3, unique=True))
    out = dict(fixed or {})
    for f in chosen:
        out[f.name] = draw(value_for(_hints(cls)[f.name], f, depth))
    if draw(st.integers(0, 15)) == 7:  # not 0, which hypothesis draws often
        out[draw(KEYS)] = draw(TOML_VALUES)
    return out


def _outside(exc: BaseException) -> bool:
    """True if ``exc`` is a known exception of a module other than config.py."""
    last = traceback.extract_tb(exc.__traceback__)[-1]
    for frame in reversed(traceback.extract_tb(exc.__traceback__)):
        if "homeokinesis" in frame.filename:
            last = frame
            break
    where = Path(last.filename).as_posix()
    return any(
        isinstance(exc, kind) and where.endswith(file) and last.name == func
        for kind, file, func in KNOWN_OUTSIDE
    )


def _check(make) -> None:
    try:
        cfg = make()
    except ConfigError as exc:
        assert "\n" not in str(exc) or _outside(exc), f"a multi-line message: {exc}"
        return
    except Exception as exc:
        if _outside(exc):
            reject()
        raise
    assert isinstance(cfg, RunConfig)
    assert all(math.isfinite(x) for x in _floats(to_mapping(cfg))), cfg
    # and the run directory's config.toml holds it exactly
    assert from_mapping(RunConfig, tomllib.loads(to_toml(to_mapping(cfg)))) == cfg


def _floats(v: Any) -> list[float]:
    if isinstance(v, dict):
        return [x for item in v.values() for x in _floats(item)]
    if isinstance(v, list):
        return [x for item in v for x in _floats(item)]
    return [v] if isinstance(v, float) else []


@FAST
@given(doc=table(RunConfig))
def test_a_toml_document_gives_a_config_or_a_config_error(doc):
    text = tomli_w.dumps(doc)  # a real document: tomli-w writes it, tomllib reads it
    _check(lambda: from_mapping(RunConfig, tomllib.loads(text)))


@settings(FAST, max_examples=60)
@given(doc=table(RunConfig), old=st.sampled_from([None, "snake", "stamper", "model", "x"]))
def test_a_config_file_on_a_scenario_gives_a_config_or_a_config_error(doc, old):
    if old is not None:  # the form before body was a table: robot = ..., [snake]
        doc = {**doc, "robot": old, old: doc.pop("body", {})}
    text = tomli_w.dumps(doc)
    _check(lambda: build_config("stamper", file=tomllib.loads(text)))


def _value_text(value: Any) -> str:
    return tomli_w.dumps({"v": value}).removeprefix("v = ").strip()


# a body's settings are also ROBOT.* (snake.kp in a snake run)
ALIASES = [
    p.replace("body.", f"{robot}.", 1)
    for robot in _members(_hints(RunConfig)["body"])
    for p in PATHS
    if p.startswith("body.")
]
KEY_TEXTS = st.one_of(
    st.sampled_from(PATHS),
    st.sampled_from(ALIASES),
    st.tuples(st.sampled_from(PATHS + ALIASES), st.text(".\n 0²x", max_size=3)).map("".join),
    st.sampled_from(PATHS).map(lambda p: p.replace(".0.", ".1.")),
    st.sampled_from(PATHS).map(lambda p: p.replace(".0.", ".².")),
    st.sampled_from(PATHS).map(lambda p: p + ".x"),
    st.sampled_from(PATHS).map(lambda p: p.rpartition(".")[0] + "." if "." in p else p + "."),
    KEYS,
)
VALUE_TEXTS = st.one_of(
    st.sampled_from(
        [
            *("inf", "-inf", "+inf", "nan", "1e309", "-1e309", "1e-05", "0", "-1", "1_000"),
            *("0x10", "true", "[]", "[1, 2]", "[inf, 0]", "{}", "{ a = 1 }", '"x"', "'x'"),
            *("1979-05-27", "sox", "dep", "homeokinetic", "[[[]]]", "1\nx = 2"),
            *("[" * 2000, "9" * 5000),
        ]
    ),
    TOML_VALUES.map(_value_text),
    st.text(max_size=12),
)


@settings(FAST, max_examples=300)
@given(pairs=st.lists(st.tuples(KEY_TEXTS, VALUE_TEXTS), max_size=4))
def test_set_pairs_give_a_config_or_a_config_error(pairs):
    _check(lambda: build_config("snake", settings=pairs))


@settings(FAST, max_examples=200)
@given(
    data=st.one_of(
        st.binary(max_size=40),
        TOML_VALUES.map(lambda v: tomli_w.dumps({"v": v}).encode()),
        st.text(max_size=40).map(lambda t: t.encode("utf-8", "surrogatepass")),
    )
)
def test_any_file_gives_a_mapping_or_a_config_error(data, tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "config.toml"
    path.write_bytes(data)
    try:
        doc = load_config_file(path)
    except ConfigError as exc:
        assert str(path) in str(exc) and "\n" not in str(exc)
    else:
        assert isinstance(doc, dict)


def test_the_paths_cover_every_setting():
    assert {
        "controller.eps_c",
        "controller.sense",
        "events.0.pos",
        "world.obstacles.0.size",
    } <= set(PATHS)
    assert set(field_names(RunConfig)) <= set(PATHS)


# ---- found by the tests above, outside config.py (now fixed there) -------------------


def test_a_huge_control_interval_ratio_is_a_config_error():
    with pytest.raises(ConfigError):
        from_mapping(RunConfig, {"control_interval": 1e300, "world": {"timestep": 1e-10}})


def test_a_list_as_the_rule_is_a_config_error():
    with pytest.raises(ConfigError):
        build_config("snake", settings=[("controller.rule", "[1]")])


def test_a_newline_in_a_key_gives_a_one_line_message():
    with pytest.raises(ConfigError) as exc:
        build_config("snake", settings=[("stamper.kp\n", "1")])
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("path", ["a\0b.xml", "a" * 5000 + ".xml", "~nosuchuser/a.xml"])
def test_an_odd_model_path_is_a_config_error(path):
    with pytest.raises(ConfigError):
        from_mapping(RunConfig, {"body": {"robot": "model", "path": path}})
