"""Our robots as Gymnasium environments: the scenario's world, stepped one control step at a time.

:class:`HomeokinesisEnv` steps the experiment runner's own world of a scenario's
:class:`RunConfig` (:class:`homeokinesis.worlds.mujoco.MujocoWorld`: the same robots,
world, physics time step and ``substeps`` physics steps per control step), and
exchanges with the caller what the runner exchanges with the controllers:

* observation: every agent's sensor vector (``robot.read_sensors``), concatenated in the
  order of ``config.agents``; float64.
* action: every agent's motor vector in [-1, 1] (``robot.write_motors``), concatenated in
  the same order; float64.

One ``step(action)`` writes the motors, advances the physics by ``config.substeps`` MuJoCo
steps and reads the sensors: the same arithmetic in the same order as one control step
of :class:`homeokinesis.run.runner.Simulation`, so driven with a controller's
outputs the observations equal the runner's sensor values bit for bit (tested).

What the env does not do, because it is the experiment's part, not the world's:

* no sensor or motor noise (``config.wiring`` is ignored): add it in your loop if you
  want it;
* no controller, no learning, no logging (``config.controller``, ``steps``, ``seed``,
  ``learn``, ``log_every``, ... are ignored);
* no scripted events: a config with ``events`` is refused (use ``Simulation``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from homeokinesis.errors import ConfigError, HomeokinesisError
from homeokinesis.run.config import RunConfig, set_setting
from homeokinesis.run.config import scenario as scenario_config
from homeokinesis.worlds.mujoco import MujocoWorld
from homeokinesis.worlds.registry import robot_entry, robots
from homeokinesis.worlds.robot import Robot

REWARDS = ("none", "forward")
"""``reward`` choices: "none" (always 0.0) or "forward" (see :class:`HomeokinesisEnv`)."""


class ActionError(HomeokinesisError, ValueError):
    """An action was rejected (wrong shape, not real, NaN or Inf); nothing changed."""


def sensor_bounds(robot: Robot) -> tuple[np.ndarray, np.ndarray]:
    """The natural bounds ``(low, high)``, each ``(n_sensors,)``, of a robot's sensor values:
    the robot's own (:meth:`homeokinesis.worlds.robot.Robot.sensor_bounds`; the stamper's
    IR values 0..1, -inf..inf where no finite bound holds for sure, as for the snake)."""
    return robot.sensor_bounds()


def sensor_names(robot: Robot) -> tuple[str, ...]:
    """Names of a robot's sensor channels, prefixed: ``snake0/j0_pitch``, ``stamper0/ir_left``,
    a model file's ``body0/hip_1``."""
    return tuple(f"{robot.prefix}/{name}" for name in robot.sensor_names)


def _mujoco_robots() -> str:
    return ", ".join(name for name, e in robots().items() if e.make_body is not None)


def motor_names(robot: Robot) -> tuple[str, ...]:
    """Names of a robot's motor channels, prefixed: ``snake0/j0_pitch``, ``stamper0/pole_x``."""
    return tuple(f"{robot.prefix}/{name}" for name in robot.joint_names)


class HomeokinesisEnv(gym.Env[np.ndarray, np.ndarray]):
    """One scenario's world as a Gymnasium environment (registered ids in the package doc).

    Args:
        scenario: the scenario whose config is used ("snake", "snake-cage",
            "stamper-free", ..., or an MJCF file's path: any body of a MuJoCo world),
            unless ``config`` is given.
        config: a whole :class:`RunConfig` to use instead of the scenario's.
        settings: dotted settings applied to the config with
            :func:`homeokinesis.run.config.set_setting`, e.g. ``{"snake.max_force": 80,
            "world.floor_friction": 0.5}`` (Python values, coerced where lossless).
        reward: "none": 0.0 every step (self-organisation needs no reward); "forward":
            the displacement of the robot's centre along +x during the step, m (the mean
            over the agents where there are several; a robot's centre is
            ``robot.centre``: a snake's mean segment position, a stamper's trunk).
        render_mode: None or "rgb_array": :meth:`render` returns ``(height, width, 3)``
            uint8 frames from the tracking camera "track".
        width, height: frame size, px.

    Spaces: ``observation_space`` a float64 Box of every agent's sensors in
    ``config.agents`` order, bounds from :func:`sensor_bounds`; ``action_space`` a
    float64 Box in [-1, 1] of every agent's motors, same order. ``sensor_names`` and
    ``motor_names`` name each entry (e.g. SnakeCage: ``snake0/j0_pitch`` ...
    ``snake0/j4_pitch``, then ``snake1/j0_pitch`` ...).

    Actions: a wrong shape, a complex or non-numeric value, NaN or Inf raise
    :class:`ActionError` (nothing changes); finite values outside [-1, 1] are clipped
    to it (the robots' servos saturate there anyway: MuJoCo clamps ``ctrl`` to the
    same range).

    Episodes: ``terminated`` is always False, ``truncated`` False too: the time limit
    comes from Gymnasium's ``TimeLimit`` wrapper that ``gymnasium.make`` adds
    (``max_episode_steps``, 10 000 control steps by default for the registered ids).
    ``reset`` puts every robot back to its start pose at rest (the world's ``reset``:
    ``mj_resetData`` on the same ``MjData``, then ``mj_forward``: the state of a fresh
    ``MjData``). The robots start deterministically, so a seed changes nothing in the
    world; it seeds ``self.np_random`` as Gymnasium's contract asks. ``options`` are
    accepted; none are defined, an unknown key is a :class:`ConfigError`.

    ``info``: a new dict of floats every call: ``time`` (simulated, s), every agent's
    observables as logged in a run (``snake0/center_x``, ``snake0/altitude_max``, ...,
    ``stamper0/tilt_x``, ...; see docs/run-directory.md), and with several agents the
    contact counts between each pair (``contacts/snake0-snake1``).

    Attributes:
        config: the RunConfig in use.
        world: the runner's MuJoCo world the env steps.
        model, data: MuJoCo's model and the live simulation state (``mj_spec``: the
            spec it was compiled from); ``data`` is the world's, read-only (the env's
            readers, writers and stepper are bound to it).
        robots: the agents' robots, in ``config.agents`` order.
        sensor_slices, motor_slices: each robot's entries of the observation / action.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(
        self,
        scenario: str = "snake",
        *,
        config: RunConfig | None = None,
        settings: Mapping[str, Any] | None = None,
        reward: str = "none",
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
    ) -> None:
        if config is None:
            cfg = scenario_config(scenario)
        elif isinstance(config, RunConfig):
            cfg = config
        else:
            raise ConfigError(f"config must be a RunConfig, got {type(config).__name__}")
        if settings is not None:
            if not isinstance(settings, Mapping):
                raise ConfigError(
                    "settings must be a mapping of dotted keys to values, e.g. "
                    f"{{'snake.max_force': 80}}, got {type(settings).__name__}"
                )
            for key, value in settings.items():
                cfg = set_setting(cfg, key, value)
        if cfg.events:
            raise ConfigError(
                f"the env does not play scripted events; this config has {len(cfg.events)} "
                "(scenario 'stamper' has two: use 'stamper-free', or run a Simulation)"
            )
        if reward not in REWARDS:
            raise ConfigError(f"reward must be one of {REWARDS}, got {reward!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ConfigError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        for name, value in (("width", width), ("height", height)):
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ConfigError(f"{name} must be a positive integer (px), got {value!r}")
        self.config = cfg
        self.reward_kind = reward
        self.render_mode = render_mode
        self.width, self.height = int(width), int(height)
        self.metadata = {**type(self).metadata, "render_fps": round(1.0 / cfg.control_interval)}

        entry = robot_entry(cfg.robot)
        # the runner's own world: the same robots, model, physics and contact counts
        world = entry.world(cfg) if entry.make_body is not None else None
        if not isinstance(world, MujocoWorld):  # gym:ENV-ID: its world is the env itself
            if world is not None:
                world.close()
            raise ConfigError(
                f"scenario {cfg.scenario!r} is of robot {cfg.robot!r}, whose world is no MuJoCo "
                f"world of bodies; the env takes the robots {_mujoco_robots()} (a Gymnasium "
                "env is made with gymnasium.make itself)"
            )
        self.world = world
        self.robots: list[Robot] = self.world.robots
        self.mj_spec, self.model = self.world.spec, self.world.model
        self._io = [self.world.io(i, fuse=False)[:2] for i in range(len(self.robots))]
        self._advance = self.world.stepper()

        self.sensor_slices: list[slice] = []
        self.motor_slices: list[slice] = []
        n = m = 0
        lows, highs = [], []
        for r in self.robots:
            self.sensor_slices.append(slice(n, n + r.n_sensors))
            self.motor_slices.append(slice(m, m + r.n_motors))
            n += r.n_sensors
            m += r.n_motors
            low, high = sensor_bounds(r)
            lows.append(low)
            highs.append(high)
        self.sensor_names = tuple(s for r in self.robots for s in sensor_names(r))
        self.motor_names = tuple(s for r in self.robots for s in motor_names(r))
        self.observation_space = spaces.Box(
            np.concatenate(lows), np.concatenate(highs), shape=(n,), dtype=np.float64
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(m,), dtype=np.float64)

        self._obs_buf = [np.empty(len(r.observable_names)) for r in self.robots]
        self._obs_keys = [
            [f"{r.prefix}/{name}" for name in r.observable_names] for r in self.robots
        ]
        self._contact_names = self.world.contact_columns
        self._contacts = np.zeros(len(self._contact_names))
        self._renderer: mujoco.Renderer | None = None
        self._camera: str | int = (
            "track"
            if mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, "track") >= 0
            else -1
        )
        self._start()

    @property
    def data(self) -> mujoco.MjData:
        """The live simulation state: the world's ``MjData``."""
        return self.world.data

    # ---- helpers ---------------------------------------------------------------------
    def _start(self) -> None:
        self.world.reset()
        self._centre_x = self._centres_x()

    def _centres_x(self) -> float:
        """Mean x of the robots' centres, m (needs current kinematics)."""
        return float(np.mean([r.centre(self.data)[0] for r in self.robots]))

    def _observation(self) -> np.ndarray:
        obs = np.empty(self.observation_space.shape)
        for (read, _), sl in zip(self._io, self.sensor_slices):
            read(obs[sl])
        return obs

    def _info(self) -> dict[str, float]:
        """Observables of the current state (needs current kinematics)."""
        info: dict[str, float] = {"time": float(self.data.time)}
        for r, buf, keys in zip(self.robots, self._obs_buf, self._obs_keys):
            r.observe(self.data, buf)
            info.update(zip(keys, buf.tolist()))
        if self._contact_names:
            self.world.count_contacts(self._contacts)
            info.update(zip(self._contact_names, self._contacts.tolist()))
        return info

    def _check_action(self, action: Any) -> np.ndarray:
        shape = self.action_space.shape
        arr = np.asarray(action)
        if arr.shape != shape:
            raise ActionError(
                f"action must have shape {shape} (the action space's: "
                f"{', '.join(self.motor_names)}), got shape {arr.shape}; nothing changed"
            )
        if np.iscomplexobj(arr):
            raise ActionError("action is complex; give real numbers; nothing changed")
        try:
            arr = arr.astype(np.float64)  # a copy: the caller's array is never changed
        except (TypeError, ValueError) as exc:
            raise ActionError(f"action is not numeric ({exc}); nothing changed") from None
        bad = ~np.isfinite(arr)
        if bad.any():
            raise ActionError(
                f"action has NaN or Inf at indices {np.flatnonzero(bad).tolist()}: "
                f"{arr.tolist()}; nothing changed"
            )
        np.clip(arr, -1.0, 1.0, out=arr)
        return arr

    # ---- Gymnasium API ---------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, float]]:
        """Every robot back to its start pose, at rest: ``(observation, info)``."""
        super().reset(seed=seed)
        if options:
            raise ConfigError(f"unknown reset options {sorted(options)}; this env defines none")
        self._start()
        return self._observation(), self._info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, float]]:
        """Motors ``action`` for one control step: ``config.substeps`` physics steps."""
        y = self._check_action(action)
        data = self.data
        for (_, write), sl in zip(self._io, self.motor_slices):
            write(y[sl])
        self._advance()  # config.substeps physics steps
        obs = self._observation()
        # after mj_step the kinematics describe the state one physics step back; the
        # observables, the reward and the picture are of the state reached. (The next
        # mj_step recomputes them from qpos, so this changes no later state: tested.)
        mujoco.mj_kinematics(self.model, data)
        reward = 0.0
        if self.reward_kind == "forward":
            centre_x = self._centres_x()
            reward = centre_x - self._centre_x
            self._centre_x = centre_x
        return obs, float(reward), False, False, self._info()

    def render(self) -> np.ndarray | None:
        """The current state from the tracking camera, ``(height, width, 3)`` uint8, a new
        array each call; None unless ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; make the env with render_mode='rgb_array'"
            )
            return None
        model, data = self.model, self.data
        if self._renderer is None:
            vis = model.vis.global_
            vis.offwidth = max(vis.offwidth, self.width)
            vis.offheight = max(vis.offheight, self.height)
            try:
                self._renderer = mujoco.Renderer(model, self.height, self.width)
            except Exception as exc:
                raise HomeokinesisError(
                    f"offscreen rendering failed ({exc}); on a headless machine set "
                    "MUJOCO_GL=egl (or osmesa) before mujoco is first imported"
                ) from exc
        # the tracking camera follows the centre of mass: positions, com and cameras
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_camlight(model, data)
        self._renderer.update_scene(data, camera=self._camera)
        return self._renderer.render()

    def close(self) -> None:
        """Free the renderer (if one was made) and the world; safe to call more than once."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.world.close()
        super().close()
