"""Tests of the snake: structure, naming, sensors and motors, servo and lifting ability."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from homeokinesis.errors import ConfigError
from homeokinesis.robots.snake import Snake, SnakeConfig
from homeokinesis.worlds.arena import WorldConfig, build_world, check_no_warnings, model_xml

CONTROL_INTERVAL = 0.01  # s, as in the experiments
PITCH = (0.0, 1.0, 0.0)
YAW = (0.0, 0.0, 1.0)


def make(
    config: SnakeConfig | None = None, world: WorldConfig | None = None
) -> tuple[Snake, mujoco.MjModel, mujoco.MjData]:
    snake = Snake(config)
    _, model = build_world([snake], world if world is not None else WorldConfig())
    return snake, model, mujoco.MjData(model)


def observe(snake: Snake, data: mujoco.MjData) -> dict[str, float]:
    out = np.empty(len(snake.observable_names))
    snake.observe(data, out)
    return dict(zip(snake.observable_names, out, strict=True))


def drive(
    snake: Snake, model: mujoco.MjModel, data: mujoco.MjData, y: np.ndarray, steps: int
) -> np.ndarray:
    """Hold ``y`` for ``steps`` control steps of 10 ms; return the sensors, (steps, n)."""
    xs = np.empty((steps, snake.n_sensors))
    substeps = round(CONTROL_INTERVAL / model.opt.timestep)
    for t in range(steps):
        snake.write_motors(data, y)
        mujoco.mj_step(model, data, nstep=substeps)
        snake.read_sensors(data, xs[t])
    return xs


def channel(snake: Snake, name: str) -> int:
    return snake.joint_names.index(name)


@pytest.mark.parametrize(
    ("kwargs", "n", "names"),
    [
        ({}, 5, ("j0_pitch", "j1_yaw", "j2_pitch", "j3_yaw", "j4_pitch")),
        ({"joint_axes": "yaw"}, 5, tuple(f"j{k}_yaw" for k in range(5))),
        ({"n_segments": 3, "joint_axes": "pitch"}, 2, ("j0_pitch", "j1_pitch")),
        ({"dof": 2}, 10, tuple(f"j{k}_{a}" for k in range(5) for a in ("pitch", "yaw"))),
    ],
)
def test_channel_counts_and_names(kwargs: dict, n: int, names: tuple[str, ...]) -> None:
    snake, model, _ = make(SnakeConfig(**kwargs))
    assert snake.n_sensors == snake.n_motors == n
    assert snake.joint_names == names
    assert model.nu == n
    assert model.nsensor == n
    assert model.njnt == n + 1  # the free root joint
    assert model.nq == 7 + n


def test_joint_axes_and_limits_are_in_radians() -> None:
    snake, model, _ = make(SnakeConfig(dof=2))
    for local in snake.joint_names:
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"snake0/{local}")
        assert model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
        np.testing.assert_allclose(model.jnt_axis[j], PITCH if local.endswith("pitch") else YAW)
        assert model.jnt_limited[j]
        np.testing.assert_allclose(model.jnt_range[j], [-math.pi / 4, math.pi / 4])


def test_angles_are_converted_for_a_bare_spec_in_degrees() -> None:
    spec = mujoco.MjSpec()  # compiler.degree is True by default, as in MJCF
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1])
    snake = Snake(SnakeConfig(start_yaw=math.pi / 2))
    snake.attach(spec)
    model = spec.compile()
    snake.bind(model)
    np.testing.assert_allclose(model.jnt_range[1], [-math.pi / 4, math.pi / 4])
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    ends = data.xpos[snake.segment_body_ids[[0, -1]]]
    np.testing.assert_allclose(ends[1] - ends[0], [0.0, 5.0, 0.0], atol=1e-9)


def test_elements_are_named_with_the_prefix() -> None:
    snake, model, _ = make()
    expected = {
        mujoco.mjtObj.mjOBJ_BODY: [f"snake0/seg{i}" for i in range(6)],
        mujoco.mjtObj.mjOBJ_GEOM: [f"snake0/seg{i}_geom" for i in range(6)],
        mujoco.mjtObj.mjOBJ_JOINT: ["snake0/root", *(f"snake0/{n}" for n in snake.joint_names)],
        mujoco.mjtObj.mjOBJ_ACTUATOR: [f"snake0/act_{n}" for n in snake.joint_names],
        mujoco.mjtObj.mjOBJ_SENSOR: [f"snake0/vel_{n}" for n in snake.joint_names],
    }
    for obj, names in expected.items():
        for name in names:
            assert mujoco.mj_name2id(model, obj, name) >= 0, name
    assert "snake0/seg2" in expected[mujoco.mjtObj.mjOBJ_BODY]
    assert "snake0/act_j1_yaw" in expected[mujoco.mjtObj.mjOBJ_ACTUATOR]


def test_start_pose_lies_straight_along_the_heading() -> None:
    config = SnakeConfig(start_pos=(1.0, 2.0), start_yaw=math.pi / 2)
    snake, model, data = make(config)
    mujoco.mj_forward(model, data)
    obs = observe(snake, data)
    assert obs["center_x"] == pytest.approx(1.0)
    assert obs["center_y"] == pytest.approx(2.0)
    for i in range(6):
        assert obs[f"seg{i}_x"] == pytest.approx(1.0, abs=1e-9)
        assert obs[f"seg{i}_y"] == pytest.approx(2.0 + (i - 2.5))
        assert obs[f"seg{i}_z"] == pytest.approx(config.radius + config.start_gap)


def test_default_start_is_the_papers() -> None:
    snake, model, data = make()
    mujoco.mj_forward(model, data)
    obs = observe(snake, data)
    assert (obs["center_x"], obs["center_y"]) == pytest.approx((-3.0, 0.0))
    assert (obs["seg0_x"], obs["seg5_x"]) == pytest.approx((-5.5, -0.5))
    np.testing.assert_allclose(model.body_mass[snake.segment_body_ids], 1.0)


def test_resting_snake_lies_at_a_tenth_of_a_metre() -> None:
    snake, model, data = make()
    mujoco.mj_step(model, data, nstep=200)
    obs = observe(snake, data)
    for i in range(6):
        assert obs[f"seg{i}_z"] == pytest.approx(0.1, abs=0.01)
    assert obs["altitude_max"] == pytest.approx(0.1, abs=0.01)
    assert obs["altitude_min"] == pytest.approx(0.1, abs=0.01)
    check_no_warnings(model, data)


def test_observe_matches_a_plain_reference() -> None:
    snake, model, data = make()
    rng = np.random.default_rng(3)
    drive(snake, model, data, rng.uniform(-1, 1, snake.n_motors), 80)
    obs = observe(snake, data)
    centres = np.array([data.body(f"snake0/seg{i}").xpos for i in range(6)])
    for i in range(6):
        for k, c in enumerate("xyz"):
            assert obs[f"seg{i}_{c}"] == centres[i, k]
    np.testing.assert_allclose(
        [obs["center_x"], obs["center_y"], obs["center_z"]], centres.mean(axis=0)
    )
    assert obs["altitude_max"] == centres[:, 2].max()
    assert obs["altitude_min"] == centres[:, 2].min()


def test_sensors_are_joint_velocities_over_max_speed() -> None:
    snake, model, data = make(SnakeConfig(dof=2))
    rng = np.random.default_rng(4)
    x = np.empty(snake.n_sensors)
    for _ in range(30):
        snake.write_motors(data, rng.uniform(-1, 1, snake.n_motors))
        mujoco.mj_step(model, data)
    snake.read_sensors(data, x)
    for k, local in enumerate(snake.joint_names):
        dof = model.jnt_dofadr[
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"snake0/{local}")
        ]
        assert x[k] == data.qvel[dof] / snake.config.max_speed
    assert np.abs(x).max() > 0.05  # it moved
    # the jointvel sensors agree once re-evaluated at the current state
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(
        data.sensordata[snake.sensor_slice] / snake.config.max_speed, x, rtol=1e-12, atol=1e-15
    )


def test_write_motors_sets_target_velocities() -> None:
    snake, model, data = make()
    y = np.array([0.5, -1.0, 0.0, 0.25, 2.0])
    snake.write_motors(data, y)
    np.testing.assert_allclose(data.ctrl, y * snake.config.max_speed)
    v, f = snake.config.max_speed, snake.config.max_force
    np.testing.assert_allclose(model.actuator_ctrlrange, [[-v, v]] * 5)  # y clamped to 1
    np.testing.assert_allclose(model.actuator_forcerange, [[-f, f]] * 5)


def test_yaw_servo_tracks_a_constant_command() -> None:
    snake, model, data = make()
    mujoco.mj_step(model, data, nstep=50)
    y = np.zeros(snake.n_motors)
    k = channel(snake, "j1_yaw")
    y[k] = 0.5
    xs = drive(snake, model, data, y, 20)
    np.testing.assert_allclose(xs[5:, k], 0.5, atol=0.3)
    assert xs[-5:, k].mean() == pytest.approx(0.5, abs=0.15)


def test_servo_in_free_fall_responds_within_a_step() -> None:
    # no contacts: x_{t+1} ~ a y_t with a in [0.5, 1] after one step at an end joint
    snake, model, data = make(SnakeConfig(start_gap=2.0), WorldConfig(gravity=0.0))
    y = np.zeros(snake.n_motors)
    y[0] = 0.1
    xs = drive(snake, model, data, y, 10)
    assert 0.5 <= xs[0, 0] / 0.1 <= 1.0
    assert xs[-1, 0] / 0.1 == pytest.approx(1.0, abs=0.05)


def test_end_pitch_joint_lifts_a_segment() -> None:
    heights = []
    for sign in (1.0, -1.0):
        snake, model, data = make()
        y = np.zeros(snake.n_motors)
        y[channel(snake, "j0_pitch")] = sign
        drive(snake, model, data, y, 100)  # 1 s
        heights.append(observe(snake, data)["altitude_max"])
        check_no_warnings(model, data)
    assert max(heights) > 0.3


def test_middle_pitch_joint_can_sit_up() -> None:
    # the middle joint has to raise three segments on either side
    heights = []
    for sign in (1.0, -1.0):
        snake, model, data = make()
        y = np.zeros(snake.n_motors)
        y[channel(snake, "j2_pitch")] = sign
        drive(snake, model, data, y, 100)
        heights.append(observe(snake, data)["altitude_max"])
    assert max(heights) > 0.5


@pytest.mark.parametrize("kwargs", [{}, {"dof": 2}, {"joint_axes": "pitch"}, {"joint_axes": "yaw"}])
def test_random_commands_stay_finite_without_warnings(kwargs: dict) -> None:
    snake, model, data = make(SnakeConfig(**kwargs))
    rng = np.random.default_rng(11)
    x = np.empty(snake.n_sensors)
    obs = np.empty(len(snake.observable_names))
    for step in range(2000):
        if step % 10 == 0:
            y = rng.uniform(-1.0, 1.0, snake.n_motors)
        snake.write_motors(data, y)
        mujoco.mj_step(model, data)
    check_no_warnings(model, data)
    snake.read_sensors(data, x)
    snake.observe(data, obs)
    assert np.isfinite(data.qpos).all()
    assert np.isfinite(x).all()
    assert np.isfinite(obs).all()
    assert obs[-1] > 0.05  # nothing fell through the floor


def test_same_commands_give_the_same_state_bit_for_bit() -> None:
    finals = []
    for _ in range(2):
        snake, model, data = make()
        rng = np.random.default_rng(5)
        for _ in range(300):
            snake.write_motors(data, rng.uniform(-1, 1, snake.n_motors))
            mujoco.mj_step(model, data)
        finals.append(data.qpos.copy())
    np.testing.assert_array_equal(finals[0], finals[1])


def test_two_snakes_own_disjoint_state() -> None:
    a = Snake(SnakeConfig(start_pos=(0.0, -2.0)), prefix="snake0")
    b = Snake(SnakeConfig(start_pos=(0.0, 2.0), dof=2), prefix="snake1")
    _, model = build_world([a, b], WorldConfig(cage_half_size=6.0))
    data = mujoco.MjData(model)
    assert a.qpos_slice == slice(0, 12)
    assert b.qpos_slice == slice(12, 12 + 7 + 10)
    assert a.qvel_slice == slice(0, 11)
    assert b.qvel_slice == slice(11, 11 + 6 + 10)
    assert set(a.segment_body_ids).isdisjoint(b.segment_body_ids)
    b.write_motors(data, np.ones(b.n_motors))
    np.testing.assert_array_equal(data.ctrl[: a.n_motors], 0.0)
    mujoco.mj_forward(model, data)
    assert observe(a, data)["center_y"] == pytest.approx(-2.0)
    assert observe(b, data)["center_y"] == pytest.approx(2.0)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_segments": 1},
        {"segment_length": 0.2},
        {"joint_axes": "roll"},
        {"dof": 3},
        {"joint_range": 0.0},
        {"max_speed": 0.0},
        {"kv": -1.0},
        {"max_force": math.inf},
        {"joint_armature": -0.1},
        {"rgba": (1.0, 0.0, 0.0)},
        {"kp": 0.0},
        {"kp": math.nan},
        {"kd": -1.0},
    ],
)
def test_invalid_config_raises(kwargs: dict) -> None:
    with pytest.raises(ConfigError):
        SnakeConfig(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"sensors": "torque"}, r"sensors must be one of \('velocity', 'angle'\), got 'torque'"),
        ({"sensors": "Angle"}, r"sensors must be one of \('velocity', 'angle'\)"),
        ({"servo": "torque"}, r"servo must be one of \('velocity', 'position'\), got 'torque'"),
        ({"servo": ""}, r"servo must be one of \('velocity', 'position'\), got ''"),
        ({"kp": -5.0}, r"kp must be > 0, got -5.0"),
        ({"kd": -0.5}, r"kd must be >= 0, got -0.5"),
    ],
)
def test_bad_modes_and_gains_are_rejected_with_the_choices(kwargs: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        SnakeConfig(**kwargs)


def test_invalid_prefix_raises() -> None:
    with pytest.raises(ConfigError, match="prefix"):
        Snake(prefix="a/b")


def test_every_config_field_has_help() -> None:
    import dataclasses

    for f in dataclasses.fields(SnakeConfig):
        assert f.metadata.get("help"), f.name


# ---- sensor and servo modes ----------------------------------------------------------

MODES = [
    {"sensors": "velocity", "servo": "velocity"},
    {"sensors": "velocity", "servo": "position"},
    {"sensors": "angle", "servo": "velocity"},
    {"sensors": "angle", "servo": "position"},
]


def hinge_qpos(snake: Snake, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """The hinge angles by name, (n_motors,), rad."""
    return np.array([data.joint(f"snake0/{n}").qpos[0] for n in snake.joint_names])


@pytest.mark.parametrize("kwargs", [{}, {"dof": 2}, {"joint_axes": "pitch"}])
def test_default_model_is_the_velocity_snakes(kwargs: dict) -> None:
    snake = Snake(SnakeConfig(**kwargs))
    spec, model = build_world([snake], WorldConfig())
    explicit = Snake(SnakeConfig(sensors="velocity", servo="velocity", **kwargs))
    spec_explicit, _ = build_world([explicit], WorldConfig())
    assert model_xml(spec) == model_xml(spec_explicit)
    xml = model_xml(spec)
    assert "jointpos" not in xml and "pos_j" not in xml
    assert model.nu == model.nsensor == snake.n_motors
    assert set(model.sensor_type.tolist()) == {int(mujoco.mjtSensor.mjSENS_JOINTVEL)}
    assert snake.angle_sensor_slice is None
    # velocity servos: gain kv on the velocity, no position term
    np.testing.assert_allclose(model.actuator_gainprm[:, 0], snake.config.kv)
    np.testing.assert_allclose(
        model.actuator_biasprm[:, :3], [[0.0, 0.0, -snake.config.kv]] * model.nu
    )


def test_angle_sensors_add_one_jointpos_sensor_per_hinge() -> None:
    snake, model, _ = make(SnakeConfig(sensors="angle", dof=2))
    n = snake.n_motors
    assert model.nsensor == 2 * n  # jointvel, then jointpos
    for local in snake.joint_names:
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, f"snake0/pos_{local}")
        assert model.sensor_type[sid] == mujoco.mjtSensor.mjSENS_JOINTPOS
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"snake0/{local}")
        assert model.sensor_objid[sid] == jid
    assert snake.angle_sensor_slice == slice(n, 2 * n)
    assert model.nu == n  # no new actuators


def test_position_servo_targets_angles_with_kp_kd() -> None:
    config = SnakeConfig(servo="position", kp=1234.0, kd=56.0)
    snake, model, data = make(config)
    assert model.nsensor == snake.n_motors  # velocity sensors: no jointpos sensors
    r, f = config.joint_range, config.max_force
    np.testing.assert_allclose(model.actuator_ctrlrange, [[-r, r]] * 5)  # y clamped to 1
    np.testing.assert_allclose(model.actuator_forcerange, [[-f, f]] * 5)
    np.testing.assert_allclose(model.actuator_gainprm[:, 0], 1234.0)
    np.testing.assert_allclose(model.actuator_biasprm[:, :3], [[0.0, -1234.0, -56.0]] * 5)
    y = np.array([0.5, -1.0, 0.0, 0.25, 2.0])
    snake.write_motors(data, y)
    np.testing.assert_array_equal(data.ctrl, y * r)


def test_position_servo_ctrl_is_in_radians_for_a_bare_spec_in_degrees() -> None:
    spec = mujoco.MjSpec()  # compiler.degree is True
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[5, 5, 0.1])
    snake = Snake(SnakeConfig(servo="position", sensors="angle"))
    snake.attach(spec)
    model = spec.compile()
    snake.bind(model)
    np.testing.assert_allclose(model.actuator_ctrlrange[0], [-math.pi / 4, math.pi / 4])
    np.testing.assert_allclose(model.jnt_range[1], [-math.pi / 4, math.pi / 4])


@pytest.mark.parametrize("servo", ["velocity", "position"])
def test_angle_sensors_are_joint_angles_over_joint_range(servo: str) -> None:
    snake, model, data = make(SnakeConfig(sensors="angle", servo=servo, dof=2))
    rng = np.random.default_rng(6)
    x = np.empty(snake.n_sensors)
    for step in range(200):
        if step % 5 == 0:
            y = rng.uniform(-1, 1, snake.n_motors)
        snake.write_motors(data, y)
        mujoco.mj_step(model, data)
    snake.read_sensors(data, x)
    q = hinge_qpos(snake, model, data)
    np.testing.assert_array_equal(x, q / snake.config.joint_range)
    assert np.abs(x).max() > 0.1  # it moved
    # the jointpos sensors agree once re-evaluated at the current state
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(
        data.sensordata[snake.angle_sensor_slice] / snake.config.joint_range,
        x,
        rtol=1e-12,
        atol=1e-15,
    )
    check_no_warnings(model, data)


@pytest.mark.parametrize("servo", ["velocity", "position"])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_angle_sensors_reach_plus_minus_one_at_the_limits(servo: str, sign: float) -> None:
    snake, model, data = make(SnakeConfig(sensors="angle", servo=servo))
    xs = drive(snake, model, data, np.full(snake.n_motors, sign), 100)  # 1 s into the limit
    # MuJoCo's joint limits are soft: a joint pushed into its limit with up to max_force
    # rests about 1 % past it (an impact overshoots more, for some 50-90 ms)
    np.testing.assert_allclose(xs[-1], sign, atol=0.02)
    assert np.abs(xs[-20:]).max() <= 1.02
    check_no_warnings(model, data)


@pytest.mark.parametrize("joint_axes", ["alternating", "yaw"])
def test_position_servo_holds_a_constant_command(joint_axes: str) -> None:
    # lying on the floor, gravity on: 1 s of y = 0.5 on every joint (paper start pose)
    config = SnakeConfig(sensors="angle", servo="position", joint_axes=joint_axes)
    snake, model, data = make(config)
    y = np.full(snake.n_motors, 0.5)
    drive(snake, model, data, y, 90)
    forces = []
    speeds = []
    for _ in range(50):  # the last 0.1 s, every physics step
        snake.write_motors(data, y)
        mujoco.mj_step(model, data)
        forces.append(data.actuator_force.copy())
        speeds.append(data.qvel[snake.hinge_dof_adr].copy())
    check_no_warnings(model, data)
    q = hinge_qpos(snake, model, data)
    np.testing.assert_allclose(q, 0.5 * config.joint_range, rtol=0.03)
    x = np.empty(snake.n_sensors)
    snake.read_sensors(data, x)
    np.testing.assert_allclose(x, 0.5, atol=0.015)
    # settled, no chattering: the joints are still and the torques do not flip sign
    # from one physics step to the next
    assert np.abs(np.array(speeds)).max() < 0.05  # rad/s
    signs = np.sign(np.array(forces))
    assert not (signs[1:] * signs[:-1] < 0).any()


def test_position_servo_steps_within_a_few_control_steps() -> None:
    # an end pitch joint, lying on the floor, stepped from 0 to half the range: torque
    # limited, it rises 10-90 % in about 90 ms without overshoot (see SnakeConfig.kp)
    config = SnakeConfig(sensors="angle", servo="position")
    snake, model, data = make(config)
    mujoco.mj_step(model, data, nstep=50)
    y = np.zeros(snake.n_motors)
    k = channel(snake, "j0_pitch")
    y[k] = 0.5
    xs = drive(snake, model, data, y, 40)[:, k] / 0.5
    assert xs[2] > 0.1  # moving after 3 steps
    assert xs[14] > 0.9  # near the target after 15
    assert xs.max() < 1.03  # no overshoot to speak of
    np.testing.assert_allclose(xs[20:], 1.0, atol=0.03)
    check_no_warnings(model, data)


@pytest.mark.parametrize("kwargs", MODES)
def test_random_commands_stay_finite_without_warnings_in_every_mode(kwargs: dict) -> None:
    snake, model, data = make(SnakeConfig(dof=2, **kwargs))
    rng = np.random.default_rng(12)
    for step in range(1500):
        if step % 5 == 0:
            y = rng.uniform(-1.0, 1.0, snake.n_motors)
        snake.write_motors(data, y)
        mujoco.mj_step(model, data)
    check_no_warnings(model, data)
    x = np.empty(snake.n_sensors)
    snake.read_sensors(data, x)
    assert np.isfinite(data.qpos).all()
    assert np.isfinite(x).all()


@pytest.mark.parametrize("kwargs", MODES)
def test_linear_io_agrees_with_read_sensors_and_write_motors(kwargs: dict) -> None:
    config = SnakeConfig(**kwargs)
    snake, model, data = make(config)
    linear = snake.linear_io(data)
    assert linear is not None
    src, divisor, dst, gain = linear
    assert divisor == (config.joint_range if config.sensors == "angle" else config.max_speed)
    assert gain == (config.joint_range if config.servo == "position" else config.max_speed)
    assert np.shares_memory(dst, data.ctrl)
    rng = np.random.default_rng(7)
    x_ref = np.empty(snake.n_sensors)
    ctrl_ref = np.empty(snake.n_motors)
    for _ in range(30):
        y = rng.uniform(-1, 1, snake.n_motors)
        snake.write_motors(data, y)
        ctrl_ref[:] = data.ctrl
        data.ctrl[:] = 0.0
        for k in range(snake.n_motors):  # as the fused step (controllers.fused) does it
            dst[k] = y[k] * gain
        np.testing.assert_array_equal(data.ctrl, ctrl_ref)
        mujoco.mj_step(model, data, nstep=5)
        snake.read_sensors(data, x_ref)
        np.testing.assert_array_equal(src / divisor, x_ref)  # views: always current
    assert np.abs(x_ref).max() > 0.05
    # views into the data: a second call returns the same arrays
    again = snake.linear_io(data)
    assert again[0] is src and again[2] is dst


@pytest.mark.parametrize("n", [1, 201, 100_000])
def test_the_number_of_segments_is_bounded(n):
    with pytest.raises(ConfigError, match="n_segments must be in 2-200"):
        SnakeConfig(n_segments=n)
