"""A Gymnasium environment as the world: ``homeokinesis run gym:ENV-ID``.

Any registered environment with Box observation and action spaces can be driven by our
controllers (:class:`homeokinesis.robots.gym.world.GymWorld`):

* motors: the controller's y in [-1, 1] is rescaled onto the action space's bounds,
  ``a = low + (y + 1) / 2 * (high - low)`` (the bounds must be finite);
* sensors (``body.sensors``): ``"auto"`` (default) is ``"joint_velocity"`` for a
  MuJoCo-based environment and ``"observation"`` for any other. ``"observation"``: every
  entry of the flattened observation; a list of indices: those entries (e.g. the joint
  velocities of Ant-v5, ``[19, 20, 21, 22, 23, 24, 25, 26]``). With ``body.obs_scale =
  "bounds"`` (default) an entry with finite bounds is mapped onto [-1, 1] by them,
  ``x = (o - mid) / half``, and an entry with infinite bounds is left as it is; ``"none"``
  leaves every entry. For MuJoCo-based environments the model file's wiring, read from
  the environment's own MjData: ``"joint_velocity"`` (the actuated joints' qdot /
  ``body.speed``), ``"joint_position"``, ``"actuator_length"``, ``"sensordata"``, each
  scaled as for a model file (``homeokinesis list --model``);
* one control step is one ``env.step``; the controller's interval is the env's ``dt``;
* termination and truncation reset the environment (``env.reset()``, its own random
  stream continued) and the controller keeps learning; the log marks each reset;
* rewards are logged (``AGENT/reward``: the reward of the step that led to the logged
  observation), never used.

Resume: MuJoCo-based environments (their state is ``MjData``, saved exactly), and pure
Python environments whose object pickles with its state; others are refused with a
message saying so.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

from homeokinesis.config import param, validate
from homeokinesis.errors import ConfigError

#: ``body.sensors`` choices besides a list of observation indices; the MuJoCo ones are a
#: model file's (robots/model_file/wiring.py), for MuJoCo-based environments only.
MUJOCO_SENSORS = ("joint_velocity", "joint_position", "actuator_length", "sensordata")
SENSOR_CHOICES = ("auto", "observation", *MUJOCO_SENSORS)
OBS_SCALES = ("bounds", "none")
PREFIX = "gym:"


def _toml_value_ok(v: Any) -> bool:
    if isinstance(v, bool | int | str):
        return True
    if isinstance(v, float):
        return math.isfinite(v)
    if isinstance(v, list | tuple):
        return all(_toml_value_ok(x) for x in v)
    return False


@dataclass(frozen=True)
class GymConfig:
    """A Gymnasium environment as the body (``homeokinesis run gym:ENV-ID``)."""

    robot: str = param("gym", "the robot: a Gymnasium environment", choices=("gym",))
    env_id: str = param("", "the registered environment id, e.g. 'Ant-v5'")
    kwargs: Any = param(
        default_factory=dict,
        help="keyword arguments of gymnasium.make (--set body.kwargs.NAME=VALUE)",
    )
    sensors: str | tuple[int, ...] = param(
        "auto",
        "the sensors: 'auto' (joint_velocity for MuJoCo-based envs, else observation), "
        "'observation' (every entry of the flattened observation), a list of indices into "
        "it, or for MuJoCo-based envs a model file's 'joint_velocity', 'joint_position', "
        "'actuator_length', 'sensordata'",
    )
    speed: float = param(
        10.0,
        "nominal joint speed of joint_velocity sensors: x = qdot / speed (rad/s, m/s)",
        gt=0.0,
    )
    obs_scale: str = param(
        "bounds",
        "'bounds': observation entries with finite bounds onto [-1, 1] by them (the rest "
        "as they are); 'none': every entry as it is",
        choices=OBS_SCALES,
    )

    def __post_init__(self) -> None:
        validate(self, context="body")
        if not isinstance(self.kwargs, dict) or not all(isinstance(k, str) for k in self.kwargs):
            raise ConfigError(
                f"body.kwargs must be a table of names to values, got {self.kwargs!r}"
            )
        for k, v in self.kwargs.items():
            if not _toml_value_ok(v):
                raise ConfigError(
                    f"body.kwargs.{k} = {v!r}: give a finite number, a string, true/false or "
                    "a list of them"
                )
        object.__setattr__(self, "kwargs", dict(self.kwargs))
        if isinstance(self.sensors, str) and self.sensors not in SENSOR_CHOICES:
            raise ConfigError(
                f"body.sensors = {self.sensors!r} is not valid; choose one of: "
                + ", ".join(repr(c) for c in SENSOR_CHOICES)
                + ", or a list of observation indices"
            )
        if isinstance(self.sensors, tuple):
            if not self.sensors:
                raise ConfigError("body.sensors is an empty list; pick at least one index")
            if any(i < 0 for i in self.sensors) or len(set(self.sensors)) != len(self.sensors):
                raise ConfigError(
                    f"body.sensors = {list(self.sensors)}: indices must be distinct and >= 0"
                )

    def __hash__(self) -> int:  # kwargs is a dict: hash what it holds
        items = repr(sorted(self.kwargs.items()))
        return hash((self.env_id, items, self.sensors, self.speed, self.obs_scale))


@dataclass(frozen=True)
class EnvInfo:
    """What a config needs to know of an environment before a run."""

    n_observation: int
    n_action: int
    dt: float
    mujoco: bool
    observation_low: tuple[float, ...]
    observation_high: tuple[float, ...]


def make_env(config: GymConfig, render_mode: str | None = None, **extra: Any) -> Any:
    """``gymnasium.make(env_id, **kwargs)``, every failure as one ConfigError line."""
    try:
        import gymnasium
    except ImportError:
        raise ConfigError(
            'a Gymnasium environment needs gymnasium: pip install "homeokinesis[gym]"'
        ) from None
    import homeokinesis.envs  # noqa: F401 (our own envs are registered ids too)

    if not config.env_id:
        raise ConfigError("robot 'gym' needs body.env_id (or run gym:ENV-ID)")
    try:
        gymnasium.spec(config.env_id)
    except gymnasium.error.Error as exc:
        raise ConfigError(f"body.env_id: {exc}") from None
    kwargs = {**config.kwargs, **extra}
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    try:
        return gymnasium.make(config.env_id, **kwargs)
    except Exception as exc:  # any env's own error: the user's kwargs or a missing extra
        text = " ".join(str(exc).split()) or type(exc).__name__
        raise ConfigError(
            f"gymnasium.make({config.env_id!r}, **{config.kwargs}) failed: {text}"
        ) from None


@functools.lru_cache(maxsize=32)
def inspect_env(config: GymConfig) -> EnvInfo:
    """The spaces and time step of the environment of ``config``, checked.

    Raises:
        ConfigError: unknown id, failing kwargs, spaces that are not Box, unbounded
            actions, sensor indices out of range.
    """
    import numpy as np
    from gymnasium import spaces

    env = make_env(config)
    try:
        obs, act = env.observation_space, env.action_space
        for what, space in (("observation", obs), ("action", act)):
            if not isinstance(space, spaces.Box):
                raise ConfigError(
                    f"{config.env_id}: its {what} space is {type(space).__name__}, not Box: "
                    "the controllers read and write real vectors"
                )
        if not (np.isfinite(act.low).all() and np.isfinite(act.high).all()):
            raise ConfigError(
                f"{config.env_id}: its action space is unbounded ({act}); the motors in "
                "[-1, 1] are rescaled onto finite bounds"
            )
        mujoco_based = hasattr(env.unwrapped, "data") and hasattr(env.unwrapped, "model")
        if config.sensors in MUJOCO_SENSORS and not mujoco_based:
            raise ConfigError(
                f"body.sensors = {config.sensors!r} reads MuJoCo's state, but "
                f"{config.env_id} is not MuJoCo-based; choose 'observation' or indices"
            )
        n = int(np.prod(obs.shape))
        if isinstance(config.sensors, tuple) and max(config.sensors) >= n:
            raise ConfigError(
                f"body.sensors: index {max(config.sensors)} is out of range; the observation "
                f"of {config.env_id} has {n} entries (0-{n - 1})"
            )
        dt = float(getattr(env.unwrapped, "dt", 0.0) or 0.0)
        low = np.asarray(obs.low, dtype=np.float64).reshape(-1)
        high = np.asarray(obs.high, dtype=np.float64).reshape(-1)
        return EnvInfo(
            n_observation=n,
            n_action=int(np.prod(act.shape)),
            dt=dt if math.isfinite(dt) and dt > 0 else 0.01,
            mujoco=mujoco_based,
            observation_low=tuple(low.tolist()),
            observation_high=tuple(high.tolist()),
        )
    finally:
        env.close()


def gym_scenario(env_id: str) -> Any:
    """The run of the environment ``env_id`` with one agent, ``agent0``: the paper rule
    with the snake's start (C diagonal, small; updates clipped to 0.005), one control
    step per env step at the env's ``dt``."""
    from homeokinesis.controllers import HomeokineticConfig
    from homeokinesis.run.config import Placement, RunConfig
    from homeokinesis.worlds.arena import WorldConfig

    body = GymConfig(env_id=env_id)
    info = inspect_env(body)
    return RunConfig(
        scenario=f"gym-{env_id.replace('/', '_')}",
        body=body,
        agents=(Placement(prefix="agent0"),),
        control_interval=info.dt,
        world=WorldConfig(timestep=info.dt),
        controller=HomeokineticConfig(
            init="diagonal", init_c_scale=0.1, clip_c=0.005, clip_h=0.005
        ),
    )
