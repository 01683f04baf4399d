"""Our robots as Gymnasium environments: the API contract, and the runner's physics exactly."""

import dataclasses
import re
import warnings
from pathlib import Path

import gymnasium
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import homeokinesis.envs as henvs
from homeokinesis.config import replace_path
from homeokinesis.controllers import make_controller
from homeokinesis.errors import ConfigError
from homeokinesis.run.config import scenario
from homeokinesis.run.runner import Simulation
from homeokinesis.wiring import Wiring

IDS = sorted(henvs.ENV_IDS)


def make(env_id="homeokinesis/Snake-v0", **kw):
    return gymnasium.make(env_id, **kw)


def random_actions(env, steps, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, size=(steps, *env.action_space.shape))


def rollout(env, actions, seed=None):
    obs, info = env.reset(seed=seed)
    out, infos = [obs], [info]
    for a in actions:
        obs, _, _, _, info = env.step(a)
        out.append(obs)
        infos.append(info)
    return np.array(out), infos


def test_ids_are_registered_with_their_scenarios_and_time_limit():
    for env_id, name in henvs.ENV_IDS.items():
        spec = gymnasium.spec(env_id)
        assert spec.kwargs["scenario"] == name
        assert spec.max_episode_steps == henvs.MAX_EPISODE_STEPS == 10_000
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        henvs.register_envs()  # again: no "overriding" warning, nothing changes
    env = gymnasium.make("homeokinesis.envs:homeokinesis/Stamper-v0")  # Gymnasium's module:id
    assert env.unwrapped.config.scenario == "stamper-free"
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_check_env_passes(env_id):
    env = make(env_id, render_mode="rgb_array", width=64, height=48)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=False)
    # the only remarks allowed: the snakes' sensors are unbounded (documented choice)
    remarks = [str(w.message) for w in caught]
    unexpected = [m for m in remarks if "infinity" not in m]
    assert not unexpected, unexpected
    if env_id == "homeokinesis/Stamper-v0":
        assert not remarks
    env.close()


def test_spaces_names_and_the_cage_order():
    env = make("homeokinesis/SnakeCage-v0").unwrapped
    assert env.observation_space.shape == env.action_space.shape == (10,)
    assert env.observation_space.dtype == env.action_space.dtype == np.float64
    assert np.all(env.action_space.low == -1.0) and np.all(env.action_space.high == 1.0)
    assert np.all(np.isinf(env.observation_space.low))
    assert env.sensor_names[:2] == ("snake0/j0_pitch", "snake0/j1_yaw")
    assert env.sensor_names[5] == "snake1/j0_pitch"
    assert env.motor_names == env.sensor_names
    assert [r.prefix for r in env.robots] == ["snake0", "snake1"]
    assert env.sensor_slices == [slice(0, 5), slice(5, 10)]
    obs, _ = env.reset()
    for a in random_actions(env, 20):
        obs, *_ = env.step(a)
    for r, sl in zip(env.robots, env.sensor_slices):
        x = np.empty(5)
        r.read_sensors(env.data, x)
        np.testing.assert_array_equal(obs[sl], x)
    # each snake's motors are its own slice of the action
    y = np.zeros(10)
    y[5:] = 0.5
    env.step(y)
    g = env.robots[1].config.max_speed
    assert np.all(env.data.ctrl[env.motor_slices[1]] == 0.5 * g)
    assert np.all(env.data.ctrl[env.motor_slices[0]] == 0.0)
    stamper = make("homeokinesis/Stamper-v0").unwrapped
    assert stamper.sensor_names == ("stamper0/ir_left", "stamper0/ir_right")
    assert stamper.motor_names == ("stamper0/pole_x", "stamper0/pole_y")
    assert np.all(stamper.observation_space.low == 0.0)
    assert np.all(stamper.observation_space.high >= 1.0)
    assert np.all(stamper.observation_space.high <= np.nextafter(1.0, 2.0))


@pytest.mark.parametrize("env_id", IDS)
def test_same_actions_from_the_same_reset_give_the_same_observations(env_id):
    env = make(env_id)
    actions = random_actions(env, 150)
    first, infos_1 = rollout(env, actions, seed=1)
    again, infos_2 = rollout(env, actions, seed=2)  # a seed changes nothing in the world
    np.testing.assert_array_equal(first, again)
    assert infos_1 == infos_2
    other = make(env_id, render_mode="rgb_array", width=32, height=24)
    obs, _ = other.reset()
    seq = [obs]
    for t, a in enumerate(actions):  # rendering in between changes nothing either
        if t % 25 == 0:  # (a frame takes 0.1 s on a CPU)
            assert other.render().shape == (24, 32, 3)
        seq.append(other.step(a)[0])
    np.testing.assert_array_equal(first, np.array(seq))
    assert np.abs(first).max() > 0.0  # it did move
    other.close()
    other.close()  # twice is fine


def test_actions_wrong_shape_or_nan_are_errors_out_of_range_is_clipped():
    env = make().unwrapped
    env.reset()
    state = env.data.qpos.copy()
    for bad, words in (
        (np.zeros(4), "shape (5,)"),
        (np.zeros((1, 5)), "got shape (1, 5)"),
        (np.array([0.0, np.nan, 0.0, 0.0, np.inf]), "indices [1, 4]"),
        (np.zeros(5, dtype=complex), "complex"),
        (np.array(["a"] * 5), "not numeric"),
    ):
        with pytest.raises(henvs.ActionError, match=re.escape(words)):
            env.step(bad)
        assert isinstance(henvs.ActionError(), ValueError)
    np.testing.assert_array_equal(env.data.qpos, state)  # nothing changed
    big = np.array([3.0, -2.0, 1.5, -1.0, 0.25])
    env.reset()
    clipped = [env.step(big)[0] for _ in range(5)]
    env.reset()
    exact = [env.step(np.clip(big, -1, 1))[0] for _ in range(5)]
    np.testing.assert_array_equal(clipped, exact)
    assert big[0] == 3.0  # the caller's array is not changed
    obs, *_ = env.step([0.1] * 5)  # any real sequence of the right shape
    assert obs.shape == (5,)


def test_reset_seeds_np_random_and_refuses_unknown_options():
    env = make().unwrapped
    env.reset(seed=5)
    a = env.np_random.random()
    env.reset(seed=5)
    assert env.np_random.random() == a
    env.reset(options={})
    with pytest.raises(ConfigError, match="unknown reset options"):
        env.reset(options={"start": 1})


def test_settings_and_config_keywords():
    env = make(settings={"snake.max_force": 80, "world.floor_friction": 0.5}).unwrapped
    assert env.config.body.max_force == 80.0
    assert np.all(env.model.actuator_forcerange[:, 1] == 80.0)
    assert env.config.world.floor_friction == 0.5
    cfg = replace_path(scenario("snake"), "body.n_segments", 4)
    env = make(config=cfg).unwrapped
    assert env.observation_space.shape == (3,)
    cfg = scenario("stamper-free")
    env = make(config=cfg, settings={"world.timestep": 0.005}).unwrapped
    assert env.model.opt.timestep == 0.005 and env.config.substeps == 2
    env.reset()
    env.step(np.zeros(2))  # one control step of 10 ms: two physics steps
    assert env.data.time == pytest.approx(0.010, abs=1e-12)
    with pytest.raises(ConfigError, match="max_forse"):
        make(settings={"snake.max_forse": 80})
    with pytest.raises(ConfigError, match="scripted events"):
        make(config=scenario("stamper"))
    with pytest.raises(ConfigError, match="reward"):
        make(reward="distance")
    with pytest.raises(ConfigError, match="RunConfig"):
        make(config={"robot": "snake"})
    with pytest.raises(ConfigError, match="render_mode"):
        henvs.HomeokinesisEnv("snake", render_mode="human")  # (make wraps rgb_array for it)


def test_info_holds_the_observables_as_floats_and_the_forward_reward():
    env = make(reward="forward")
    obs, info = env.reset()
    assert info["snake0/center_x"] == pytest.approx(-3.0)
    assert info["snake0/altitude_min"] == pytest.approx(0.102, abs=1e-3)
    assert all(type(v) is float for v in info.values())
    assert len(info) == 1 + len(env.unwrapped.robots[0].observable_names)
    start, total = info["snake0/center_x"], 0.0
    for a in random_actions(env, 100):
        obs, reward, terminated, truncated, info = env.step(a)
        assert type(reward) is float and terminated is False and truncated is False
        total += reward
    assert total == pytest.approx(info["snake0/center_x"] - start, abs=1e-12)
    assert info["time"] == pytest.approx(1.0)
    plain = make()
    plain.reset()
    assert plain.step(np.ones(5))[1] == 0.0
    cage = make("homeokinesis/SnakeCage-v0")
    _, info = cage.reset()
    assert info["contacts/snake0-snake1"] == 0.0


def test_time_limit_truncates():
    env = make(max_episode_steps=3)
    env.reset()
    flags = [env.step(np.zeros(5))[3] for _ in range(3)]
    assert flags == [False, False, True]


def run_seeds(cfg):
    """The controller seeds and wiring generators the runner gives each agent."""
    pairs = [s.spawn(2) for s in np.random.SeedSequence(cfg.seed).spawn(len(cfg.agents))]
    return [
        (int(c.generate_state(1, dtype=np.uint64)[0]), np.random.default_rng(w)) for c, w in pairs
    ]


def runner_steps(cfg, steps):
    """x_t and y_t of every agent for t < steps, from the project's own runner."""
    sim = Simulation(cfg)
    xs, ys = [], []
    for t in range(steps):
        sim.run(t + 1, final=False)
        xs.append(np.concatenate([a.x for a in sim.agents]))
        ys.append(np.concatenate([a.y for a in sim.agents]))
    return np.array(xs), np.array(ys)


NO_SENSOR_NOISE = {"wiring.sensor_noise.kind": "none"}
HALF_CHEETAH = str(Path(gymnasium.__file__).parent / "envs/mujoco/assets/half_cheetah.xml")
MOTOR_NOISE_ONLY = {**NO_SENSOR_NOISE, "wiring.motor_noise.kind": "white-uniform"}


@pytest.mark.parametrize(
    "name, wiring",
    [
        ("snake", NO_SENSOR_NOISE),
        ("snake-cage", NO_SENSOR_NOISE),
        ("stamper-free", NO_SENSOR_NOISE),
        # at rest and with no noise at all the snakes hardly move (|y| < 1e-5); motor
        # noise (sent to the world, so part of the action) moves them, sensors still clean
        ("snake", MOTOR_NOISE_ONLY),
        ("snake-cage", MOTOR_NOISE_ONLY),
        ("stamper-free", MOTOR_NOISE_ONLY),
        ("snake", {}),  # the run's own sensor noise: the runner's x are the clean sensors
        # any body of a MuJoCo world: a model file of another project, wired by its joints
        (HALF_CHEETAH, MOTOR_NOISE_ONLY),
    ],
)
def test_the_env_is_the_runners_physics_bit_for_bit(name, wiring):
    steps = 200
    cfg = scenario(name)
    for key, value in wiring.items():
        cfg = replace_path(cfg, key, value)
    sim_x, sim_y = runner_steps(cfg, steps)
    if name in henvs.ENV_IDS.values():  # through the registered id, as users make it
        env_id = next(k for k, v in henvs.ENV_IDS.items() if v == name)
        env = make(env_id, config=cfg).unwrapped
    else:
        env = henvs.HomeokinesisEnv(config=cfg)
    obs, _ = env.reset(seed=123)
    # the controllers and their wiring, seeded as the runner seeds them
    seeds = run_seeds(cfg)
    wired = []
    for r, (seed, rng) in zip(env.robots, seeds):
        ctrl = make_controller(
            cfg.controller.rule, r.n_sensors, r.n_motors, config=cfg.controller, seed=seed
        )
        wired.append(Wiring(ctrl, cfg.wiring, rng))
    # with no noise at all, the policy (the scenario's settings) acts as the controller
    policy = None
    if len(env.robots) == 1 and wiring == NO_SENSOR_NOISE:
        policy = henvs.SelfOrganizingPolicy.for_env(env, seed=seeds[0][0])
    for t in range(steps):
        assert np.array_equal(obs, sim_x[t]), (t, obs, sim_x[t])
        y = np.concatenate([w.step(obs[sl]) for w, sl in zip(wired, env.sensor_slices)])
        assert np.array_equal(y, sim_y[t]), t
        if policy is not None:
            assert np.array_equal(policy.act(obs), y), t
        obs, *_ = env.step(y)
    moving = wiring != NO_SENSOR_NOISE or name == "stamper-free"
    assert np.ptp(sim_x, axis=0).max() > (1e-2 if moving else 0.0)  # the sensors changed


def test_a_model_files_body_names_its_channels_and_other_worlds_are_refused():
    env = henvs.HomeokinesisEnv(HALF_CHEETAH)
    with pytest.raises(AttributeError):  # the state is the world's: stepping is bound to it
        env.data = mujoco.MjData(env.model)
    assert env.data is env.world.data
    assert env.sensor_names[:2] == ("body0/bthigh", "body0/bshin")  # joint velocities
    assert env.motor_names[:2] == ("body0/bthigh", "body0/bshin")
    assert env.observation_space.shape == (6,)
    assert np.all(np.isinf(env.observation_space.low))
    obs, info = env.reset()
    assert obs.shape == (6,) and "body0/root_x" in info
    # a Gymnasium env's own world is not ours to wrap: one line that says what to do
    with pytest.raises(ConfigError, match="robot 'gym'.*gymnasium.make"):
        henvs.HomeokinesisEnv("gym:Swimmer-v5")


def test_render_frames_from_the_tracking_camera():
    env = make("homeokinesis/Stamper-v0", render_mode="rgb_array", width=80, height=60)
    env.reset()
    a = env.render()
    b = env.render()
    assert a.shape == (60, 80, 3) and a.dtype == np.uint8 and a.std() > 1.0
    assert a is not b and np.array_equal(a, b)
    assert env.unwrapped._camera == "track"
    env.close()
    assert env.unwrapped._renderer is None
    big = make(render_mode="rgb_array", width=1300, height=740)  # beyond the model's offscreen
    big.reset()
    assert big.render().shape == (740, 1300, 3)
    big.close()
    none = make().unwrapped
    none.reset()
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        assert none.render() is None
    assert isinstance(none.model, mujoco.MjModel)
    assert dataclasses.is_dataclass(none.config)
