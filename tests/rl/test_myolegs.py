"""The MyoLegs walking task: spaces, the documented reward, the fall, and DEP on muscles."""

import gymnasium as gym
import numpy as np
import pytest

from homeokinesis.rl import myolegs
from homeokinesis.rl.wrappers import DEPSensors

pytestmark = pytest.mark.skipif(
    not myolegs.default_model().is_file(), reason="the myo_sim models are not here"
)


@pytest.fixture(scope="module")
def env():
    myolegs.register()
    e = gym.make(myolegs.ENV_ID)
    yield e
    e.close()


def test_spaces_and_seeded_reset(env):
    u = env.unwrapped
    assert env.action_space.shape == (80,) and (env.action_space.low == 0).all()
    assert env.observation_space.shape == (33 + 34 + 80,)
    o1, _ = env.reset(seed=3)
    o2, _ = env.reset(seed=3)
    o3, _ = env.reset(seed=4)
    assert np.array_equal(o1, o2) and not np.array_equal(o1, o3)
    assert u.data.qpos[2] == pytest.approx(0.92)
    assert env.spec.max_episode_steps == 1000


def test_reward_is_the_documented_one(env):
    env.reset(seed=0)
    u, c = env.unwrapped, env.unwrapped.cfg
    a = np.full(80, 0.3)
    before = u.data.xpos[u.model.body("pelvis").id, :2].copy()
    _, r, term, trunc, info = env.step(a)
    after = u.data.xpos[u.model.body("pelvis").id, :2]
    v = -(after[1] - before[1]) / 0.01
    assert info["forward_velocity"] == pytest.approx(v, rel=1e-12)
    effort = np.mean(u.data.act**2)
    want = c.forward_weight * v + c.healthy_reward - c.effort_weight * effort
    assert r == pytest.approx(want, rel=1e-12)
    assert not term and not trunc


def test_falls_end_the_episode(env):
    env.reset(seed=0)
    steps, term = 0, False
    while not term and steps < 400:  # limp muscles: the legs fold
        _, r, term, trunc, info = env.step(np.zeros(80))
        steps += 1
    assert term and info["pelvis_height"] < 0.7 and steps < 400


def test_dep_senses_muscle_lengths(env):
    w = DEPSensors(env)
    assert w.kind == "muscle"
    _, info = w.reset(seed=0)
    for _ in range(20):
        _, _, _, _, info = w.step(np.full(80, 0.5))
    s = info["dep_sensors"]
    assert s.shape == (80,) and (np.abs(s) <= 1).all() and np.ptp(s) > 0.5
