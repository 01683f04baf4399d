"""SB3's SAC and TD3 with an explorer that takes over the actions it is scheduled to choose.

SB3 drives its own training loop. It asks ``_sample_action`` (the hook of its
off-policy algorithms) for each step's action and the scaled action it stores in the
replay buffer; :class:`ExploringMixin` lets the policy propose (SAC: its stochastic
sample, TD3: its action plus noise; the warm-up: SB3's uniform draw), asks the
:class:`~homeokinesis.rl.schemes.Schedule` who acts in each env, steps the explorer where
it is scheduled to be stepped, and puts the explorer's action in both where it acts. So
the replay buffer stores the action executed, whichever chose it.

The explorer's sensors of the current state (``"observation"``: SB3's last observation,
``"info"``: ``info["dep_sensors"]``) are kept in :attr:`ExploringMixin.dep_sensors`,
updated after every step (from ``reset_infos`` where an episode ended and the vector env
reset it). Every finished training episode is recorded in :attr:`train_episodes`.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from stable_baselines3 import SAC, TD3

from homeokinesis.errors import ConfigError
from homeokinesis.rl.explorer import INFO_KEY, Explorer
from homeokinesis.rl.schemes import Schedule

#: what ``save`` of SB3 must not pickle: kept in the run's own checkpoint files
_OURS = [
    "explorer",
    "schedule",
    "sensor_source",
    "dep_sensors",
    "train_episodes",
    "_episode_dep",
    "exploration_seconds",
]


class ExploringMixin:
    """Mixed into an SB3 off-policy algorithm (see the module docstring).

    Without :meth:`setup_exploration` it is the plain algorithm (records episodes only).
    """

    explorer: Explorer | None = None
    schedule: Schedule | None = None
    sensor_source: str = "observation"
    dep_sensors: np.ndarray | None = None
    #: wall time of everything the mixin adds to a step (schedule, explorer, sensors), s
    exploration_seconds: float = 0.0

    def setup_exploration(
        self, explorer: Explorer | None, schedule: Schedule, sensor_source: str
    ) -> None:
        """Attach the explorer and its schedule; ``sensor_source``: observation or info."""
        if sensor_source not in ("observation", "info"):
            raise ConfigError(f"sensor source {sensor_source!r}: choose observation or info")
        self.explorer = explorer
        self.schedule = schedule
        self.sensor_source = sensor_source
        self.train_episodes: list[dict[str, Any]] = []
        self._episode_dep = np.zeros(schedule.n_envs, dtype=np.int64)
        self.exploration_seconds = 0.0

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), *_OURS]

    def _read_sensors(self, infos: list[dict[str, Any]] | None = None) -> None:
        if self.sensor_source == "observation":
            obs = self._last_obs
            if not isinstance(obs, np.ndarray):
                raise ConfigError("the explorer reads Box observations; this env has a Dict")
            self.dep_sensors = obs.reshape(obs.shape[0], -1).astype(np.float64)
            return
        rows = infos if infos is not None else self.env.reset_infos
        try:
            self.dep_sensors = np.stack([np.asarray(i[INFO_KEY], dtype=np.float64) for i in rows])
        except KeyError:
            raise ConfigError(
                f"the env gives no info[{INFO_KEY!r}]: wrap it in DEPSensors or read the "
                "observation (sensors = 'observation')"
            ) from None

    def _setup_learn(
        self,
        total_timesteps: int,
        callback: Any = None,
        reset_num_timesteps: bool = True,
        *args: Any,
        **kwargs: Any,
    ) -> Any:
        # SB3 resets the env (and so the sensors) on a fresh start or without an observation
        reset = self._last_obs is None or reset_num_timesteps
        out = super()._setup_learn(total_timesteps, callback, reset_num_timesteps, *args, **kwargs)
        if self.schedule is not None and (reset or self.dep_sensors is None):
            self._read_sensors()
        return out

    def _sample_action(
        self, learning_starts: int, action_noise: Any = None, n_envs: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        action, buffer_action = super()._sample_action(learning_starts, action_noise, n_envs)
        if self.schedule is None:
            return action, buffer_action
        t0 = time.perf_counter()
        acts, stepped = self.schedule.decide(self.num_timesteps)
        if self.explorer is not None and stepped.any():
            # an env whose episode the policy runs alone (a test episode) does not step
            # its controller, whatever the other envs do
            y = self.explorer.step(self.dep_sensors, stepped)
            if acts.any():
                buffer_action = buffer_action.copy()
                buffer_action[acts] = y[acts]
                action = self.policy.unscale_action(buffer_action)
                self._episode_dep[acts] += 1
        self.exploration_seconds += time.perf_counter() - t0
        return action, buffer_action

    def _store_transition(
        self,
        replay_buffer: Any,
        buffer_action: np.ndarray,
        new_obs: Any,
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        if self.schedule is None:
            return
        t0 = time.perf_counter()
        for i, done in enumerate(dones):
            if done and "episode" in infos[i]:  # Monitor's summary of the episode
                ep = infos[i]["episode"]
                self.train_episodes.append(
                    {
                        "step": int(self.num_timesteps),
                        "env": i,
                        "return": float(ep["r"]),
                        "length": int(ep["l"]),
                        # a test episode in (or reaching into) the warm-up had the
                        # explorer acting: it is not one of the policy alone
                        "test": bool(self.schedule.test[i]) and self._episode_dep[i] == 0,
                        "explorer_steps": int(self._episode_dep[i]),
                        "nonfinite": bool(infos[i].get("nonfinite", False)),
                    }
                )
        self._episode_dep[np.asarray(dones, dtype=bool)] = 0
        self.schedule.episodes_done(dones)
        if self.sensor_source == "observation":
            self._read_sensors()  # SB3 has set _last_obs to the new observation
        else:
            rows = [self.env.reset_infos[i] if done else infos[i] for i, done in enumerate(dones)]
            self._read_sensors(rows)
        self.exploration_seconds += time.perf_counter() - t0


class ExploringSAC(ExploringMixin, SAC):
    """SAC (Haarnoja et al. 2018) with an explorer."""


class ExploringTD3(ExploringMixin, TD3):
    """TD3 (Fujimoto et al. 2018) with an explorer."""


ALGOS: dict[str, type] = {"sac": ExploringSAC, "td3": ExploringTD3}
