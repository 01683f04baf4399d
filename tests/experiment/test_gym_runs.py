"""Runs of Gymnasium environments: `homeokinesis run gym:ENV-ID` (issue 9)."""

from __future__ import annotations

import json
import tomllib

import gymnasium
import imageio.v2 as imageio
import numpy as np
import pytest

from homeokinesis.analysis.logs import read_stream
from homeokinesis.cli import main
from homeokinesis.errors import ConfigError, HomeokinesisError
from homeokinesis.run import rundir
from homeokinesis.run.config import build_config


class _Unsaveable(gymnasium.Env):
    """A pure-Python env whose state cannot be pickled (it holds a lambda)."""

    observation_space = gymnasium.spaces.Box(-1.0, 1.0, (2,))
    action_space = gymnasium.spaces.Box(-1.0, 1.0, (2,))
    dt = 0.02

    def __init__(self) -> None:
        self.hook = lambda: None
        self.state = np.zeros(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = self.np_random.uniform(-0.1, 0.1, 2)
        return self.state.astype(np.float32), {}

    def step(self, action):
        self.state = np.clip(0.9 * self.state + 0.1 * np.asarray(action), -1, 1)
        return self.state.astype(np.float32), float(-np.sum(self.state**2)), False, False, {}


gymnasium.register("homeokinesis-test/Unsaveable-v0", entry_point=_Unsaveable)


def _run(tmp_path, name, *args):
    out = tmp_path / name
    assert main(["run", *args, "--out", str(out), "--quiet"]) == 0
    return out


def test_a_mujoco_env_runs_with_resets_rewards_and_the_model_files_wiring(tmp_path):
    out = _run(tmp_path, "ant", "gym:Ant-v5", "--steps", "600")
    cfg = tomllib.loads((out / "config.toml").read_text())
    assert cfg["body"]["robot"] == "gym" and cfg["body"]["env_id"] == "Ant-v5"
    meta = json.loads((out / "meta.json").read_text())
    agent = meta["agents"][0]
    assert agent["robot"] == "gym" and agent["n_motors"] == 8 and agent["n_sensors"] == 8
    assert agent["characterization"]["sensors"] == "joint_velocity"
    assert agent["channel_names"][0] == "hip_4"  # the env's own actuator names
    assert agent["sensor_names"][:2] == ["hip_4", "ankle_4"]  # their joints' velocities
    assert meta["control_interval"] == pytest.approx(0.05)  # the env's dt
    assert "<mujoco" in (out / "model.xml").read_text()
    sig = read_stream(out, "signals")
    assert len(sig["step"]) == 600
    assert sig["agent0/reset"][0] == 1.0  # the first observation opens episode 0
    resets = np.flatnonzero(sig["agent0/reset"][1:] > 0) + 1
    assert len(resets) >= 1  # it falls over (unhealthy) and is reset, and goes on
    assert np.array_equal(sig["agent0/episode"][resets], np.arange(1, len(resets) + 1))
    assert np.isfinite(sig["agent0/reward"]).all() and np.any(sig["agent0/reward"] != 0)
    m = json.loads((out / "metrics.json").read_text())
    assert m["episodes"] == len(resets) + 1 and m["resets"] == len(resets)
    assert m["nonfinite_params"] == 0
    # the env's qpos is logged each step, for the video
    assert sum(c.startswith("qpos") for c in meta["signal_columns"]) == 15


def test_kwargs_reach_gymnasium_make_and_observation_sensors_pick_indices(tmp_path):
    out = _run(
        tmp_path,
        "pend",
        "gym:Pendulum-v1",
        "--steps",
        "300",
        "--set",
        "gym.kwargs.max_episode_steps=50",
        "--set",
        "body.kwargs.g=5.0",
        "--set",
        "body.sensors=[2, 0]",
    )
    cfg = tomllib.loads((out / "config.toml").read_text())
    assert cfg["body"]["kwargs"] == {"max_episode_steps": 50, "g": 5.0}
    m = json.loads((out / "metrics.json").read_text())
    assert m["episode_length_mean"] == 50.0 and m["episodes"] == 6
    meta = json.loads((out / "meta.json").read_text())
    assert meta["agents"][0]["n_sensors"] == 2
    assert meta["agents"][0]["sensor_names"] == ["obs2", "obs0"]  # by observation index
    sig = read_stream(out, "signals", ["agent0/x0", "agent0/x1"])
    # index 2 is the angular velocity, bounded +-8: scaled onto [-1, 1]
    assert np.abs(sig["agent0/x0"]).max() <= 1.0 and np.abs(sig["agent0/x1"]).max() <= 1.0


@pytest.mark.parametrize("env_id", ["InvertedPendulum-v5", "Pendulum-v1"])
def test_resume_continues_bit_for_bit(tmp_path, env_id):
    cfg = build_config(
        f"gym:{env_id}",
        settings=[("chunk_steps", "100"), ("checkpoint_every", "100")],
        steps=300,
    )
    full = tmp_path / "full"
    rundir.create(cfg, full).run(300)
    part = tmp_path / "part"
    rundir.create(cfg, part).run(200)
    sim = rundir.resume(part, steps=300)
    assert sim.step == 200
    sim.run(300)
    a, b = read_stream(full, "signals"), read_stream(part, "signals")
    assert len(a["step"]) == 300
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=True), k


def test_an_env_whose_state_cannot_be_saved_runs_but_resume_says_why(tmp_path):
    cfg = build_config(
        "gym:homeokinesis-test/Unsaveable-v0",
        settings=[("chunk_steps", "100"), ("checkpoint_every", "100")],
        steps=300,
    )
    out = tmp_path / "u"
    rundir.create(cfg, out).run(200)
    assert len(read_stream(out, "signals")["step"]) == 200
    with pytest.raises(HomeokinesisError, match="cannot be resumed: .* cannot be pickled"):
        rundir.resume(out, steps=300)


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["gym:NoSuchEnv-v0"], "body.env_id: .*NoSuchEnv"),
        (["gym:CartPole-v1"], "action space is Discrete, not Box"),
        (["gym:Pendulum-v1", "--set", "body.sensors=[7]"], "index 7 is out of range"),
        (["gym:Pendulum-v1", "--set", "body.sensors=joint_velocity"], "not MuJoCo-based"),
        (["gym:Pendulum-v1", "--set", "gym.kwargs.nonsense=1"], r"gymnasium.make\('Pendulum-v1'"),
        (["gym:Pendulum-v1", "--set", "snake.max_speed=1"], "robot is 'gym', not 'snake'"),
        (["gym:"], "needs an environment id"),
    ],
)
def test_bad_gym_input_is_one_error_line(tmp_path, capsys, args, match):
    assert main(["run", *args, "--steps", "5", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert __import__("re").search(match, err), err


def test_events_other_than_set_param_are_refused_for_an_env():
    with pytest.raises(ConfigError, match="takes only set_param events"):
        build_config(
            "gym:Pendulum-v1",
            settings=[("events", '[{step = 5, kind = "add_obstacle", target = "box"}]')],
        )


def test_the_video_of_a_mujoco_env_is_rendered_by_the_env(tmp_path):
    out = _run(tmp_path, "ip", "gym:InvertedPendulum-v5", "--steps", "100")
    args = ["--seconds", "1", "--speed", "1", "--width", "160", "--height", "120"]
    assert main(["video", str(out), *args]) == 0
    frames = imageio.mimread(out / "video.mp4")
    assert len(frames) >= 20 and frames[0].shape == (120, 160, 3)
    assert np.std(frames[0]) > 5  # a picture, not a blank frame
