"""Any registered learning rule as a policy for any Gymnasium env with Box spaces.

:class:`SelfOrganizingPolicy` wraps a controller (:func:`homeokinesis.make_controller`) as
``act(observation) -> action``. It learns at every call, as the controller does in a run:
no reward is used, the behaviour self-organises from the sensorimotor loop itself, so it
serves as an exploration policy, a source of rich motion for data collection, or a
behaviour generator in its own right.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from homeokinesis.controllers.base import Controller
from homeokinesis.controllers.registry import DEFAULT_RULE, make_controller
from homeokinesis.errors import ConfigError, SensorError
from homeokinesis.wiring import NoiseConfig, Wiring, WiringConfig

OBS_SCALES = ("bounds", "none")
"""``obs_scale`` choices of :class:`SelfOrganizingPolicy`."""


def _box(space: Any, what: str) -> spaces.Box:
    if not isinstance(space, spaces.Box):
        raise ConfigError(
            f"{what} must be a gymnasium.spaces.Box, got {type(space).__name__}: "
            "the controllers read and write real vectors"
        )
    return space


def _wiring_config(noise: Any) -> WiringConfig:
    none = NoiseConfig(kind="none")
    if noise is None:
        return WiringConfig(sensor_noise=none, motor_noise=none)
    if isinstance(noise, WiringConfig):
        return noise
    if isinstance(noise, NoiseConfig):
        return WiringConfig(sensor_noise=noise, motor_noise=none)
    if isinstance(noise, bool) or not isinstance(noise, int | float | np.integer | np.floating):
        raise ConfigError(
            "noise must be a strength >= 0, None, a NoiseConfig or a WiringConfig, got "
            f"{type(noise).__name__}"
        )
    if not (np.isfinite(noise) and noise >= 0):
        raise ConfigError(f"noise must be a finite strength >= 0, got {noise}")
    if noise == 0:
        return WiringConfig(sensor_noise=none, motor_noise=none)
    return WiringConfig(
        sensor_noise=NoiseConfig(kind="white-uniform", strength=float(noise)), motor_noise=none
    )


class SelfOrganizingPolicy:
    """A self-organising controller of any registered rule as a policy for a Box env.

    Args:
        observation_space: the env's observation space, a ``Box`` of any shape (it is
            flattened, C order).
        action_space: the env's action space, a ``Box`` of any shape with finite bounds.
        rule: the learning rule: "homeokinetic" (the paper's, default), "sox" or "dep".
        seed: seed of the controller's initial random draws (None: fresh entropy).
        sensors: indices into the flattened observation of the entries the controller
            sees (None: all), distinct; e.g. only the joint angles of a larger state.
        obs_scale: how an observation becomes the controller's input:
            "bounds" (default): entries whose Box bounds are both finite are mapped
            linearly onto [-1, 1], ``(x - (high + low) / 2) / ((high - low) / 2)``,
            the rest are passed as they are (a value outside the bounds maps outside
            [-1, 1]; it is not clipped); "none": every entry as it is.
        noise: noise between the observation and the controller, as a run's wiring
            adds it (:mod:`homeokinesis.wiring`): a number s: white uniform sensor noise
            ``s * U(-1, 1)`` added to each scaled input (default 0.1, LpzRobots' usual);
            0 or None: none; a ``NoiseConfig``: that sensor noise; a ``WiringConfig``:
            its sensor and motor noise (motor noise is added to ``y``, clipped to
            [-1, 1], and the controller is told the values sent). Its stream is seeded
            from ``seed``. The noise matters: in a deterministic world at rest the
            controller's model error is zero and the rule has nothing to learn from
            (measured: on Snake-v0 without noise the motors stay at 1e-12 after 3 000
            steps; with 0.1 the snake comes alive after some 400).
        learn: learn at every :meth:`act` (default); False acts with frozen parameters.
        **settings: the rule's settings (e.g. ``eps_c=0.05``, ``config=...``), as for
            :func:`make_controller`; an unknown one is an error listing the valid ones.

    The action is the controller's output ``y`` in [-1, 1] mapped linearly onto the action
    space's bounds, ``(high + low) / 2 + y (high - low) / 2`` (exactly ``y`` for bounds
    [-1, 1]), clipped to them against rounding, reshaped to the space's shape and cast
    to its dtype: a new array each call.

    Raises:
        ConfigError: a space that is not a Box, an action space with infinite bounds, bad
            ``sensors`` or ``obs_scale``, an unknown rule or setting.
    """

    def __init__(
        self,
        observation_space: spaces.Box,
        action_space: spaces.Box,
        rule: str = DEFAULT_RULE,
        seed: int | None = None,
        sensors: Sequence[int] | None = None,
        *,
        obs_scale: str = "bounds",
        noise: float | NoiseConfig | WiringConfig | None = 0.1,
        learn: bool = True,
        **settings: Any,
    ) -> None:
        obs_box = _box(observation_space, "observation_space")
        act_box = _box(action_space, "action_space")
        if obs_scale not in OBS_SCALES:
            raise ConfigError(f"obs_scale must be one of {OBS_SCALES}, got {obs_scale!r}")
        low_a = np.asarray(act_box.low, dtype=np.float64).reshape(-1)
        high_a = np.asarray(act_box.high, dtype=np.float64).reshape(-1)
        if not (np.isfinite(low_a).all() and np.isfinite(high_a).all()):
            raise ConfigError(
                "action_space needs finite bounds: the controller's outputs in [-1, 1] are "
                f"mapped onto them; got low {low_a.tolist()}, high {high_a.tolist()}"
            )
        self.observation_space, self.action_space = obs_box, act_box
        n_obs = int(np.prod(obs_box.shape, dtype=np.int64))
        if sensors is None:
            index = None
        else:
            index = np.asarray(sensors)
            if (
                index.ndim != 1
                or index.size == 0
                or not np.issubdtype(index.dtype, np.integer)
                or index.min() < 0
                or index.max() >= n_obs
                or len(np.unique(index)) != index.size
            ):
                raise ConfigError(
                    f"sensors must be distinct indices in 0..{n_obs - 1} of the flattened "
                    f"observation, got {list(sensors)!r}"
                )
            index = index.astype(np.intp)
        self.sensors = None if index is None else tuple(int(i) for i in index)
        self._index = index
        self.obs_scale = obs_scale
        self.rule = rule
        self.seed = seed
        self.learn = bool(learn)
        self._settings = dict(settings)

        # observation -> controller input: x' = (x - centre) / half on the scaled entries
        low = np.asarray(obs_box.low, dtype=np.float64).reshape(-1)
        high = np.asarray(obs_box.high, dtype=np.float64).reshape(-1)
        if index is not None:
            low, high = low[index], high[index]
        scaled = (
            np.isfinite(low) & np.isfinite(high) & (high > low)
            if obs_scale == "bounds"
            else np.zeros(low.shape, dtype=bool)
        )
        self._scaled = np.flatnonzero(scaled)
        self._obs_centre = (high[scaled] + low[scaled]) / 2
        self._obs_half = (high[scaled] - low[scaled]) / 2
        self._n_obs = n_obs
        # controller output -> action; bounds [-1, 1] pass y as it is, bit for bit
        self._act_identity = bool((low_a == -1.0).all() and (high_a == 1.0).all())
        self._act_centre = (high_a + low_a) / 2
        self._act_half = (high_a - low_a) / 2
        self._act_low, self._act_high = low_a, high_a

        self.n_sensors = n_obs if index is None else int(index.size)
        self.n_motors = int(low_a.size)
        self.wiring_config = _wiring_config(noise)
        self.controller: Controller = self._make()
        self._skip_learning = False
        self._x = np.empty(self.n_sensors)
        self._y = np.empty(self.n_motors)

    def _make(self) -> Controller:
        ctrl = make_controller(
            self.rule, self.n_sensors, self.n_motors, seed=self.seed, **self._settings
        )
        # the noise's own stream, apart from the controller's draws: a child of the seed
        rng = np.random.default_rng(np.random.SeedSequence(self.seed).spawn(1)[0])
        self.wiring = Wiring(ctrl, self.wiring_config, rng)
        return ctrl

    def _input(self, observation: Any) -> np.ndarray:
        """The controller's input of an observation, checked (SensorError: nothing changed)."""
        arr = np.asarray(observation)
        shape = self.observation_space.shape
        if arr.shape != shape:
            raise SensorError(
                f"observation must have shape {shape} (the observation space's), got shape "
                f"{arr.shape}; nothing changed"
            )
        if np.iscomplexobj(arr):
            raise SensorError("observation is complex; give real numbers; nothing changed")
        try:
            flat = arr.astype(np.float64).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise SensorError(f"observation is not numeric ({exc}); nothing changed") from None
        x = flat if self._index is None else flat[self._index]
        bad = ~np.isfinite(x)
        if bad.any():
            where = np.flatnonzero(bad) if self._index is None else self._index[bad]
            raise SensorError(
                f"observation has NaN or Inf at indices {where.tolist()} (of the flattened "
                f"observation): {x.tolist()}; nothing changed"
            )
        if self._scaled.size:
            x[self._scaled] = (x[self._scaled] - self._obs_centre) / self._obs_half
        self._x[:] = x
        return self._x

    def act(self, observation: Any) -> np.ndarray:
        """One controller step: ``observation`` -> action (a new array of the space's shape
        and dtype). Learns first unless ``learn`` is False (the rule's own order).

        Raises:
            SensorError: the observation has the wrong shape, is not real, or holds NaN
                or Inf; nothing changed (the controller neither learned nor acted).
        """
        x = self._input(observation)
        y = self._y
        self.wiring.step(x, y, self.learn and not self._skip_learning)
        self._skip_learning = False
        if self._act_identity:
            action = y.copy()
        else:
            action = self._act_centre + y * self._act_half
            np.clip(action, self._act_low, self._act_high, out=action)
        return action.reshape(self.action_space.shape).astype(self.action_space.dtype, copy=False)

    def reset(self, *, fresh: bool = False) -> None:
        """Mark the start of a new episode.

        By default learning goes on across episodes (self-organisation continues): the
        controller keeps its parameters and its histories; the first :meth:`act` after
        a reset acts without learning, since the pair of observations that spans the
        reset is no transition of the world (a rule that looks further back, e.g. DEP
        with ``timedist`` 2 or ``s4delay`` > 1, still mixes the episodes for those few
        steps). ``fresh=True`` builds a new controller and noise stream instead, with
        the same rule, settings and ``seed``: as the policy was made (with ``seed=None``:
        new random draws).
        """
        if fresh:
            self.controller = self._make()
            self._skip_learning = False
        else:
            self._skip_learning = True

    def __repr__(self) -> str:
        return (
            f"SelfOrganizingPolicy(rule={self.rule!r}, n_sensors={self.n_sensors}, "
            f"n_motors={self.n_motors}, obs_scale={self.obs_scale!r}, learn={self.learn})"
        )

    @classmethod
    def for_env(cls, env: Any, seed: int | None = None, **kwargs: Any) -> SelfOrganizingPolicy:
        """A policy for ``env`` (a Gymnasium env, wrapped or not), from its spaces.

        For one of our envs (``HomeokinesisEnv`` under the wrappers) the controller
        gets the rule and settings of the env's ``config.controller`` (the scenario's,
        e.g. the snake's diagonal start and small update clips) and ``obs_scale="none"``,
        as in a run; for a rule other than the scenario's, make the env with
        ``config=scenario(name, rule=...)``, which sets the robot up for that rule too.
        The noise is the config's wiring (the scenario's: white uniform sensor noise
        0.1), seeded from ``seed``.
        One controller drives all of the env's motors (SnakeCage: one 10 x 10 controller
        for both snakes; a run gives each snake its own). Keywords override these
        choices and go to the constructor.
        """
        from homeokinesis.envs.robot_env import HomeokinesisEnv

        base = getattr(env, "unwrapped", env)
        if isinstance(base, HomeokinesisEnv):
            ctrl = base.config.controller
            kwargs = {
                "rule": ctrl.rule,
                "config": ctrl,
                "obs_scale": "none",
                "noise": base.config.wiring,
                **kwargs,
            }
        return cls(env.observation_space, env.action_space, seed=seed, **kwargs)
