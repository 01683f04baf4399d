"""Any learning rule as a policy for any Box env: ours, and one without MuJoCo."""

import re

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces

import homeokinesis.envs as henvs
from homeokinesis.controllers import make_controller
from homeokinesis.errors import ConfigError, SensorError
from homeokinesis.wiring import NoiseConfig, WiringConfig

Policy = henvs.SelfOrganizingPolicy


def test_it_brings_the_snake_env_alive():
    env = gymnasium.make("homeokinesis/Snake-v0")
    policy = Policy.for_env(env, seed=0)
    assert policy.controller.config == env.unwrapped.config.controller  # the scenario's
    assert policy.obs_scale == "none" and policy.wiring_config == env.unwrapped.config.wiring
    obs, info = env.reset(seed=0)
    start = np.array([info["snake0/center_x"], info["snake0/center_y"]])
    ys = []
    for _ in range(1000):
        action = policy.act(obs)
        assert action in env.action_space
        ys.append(action)
        obs, _, _, _, info = env.step(action)
    ys = np.array(ys)
    assert np.abs(ys[:100]).mean() < 0.1 < 0.3 < np.abs(ys[-300:]).mean()  # it came alive
    end = np.array([info["snake0/center_x"], info["snake0/center_y"]])
    assert np.linalg.norm(end - start) > 0.3  # and went somewhere


def test_plain_constructor_on_our_env_and_other_rules():
    env = gymnasium.make("homeokinesis/Stamper-v0")
    for rule in ("homeokinetic", "sox", "dep"):
        policy = Policy(env.observation_space, env.action_space, rule=rule, seed=1)
        assert policy.controller.rule == rule
        obs, _ = env.reset()
        for _ in range(50):
            obs, *_ = env.step(policy.act(obs))
    with pytest.raises(ConfigError, match="eps_q"):
        Policy(env.observation_space, env.action_space, eps_q=0.1)
    with pytest.raises(ConfigError, match="unknown rule"):
        Policy(env.observation_space, env.action_space, rule="ppo")


def test_pendulum_without_mujoco_learns_and_keeps_learning_across_episodes():
    env = gymnasium.make("Pendulum-v1")  # obs Box [-1, 1] x [-1, 1] x [-8, 8], float32
    policy = Policy(env.observation_space, env.action_space, seed=3, eps_c=0.2)
    c0 = policy.controller.params()["C"].copy()
    obs, _ = env.reset(seed=0)
    actions = []
    for _ in range(400):
        action = policy.act(obs)
        assert action.shape == (1,) and action.dtype == np.float32
        assert -2.0 <= action[0] <= 2.0
        actions.append(action[0])
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:  # Pendulum truncates at 200 steps
            obs, _ = env.reset()
            policy.reset()
    c1 = policy.controller.params()["C"].copy()
    assert not np.array_equal(c0, c1)  # it learned, across the episode boundary
    assert np.std(actions) > 0.01
    policy.reset(fresh=True)  # a new controller, as the policy was made
    np.testing.assert_array_equal(policy.controller.params()["C"], c0)


def test_same_seed_same_actions_and_the_first_act_after_reset_does_not_learn():
    space = spaces.Box(-1.0, 1.0, shape=(3,), dtype=np.float64)
    rng = np.random.default_rng(0)
    xs = rng.uniform(-1, 1, size=(60, 3))
    a, b = Policy(space, space, seed=7), Policy(space, space, seed=7)
    np.testing.assert_array_equal([a.act(x) for x in xs], [b.act(x) for x in xs])
    c = a.controller.params()["C"].copy()
    a.reset()
    a.act(xs[0])
    np.testing.assert_array_equal(a.controller.params()["C"], c)  # no cross-episode step
    a.act(xs[1])
    assert not np.array_equal(a.controller.params()["C"], c)  # learning goes on
    frozen = Policy(space, space, seed=7, learn=False)
    c = frozen.controller.params()["C"].copy()
    for x in xs[:10]:
        frozen.act(x)
    np.testing.assert_array_equal(frozen.controller.params()["C"], c)


def test_scaling_by_bounds_sensor_subsets_and_action_bounds_as_documented():
    obs_space = spaces.Box(
        np.array([0.0, -np.inf, 2.0, -5.0]), np.array([10.0, np.inf, 4.0, 5.0]), dtype=np.float64
    )
    act_space = spaces.Box(np.array([0.0, -3.0]), np.array([4.0, 1.0]), dtype=np.float64)
    policy = Policy(obs_space, act_space, seed=2, sensors=[0, 1, 2], noise=None)
    ctrl = make_controller("homeokinetic", 3, 2, seed=2)  # the bare controller it wraps
    rng = np.random.default_rng(1)
    for _ in range(30):
        obs = rng.uniform([0, -50, 2, -5], [10, 50, 4, 5])
        x = np.array([(obs[0] - 5.0) / 5.0, obs[1], (obs[2] - 3.0) / 1.0])
        y = ctrl.step(x).copy()
        action = policy.act(obs)
        np.testing.assert_array_equal(
            action, np.clip([2.0 + 2.0 * y[0], -1.0 + 2.0 * y[1]], act_space.low, act_space.high)
        )
    as_is = Policy(obs_space, act_space, seed=2, sensors=[0, 1, 2], noise=None, obs_scale="none")
    ctrl = make_controller("homeokinetic", 3, 2, seed=2)
    obs = np.array([7.0, 1.0, 3.5, 0.0])
    np.testing.assert_array_equal(as_is.act(obs)[1], -1.0 + 2.0 * ctrl.step(obs[:3])[1])
    # any Box shape: flattened in, reshaped out
    grid = Policy(spaces.Box(-1, 1, (2, 3)), spaces.Box(-1, 1, (2, 2)), seed=0)
    assert grid.n_sensors == 6 and grid.n_motors == 4
    assert grid.act(np.zeros((2, 3))).shape == (2, 2)


def test_noise_options():
    space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float64)
    none = NoiseConfig(kind="none")
    assert Policy(space, space, noise=0).wiring_config.sensor_noise == none
    assert Policy(space, space, noise=None).wiring_config.sensor_noise == none
    default = Policy(space, space).wiring_config.sensor_noise
    assert default == NoiseConfig(kind="white-uniform", strength=0.1)
    normal = NoiseConfig(kind="white-normal", strength=0.05)
    assert Policy(space, space, noise=normal).wiring_config.sensor_noise == normal
    wiring = WiringConfig(sensor_noise=none, motor_noise=normal)
    assert Policy(space, space, noise=wiring).wiring_config == wiring
    for bad in (-0.1, float("nan"), "loud", True):
        with pytest.raises(ConfigError, match="noise"):
            Policy(space, space, noise=bad)
    # seeded: the same seed, the same noisy actions; another seed, others
    x = np.full(2, 0.3)
    first = [Policy(space, space, seed=5).act(x) for _ in range(2)]
    np.testing.assert_array_equal(first[0], first[1])
    assert not np.array_equal(first[0], Policy(space, space, seed=6).act(x))


def test_bad_observations_raise_clear_errors_and_change_nothing():
    env = gymnasium.make("Pendulum-v1")
    policy = Policy(env.observation_space, env.action_space, seed=0)
    policy.act(np.array([1.0, 0.0, 0.5], dtype=np.float32))
    state = policy.controller.inspect()
    for bad, words in (
        (np.zeros(2), "must have shape (3,)"),
        (np.zeros((1, 3)), "got shape (1, 3)"),
        (np.array([0.0, np.nan, 1.0]), "NaN or Inf at indices [1]"),
        (np.array([np.inf, 0.0, 1.0]), "NaN or Inf at indices [0]"),
        (np.zeros(3, dtype=complex), "complex"),
        (np.array(["a", "b", "c"]), "not numeric"),
    ):
        with pytest.raises(SensorError, match=re.escape(words)):
            policy.act(bad)
    after = policy.controller.inspect()
    assert after["t"] == state["t"]
    np.testing.assert_array_equal(after["C"], state["C"])
    assert isinstance(SensorError("x"), ValueError)
    sub = Policy(spaces.Box(-1, 1, (4,)), spaces.Box(-1, 1, (1,)), sensors=[3, 1])
    with pytest.raises(SensorError, match=re.escape("indices [1]")):
        sub.act(np.array([0.0, np.nan, 0.0, 0.0]))  # named by its index in the observation
    sub.act(np.array([np.nan, 0.0, 0.0, 0.0]))  # an entry it does not read


def test_bad_spaces_and_arguments_are_errors():
    box = spaces.Box(-1.0, 1.0, shape=(2,))
    with pytest.raises(ConfigError, match="Box"):
        Policy(spaces.Discrete(3), box)
    with pytest.raises(ConfigError, match="Box"):
        Policy(box, spaces.Discrete(3))
    with pytest.raises(ConfigError, match="finite bounds"):
        Policy(box, spaces.Box(-np.inf, np.inf, shape=(2,)))
    for sensors in ([], [2], [0, 0], [-1], [0.5]):
        with pytest.raises(ConfigError, match="sensors"):
            Policy(box, box, sensors=sensors)
    with pytest.raises(ConfigError, match="obs_scale"):
        Policy(box, box, obs_scale="minmax")
    assert "homeokinetic" in repr(Policy(box, box))
