"""A Gymnasium environment as the world of a run (the wiring: robots/gym/env.py).

One control step is one ``env.step``. The world keeps the latest observation; the
agent's sensor reader scales the chosen entries into x, the motor writer rescales y
onto the action space, and the stepper calls ``env.step`` and, when the episode ends
(terminated or truncated), ``env.reset()``. The log rows hold, per step t, the
observation x_t the controller saw, its action y_t, and as observables the reward of
the step that led to x_t, whether x_t is the first observation of an episode, and the
episode's number; a MuJoCo-based environment's ``qpos`` is logged too, for videos.
"""

from __future__ import annotations

import itertools
import json
import pickle
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from homeokinesis.errors import ConfigError, HomeokinesisError, SensorError
from homeokinesis.robots.gym.env import MUJOCO_SENSORS, GymConfig, inspect_env, make_env
from homeokinesis.storage.files import dump_pickle, load_pickle
from homeokinesis.worlds.base import AgentIO, World


class GymBody:
    """The agent of an environment, as the runner sees a body."""

    observable_names = ("reward", "reset", "episode")
    n_raw_observables = 3

    def __init__(
        self,
        prefix: str,
        *,
        n_motors: int,
        names: tuple[str, ...],
        sensor_names: tuple[str, ...],
    ) -> None:
        self.prefix = prefix
        self.n_sensors = len(sensor_names)
        self.n_motors = n_motors
        self.joint_names = names
        self.sensor_names = sensor_names

    def complete_observables(self, block: np.ndarray) -> None:
        return  # nothing derived


def _episode_limits(env: Any) -> list[Any]:
    """The TimeLimit wrappers of ``env`` (their step counters are part of the state)."""
    from gymnasium.wrappers import TimeLimit

    out, e = [], env
    while e is not None:
        if isinstance(e, TimeLimit):
            out.append(e)
        e = getattr(e, "env", None)
    return out


class GymWorld(World):
    """The environment of ``cfg.body`` (a :class:`GymConfig`), reset with the run's seed."""

    def __init__(self, cfg: Any) -> None:
        body: GymConfig = cfg.body
        self.cfg = cfg
        self.info = inspect_env(body)
        self.env = make_env(body)
        env = self.env
        self._mujoco = self.info.mujoco
        # the env's own stream: a child of the run's seed, apart from the agents' streams
        seq = np.random.SeedSequence(cfg.seed, spawn_key=(0x67796D,))
        self._env_seed = int(seq.generate_state(1, dtype=np.uint32)[0])
        obs, _ = env.reset(seed=self._env_seed)
        self._obs = np.zeros(self.info.n_observation)
        self._store(obs)
        act = env.action_space
        self._low = np.asarray(act.low, dtype=np.float64).reshape(-1)
        self._span = np.asarray(act.high, dtype=np.float64).reshape(-1) - self._low
        self._action = np.zeros(self.info.n_action)
        self._action_shaped = self._action.reshape(act.shape)
        self._act_dtype = act.dtype
        choice = body.sensors
        if choice == "auto":
            choice = "joint_velocity" if self._mujoco else "observation"
        self.sensors_choice = choice
        self._channels = self._mujoco_channels(choice) if choice in MUJOCO_SENSORS else None
        self._index = None if isinstance(choice, str) else np.array(choice, dtype=np.int64)
        low = np.array(self.info.observation_low)
        high = np.array(self.info.observation_high)
        if self._index is not None:
            low, high = low[self._index], high[self._index]
        scaled = np.isfinite(low) & np.isfinite(high) & (high > low)
        if body.obs_scale == "none":
            scaled[:] = False
        self._scaled = np.flatnonzero(scaled)
        self._centre = (low[scaled] + high[scaled]) / 2
        self._half = (high[scaled] - low[scaled]) / 2
        if self._channels is not None:
            sensor_names = self._channel_names
        else:  # observation entries, by their index in the env's observation
            entries = range(len(low)) if self._index is None else self._index.tolist()
            sensor_names = tuple(f"obs{k}" for k in entries)
        self.bodies = [
            GymBody(
                cfg.agents[0].prefix,
                n_motors=self.info.n_action,
                names=self._action_names(),
                sensor_names=sensor_names,
            )
        ]
        # observables: reward of the step into the current observation, reset flag, episode
        self._reward = 0.0
        self._first = 1.0
        self._episode = 0
        self._time = 0.0
        self._dt = self.info.dt
        self.columns = []
        self.watch = None  # MuJoCo's own resets of a MuJoCo env's physics
        if self._mujoco:
            from homeokinesis.worlds.mujoco import ResetWatch

            self.columns = [f"qpos{k}" for k in range(env.unwrapped.model.nq)]
            if ResetWatch.possible(env.unwrapped.model):
                self.watch = ResetWatch()

    def _mujoco_channels(self, choice: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A model file's wiring on the env's own model: for each sensor channel the
        flat index into the MjData array, its offset and scale (one array per choice)."""
        import mujoco

        from homeokinesis.robots.model_file.wiring import ModelConfig, _sensor_channels

        m = self.env.unwrapped.model
        channels = _sensor_channels(
            m, ModelConfig(sensors=choice, speed=self.cfg.body.speed), self.cfg.body.env_id
        )
        obj = {"qvel": mujoco.mjtObj.mjOBJ_JOINT, "qpos": mujoco.mjtObj.mjOBJ_JOINT}
        idx = []
        for c in channels:
            kind = obj.get(c.array) or (
                mujoco.mjtObj.mjOBJ_ACTUATOR
                if c.array == "actuator_length"
                else mujoco.mjtObj.mjOBJ_SENSOR
            )
            i = mujoco.mj_name2id(m, kind, c.element) if c.element else -1
            if i < 0:
                raise ConfigError(
                    f"body.sensors = {choice!r}: {self.cfg.body.env_id}'s model leaves a "
                    f"{c.obj} unnamed, so it cannot be wired by name; choose 'observation' "
                    "or a list of observation indices"
                )
            if c.array == "qvel":
                idx.append(int(m.jnt_dofadr[i]))
            elif c.array == "qpos":
                idx.append(int(m.jnt_qposadr[i]))
            elif c.array == "actuator_length":
                idx.append(i)
            else:
                idx.append(int(m.sensor_adr[i]) + c.component)
        self._channel_array = channels[0].array
        self._channel_names = tuple(c.name for c in channels)
        return (
            np.array(idx, dtype=np.int64),
            np.array([c.offset for c in channels]),
            np.array([c.scale for c in channels]),
        )

    def _action_names(self) -> tuple[str, ...]:
        if self._mujoco:
            import mujoco

            m = self.env.unwrapped.model

            def name(i: int) -> str:
                # an unnamed actuator by the joint it drives, as for model files
                if m.actuator(i).name:
                    return m.actuator(i).name
                if int(m.actuator_trntype[i]) == int(mujoco.mjtTrn.mjTRN_JOINT):
                    return m.joint(int(m.actuator_trnid[i, 0])).name or f"a{i}"
                return f"a{i}"

            if m.nu == self.info.n_action:
                return tuple(name(i) for i in range(m.nu))
        return tuple(f"a{i}" for i in range(self.info.n_action))

    def _store(self, obs: Any) -> None:
        flat = np.asarray(obs, dtype=np.float64).reshape(-1)
        if flat.shape != self._obs.shape:
            raise SensorError(
                f"{self.cfg.body.env_id} returned an observation of {flat.size} entries, its "
                f"space has {self._obs.size}"
            )
        self._obs[:] = flat

    # ---- the hot loop's callables ------------------------------------------------------
    def io(self, index: int, *, fuse: bool) -> AgentIO:
        return self._mujoco_io() if self._channels is not None else self._observation_io()

    def _observation_io(self) -> AgentIO:
        obs, idx = self._obs, self._index
        scaled, centre, half = self._scaled, self._centre, self._half
        action, low, span = self._action, self._low, self._span

        def read(x: np.ndarray) -> None:
            x[:] = obs if idx is None else obs[idx]
            if len(scaled):
                x[scaled] = (x[scaled] - centre) / half

        half_span = 0.5 * span

        def write(y: np.ndarray) -> None:
            np.add(y, 1.0, out=action)
            np.multiply(action, half_span, out=action)
            np.add(action, low, out=action)

        return read, write, None

    def _mujoco_io(self) -> AgentIO:
        src = getattr(self.env.unwrapped.data, self._channel_array)
        idx, offset, scale = self._channels
        _, write, _ = self._observation_io()
        tmp = np.empty(len(idx))

        def read(x: np.ndarray) -> None:
            np.take(src, idx, out=tmp)
            np.subtract(tmp, offset, out=tmp)
            np.divide(tmp, scale, out=x)

        return read, write, None

    def stepper(self) -> Callable[[], bool | None]:
        env, shaped, dtype = self.env, self._action_shaped, self._act_dtype
        watch = self.watch
        if watch is not None:  # a MuJoCo env: its physics may reset itself (ResetWatch)
            model, data = env.unwrapped.model, env.unwrapped.data
            nstep = max(1, round(self._dt / model.opt.timestep))  # the env's frame skip
            short, bad = watch.bounds(model, data, nstep)

        def advance() -> bool:
            if watch is not None:
                t0 = data.time
            obs, reward, terminated, truncated, _ = env.step(shaped.astype(dtype, copy=False))
            # before an episode's end resets the env: that reset is the env's, not MuJoCo's
            reset = False
            if watch is not None and (data.time < t0 + short or (t0 == 0.0 and bad())):
                watch.note(model, data, t0)
                reset = True
            self._reward = float(reward)
            self._time += self._dt
            if terminated or truncated:
                obs, _ = env.reset()
                self._first = 1.0
                self._episode += 1
            else:
                self._first = 0.0
            self._store(obs)
            return reset

        return advance

    @property
    def physics_resets(self) -> int:
        return self.watch.resets if self.watch is not None else 0

    @property
    def last_reset(self) -> dict[str, Any] | None:
        return self.watch.last if self.watch is not None else None

    def logger(
        self, time: np.ndarray, observables: list[np.ndarray], world: np.ndarray
    ) -> Callable[[], None]:
        out = observables[0]
        qpos = self.env.unwrapped.data.qpos if self._mujoco else None

        def log() -> None:
            time[0] = self._time
            out[0] = self._reward
            out[1] = self._first
            out[2] = self._episode
            if qpos is not None:
                world[:] = qpos

        return log

    def apply_event(self, event: Any) -> None:
        raise HomeokinesisError(f"a Gymnasium environment cannot apply a {event.kind!r} event")

    # ---- checkpoints -------------------------------------------------------------------
    def _own_state(self) -> dict[str, Any]:
        return {
            "obs": self._obs.copy(),
            "reward": self._reward,
            "first": self._first,
            "episode": self._episode,
            "time": self._time,
            "physics": self.watch.state() if self.watch is not None else None,
            "elapsed": [getattr(w, "_elapsed_steps", None) for w in _episode_limits(self.env)],
        }

    def _resumable(self) -> str | None:
        """None if the env's state can be saved exactly, else why not."""
        from gymnasium.utils import EzPickle

        if self._mujoco:
            return None
        if isinstance(self.env.unwrapped, EzPickle):
            # EzPickle pickles the constructor's arguments only: the state would be lost
            return f"{self.cfg.body.env_id} pickles its arguments only, not its state"
        try:
            pickle.dumps(self.env.unwrapped)
        except Exception as exc:
            return f"{self.cfg.body.env_id}'s state cannot be pickled ({type(exc).__name__})"
        return None

    def save(self, folder: Path) -> None:
        folder = Path(folder)
        why = self._resumable()
        (folder / "world.json").write_text(json.dumps({"resumable": why is None, "why": why}))
        if why is not None:
            return  # the logs are complete; only a resume is refused (load says why)
        state = self._own_state()
        unwrapped = self.env.unwrapped
        state["np_random"] = unwrapped.np_random.bit_generator.state
        if self._mujoco:
            state["mjdata"] = unwrapped.data
        else:
            state["env"] = unwrapped
        dump_pickle(state, folder / "env.pkl")

    def load(self, folder: Path, step: int) -> None:
        import mujoco

        folder = Path(folder)
        facts = json.loads((folder / "world.json").read_text())
        if not facts.get("resumable"):
            raise HomeokinesisError(
                f"{folder}: this run cannot be resumed: {facts.get('why')}; its logs up to "
                f"step {step} are complete: start a new run to go on"
            )
        state = load_pickle(folder / "env.pkl")
        unwrapped = self.env.unwrapped
        if self._mujoco:
            mujoco.mj_copyData(unwrapped.data, unwrapped.model, state["mjdata"])
        else:
            unwrapped.__dict__.update(state["env"].__dict__)
        unwrapped.np_random.bit_generator.state = state["np_random"]
        for w, n in zip(_episode_limits(self.env), state["elapsed"]):
            w._elapsed_steps = n
        self._obs[:] = state["obs"]
        self._reward, self._first = state["reward"], state["first"]
        self._episode, self._time = state["episode"], state["time"]
        if self.watch is not None:  # a checkpoint from before resets were counted: none
            self.watch.set_state(state.get("physics") or {})

    # ---- facts -------------------------------------------------------------------------
    def warnings(self) -> dict[str, int]:
        if not self._mujoco:
            return {}
        if self.watch is not None:
            return self.watch.warnings(self.env.unwrapped.data)
        import mujoco

        data = self.env.unwrapped.data
        return {
            mujoco.mjtWarning(i).name: int(data.warning[i].number)
            for i in range(len(data.warning))
            if int(data.warning[i].number)
        }

    def description(self) -> str | None:
        path = getattr(self.env.unwrapped, "fullpath", None)
        if self._mujoco and path and Path(path).is_file():
            return Path(path).read_text()
        return None

    def characterize(self, index: int) -> dict[str, Any]:
        import gymnasium

        body = self.cfg.body
        return {
            "env_id": body.env_id,
            "kwargs": body.kwargs,
            "gymnasium": gymnasium.__version__,
            "observation_space": str(self.env.observation_space),
            "action_space": str(self.env.action_space),
            "dt": self._dt,
            "mujoco": self._mujoco,
            "env_seed": self._env_seed,
            "sensors": self.sensors_choice
            if isinstance(self.sensors_choice, str)
            else list(self.sensors_choice),
            "scaled_sensors": self._scaled.tolist(),
            "resumable": self._resumable() is None,
        }

    def close(self) -> None:
        self.env.close()


# ---- metrics and video -------------------------------------------------------------------


def gym_metric_columns(agent: dict, names: list[str]) -> list[str]:
    """The signal columns :func:`gym_metrics` reads."""
    return [f"{agent['prefix']}/{o}" for o in GymBody.observable_names]


def gym_metrics(agent: dict, sig: dict, par: dict | None, meta: dict, run_dir: Any) -> dict:
    """Rewards and episodes of an environment's agent (rewards are logged, never used).

    - ``episodes``: episodes begun in the logged steps (the first, plus one per reset);
      ``resets``: resets (terminated or truncated episodes);
    - ``episode_length_mean``: mean length of the completed episodes, control steps
      (null if none completed);
    - ``episode_return_mean``: mean sum of rewards over the completed episodes;
    - ``reward_total`` and ``reward_per_step``: over every logged step.
    """
    p = agent["prefix"]
    steps = sig["step"]
    reward, first = sig.get(f"{p}/reward"), sig.get(f"{p}/reset")
    if reward is None or first is None or not len(steps):
        return {}
    log_every = int(meta.get("log_every", 1) or 1)
    starts = np.flatnonzero(first > 0.5)
    res: dict = {
        "resets": int(max(0, len(starts) - (1 if len(starts) and starts[0] == 0 else 0))),
        "reward_total": float(np.sum(reward)) * log_every,
        "reward_per_step": float(np.mean(reward)),
    }
    res["episodes"] = res["resets"] + 1
    if log_every == 1 and len(starts) >= 2:
        lengths = np.diff(starts)
        # the reward logged with an episode's first observation belongs to the last step
        # of the episode before it
        returns = [float(np.sum(reward[a + 1 : b + 1])) for a, b in itertools.pairwise(starts)]
        res["episode_length_mean"] = float(np.mean(lengths))
        res["episode_return_mean"] = float(np.mean(returns))
    else:
        res["episode_length_mean"] = None
        res["episode_return_mean"] = None
    return res
