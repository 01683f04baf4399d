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
    from homeokinesis.experiment.config import scenario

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
    from homeokinesis.robots.world import WorldConfig

    assert from_mapping(WorldConfig, {"offscreen_size": [640, 480]}).offscreen_size == (640, 480)
    with pytest.raises(ConfigError, match=r"offscreen_size\[1\]"):
        from_mapping(WorldConfig, {"offscreen_size": [640, 480.5]})
    with pytest.raises(ConfigError, match="expected 2 values"):
        from_mapping(WorldConfig, {"offscreen_size": [640]})
