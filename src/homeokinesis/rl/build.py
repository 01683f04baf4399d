"""Building an RL run's pieces from its settings: envs, the agent, the explorer."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from homeokinesis.errors import ConfigError
from homeokinesis.rl.config import RLConfig
from homeokinesis.rl.explorer import Explorer, observation_scaling
from homeokinesis.rl.schemes import Schedule
from homeokinesis.rl.wrappers import DEPSensors, NonFiniteTruncation


def _register() -> None:
    from homeokinesis.rl import myolegs

    myolegs.register()
    try:  # our robots' envs (homeokinesis/Snake-v0, ...)
        import homeokinesis.envs  # noqa: F401
    except ImportError:
        pass


def make_env(cfg: RLConfig) -> gym.Env:
    """One env of the run: the id, then DEPSensors (if the explorer reads actuators), the
    non-finite truncation, and SB3's Monitor (episode returns)."""
    from stable_baselines3.common.monitor import Monitor

    _register()
    env = _base_env(cfg)
    for what, space in (("action", env.action_space), ("observation", env.observation_space)):
        if not isinstance(space, gym.spaces.Box):
            raise ConfigError(f"env {cfg.env!r}: its {what} space is not a Box")
    kind = sensor_kind(cfg, env)
    if kind != "observation":
        env = DEPSensors(env, kind=kind, force_scale=cfg.force_scale)
    return Monitor(NonFiniteTruncation(env))


MODEL_FILE_EPISODE = 1000
"""Episode length of a model file's env, env steps (10 s at the default 10 ms)."""


def _ours(env_id: str) -> bool:
    """Whether ``env_id`` is one of our robots' envs (they take a ``reward`` keyword)."""
    try:
        from homeokinesis.envs import ENV_IDS
    except ImportError:
        return False
    return env_id in ENV_IDS


def _base_env(cfg: RLConfig) -> gym.Env:
    """The env of ``cfg.env``, with its time limit, before our wrappers."""
    if cfg.env.endswith(".xml"):
        from homeokinesis.envs import HomeokinesisEnv

        reward = "forward" if cfg.reward == "auto" else cfg.reward
        env = HomeokinesisEnv(cfg.env, reward=reward)
        limit = cfg.max_episode_steps or MODEL_FILE_EPISODE
        return gym.wrappers.TimeLimit(env, max_episode_steps=limit)
    kwargs: dict[str, Any] = {}
    if cfg.max_episode_steps is not None:
        kwargs["max_episode_steps"] = cfg.max_episode_steps
    if _ours(cfg.env):
        kwargs["reward"] = "forward" if cfg.reward == "auto" else cfg.reward
    elif cfg.reward != "auto":
        raise ConfigError(
            f"reward = {cfg.reward!r} applies to our robots' envs and model files only; "
            f"{cfg.env} has its own reward (leave reward = 'auto')"
        )
    try:
        return gym.make(cfg.env, **kwargs)
    except gym.error.Error as exc:
        raise ConfigError(f"env {cfg.env!r}: {' '.join(str(exc).split())}") from None


def sensor_kind(cfg: RLConfig, env: gym.Env) -> str:
    """ "muscle", "joint" or "observation": what the explorer senses in this env."""
    if cfg.sensors != "auto":
        return cfg.sensors
    import mujoco

    u = env.unwrapped
    model = getattr(u, "model", None)
    if not isinstance(model, mujoco.MjModel) or hasattr(u, "robots"):
        return "observation"  # not MuJoCo, or our robots' env: its observation is sensors
    if (model.actuator_dyntype == mujoco.mjtDyn.mjDYN_MUSCLE).all():
        return "muscle"
    if (model.actuator_trntype == mujoco.mjtTrn.mjTRN_JOINT).all():
        return "joint"
    return "observation"


def make_vec(cfg: RLConfig) -> Any:
    """The run's training envs: SB3's DummyVecEnv of n_envs (one process, one batch)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    return DummyVecEnv([lambda: make_env(cfg) for _ in range(cfg.n_envs)])


def agent_kwargs(cfg: RLConfig, vec: Any) -> dict[str, Any]:
    """The SB3 constructor's keywords of the run's settings."""
    kw: dict[str, Any] = {
        "learning_rate": cfg.learning_rate,
        # no more than the run's steps: SB3 allocates (and a checkpoint stores) it whole
        "buffer_size": min(cfg.buffer_size, cfg.steps),
        "learning_starts": cfg.explore.warmup_steps,
        "batch_size": cfg.batch_size,
        "gamma": cfg.gamma,
        "policy_kwargs": {"net_arch": list(cfg.net_arch)},
        "seed": cfg.seed,
        "device": "cpu",
        "verbose": 0,
    }
    if cfg.algo == "td3" and cfg.action_noise > 0:
        from stable_baselines3.common.noise import NormalActionNoise

        m = vec.action_space.shape[0]
        kw["action_noise"] = NormalActionNoise(np.zeros(m), np.full(m, cfg.action_noise))
    return kw


def attach_explorer(cfg: RLConfig, model: Any) -> None:
    """Give the agent its explorer and schedule (seeded by children of cfg.seed)."""
    vec = model.env
    env0 = vec.envs[0]
    kind = sensor_kind(cfg, env0)
    n_motors = int(np.prod(vec.action_space.shape))
    explorer_seed, schedule_seed = np.random.SeedSequence(cfg.seed).spawn(2)
    schedule = Schedule(
        cfg.explore, cfg.n_envs, int(schedule_seed.generate_state(1, dtype=np.uint64)[0])
    )
    explorer = None
    if cfg.explore.uses_explorer:
        if kind == "observation":
            space = vec.observation_space
            centre, half = observation_scaling(space.low, space.high)
            n_sensors = centre.size
        else:
            centre = half = None
            n_sensors = n_motors
        explorer = Explorer(
            cfg.explore.controller,
            cfg.n_envs,
            n_sensors,
            n_motors,
            seed=int(explorer_seed.generate_state(1, dtype=np.uint64)[0]),
            centre=centre,
            half=half,
        )
    model.setup_exploration(explorer, schedule, "observation" if kind == "observation" else "info")
