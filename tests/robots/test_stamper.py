"""Tests of the rocking stamper: naming, IR sensors, servos, rocking, resonance, waddling."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import mujoco
import numpy as np
import pytest

from homeokinesis.errors import ConfigError
from homeokinesis.robots.stamper import Stamper, StamperConfig, free_swing_test, sensor_response
from homeokinesis.worlds.arena import WorldConfig, build_world, check_no_warnings

CONTROL_INTERVAL = 0.01  # s, as in the experiments
PREFIX = "stamper0/"
_NAMED = {
    mujoco.mjtObj.mjOBJ_BODY: "nbody",
    mujoco.mjtObj.mjOBJ_JOINT: "njnt",
    mujoco.mjtObj.mjOBJ_GEOM: "ngeom",
    mujoco.mjtObj.mjOBJ_SITE: "nsite",
    mujoco.mjtObj.mjOBJ_ACTUATOR: "nu",
    mujoco.mjtObj.mjOBJ_SENSOR: "nsensor",
}


def make(
    config: StamperConfig | None = None, world: WorldConfig | None = None
) -> tuple[Stamper, mujoco.MjModel, mujoco.MjData]:
    robot = Stamper(config)
    _, model = build_world([robot], world if world is not None else WorldConfig())
    return robot, model, mujoco.MjData(model)


def observe(robot: Stamper, data: mujoco.MjData) -> dict[str, float]:
    out = np.empty(len(robot.observable_names))
    robot.observe(data, out)
    return dict(zip(robot.observable_names, out, strict=True))


def sensors(robot: Stamper, data: mujoco.MjData) -> np.ndarray:
    x = np.empty(robot.n_sensors)
    robot.read_sensors(data, x)
    return x


def pose(
    robot: Stamper,
    model: mujoco.MjModel,
    data: mujoco.MjData,
    *,
    roll: float = 0.0,
    pitch: float = 0.0,
    z: float | None = None,
) -> None:
    """Put the trunk at rest with the given roll and pitch, resting on the floor (or at z)."""
    cfg = robot.config
    q = data.qpos[robot.qpos_slice]
    mujoco.mju_euler2Quat(q[3:7], np.array([roll, pitch, 0.0]), "XYZ")
    if z is None:
        # support height of the tilted ellipsoid: |R^T e_z| in the metric of its semi-axes
        up = np.array([-math.sin(pitch), math.cos(pitch) * math.sin(roll), 0.0])
        up[2] = math.cos(pitch) * math.cos(roll)
        axes = np.array([cfg.trunk_half_length, cfg.trunk_half_width, cfg.trunk_half_height])
        z = float(np.linalg.norm(axes * up))
    q[2] = z
    q[7:9] = 0.0
    data.qvel[robot.qvel_slice] = 0.0
    mujoco.mj_forward(model, data)


def drive(
    robot: Stamper,
    model: mujoco.MjModel,
    data: mujoco.MjData,
    motor: Callable[[float], object],
    steps: int,
) -> np.ndarray:
    """Apply ``motor(t) -> y`` for ``steps`` control steps; return the observables per step."""
    substeps = round(CONTROL_INTERVAL / model.opt.timestep)
    obs = np.empty((steps, len(robot.observable_names)))
    x = np.empty(2)
    for t in range(steps):
        robot.read_sensors(data, x)
        robot.write_motors(data, motor(t * CONTROL_INTERVAL))
        mujoco.mj_step(model, data, nstep=substeps)
        mujoco.mj_kinematics(model, data)
        robot.observe(data, obs[t])
    check_no_warnings(model, data)
    return obs


@pytest.fixture(scope="module")
def swing() -> dict[str, float]:
    return free_swing_test()


def test_channels_and_counts() -> None:
    robot, model, _ = make()
    assert robot.n_sensors == robot.n_motors == 2
    assert robot.joint_names == robot.channel_names == ("pole_x", "pole_y")
    assert (model.nu, model.nsensor, model.njnt, model.nq, model.nv) == (2, 2, 3, 9, 8)
    assert robot.qpos_slice == slice(0, 9)
    assert robot.qvel_slice == slice(0, 8)
    assert robot.trunk_body_id == mujoco.mj_name2id(
        model, mujoco.mjtObj.mjOBJ_BODY, "stamper0/trunk"
    )
    pole = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "stamper0/pole")
    np.testing.assert_array_equal(robot.segment_body_ids, [robot.trunk_body_id, pole])
    assert robot.n_raw_observables == len(robot.observable_names) == 9


def test_every_element_is_named_uniquely_with_the_prefix() -> None:
    robot, model, _ = make()
    names = []
    for obj, count in _NAMED.items():
        start = 1 if obj == mujoco.mjtObj.mjOBJ_BODY else 0  # body 0: the world
        for i in range(start, getattr(model, count)):
            name = mujoco.mj_id2name(model, obj, i)
            assert name, f"unnamed {obj.name} {i}"
            if obj == mujoco.mjtObj.mjOBJ_GEOM and name == "floor":
                continue
            assert name.startswith(PREFIX), name
            names.append(name)
    assert len(set(names)) == len(names)
    for name in ("pole_x", "pole_y", "root", "act_pole_x", "ir_left", "ir_right_site"):
        assert PREFIX + name in names


def test_two_stampers_share_a_world() -> None:
    robots = [
        Stamper(prefix="stamper0"),
        Stamper(StamperConfig(start_pos=(1.0, 0.0)), prefix="stamper1"),
    ]
    _, model = build_world(robots, WorldConfig())
    data = mujoco.MjData(model)
    robots[1].write_motors(data, np.array([1.0, -1.0]))
    np.testing.assert_allclose(data.ctrl, [0.0, 0.0, 0.5, -0.5])
    assert robots[1].qpos_slice == slice(9, 18)
    mujoco.mj_forward(model, data)
    assert observe(robots[1], data)["trunk_x"] == pytest.approx(1.0)


def test_random_targets_step_without_warnings() -> None:
    robot, model, data = make()
    rng = np.random.default_rng(0)
    targets = rng.uniform(-1.0, 1.0, size=(400, 2))
    obs = drive(robot, model, data, lambda t: targets[round(t / CONTROL_INTERVAL)], 400)
    assert data.time == pytest.approx(4.0)  # 2000 physics steps of 2 ms
    assert np.isfinite(data.qpos).all() and np.isfinite(data.qvel).all()
    assert np.isfinite(obs).all()
    x = sensors(robot, data)
    assert ((x >= 0.0) & (x <= 1.0)).all()


def test_stands_upright_at_rest_with_equal_ir_values() -> None:
    robot, model, data = make()
    mujoco.mj_step(model, data, nstep=1000)  # 2 s
    obs = observe(robot, data)
    assert abs(obs["tilt_x"]) < 0.02
    assert abs(obs["tilt_y"]) < 0.02
    assert obs["trunk_z"] == pytest.approx(robot.config.trunk_half_height, abs=0.003)
    x = sensors(robot, data)
    assert (x > 0.3).all() and (x < 0.7).all()
    assert x[0] == pytest.approx(x[1], abs=1e-3)
    check_no_warnings(model, data)


def test_ir_value_follows_the_characteristic_of_the_true_distance() -> None:
    config = StamperConfig(ir_range=0.3, ir_exponent=2.0)
    robot, model, data = make(config)
    for z in (0.09, 0.12, 0.16):
        pose(robot, model, data, z=z)
        x = sensors(robot, data)
        obs = observe(robot, data)
        for i, side in enumerate(("left", "right")):
            site = robot.ir_site_ids[i]
            origin, ray = data.site_xpos[site], data.site_xmat[site].reshape(3, 3)[:, 2]
            true_d = origin[2] / -ray[2]  # straight down to the floor plane along the ray
            assert obs[f"ir_{side}_distance"] == pytest.approx(true_d, rel=1e-9)
            # MuJoCo's rangefinder agrees once the sensors are current (mj_forward)
            assert data.sensordata[robot.ir_sensor_adr[i]] == pytest.approx(true_d, rel=1e-9)
            assert x[i] == pytest.approx(max(0.0, (0.3 - true_d) / 0.3) ** 2.0, rel=1e-9)
    pose(robot, model, data, z=1.0)  # the floor is out of range
    np.testing.assert_array_equal(sensors(robot, data), [0.0, 0.0])
    obs = observe(robot, data)
    assert (obs["ir_left_distance"], obs["ir_right_distance"]) == (0.3, 0.3)


def test_inverse_ir_characteristic_of_the_true_distance() -> None:
    # x = (k / (d + k) - c) / (1 - c), c = k / (range + k): 1 at d = 0, 0 at the range
    k, r = 0.1, 0.5
    robot, model, data = make(StamperConfig(ir_curve="inverse", ir_knee=k, ir_range=r))
    c = k / (r + k)
    for z in (0.09, 0.12, 0.16):
        pose(robot, model, data, z=z)
        x = sensors(robot, data)
        d = np.array([observe(robot, data)[f"ir_{s}_distance"] for s in ("left", "right")])
        np.testing.assert_allclose(x, (k / (d + k) - c) / (1 - c), rtol=1e-12)
        np.testing.assert_array_equal(robot.ir_value(d), x)
    np.testing.assert_allclose(robot.ir_value([0.0, r, 2 * r, -1.0]), [1.0, 0.0, 0.0, 0.0])
    # steeper near the robot than far off: the slope at 3 cm is 4.3 times that at 17 cm
    slope = -np.diff(robot.ir_value([0.03, 0.031, 0.17, 0.171]))[::2] / 0.001
    assert slope[0] / slope[1] == pytest.approx(((0.17 + k) / (0.03 + k)) ** 2, rel=0.02)


def test_linear_ir_value_matches_the_sensor_reading() -> None:
    robot, model, data = make(StamperConfig(ir_range=0.3, ir_exponent=2.0))
    pose(robot, model, data, z=0.12)
    d = np.array([observe(robot, data)[f"ir_{s}_distance"] for s in ("left", "right")])
    np.testing.assert_array_equal(robot.ir_value(d), sensors(robot, data))


def test_ir_sensors_see_the_state_after_the_last_step() -> None:
    robot, model, data = make()
    robot.write_motors(data, np.array([1.0, -1.0]))
    mujoco.mj_step(model, data, nstep=60)  # moving: the pole swings, the trunk tilts
    x = sensors(robot, data)
    stale = data.sensordata[robot.ir_sensor_adr].copy()  # from before the last step
    mujoco.mj_forward(model, data)
    fresh = data.sensordata[robot.ir_sensor_adr]
    r = robot.config.ir_range
    np.testing.assert_allclose(x, (r - fresh) / r, rtol=1e-12)
    assert not np.allclose(stale, fresh, rtol=1e-6)


def test_rolling_moves_the_ir_values_apart_and_pitching_together() -> None:
    robot, model, data = make()
    pose(robot, model, data)
    upright = sensors(robot, data)
    pose(robot, model, data, roll=0.15)  # left side up
    left_up = sensors(robot, data)
    assert observe(robot, data)["tilt_x"] == pytest.approx(0.15)
    assert left_up[0] < upright[0] - 0.05
    assert left_up[1] > upright[1] + 0.05
    pose(robot, model, data, roll=-0.15)
    np.testing.assert_allclose(sensors(robot, data), left_up[::-1], atol=1e-9)
    pose(robot, model, data, pitch=0.15)  # front down: both rays shorter
    nose_down = sensors(robot, data)
    assert observe(robot, data)["tilt_y"] == pytest.approx(0.15)
    assert (nose_down > upright + 0.03).all()
    assert nose_down[0] == pytest.approx(nose_down[1], abs=1e-9)


@pytest.mark.parametrize("channel", [0, 1])
def test_servo_brings_the_pole_to_the_commanded_angle(channel: int) -> None:
    robot, model, data = make()
    y = np.zeros(2)
    y[channel] = 0.5
    obs = drive(robot, model, data, lambda t: y, 50)  # 0.5 s
    angle = obs[-1, 5 + channel]
    target = 0.5 * robot.config.max_angle
    assert angle == pytest.approx(target, rel=0.05)
    assert abs(obs[-1, 5 + 1 - channel]) < 0.01 * target  # the other hinge stays put
    assert observe(robot, data)[f"{robot.joint_names[channel]}_angle"] == pytest.approx(angle)


def test_free_swing_frequencies(swing: dict[str, float]) -> None:
    assert set(swing) == {"roll_hz", "pitch_hz", "damping_ratio_roll", "damping_ratio_pitch"}
    assert 0.5 < swing["roll_hz"] < 5.0
    assert 0.5 < swing["pitch_hz"] < 5.0
    assert swing["pitch_hz"] > swing["roll_hz"]  # the trunk is longer than wide
    assert 0.02 < swing["damping_ratio_roll"] < 0.3
    assert 0.02 < swing["damping_ratio_pitch"] < 0.3


def test_free_swing_rings_longer_without_rocking_damping(swing: dict[str, float]) -> None:
    bare = free_swing_test(StamperConfig(rocking_damping=0.0), seconds=4.0)
    assert bare["damping_ratio_roll"] < 0.5 * swing["damping_ratio_roll"]
    assert bare["roll_hz"] == pytest.approx(swing["roll_hz"], rel=0.05)


def test_free_swing_rejects_bad_arguments() -> None:
    with pytest.raises(ConfigError, match="tilt"):
        free_swing_test(tilt=0.0)
    with pytest.raises(ConfigError, match="seconds"):
        free_swing_test(seconds=-1.0)


def test_swinging_the_pole_at_the_eigenfrequency_excites_rocking(
    swing: dict[str, float],
) -> None:
    def roll_amplitude(hz: float) -> float:
        robot, model, data = make()
        obs = drive(robot, model, data, lambda t: (0.5 * math.sin(2 * math.pi * hz * t), 0.0), 800)
        return float(np.abs(obs[400:, 3]).max())  # after 4 s

    resonant = roll_amplitude(swing["roll_hz"])
    fast = roll_amplitude(3.0 * swing["roll_hz"])
    assert resonant > 2.0 * fast
    assert resonant > 0.15


def test_a_circling_pole_makes_it_waddle_over_the_floor(swing: dict[str, float]) -> None:
    hz = 0.85 * swing["roll_hz"]

    def circle(t: float) -> tuple[float, float]:
        phase = 2 * math.pi * hz * t
        return 0.5 * math.sin(phase), 0.5 * math.sin(phase + math.pi / 2)

    def travel(config: StamperConfig) -> float:
        robot, model, data = make(config)
        obs = drive(robot, model, data, circle, 3000)  # 30 s
        start, end = obs[:200, :2].mean(axis=0), obs[-200:, :2].mean(axis=0)
        return float(np.hypot(*(end - start)))

    assert travel(StamperConfig()) > 0.25
    # a mirror-symmetric body only rocks on the spot
    assert travel(StamperConfig(pole_offset=0.0)) < 0.05


@pytest.mark.parametrize(("condim", "spins"), [(3, True), (4, False)])
def test_torsional_floor_friction_stops_a_spinning_trunk(condim: int, spins: bool) -> None:
    # the trunk rests on one contact point: only torsional friction (condim 4) resists
    # a spin about the vertical (the free joint's viscous damping is off here)
    world = WorldConfig(floor_condim=condim, floor_torsional_friction=0.02)
    robot, model, data = make(StamperConfig(rocking_damping=0.0), world=world)
    pose(robot, model, data)
    mujoco.mj_step(model, data, nstep=200)  # settle onto the floor
    data.qvel[robot.qvel_slice][5] = 3.0  # rad/s about the vertical
    mujoco.mj_step(model, data, nstep=250)  # 0.5 s
    spin = abs(data.qvel[robot.qvel_slice][5])
    assert (spin > 1.0) == spins, spin
    check_no_warnings(model, data)


def test_angles_are_converted_for_a_bare_spec_in_degrees() -> None:
    spec = mujoco.MjSpec()  # compiler.degree is True by default, as in MJCF
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1])
    robot = Stamper(StamperConfig(start_yaw=math.pi / 2))
    robot.attach(spec)
    model = spec.compile()
    robot.bind(model)
    limit = 1.2 * robot.config.max_angle
    np.testing.assert_allclose(model.jnt_range[1:], [[-limit, limit]] * 2)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(
        data.xmat[robot.trunk_body_id].reshape(3, 3)[:, 0], [0, 1, 0], atol=1e-12
    )


def test_start_pose_and_heading() -> None:
    config = StamperConfig(start_pos=(1.0, -2.0), start_yaw=0.7)
    robot, model, data = make(config)
    mujoco.mj_step(model, data, nstep=500)
    obs = observe(robot, data)
    assert (obs["trunk_x"], obs["trunk_y"]) == pytest.approx((1.0, -2.0), abs=1e-3)
    assert abs(obs["tilt_x"]) < 0.02 and abs(obs["tilt_y"]) < 0.02  # tilts ignore the heading
    x = sensors(robot, data)
    assert x[0] == pytest.approx(x[1], abs=1e-3)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"trunk_half_height": 0.0}, "trunk_half_height"),
        ({"ballast_mass": -1.0}, "ballast_mass"),
        ({"ballast_depth": 0.08}, "ballast"),
        ({"pole_offset": 0.5}, "pole_offset"),
        ({"max_angle": 2.0}, "max_angle"),
        ({"ir_range": 0.0}, "ir_range"),
        ({"ir_exponent": float("nan")}, "ir_exponent"),
        ({"ir_curve": "sharp"}, "ir_curve must be one of"),
        ({"ir_knee": 0.0}, "ir_knee"),
        ({"ir_azimuth": 2.0}, "ir_azimuth"),
        ({"ir_tilt_out": 1.6}, "ir_tilt_out"),
        ({"kv": -0.1}, "kv"),
        ({"start_pos": (0.0,)}, "start_pos"),
        ({"rgba": (1.0, 0.0, 0.0)}, "rgba"),
    ],
)
def test_invalid_config_is_rejected(kwargs: dict, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        StamperConfig(**kwargs)


def test_prefix_is_validated() -> None:
    with pytest.raises(ConfigError, match="prefix"):
        Stamper(prefix="a/b")


def test_config_is_frozen_with_help_on_every_field() -> None:
    config = StamperConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.kp = 1.0  # type: ignore[misc]
    for f in dataclasses.fields(StamperConfig):
        assert f.metadata.get("help"), f.name


def _corner_world_and_pose() -> tuple[WorldConfig, tuple[float, float], float]:
    from homeokinesis.robots.stamper import CORNER, CORNER_DISTANCE
    from homeokinesis.run.config import scenario

    d = CORNER_DISTANCE / math.sqrt(2)
    return scenario("stamper").world, (CORNER[0] - d, CORNER[1] - d), math.pi / 4


def test_the_corner_weakens_the_sensors_response_to_the_pole() -> None:
    # The corner scenario's walls: the rays hit them 2.8 cm away, where a roll moves the
    # hit point less than on the floor 17 cm away; the linear curve keeps that weakening,
    # the 1/d-like one (steeper near) makes up for it.
    world, pos, yaw = _corner_world_and_pose()
    gains = {}
    for curve in ("linear", "inverse"):
        base = StamperConfig(ir_curve=curve, ir_knee=0.1)
        free = sensor_response(base, world)
        corner = sensor_response(dataclasses.replace(base, start_pos=pos, start_yaw=yaw), world)
        gains[curve] = np.abs(corner).mean() / np.abs(free).mean()
        assert np.abs(free).min() > 0.2  # the pole moves both sensors at 2.2 Hz
        # the same phase in both places: the walls change the gain, not its sign
        np.testing.assert_allclose(np.angle(corner / free), 0.0, atol=0.3)
    assert gains["linear"] < 0.4  # measured 0.23
    assert 0.8 < gains["inverse"] < 1.5  # measured 1.14


def test_sensor_response_rejects_bad_arguments() -> None:
    with pytest.raises(ConfigError, match="frequency"):
        sensor_response(frequency=0.0)
    with pytest.raises(ConfigError, match="amplitude"):
        sensor_response(amplitude=1.5)
    with pytest.raises(ConfigError, match="multiple"):
        sensor_response(control_interval=0.003)
