"""The explorer's sensors (muscle lengths, joint angles) and the non-finite truncation."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from homeokinesis.errors import ConfigError
from homeokinesis.rl.wrappers import DEPSensors, NonFiniteTruncation

ARM = """
<mujoco>
  <compiler angle="radian"/>
  <option timestep="0.002"/>
  <worldbody>
    <site name="anchor_a" pos="0 0.1 0"/>
    <site name="anchor_b" pos="0 -0.1 0"/>
    <body name="arm">
      <joint name="elbow" type="hinge" axis="0 0 1" range="-1.5 1.5" limited="true"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.02" mass="0.5"/>
      <site name="tip_a" pos="0.2 0.02 0"/>
      <site name="tip_b" pos="0.2 -0.02 0"/>
    </body>
  </worldbody>
  <tendon>
    <spatial name="ta"><site site="anchor_a"/><site site="tip_a"/></spatial>
    <spatial name="tb"><site site="anchor_b"/><site site="tip_b"/></spatial>
  </tendon>
  <actuator>
    <muscle name="ma" tendon="ta" force="30"/>
    <muscle name="mb" tendon="tb" force="20"/>
  </actuator>
</mujoco>
"""

HINGES = ARM.replace(
    """<muscle name="ma" tendon="ta" force="30"/>
    <muscle name="mb" tendon="tb" force="20"/>""",
    """<motor joint="elbow" gear="1"/>""",
)


class _MjEnv(gym.Env):
    """A bare MuJoCo env over an MJCF string (model, data, ctrl from the action)."""

    def __init__(self, xml: str) -> None:
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        nu = self.model.nu
        self.action_space = gym.spaces.Box(-1.0, 1.0, (nu,))
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (2,))

    def _obs(self):
        return np.array([self.data.qpos[0], self.data.qvel[0]])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)
        return self._obs(), {}

    def step(self, action):
        self.data.ctrl[:] = action
        mujoco.mj_step(self.model, self.data, nstep=5)
        return self._obs(), float(self.data.qpos[0]), False, False, {}


def test_muscle_lengths_rescaled_by_running_range():
    env = DEPSensors(_MjEnv(ARM), kind="auto")
    assert env.kind == "muscle"
    _, info = env.reset(seed=0)
    lengths = [env.unwrapped.data.actuator_length.copy()]
    assert np.array_equal(info["dep_sensors"], np.zeros(2))  # no range yet: 0
    rng = np.random.default_rng(0)
    for _ in range(200):
        _, _, _, _, info = env.step(rng.uniform(0, 1, 2))
        length = env.unwrapped.data.actuator_length.copy()
        lengths.append(length)
        lo, hi = np.min(lengths, axis=0), np.max(lengths, axis=0)
        want = 2 * (length - lo) / (hi - lo) - 1
        np.testing.assert_allclose(info["dep_sensors"], want, rtol=0, atol=1e-12)
    assert (np.abs(info["dep_sensors"]) <= 1).all()
    assert np.ptp(np.array(lengths), axis=0).min() > 1e-3  # the arm did move


def test_muscle_force_term():
    plain = DEPSensors(_MjEnv(ARM), kind="muscle")
    forced = DEPSensors(_MjEnv(ARM), kind="muscle", force_scale=0.5)
    plain.reset(seed=0)
    forced.reset(seed=0)
    for _ in range(30):
        a = np.array([1.0, 0.2])
        _, _, _, _, i1 = plain.step(a)
        _, _, _, _, i2 = forced.step(a)
    d = forced.unwrapped.data
    f = -d.actuator_force / np.array([30.0, 20.0])
    assert (f > 0).all() and (f <= 1.2).all()  # muscles pull; near or under full force
    np.testing.assert_allclose(i2["dep_sensors"] - i1["dep_sensors"], 0.5 * f, atol=1e-12)


def test_joint_sensors_rescaled_by_range():
    env = DEPSensors(_MjEnv(HINGES))
    assert env.kind == "joint"
    env.reset(seed=0)
    for _ in range(50):
        _, _, _, _, info = env.step(np.array([0.3]))
    q = env.unwrapped.data.qpos[0]
    assert info["dep_sensors"][0] == pytest.approx(q / 1.5, abs=1e-15)


def test_wrong_kind_is_named():
    with pytest.raises(ConfigError, match="not muscles"):
        DEPSensors(_MjEnv(HINGES), kind="muscle")
    with pytest.raises(ConfigError, match="kind"):
        DEPSensors(_MjEnv(ARM), kind="tendon")
    with pytest.raises(ConfigError, match="not a MuJoCo env"):
        DEPSensors(gym.make("Pendulum-v1"))


class _Blows(gym.Env):
    """Finite for ``good`` steps, then NaN observations."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,))
    action_space = gym.spaces.Box(-1.0, 1.0, (1,))

    def __init__(self, good: int) -> None:
        self.good, self.t = good, 0

    def reset(self, *, seed=None, options=None):
        self.t = 0
        return np.zeros(2), {}

    def step(self, action):
        self.t += 1
        x = np.full(2, float(self.t)) if self.t <= self.good else np.full(2, np.nan)
        return x, 1.0, False, False, {"dep_sensors": x.copy()}


def test_nonfinite_observation_truncates_with_the_last_good_one():
    env = NonFiniteTruncation(_Blows(3))
    env.reset()
    for t in range(1, 4):
        obs, r, term, trunc, info = env.step(np.zeros(1))
        assert not trunc and r == 1.0 and obs[0] == t
    obs, r, term, trunc, info = env.step(np.zeros(1))
    assert trunc and not term and r == 0.0 and info["nonfinite"]
    assert np.array_equal(obs, [3.0, 3.0])
    assert np.isfinite(info["dep_sensors"]).all()
    assert env.truncations == 1


def test_unstable_mujoco_truncates():
    env = NonFiniteTruncation(_MjEnv(HINGES))
    env.reset(seed=0)
    env.step(np.zeros(1))
    env.unwrapped.data.qvel[0] = 1e200  # MuJoCo warns of a bad acceleration and resets
    obs, r, term, trunc, info = env.step(np.zeros(1))
    assert trunc and info["nonfinite"] and np.isfinite(obs).all()
    env.reset(seed=0)
    obs, r, term, trunc, info = env.step(np.zeros(1))
    assert not trunc
