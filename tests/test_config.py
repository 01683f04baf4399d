"""Validated configuration: unknown keys and bad values are errors, never ignored."""

import pytest

from homeokinesis.config import describe, from_mapping, parse_value, replace_path, to_mapping
from homeokinesis.controllers import HomeokineticConfig
from homeokinesis.errors import ConfigError
from homeokinesis.wiring import NoiseConfig, WiringConfig


def test_round_trip_through_a_mapping():
    cfg = HomeokineticConfig(eps_c=0.2, init="diagonal")
    assert from_mapping(HomeokineticConfig, to_mapping(cfg)) == cfg


def test_unknown_key_lists_the_valid_ones():
    with pytest.raises(ConfigError) as exc:
        from_mapping(HomeokineticConfig, {"epsc": 0.1})
    assert "'epsc'" in str(exc.value) and "eps_c" in str(exc.value)


def test_ill_typed_values_are_rejected():
    with pytest.raises(ConfigError, match="s4delay"):
        from_mapping(HomeokineticConfig, {"s4delay": "2"})
    with pytest.raises(ConfigError, match="model_bias"):
        from_mapping(HomeokineticConfig, {"model_bias": 1})
    assert from_mapping(HomeokineticConfig, {"eps_c": 1}).eps_c == 1.0  # int -> float is lossless


def test_nested_paths_and_set_values():
    cfg = WiringConfig()
    cfg2 = replace_path(cfg, "sensor_noise.strength", parse_value("0.2"))
    assert cfg2.sensor_noise.strength == 0.2 and cfg.sensor_noise.strength == 0.1
    with pytest.raises(ConfigError, match="sensor_noise.*valid keys: kind, strength, tau"):
        replace_path(cfg, "sensor_noise.strenght", 0.1)
    with pytest.raises(ConfigError, match="coloured-uniform"):
        replace_path(cfg, "motor_noise.kind", "pink")
    nested = from_mapping(WiringConfig, {"motor_noise": {"kind": "white-normal"}})
    assert nested.motor_noise == NoiseConfig(kind="white-normal")


def test_an_index_part_sets_one_entry_of_a_tuple_of_settings():
    from homeokinesis.run.config import scenario

    cfg = scenario("stamper")
    moved = replace_path(cfg, "events.0.pos", parse_value("[3.8, 3.7]"))
    assert moved.events[0].pos == (3.8, 3.7)
    assert moved.events[1] == cfg.events[1] and cfg.events[0].pos != (3.8, 3.7)
    wall = replace_path(cfg, "world.obstacles.1.size", [0.1, 0.2, 0.3])
    assert wall.world.obstacles[1].size == (0.1, 0.2, 0.3)
    assert wall.world.obstacles[0] == cfg.world.obstacles[0]
    for path, match in [
        ("events.2.pos", "events has 2 entries, valid indices 0-1"),
        ("events.first.pos", "valid indices 0-1"),
        ("events.0", "name a setting of the entry"),
        ("events.0.when", "valid keys: step, kind"),
        ("events.1.kind", "choices|one of"),
    ]:
        with pytest.raises(ConfigError, match=match):
            replace_path(cfg, path, "jump" if path.endswith("kind") else 1)


def test_parse_value_reads_toml_literals():
    assert parse_value("0.5") == 0.5
    assert parse_value("true") is True
    assert parse_value("[1, 2]") == [1, 2]
    assert parse_value("diagonal") == "diagonal"


def test_every_setting_is_described():
    for name, _type, _default, text in describe(HomeokineticConfig):
        assert text, f"{name} has no description"


def test_fixed_length_tuples_are_checked_element_by_element():
    from homeokinesis.worlds.arena import WorldConfig

    assert from_mapping(WorldConfig, {"offscreen_size": [640, 480]}).offscreen_size == (640, 480)
    with pytest.raises(ConfigError, match=r"offscreen_size\[1\]"):
        from_mapping(WorldConfig, {"offscreen_size": [640, 480.5]})
    with pytest.raises(ConfigError, match="expected 2 values"):
        from_mapping(WorldConfig, {"offscreen_size": [640]})


# ---- every float is finite (issue 10) -------------------------------------------------

NON_FINITE_TEXTS = ["inf", "-inf", "+inf", "nan", "1e309", "-1e309"]


@pytest.mark.parametrize("text", NON_FINITE_TEXTS)
@pytest.mark.parametrize(
    "key",
    [
        "controller.clip_c",
        "control_interval",
        "world.gravity",
        "world.floor_half_size",
        "world.cage_half_size",  # optional
        "body.start_yaw",
        "snake.max_speed",  # the robot's name for body
        "wiring.sensor_noise.strength",
        "agents.0.yaw",  # optional
    ],
)
def test_a_set_float_must_be_finite(key, text):
    from homeokinesis.run.config import build_config

    with pytest.raises(ConfigError) as exc:
        build_config("snake", settings=[(key, text)])
    message = str(exc.value)
    name = key.replace("snake.", "body.")
    assert message.startswith(f"{name} = "), message
    assert "must be a finite number" in message and "\n" not in message


@pytest.mark.parametrize("text", NON_FINITE_TEXTS)
@pytest.mark.parametrize(
    "key, value, name",
    [
        ("events.0.pos", "[3.0, {}]", "events.0.pos[1]"),
        ("world.obstacles.1.size", "[0.1, {}, 0.1]", "world.obstacles.1.size[1]"),
        ("body.start_pos", "[{}, 0.0]", "body.start_pos[0]"),
        ("events", '[{{kind = "set_param", target = "eps_c", value = {}}}]', "events[0].value"),
    ],
)
def test_a_float_inside_a_list_must_be_finite(key, value, name, text):
    from homeokinesis.run.config import build_config

    with pytest.raises(ConfigError) as exc:
        build_config("stamper", settings=[(key, value.format(text))])
    assert str(exc.value).startswith(f"{name} = ") and "must be a finite number" in str(exc.value)


@pytest.mark.parametrize("text", NON_FINITE_TEXTS)
def test_a_config_file_float_must_be_finite(text, tmp_path):
    from homeokinesis.run.config import RunConfig, build_config
    from homeokinesis.storage.tomlfile import load_config_file

    docs = {
        "control_interval": f"control_interval = {text}\n",
        "controller.clip_c": f"[controller]\nclip_c = {text}\n",
        "events[0].pos[2]": (
            f'[[events]]\nkind = "add_obstacle"\ntarget = "b"\npos = [0, 0, {text}]\n'
        ),
        "world.obstacles[0].size[0]": (
            f'[[world.obstacles]]\nname = "b"\npos = [0, 0, 0]\nsize = [{text}, 1, 1]\n'
        ),
    }
    for name, doc in docs.items():
        path = tmp_path / "c.toml"
        path.write_text(doc)
        for make in (
            lambda: from_mapping(RunConfig, load_config_file(path)),
            lambda: build_config("snake", file=load_config_file(path)),
        ):
            with pytest.raises(ConfigError) as exc:
                make()
            message = str(exc.value)
            assert message.startswith(f"{name} = ") and "must be a finite number" in message


def test_a_float_built_in_python_must_be_finite_too():
    import math

    from homeokinesis.run.config import Event, RunConfig
    from homeokinesis.worlds.arena import WorldConfig

    # WorldConfig checks some of its floats itself; RunConfig's validation covers the rest
    with pytest.raises(ConfigError, match=r"^world\.floor_half_size = inf: it must be a finite"):
        RunConfig(world=WorldConfig(floor_half_size=math.inf))
    with pytest.raises(ConfigError, match=r"^pos\[1\] = -inf"):
        Event(target="eps_c", pos=(0.0, -math.inf))
    with pytest.raises(ConfigError, match=r"^eps_c = nan: it must be a finite number"):
        HomeokineticConfig(eps_c=math.nan)


def test_an_integer_too_large_for_a_float_is_a_config_error():
    with pytest.raises(ConfigError, match="eps_c = 1000.*too large for a float"):
        from_mapping(HomeokineticConfig, {"eps_c": 10**400})


def test_a_setting_may_allow_infinity_where_it_says_so():
    import math
    from dataclasses import dataclass

    from homeokinesis.config import param, validate

    @dataclass(frozen=True)
    class Limits:
        high: float = param(math.inf, "upper limit; inf: none", finite=False)
        low: float = param(0.0, "lower limit")
        span: tuple[float, ...] = param((), "limits per channel; inf: none", finite=False)

        def __post_init__(self) -> None:
            validate(self)

    assert Limits().high == math.inf
    assert from_mapping(Limits, {"high": -math.inf, "span": [1.0, math.inf]}).span[1] == math.inf
    assert replace_path(Limits(), "high", 1e309).high == math.inf
    with pytest.raises(ConfigError, match="high = nan"):
        from_mapping(Limits, {"high": math.nan})
    with pytest.raises(ConfigError, match="low = inf"):
        from_mapping(Limits, {"low": math.inf})


# ---- other bad values are ConfigErrors that name the setting (issue 12) --------------


def test_a_tag_that_is_a_list_or_a_table_is_not_valid():
    from homeokinesis.run.config import RunConfig, scenario

    for doc, key in [
        ({"controller": {"rule": [1]}}, "controller.rule"),
        ({"controller": {"rule": {}}}, "controller.rule"),
        ({"body": {"robot": ["snake"]}}, "body.robot"),
    ]:
        with pytest.raises(ConfigError, match=rf"^{key} = .* is not valid; choose one of"):
            from_mapping(RunConfig, doc)
    with pytest.raises(ConfigError, match=r"^controller\.rule = \['sox'\] is not valid"):
        replace_path(scenario("snake"), "controller.rule", ["sox"])


def test_an_index_must_be_a_plain_number_of_an_entry():
    from homeokinesis.run.config import scenario

    with pytest.raises(ConfigError, match="valid indices 0-1"):
        replace_path(scenario("stamper"), "events.².pos", [1.0, 2.0])
    with pytest.raises(ConfigError, match="events has no entries; set the whole list"):
        replace_path(scenario("snake"), "events.0.step", 1)


def test_a_missing_required_setting_is_named():
    from homeokinesis.worlds.arena import WorldConfig

    with pytest.raises(
        ConfigError, match=r"^obstacles\[0\]: Obstacle needs the setting\(s\) pos, size"
    ):
        from_mapping(WorldConfig, {"obstacles": [{"name": "box"}]})


def test_errors_of_nested_settings_carry_their_path():
    from homeokinesis.run.config import RunConfig

    with pytest.raises(ConfigError, match=r"^controller\.clip_c = -1\.0 is out of range"):
        from_mapping(RunConfig, {"controller": {"clip_c": -1}})
    with pytest.raises(ConfigError, match=r"^world\.timestep must be > 0"):
        from_mapping(RunConfig, {"world": {"timestep": 0}})
    with pytest.raises(
        ConfigError, match=r"^events\[0\]: event move_body at step 0 needs an agent"
    ):
        from_mapping(RunConfig, {"events": [{"kind": "move_body"}]})


def test_messages_are_one_short_line():
    from homeokinesis.run.config import scenario

    with pytest.raises(ConfigError) as exc:
        from_mapping(HomeokineticConfig, {"eps_c": "x" * 1000})
    assert len(str(exc.value)) < 120
    with pytest.raises(ConfigError) as exc:
        replace_path(scenario("snake"), "\n", 1)
    assert "\n" not in str(exc.value) and "'\\n': unknown setting" in str(exc.value)


def test_parse_value_takes_one_value_or_the_text():
    assert parse_value("1\nx = 2") == "1\nx = 2"
    assert parse_value("9" * 5000) == "9" * 5000  # beyond Python's 4300 digits
    assert parse_value("[" * 3000) == "[" * 3000  # deeper than the parser recurses
    assert parse_value("1e309") == float("inf")  # then refused by the setting


# ---- config.toml: written by tomli-w, read back exactly (issue 10) --------------------


def _scenario_rules() -> list[tuple[str, str | None]]:
    from homeokinesis.run.config import SCENARIOS

    return [(name, rule) for name in SCENARIOS for rule in (None, "sox", "dep")]


@pytest.mark.parametrize("name, rule", _scenario_rules())
def test_every_scenario_reads_back_from_its_toml(name, rule, tmp_path):
    import tomllib

    from homeokinesis.run.config import RunConfig, scenario
    from homeokinesis.storage.tomlfile import load_config_file, to_toml

    cfg = scenario(name, rule=rule)
    text = to_toml(to_mapping(cfg))
    assert from_mapping(RunConfig, tomllib.loads(text)) == cfg
    (tmp_path / "config.toml").write_text(text, encoding="utf-8")
    assert from_mapping(RunConfig, load_config_file(tmp_path / "config.toml")) == cfg


def test_toml_leaves_none_out_and_keeps_every_number_exactly():
    import math
    import tomllib

    from homeokinesis.storage.tomlfile import to_toml

    numbers = {
        "small": 1e-05,
        "sum": 0.1 + 0.2,
        "tiny": 5e-324,
        "huge": 1.7976931348623157e308,
        "negative_zero": -0.0,
        "int": 2**63 + 1,
        "negative": -(2**70),
    }
    mapping = {
        "unset": None,
        **numbers,
        "text": 'a "quoted" \\ line\nand \t tab, ü, \x7f',
        "empty": [],
        "pair": (1.5, 2),
        "table": {"unset": None, "deep": {"x": 1}},
        "items": [{"name": "a", "unset": None, "pos": [0.0, 1.0]}, {"name": "b"}],
    }
    back = tomllib.loads(to_toml(mapping))
    assert "unset" not in back and "unset" not in back["table"] and "unset" not in back["items"][0]
    for key, value in numbers.items():
        assert back[key] == value and type(back[key]) is type(value), key
    assert math.copysign(1.0, back["negative_zero"]) == -1.0
    assert back["text"] == mapping["text"] and back["empty"] == [] and back["pair"] == [1.5, 2]
    assert back["table"] == {"deep": {"x": 1}}
    assert back["items"] == [{"name": "a", "pos": [0.0, 1.0]}, {"name": "b"}]


# ---- config files that cannot be read give one line naming the file (issue 10) --------


def _load_error(path) -> str:
    from homeokinesis.storage.tomlfile import load_config_file

    with pytest.raises(ConfigError) as exc:
        load_config_file(path)
    message = str(exc.value)
    assert str(path) in message and "\n" not in message, message
    return message


def test_a_config_file_that_is_not_there_or_a_directory(tmp_path):
    assert "does not exist" in _load_error(tmp_path / "nope.toml")
    assert "is a directory" in _load_error(tmp_path)


def test_a_config_file_that_is_binary_or_not_utf8(tmp_path):
    binary = tmp_path / "run.parquet"
    binary.write_bytes(b"PAR1\x00\x15\x04" + bytes(range(256)))
    assert "is a binary file" in _load_error(binary)
    latin = tmp_path / "latin.toml"
    latin.write_bytes('scenario = "café"\n'.encode("latin-1"))
    assert "is not UTF-8 text (byte 0xe9 at offset 15)" in _load_error(latin)


def test_a_config_file_that_cannot_be_read(tmp_path, monkeypatch):
    import os
    from pathlib import Path

    path = tmp_path / "secret.toml"
    path.write_text("seed = 1\n")
    path.chmod(0)
    if os.access(path, os.R_OK):  # root reads any file: make the read fail as it would

        def refuse(self):
            raise PermissionError(13, "Permission denied", str(self))

        monkeypatch.setattr(Path, "read_bytes", refuse)
    try:
        assert "cannot be read: permission denied" in _load_error(path)
    finally:
        path.chmod(0o644)


@pytest.mark.parametrize(
    "text, reason",
    [
        ("seed = = 1\n", "line 1"),
        ("[controller\neps_c = 0.1\n", "line 1"),
        ("seed = 1\nseed = 2\n", "line 2"),
        ("steps = " + "9" * 5000 + "\n", "4300 digits"),
        ("x = " + "[" * 5000 + "]" * 5000 + "\n", "RecursionError|recursion"),
    ],
)
def test_a_config_file_that_is_not_valid_toml(text, reason, tmp_path):
    import re

    path = tmp_path / "bad.toml"
    path.write_text(text)
    message = _load_error(path)
    assert "is not valid TOML" in message and re.search(reason, message), message
