"""An env's state taken and put back: the copy continues as the original, bit for bit."""

import pickle

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.monitor import Monitor

from homeokinesis.rl import env_state
from homeokinesis.rl.wrappers import DEPSensors, NonFiniteTruncation


def _make(env_id):
    return Monitor(NonFiniteTruncation(DEPSensors(gym.make(env_id))))


@pytest.mark.parametrize("env_id", ["Ant-v5", "InvertedPendulum-v5"])
def test_state_round_trip(env_id):
    rng = np.random.default_rng(0)
    e = _make(env_id)
    e.reset(seed=3)
    for _ in range(3):
        e.step(rng.uniform(-0.05, 0.05, e.action_space.shape))
    copy = _make(env_id)
    assert env_state.restorable(copy)
    env_state.set_state(copy, pickle.loads(pickle.dumps(env_state.get_state(e))))
    ends = 0
    for _ in range(60):
        a = rng.uniform(-1, 1, e.action_space.shape)
        r1, r2 = e.step(a), copy.step(a)
        assert np.array_equal(r1[0], r2[0]) and r1[1:4] == r2[1:4]
        assert np.array_equal(r1[4]["dep_sensors"], r2[4]["dep_sensors"])
        if r1[2] or r1[3]:
            ends += 1
            assert np.array_equal(e.reset()[0], copy.reset()[0])  # the env's own stream
    assert env_id == "Ant-v5" or ends > 0


def test_other_wrappers_are_refused():
    e = _make("InvertedPendulum-v5")
    e.reset(seed=0)
    with pytest.raises(ValueError, match="wrappers"):
        env_state.set_state(gym.make("InvertedPendulum-v5"), env_state.get_state(e))
