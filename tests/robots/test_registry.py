"""A new robot is one module: registered from another package through the entry-point
group ``homeokinesis.robots``, it runs, logs, is measured, listed and swept with no
change anywhere else (issue 9)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

from homeokinesis.worlds.registry import robots

PLUGIN = '''
"""A pendulum on a hinge, driven by a velocity servo: a robot from outside the package."""
from dataclasses import dataclass

import mujoco
import numpy as np

from homeokinesis.config import param, validate
from homeokinesis.worlds.robot import Robot
from homeokinesis.worlds.registry import RobotEntry, Scenario


@dataclass(frozen=True)
class PendulumConfig:
    robot: str = param("pendulum", "the robot", choices=("pendulum",))
    length: float = param(0.5, "pole length, m", gt=0.0)
    start_pos: tuple[float, float] = param((0.0, 0.0), "where it stands (x, y), m")
    start_yaw: float = param(0.0, "heading, rad")

    def __post_init__(self):
        validate(self, context="body")


class Pendulum(Robot):
    n_sensors = n_motors = 1
    observable_names = ("angle",)
    joint_names = ("hinge",)

    def __init__(self, config, prefix):
        self.config, self.prefix = config, prefix

    def attach(self, spec):
        x, y = self.config.start_pos
        base = spec.worldbody.add_body(name=f"{self.prefix}/base", pos=[x, y, 1.0])
        pole = base.add_body(name=f"{self.prefix}/pole")
        pole.add_joint(name=f"{self.prefix}/hinge", type=mujoco.mjtJoint.mjJNT_HINGE,
                       axis=[0, 1, 0], damping=0.05)
        pole.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.03, 0, 0],
                      fromto=[0, 0, 0, 0, 0, -self.config.length], mass=0.5)
        spec.add_actuator(name=f"{self.prefix}/servo", target=f"{self.prefix}/hinge",
                          trntype=mujoco.mjtTrn.mjTRN_JOINT, gaintype=mujoco.mjtGain.mjGAIN_FIXED,
                          gainprm=[2.0] + [0] * 9, biastype=mujoco.mjtBias.mjBIAS_AFFINE,
                          biasprm=[0, 0, -2.0] + [0] * 7, ctrlrange=[-5, 5], ctrllimited=1)

    def bind(self, model):
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{self.prefix}/hinge")
        self.q, self.v = int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j])
        self.u = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{self.prefix}/servo")
        self.segment_body_ids = np.array(
            [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{self.prefix}/pole")]
        )

    def read_sensors(self, data, out):
        out[0] = data.qvel[self.v] / 5.0

    def write_motors(self, data, y):
        data.ctrl[self.u] = 5.0 * y[0]

    def observe(self, data, out):
        out[0] = data.qpos[self.q]


def _scenario():
    from homeokinesis.run.config import Placement, RunConfig

    return RunConfig(scenario="pendulum", body=PendulumConfig(), steps=500,
                     agents=(Placement(prefix="pend0"),))


def _world(cfg):
    from homeokinesis.worlds.mujoco import MujocoWorld

    return MujocoWorld(cfg)


def swing(agent, sig, par, meta, run_dir):
    angle = sig[f"{agent['prefix']}/angle"]
    return {"angle_range": float(angle.max() - angle.min())}


def columns(agent, names):
    return [f"{agent['prefix']}/angle"]


ROBOT = RobotEntry(
    name="pendulum",
    description="a pendulum from a plugin package",
    config=PendulumConfig,
    world=_world,
    make_body=lambda config, prefix, index: Pendulum(config, prefix),
    scenarios=(Scenario("pendulum", _scenario, "a plugin's pendulum"),),
    metrics="pendulum_plugin:swing",
    metric_columns="pendulum_plugin:columns",
    summary=(("swing", "angle_range"), ("flip", "flip_fraction")),
)
'''


def _plugin(tmp_path: Path) -> dict[str, str]:
    (tmp_path / "pendulum_plugin.py").write_text(textwrap.dedent(PLUGIN))
    info = tmp_path / "pendulum_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: pendulum-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[homeokinesis.robots]\npendulum = pendulum_plugin:ROBOT\n"
    )
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}


def _cli(env: dict[str, str], *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "homeokinesis.cli", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_a_robot_from_another_package_runs_with_no_change_here(tmp_path):
    env = _plugin(tmp_path)
    listed = _cli(env, "list")
    assert listed.returncode == 0, listed.stderr
    assert "pendulum" in listed.stdout and "a plugin's pendulum" in listed.stdout
    out = tmp_path / "run"
    ran = _cli(env, "run", "pendulum", "--out", str(out), "--quiet", "--set", "body.length=0.4")
    assert ran.returncode == 0, ran.stderr
    assert "swing" in ran.stdout or "angle_range" in ran.stdout  # its own summary column
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["robot"] == "pendulum" and metrics["angle_range"] > 0
    assert (out / "report.html").is_file() and (out / "plots" / "sensors_motors.svg").exists()
    agent = json.loads((out / "meta.json").read_text())["agents"][0]
    assert agent["sensor_names"] == ["x0"]  # a robot that names none: by number
    swept = _cli(
        env,
        "sweep",
        "pendulum",
        "--seeds",
        "0-1",
        "--workers",
        "1",
        "--quiet",
        "--out",
        str(tmp_path / "sweep"),
        "--steps",
        "200",
    )
    assert swept.returncode == 0, swept.stderr
    assert "swing" in swept.stdout


def test_every_registered_robot_is_complete():
    for name, entry in robots().items():
        cfg = entry.config()
        assert cfg.robot == name  # the tag of the body union
        for s in entry.scenarios:
            assert s.make().robot == name, s.name
        assert entry.summary, name


def test_a_body_of_an_older_world_without_sensor_names_is_named_by_number():
    from types import SimpleNamespace

    from homeokinesis.worlds.base import sensor_names

    assert sensor_names(SimpleNamespace(n_sensors=3)) == ("x0", "x1", "x2")
    assert sensor_names(SimpleNamespace(n_sensors=1, sensor_names=["ir"])) == ("ir",)
