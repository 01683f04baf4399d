"""Real robots no one here wrote: MuJoCo Menagerie, MyoSuite's myo_sim, dm_control's suite.

Each failure a new user met with them (issue 20) is a regression test here: models that
could not be wired, the file's physics overridden, keyframes ignored, motor ranges used
blindly, the wrong root, a model.xml that does not load on its own. The Menagerie and
myo_sim models come from ``../shared/models`` beside the checkout (CI has it; a clone
without it skips those tests, saying so); dm_control's from the installed package.
"""

import importlib.util
import os
import subprocess
import sys
import warnings
from pathlib import Path

import mujoco
import numpy as np
import pytest

from homeokinesis.errors import ConfigError
from homeokinesis.robots.model_file import ModelConfig, ModelFile, inspect_model
from homeokinesis.run.config import build_config
from homeokinesis.worlds.mujoco import MujocoWorld

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared" / "models"
MENAGERIE = {
    "go2": "menagerie/unitree_go2/scene.xml",
    "h1": "menagerie/unitree_h1/scene.xml",
    "panda": "menagerie/franka_emika_panda/scene.xml",
    "hand": "menagerie/shadow_hand/scene_right.xml",
    "x2": "menagerie/skydio_x2/scene.xml",
    "myoelbow": "myo_sim/elbow/myoelbow_2dof6muscles.xml",
    "myohand": "myo_sim/hand/myohand.xml",
    "myolegs": "myo_sim/leg/myolegs.xml",
}
DM_SUITE = ("quadruped", "walker", "humanoid", "cheetah")


def shared(name: str) -> str:
    path = SHARED / MENAGERIE[name]
    if not path.is_file():
        pytest.skip(f"{path} is not here (the shared models lie beside the checkout in CI)")
    return str(path)


def dm_suite(name: str) -> str:
    spec = importlib.util.find_spec("dm_control")
    if spec is None or not spec.submodule_search_locations:
        pytest.skip("dm-control is not installed (pip install -e '.[dev]')")
    return str(Path(spec.submodule_search_locations[0]) / "suite" / f"{name}.xml")


def model_path(name: str) -> str:
    return dm_suite(name) if name in DM_SUITE else shared(name)


ALL = (*MENAGERIE, *DM_SUITE)


@pytest.mark.parametrize("name", ALL)
@pytest.mark.parametrize("rule", ["homeokinetic", "sox", "dep"])
def test_every_model_is_wired_for_every_rule_and_steps_cleanly(name, rule):
    """Every model compiles into our world with each rule's wiring (tendons, sites and
    muscles included: the panda, the hand, the x2 and myo_sim were refused before), its
    motors' targets and commands stay inside their ranges, and 50 control steps with
    y = +-1 raise no MuJoCo warning and leave the state finite."""
    cfg = build_config(model_path(name), settings=[("controller.rule", rule)])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no attach conflict (gymnasium's znear, njmax)
        world = MujocoWorld(cfg)
    robot = world.robots[0]
    info = robot.info
    assert len(info.motors) == robot.n_motors == world.model.nu
    assert robot.n_sensors >= 1
    for sign in (1.0, -1.0):
        robot.write_motors(world.data, np.full(robot.n_motors, sign))
        m = world.model
        for a in range(m.nu):
            if m.actuator_ctrllimited[a]:
                lo, hi = m.actuator_ctrlrange[a]
                assert lo - 1e-9 <= world.data.ctrl[a] <= hi + 1e-9, (info.motors[a].name, sign)
    x = np.zeros(robot.n_sensors)
    step = world.stepper()
    for k in range(50):
        robot.write_motors(world.data, np.full(robot.n_motors, 1.0 if k % 20 < 10 else -1.0))
        step()
        robot.read_sensors(world.data, x)
    assert np.isfinite(x).all() and np.isfinite(world.data.qpos).all()
    assert world.warnings() == {}


def test_settings_apply_before_the_wiring_is_checked_and_list_shows_them():
    """`--set body.sensors=...` reached a model only after its default wiring had been
    refused; now every choice is a setting like any other, and list --model takes --set."""
    path = shared("panda")
    cfg = build_config(path, settings=[("body.sensors", "actuator_length")])
    assert inspect_model(cfg.body).sensors[-1].source == "actuator_length"
    out = subprocess.run(
        [
            *(sys.executable, "-m", "homeokinesis.cli", "list", "--model", path),
            *("--set", "body.sensors=position", "--set", "body.amplitude=0.25"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert "body.sensors = 'position'" in out.stdout and "amplitude 0.25" in out.stdout
    assert "physics in force: timestep 0.002 s, integrator implicitfast" in out.stdout


def test_the_files_physics_is_kept_and_the_control_interval_rounded_to_its_steps():
    x2 = build_config(shared("x2"))
    assert x2.world.timestep == 0.01 and x2.substeps == 1  # the file asks for 0.01 s
    legs = build_config(shared("myolegs"))
    assert legs.world.timestep == 0.001 and legs.substeps == 10
    panda = build_config(shared("panda"))
    assert panda.world.integrator == "implicitfast"  # the file's, not the world's default
    # the user's setting still wins
    mine = build_config(shared("x2"), settings=[("world.timestep", "0.002")])
    assert mine.world.timestep == 0.002 and mine.substeps == 5


def test_the_home_keyframe_is_the_start_state_and_none_opts_out():
    path = shared("go2")
    world = MujocoWorld(build_config(path))
    key = mujoco.MjModel.from_xml_path(path)
    home = key.key("home").qpos
    robot = world.robots[0]
    assert np.allclose(world.data.qpos[robot.qpos_slice], home)
    assert robot.info.keyframe == "home"
    plain = MujocoWorld(build_config(path, settings=[("body.keyframe", "none")]))
    assert not np.allclose(plain.data.qpos[robot.qpos_slice], home)
    world.reset()  # a reset goes back to the keyframe, not to qpos0
    assert np.allclose(world.data.qpos[robot.qpos_slice], home)
    with pytest.raises(ConfigError, match=r"no such keyframe; .*0 \(home\)") as info:
        ModelConfig(path=path, keyframe="crouch")
    assert "\n" not in str(info.value)


def test_a_keyframes_free_joint_follows_the_start_position_and_yaw():
    path = shared("go2")
    cfg = build_config(path, settings=[("body.start_pos", "[1.0, 2.0]")])
    world = MujocoWorld(cfg)
    root = world.robots[0].root_body_id
    assert np.allclose(world.data.xpos[root][:2], [1.0, 2.0], atol=1e-9)


def test_the_root_is_the_robot_not_a_loose_object():
    info = inspect_model(ModelConfig(path=shared("hand")))
    assert info.root_body == "rh_forearm"  # the scene's loose cube was taken before
    assert not info.free_root
    cube = inspect_model(ModelConfig(path=shared("hand"), root="object"))
    assert cube.root_body == "object" and cube.free_root
    with pytest.raises(ConfigError, match="no such body; its top bodies are: .*rh_forearm"):
        ModelConfig(path=shared("hand"), root="nose")


def test_position_targets_lie_about_the_start_pose_within_the_joints_range():
    info = inspect_model(ModelConfig(path=shared("panda")))
    m = mujoco.MjModel.from_xml_path(shared("panda"))
    home = m.key("home").qpos
    for i, mo in enumerate(info.motors[:7]):  # the arm's seven joint servos
        j = m.actuator_trnid[i, 0]
        lo, hi = m.jnt_range[j]
        assert mo.kind == "position"
        assert lo <= mo.offset - mo.gain and mo.offset + mo.gain <= hi
        assert mo.offset - mo.gain <= home[m.jnt_qposadr[j]] <= mo.offset + mo.gain
        assert np.isclose(mo.gain, 0.3 * 0.5 * (hi - lo))  # amplitude 0.3 of half the range


def test_torque_motors_get_a_servo_about_the_home_pose_and_the_go2_stands():
    """A torque-driven quadruped from its home keyframe stands on the servos over its
    motors (torso above 0.2 m after 2 s with y = 0; it lay at 0.09 m before)."""
    cfg = build_config(shared("go2"))
    world = MujocoWorld(cfg)
    robot = world.robots[0]
    assert all(mo.servo is not None for mo in robot.info.motors)
    step = world.stepper()
    for _ in range(200):
        robot.write_motors(world.data, np.zeros(robot.n_motors))
        step()
    assert world.data.xpos[robot.root_body_id][2] > 0.2
    off = inspect_model(ModelConfig(path=shared("go2"), torque_servo="off"))
    assert all(mo.servo is None and mo.kind == "torque" for mo in off.motors)


def test_thrusters_hover_at_y_zero():
    info = inspect_model(ModelConfig(path=shared("x2")))
    m = mujoco.MjModel.from_xml_path(shared("x2"))
    weight = m.body_subtreemass[1] * 9.81
    assert all(mo.kind == "thrust" for mo in info.motors)
    assert np.isclose(sum(mo.offset for mo in info.motors), weight)


def test_muscles_take_activations_and_sense_their_lengths():
    info = inspect_model(ModelConfig(path=shared("myoelbow")))
    assert {mo.kind for mo in info.motors} == {"muscle"}
    for mo in info.motors:
        lo, hi = mo.ctrlrange
        assert np.isclose(mo.offset - mo.gain, lo) and np.isclose(mo.offset + mo.gain, hi)
    assert {s.source for s in info.sensors} == {"actuator_length"}


def test_a_run_directorys_model_loads_on_its_own_from_anywhere(tmp_path):
    """The go2's meshes: model.xml named them relative to a folder it does not hold."""
    world = MujocoWorld(build_config(shared("go2")))
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "model.xml").write_text(world.description())
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    cwd = os.getcwd()
    try:
        os.chdir(elsewhere)
        model = mujoco.MjModel.from_xml_path(str(tmp_path / "run" / "model.xml"))
    finally:
        os.chdir(cwd)
    assert model.nu == world.model.nu and model.nmesh == world.model.nmesh > 0


def test_a_models_own_sensors_are_calibrated_at_the_start():
    """The x2's accelerometer read -9.81 and its quaternion 1 at rest: unscaled, so dead
    could not be told from alive. Now each reads 0 at the start, in units of g and so on."""
    path = shared("x2")
    cfg = build_config(path, settings=[("body.sensors", "sensordata")])
    world = MujocoWorld(cfg)
    robot = world.robots[0]
    x = np.zeros(robot.n_sensors)
    mujoco.mj_forward(world.model, world.data)
    robot.read_sensors(world.data, x)
    assert np.allclose(x, 0.0, atol=1e-6)
    assert any("/ g" in s.rule for s in robot.info.sensors)


def test_a_model_file_robot_builds_alone(tmp_path):
    """ModelFile keeps working on a plain MJCF of our own (no keyframe, no floor)."""
    xml = (
        "<mujoco><worldbody><body pos='0 0 1'><freejoint/><geom size='.1'/>"
        "<body><joint name='j' range='-1 1'/>"
        "<geom type='capsule' size='.05' fromto='0 0 0 .2 0 0'/>"
        "</body></body></worldbody><actuator><motor joint='j' ctrlrange='-1 1'/>"
        "</actuator></mujoco>"
    )
    path = tmp_path / "b.xml"
    path.write_text(xml)
    robot = ModelFile(ModelConfig(path=str(path)))
    assert robot.info.keyframe is None and robot.info.motors[0].servo is None


def test_dep_on_a_body_moved_by_muscles_gets_synboost_3_and_others_keep_5():
    """DEP's model-file defaults depend on the body: muscles get synboost 3 (measured
    against chatter, docs/real-robots.md), any other body DEP's own 5; a --set wins."""
    dep = [("controller.rule", "dep")]
    assert build_config(shared("myohand"), settings=dep).controller.synboost == 3.0
    assert build_config(shared("go2"), settings=dep).controller.synboost == 5.0
    mine = build_config(shared("myohand"), settings=[*dep, ("controller.synboost", "4")])
    assert mine.controller.synboost == 4.0
    assert build_config(shared("myohand")).controller.rule == "homeokinetic"


def test_dep_defaults_follow_the_body_the_settings_end_with():
    """--set body.path (a sweep over bodies) gets the rule's body-dependent settings of
    that body, not of the scenario's; one given explicitly stays."""
    dep = [("controller.rule", "dep")]
    to_hand = build_config(shared("go2"), settings=[*dep, ("body.path", shared("myohand"))])
    assert to_hand.controller.synboost == 3.0
    to_go2 = build_config(shared("myohand"), settings=[*dep, ("body.path", shared("go2"))])
    assert to_go2.controller.synboost == 5.0
    mine = [*dep, ("controller.synboost", "4"), ("body.path", shared("go2"))]
    assert build_config(shared("myohand"), settings=mine).controller.synboost == 4.0


@pytest.mark.slow
def test_the_walker_under_the_paper_rule_moves_without_chattering(tmp_path):
    """dm_control's walker under the paper rule went bang-bang at its defaults (a sign
    change with a jump > 1 at 5.6-5.9 % of (step, motor) pairs, 63 % saturated): once
    its loop ran into saturation, the prediction error grew by orders of magnitude and so
    did the gradient. Model files now learn on ln(E + e0) (error_scaling = "log")."""
    import json

    from homeokinesis.cli import main

    path = dm_suite("walker")
    assert build_config(path).controller.error_scaling == "log"
    out = tmp_path / "walker"
    args = ["run", path, "--steps", "20000", "--seed", "0", "--quiet", "--out", str(out)]
    assert main(args) == 0
    agent = json.loads((out / "metrics.json").read_text())["agents"]["body0"]
    assert agent["chatter_fraction"] < 0.05 and not agent["dead"]
    assert agent["saturation_fraction_mean"] < 0.3 and agent["root_path_length"] > 50
