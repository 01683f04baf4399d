"""Tests of the world builder: scenery, naming, XML round trip, warnings."""

from __future__ import annotations

import pathlib

import mujoco
import numpy as np
import pytest

from homeokinesis.errors import ConfigError, ModelError
from homeokinesis.robots.snake import Snake, SnakeConfig
from homeokinesis.worlds.arena import (
    Obstacle,
    WorldConfig,
    build_world,
    check_no_warnings,
    model_xml,
)

_NAMED = {
    "body": (mujoco.mjtObj.mjOBJ_BODY, "nbody"),
    "joint": (mujoco.mjtObj.mjOBJ_JOINT, "njnt"),
    "geom": (mujoco.mjtObj.mjOBJ_GEOM, "ngeom"),
    "actuator": (mujoco.mjtObj.mjOBJ_ACTUATOR, "nu"),
    "sensor": (mujoco.mjtObj.mjOBJ_SENSOR, "nsensor"),
    "light": (mujoco.mjtObj.mjOBJ_LIGHT, "nlight"),
    "camera": (mujoco.mjtObj.mjOBJ_CAMERA, "ncam"),
}


def two_snakes_in_cage() -> tuple[list[Snake], mujoco.MjSpec, mujoco.MjModel]:
    snakes = [
        Snake(SnakeConfig(start_pos=(0.0, -2.0)), prefix="snake0"),
        Snake(SnakeConfig(start_pos=(0.0, 2.0), start_yaw=np.pi), prefix="snake1"),
    ]
    config = WorldConfig(
        cage_half_size=5.0,
        obstacles=(Obstacle(name="block", pos=(3.0, 0.0, 0.25), size=(0.5, 0.5, 0.25)),),
    )
    spec, model = build_world(snakes, config)
    return snakes, spec, model


def element_names(model: mujoco.MjModel, kind: str) -> list[str]:
    obj, count = _NAMED[kind]
    start = 1 if kind == "body" else 0  # body 0 is MuJoCo's unnamed world body
    return [mujoco.mj_id2name(model, obj, i) for i in range(start, getattr(model, count))]


def test_empty_world_has_named_floor_lights_and_camera() -> None:
    _, model = build_world([], WorldConfig(floor_friction=0.7))
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    assert floor >= 0
    assert model.geom_type[floor] == mujoco.mjtGeom.mjGEOM_PLANE
    assert model.geom_friction[floor, 0] == pytest.approx(0.7)
    assert model.nlight >= 1
    assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "track") >= 0
    assert model.opt.timestep == pytest.approx(0.002)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    np.testing.assert_allclose(model.opt.gravity, [0.0, 0.0, -9.81])


def test_floor_contact_settings_are_applied() -> None:
    config = WorldConfig(
        floor_condim=6, floor_torsional_friction=0.03, floor_rolling_friction=0.002
    )
    _, model = build_world([], config)
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    assert model.geom_condim[floor] == 6
    np.testing.assert_allclose(model.geom_friction[floor], [1.0, 0.03, 0.002])
    assert model.geom_priority[floor] == 1  # so these hold in every robot-floor contact


def test_options_are_applied() -> None:
    config = WorldConfig(
        timestep=0.002, gravity=-1.0, integrator="euler", textures=False, tracking_camera=False
    )
    _, model = build_world([], config)
    assert model.opt.timestep == pytest.approx(0.002)
    assert model.opt.gravity[2] == pytest.approx(-1.0)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert model.ntex == 0
    assert model.ncam == 0


def test_cage_inner_faces_are_at_half_size() -> None:
    half, thickness, height = 4.0, 0.3, 1.2
    config = WorldConfig(cage_half_size=half, wall_thickness=thickness, wall_height=height)
    _, model = build_world([], config)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    for name, axis, sign in [
        ("wall_px", 0, 1),
        ("wall_nx", 0, -1),
        ("wall_py", 1, 1),
        ("wall_ny", 1, -1),
    ]:
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        assert g >= 0, name
        inner = data.geom_xpos[g, axis] - sign * model.geom_size[g, axis]
        assert inner == pytest.approx(sign * half)
        assert model.geom_size[g, axis] == pytest.approx(thickness / 2)
        assert model.geom_size[g, 2] == pytest.approx(height / 2)
        assert data.geom_xpos[g, 2] == pytest.approx(height / 2)


def test_obstacles_are_placed_boxes() -> None:
    obstacle = Obstacle(name="rock", pos=(1.0, 2.0, 0.3), size=(0.4, 0.2, 0.3))
    _, model = build_world([], WorldConfig(obstacles=(obstacle,)))
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "rock")
    assert model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
    np.testing.assert_allclose(model.geom_pos[g], obstacle.pos)
    np.testing.assert_allclose(model.geom_size[g], obstacle.size)


def test_obstacle_yaw_turns_the_box_about_the_vertical() -> None:
    obstacle = Obstacle(name="wall", pos=(0.0, 0.0, 0.3), size=(1.0, 0.05, 0.3), yaw=np.pi / 2)
    _, model = build_world([], WorldConfig(obstacles=(obstacle,)))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "wall")
    long_axis = data.geom_xmat[g].reshape(3, 3)[:, 0]  # the box's x axis in the world
    np.testing.assert_allclose(long_axis, [0.0, 1.0, 0.0], atol=1e-12)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"timestep": 0.0},
        {"integrator": "leapfrog"},
        {"floor_friction": -1.0},
        {"floor_condim": 2},
        {"floor_torsional_friction": -0.01},
        {"floor_rolling_friction": float("nan")},
        {"cage_half_size": 0.0},
        {"wall_height": 0.0},
        {"wall_thickness": -0.1},
        {"obstacles": (Obstacle("a", (0, 0, 0), (1, 1, 1)), Obstacle("a", (2, 0, 0), (1, 1, 1)))},
    ],
)
def test_invalid_config_raises(kwargs: dict) -> None:
    with pytest.raises(ConfigError):
        WorldConfig(**kwargs)


def test_invalid_obstacle_raises() -> None:
    with pytest.raises(ConfigError, match="size"):
        Obstacle(name="flat", pos=(0.0, 0.0, 0.0), size=(1.0, 1.0, 0.0))


def test_duplicate_robot_prefix_raises() -> None:
    with pytest.raises(ConfigError, match="prefix"):
        build_world([Snake(prefix="s"), Snake(prefix="s")], WorldConfig())


def test_obstacle_named_like_scenery_raises() -> None:
    with pytest.raises(ConfigError, match="wall_px"):
        WorldConfig(obstacles=(Obstacle(name="wall_px", pos=(0, 0, 0.5), size=(1, 1, 0.5)),))


def test_mujoco_refusal_is_a_model_error() -> None:
    clash = Obstacle(name="snake0/seg0_geom", pos=(0.0, 0.0, 0.5), size=(0.5, 0.5, 0.5))
    with pytest.raises(ModelError, match="repeated name"):
        build_world([Snake(prefix="snake0")], WorldConfig(obstacles=(clash,)))


def test_every_element_has_a_unique_nonempty_name() -> None:
    _, _, model = two_snakes_in_cage()
    for kind in _NAMED:
        names = element_names(model, kind)
        assert all(names), f"unnamed {kind}: {names}"
        assert len(set(names)) == len(names), f"duplicate {kind} names: {names}"


def test_model_xml_round_trips() -> None:
    _, spec, model = two_snakes_in_cage()
    again = mujoco.MjModel.from_xml_string(model_xml(spec))
    for count in ("nbody", "njnt", "ngeom", "nu", "nsensor", "nq", "nv"):
        assert getattr(again, count) == getattr(model, count), count
    # to_xml writes 6 significant digits, so the round trip is exact only to ~1e-6
    for field in ("jnt_range", "jnt_axis", "body_mass", "body_pos", "body_quat", "qpos0"):
        np.testing.assert_allclose(getattr(again, field), getattr(model, field), 1e-6, 1e-9)
    for field in ("actuator_gainprm", "actuator_biasprm", "actuator_forcerange", "geom_size"):
        np.testing.assert_allclose(getattr(again, field), getattr(model, field), 1e-6, 1e-9)
    assert again.opt.timestep == model.opt.timestep
    assert again.opt.integrator == model.opt.integrator


def test_two_snakes_in_cage_random_commands_stay_finite_without_warnings() -> None:
    snakes, _, model = two_snakes_in_cage()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(7)
    x = np.zeros(snakes[0].n_sensors)
    for step in range(2000):
        if step % 5 == 0:
            commands = [rng.uniform(-1.0, 1.0, s.n_motors) for s in snakes]
        for snake, y in zip(snakes, commands, strict=True):
            snake.write_motors(data, y)
        mujoco.mj_step(model, data)
    check_no_warnings(model, data)
    assert np.isfinite(data.qpos).all()
    assert np.isfinite(data.qvel).all()
    for snake in snakes:
        snake.read_sensors(data, x)
        assert np.isfinite(x).all()
    # the cage holds them (inner half-size 5 m; a segment centre can touch the wall at 4.9)
    for snake in snakes:
        xy = data.xpos[snake.segment_body_ids, :2]
        assert np.abs(xy).max() < 5.0


def test_check_no_warnings_names_the_warning(
    tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo appends the warning to ./MUJOCO_LOG.TXT
    _, model = build_world([Snake()], WorldConfig())
    data = mujoco.MjData(model)
    check_no_warnings(model, data)
    data.qpos[0] = np.nan
    mujoco.mj_step(model, data)
    with pytest.raises(ModelError, match="mjWARN_BADQPOS"):
        check_no_warnings(model, data)
