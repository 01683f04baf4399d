"""Any MuJoCo model file as the body: attaching, wiring, names, floors, bad input."""

import math
import warnings
from pathlib import Path

import gymnasium
import mujoco
import numpy as np
import pytest

from homeokinesis.errors import ConfigError
from homeokinesis.robots.model_file import ModelConfig, ModelFile, file_sha256, inspect_model
from homeokinesis.worlds.arena import WorldConfig, build_world

ASSETS = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets"
GYM_MODELS = {"ant": 8, "half_cheetah": 6, "swimmer": 2}


def gym_model(name: str) -> str:
    return str(ASSETS / f"{name}.xml")


def write(tmp_path: Path, xml: str, name: str = "m.xml") -> str:
    path = tmp_path / name
    path.write_text(xml)
    return str(path)


def world(cfg: ModelConfig, **kw):
    robot = ModelFile(cfg, **kw)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no attach conflict, no deprecation
        spec, model = build_world([robot], WorldConfig())
    return robot, spec, model


# a small body of our own: a free base with a limited hinge (motor, ctrlrange [0, 2]),
# an unlimited hinge (position servo without ctrlrange), a slide joint and two sensors
ARM = """
<mujoco model="arm">
  <compiler angle="radian"/>
  <worldbody>
    <body name="base" pos="0 0 0.5">
      <freejoint/>
      <geom type="box" size="0.2 0.2 0.1" mass="2"/>
      <body name="link" pos="0.3 0 0">
        <joint name="elbow" type="hinge" axis="0 1 0" range="-1 0.5"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="0.5"/>
        <body pos="0.3 0 0">
          <joint name="wrist" type="hinge" axis="0 0 1"/>
          <geom type="sphere" size="0.05" mass="0.2"/>
          <body pos="0.1 0 0">
            <joint name="slider" type="slide" axis="1 0 0" range="0 0.2"/>
            <geom type="sphere" size="0.03" mass="0.1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="elbow" ctrlrange="0 2" gear="3"/>
    <position name="wrist_servo" joint="wrist" kp="5"/>
    <motor joint="slider" ctrlrange="-4 4"/>
  </actuator>
  <sensor>
    <jointpos joint="elbow" cutoff="2"/>
    <framepos name="tip" objtype="body" objname="base"/>
  </sensor>
</mujoco>
"""


@pytest.mark.parametrize("name", sorted(GYM_MODELS))
def test_a_gymnasium_model_compiles_into_our_world_with_its_motors(name):
    cfg = ModelConfig(path=gym_model(name))
    robot, spec, model = world(cfg)
    n = GYM_MODELS[name]
    assert robot.n_motors == n and robot.n_sensors == n
    assert model.nu == n  # every actuator is a motor
    assert all(model.actuator(i).name.startswith("body0/") for i in range(model.nu))
    # the model as written: it weighs what it does in the file's own compile (the
    # cheetah's settotalmass: 14 kg; compiling it alone would log MuJoCo's deprecation)
    total = 14.0 if name == "half_cheetah" else None
    if total is None:
        total = mujoco.MjModel.from_xml_path(gym_model(name)).body_mass.sum()
    assert np.isclose(model.body_mass[robot.segment_body_ids].sum(), total)
    # the run's physics step and integrator, not the file's
    assert model.opt.timestep == WorldConfig().timestep
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert spec.to_xml().startswith("<mujoco")


def test_the_cheetahs_settotalmass_is_honoured():
    robot, _, model = world(ModelConfig(path=gym_model("half_cheetah")))
    assert np.isclose(model.body_mass[robot.segment_body_ids].sum(), 14.0)


def test_the_swimmers_fluid_is_kept_and_its_floor_too():
    robot, _, model = world(ModelConfig(path=gym_model("swimmer")))
    assert model.opt.density == 4000.0 and model.opt.viscosity == 0.1
    names = [model.geom(g).name for g in range(model.ngeom)]
    assert "body0/floor" in names and "floor" not in names  # its own, not a second one
    assert robot.provides_floor


def test_a_model_without_a_floor_gets_the_worlds_and_world_replaces_a_models(tmp_path):
    _, _, model = world(ModelConfig(path=write(tmp_path, ARM)))
    names = [model.geom(g).name for g in range(model.ngeom)]
    assert "floor" in names
    _, _, model = world(ModelConfig(path=gym_model("ant"), floor="world"))
    names = [model.geom(g).name for g in range(model.ngeom)]
    assert "floor" in names and "body0/floor" not in names
    # a second agent does not bring a second floor
    cfg = ModelConfig(path=gym_model("ant"))
    robots = [ModelFile(cfg, prefix="a0"), ModelFile(cfg, prefix="a1", keep_floor=False)]
    _, model = build_world(robots, WorldConfig())
    floors = [g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE]
    assert [model.geom(g).name for g in floors] == ["a0/floor"]


def test_motors_map_onto_each_ctrlrange_and_raw_without_one(tmp_path):
    robot, _, model = world(ModelConfig(path=write(tmp_path, ARM), motors="ctrlrange"))
    assert robot.joint_names == ("elbow", "wrist_servo", "slider")  # unnamed: after its joint
    data = mujoco.MjData(model)
    robot.write_motors(data, np.array([-1.0, 0.5, 0.25]))
    assert data.ctrl.tolist() == [0.0, 0.5, 1.0]  # [0, 2] ends at -1; no range: raw; [-4, 4]
    robot.write_motors(data, np.array([1.0, -1.0, 0.0]))
    assert data.ctrl.tolist() == [2.0, -1.0, 0.0]


def test_motor_scale_narrows_every_range_about_its_centre(tmp_path):
    robot, _, model = world(
        ModelConfig(path=write(tmp_path, ARM), motors="ctrlrange", motor_scale=0.5)
    )
    data = mujoco.MjData(model)
    robot.write_motors(data, np.array([1.0, 1.0, -1.0]))
    assert data.ctrl.tolist() == [1.5, 0.5, -2.0]


def test_the_sensor_choices_scale_as_documented(tmp_path):
    path = write(tmp_path, ARM)
    robot, _, model = world(ModelConfig(path=path, sensors="joint_position"))
    data = mujoco.MjData(model)
    q = {n: model.jnt_qposadr[model.joint(f"body0/{n}").id] for n in ("elbow", "wrist", "slider")}
    data.qpos[q["elbow"]], data.qpos[q["wrist"]], data.qpos[q["slider"]] = 0.5, 1.0, 0.05
    x = np.zeros(3)
    robot.read_sensors(data, x)
    assert np.allclose(x, [1.0, 1.0 / math.pi, -0.5])  # range onto [-1, 1]; no range: / pi

    robot, _, model = world(ModelConfig(path=path, speed=4.0))
    data = mujoco.MjData(model)
    dof = model.jnt_dofadr[model.joint("body0/elbow").id]
    data.qvel[dof] = 2.0
    robot.read_sensors(data, x)
    assert x[0] == 0.5  # qdot / speed

    robot, _, model = world(ModelConfig(path=path, sensors="actuator_length"))
    data = mujoco.MjData(model)
    data.qpos[q["elbow"]] = -1.0  # gear 3: length -3, the end of gear x range [-3, 1.5]
    robot.read_sensors(data, x)
    assert np.isclose(x[0], -1.0)

    robot, _, model = world(ModelConfig(path=path, sensors="sensordata"))
    assert robot.n_sensors == 1 + 3  # jointpos (1) and framepos (3)
    data = mujoco.MjData(model)
    data.qpos[q["elbow"]] = 0.5
    mujoco.mj_forward(model, data)
    x = np.zeros(4)
    robot.read_sensors(data, x)
    assert np.isclose(x[0], 0.25)  # divided by its cutoff 2
    # framepos has no cutoff and no scale of its type: its value less its start value
    start = [s.offset for s in robot.info.sensors[1:]]
    assert np.allclose(x[1:], data.xpos[model.body("body0/base").id] - start)
    assert np.allclose(start, [0.0, 0.0, 0.5])  # the base's start position

    cfg = ModelConfig(path=path, sensors=("tip", "joint_velocity:wrist", "joint_position:elbow"))
    assert [s.name for s in inspect_model(cfg).sensors] == [
        "tip[0]",
        "tip[1]",
        "tip[2]",
        "wrist",
        "elbow",
    ]


def test_a_slide_without_range_cannot_be_position_sensed(tmp_path):
    xml = ARM.replace('range="0 0.2"', "")
    with pytest.raises(ConfigError, match="slide joint slider .* has no range"):
        ModelConfig(path=write(tmp_path, xml), sensors="joint_position")


def test_a_free_root_is_observed_and_movable(tmp_path):
    cfg = ModelConfig(path=write(tmp_path, ARM), start_pos=(1.0, -2.0))
    info = inspect_model(cfg)
    assert info.free_root and info.root_body == "base"
    robot, _, model = world(cfg)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    out = np.zeros(4)
    robot.observe(data, out)
    assert np.allclose(out, [1.0, -2.0, 0.5, 1.0])  # root x, y, z and upright
    assert data.qpos[robot.qpos_slice][:3].tolist() == [1.0, -2.0, 0.5]
    assert robot.qpos_slice.stop - robot.qpos_slice.start == model.nq
    assert not inspect_model(ModelConfig(path=gym_model("half_cheetah"))).free_root


def test_the_file_is_recorded_by_its_sha256_and_a_changed_one_refused(tmp_path):
    path = write(tmp_path, ARM)
    cfg = ModelConfig(path=path)
    assert cfg.sha256 == file_sha256(path) and len(cfg.sha256) == 64
    assert Path(cfg.path).is_absolute()
    assert ModelConfig(path=path, sha256=cfg.sha256) == cfg
    Path(path).write_text(ARM.replace('kp="5"', 'kp="6"'))
    with pytest.raises(ConfigError, match="has changed since this run was set up"):
        ModelConfig(path=path, sha256=cfg.sha256)


@pytest.mark.parametrize(
    ("make", "sensors", "match"),
    [
        (lambda d: str(d / "missing.xml"), "joint_velocity", r"missing\.xml does not exist"),
        (lambda d: write(d, "<html><body/></html>"), "joint_velocity", "is not valid MJCF"),
        (lambda d: write(d, "not xml at all <<"), "joint_velocity", "is not valid MJCF"),
        (lambda d: write(d, ARM, "arm.txt"), "joint_velocity", r"expected a \.xml file"),
        (
            lambda d: write(
                d, "<mujoco><worldbody><body><joint/><geom size='1'/></body></worldbody></mujoco>"
            ),
            "joint_velocity",
            "has no actuators",
        ),
        (lambda d: write(d, ARM), "joint_speed", "choose one of: 'auto', 'velocity', 'position'"),
        (lambda d: write(d, ARM), ("nose",), r"has no sensor 'nose'; valid: .*tip"),
        (lambda d: write(d, ARM), ("joint_velocity:knee",), "has no joint 'knee'; valid: .*elbow"),
    ],
)
def test_bad_input_is_one_line_naming_the_problem(tmp_path, make, sensors, match):
    with pytest.raises(ConfigError, match=match) as info:
        ModelConfig(path=make(tmp_path), sensors=sensors)
    assert "\n" not in str(info.value)
