"""MyoLegs walking: MyoSuite's 80-muscle legs (../shared/models/myo_sim) with a reward of ours.

Built directly on MuJoCo (not on :mod:`homeokinesis.robots`, whose model-file wiring of
tendon and muscle actuators is being reworked): every simulator detail of the task is here.

Body: ``myo_sim/leg/myolegs.xml``, 80 muscle actuators (dyntype muscle, tendon
transmission, control in [0, 1]), a free root, physics step 1 ms, ``frame_skip`` = 10
physics steps per env step (10 ms). Forward is -y (the feet point that way in the model).

Reward per env step (all weights in :class:`MyoLegsConfig`)::

    r = forward_weight * v + healthy_reward - effort_weight * mean(a^2)

v the pelvis's velocity along forward (its displacement over the step / 10 ms, m/s), a
the 80 muscle activations after the step. ``terminated`` when the pelvis is below
``min_height`` (0.7 m; it stands at 0.92 m): a fall. Time limit ``max_episode_steps`` =
1000 env steps (10 s) by Gymnasium's TimeLimit (the registered id).

Observation (147,): qpos without the root's x and y (33), qvel (34), activations (80).
Reset: keyframe 0 (standing) with uniform noise of +-``reset_noise`` rad on every joint
but the root, drawn from ``self.np_random`` (seeded by ``reset(seed=...)``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from homeokinesis.config import param, validate
from homeokinesis.errors import ConfigError

ENV_ID = "homeokinesis/MyoLegsWalk-v0"
MAX_EPISODE_STEPS = 1000
MODELS = Path(__file__).resolve().parents[4] / "shared" / "models"


def default_model() -> Path:
    """The myolegs model file: $HOMEOKINESIS_MODELS or ../shared/models beside the checkout."""
    import os

    root = Path(os.environ.get("HOMEOKINESIS_MODELS", MODELS))
    return root / "myo_sim" / "leg" / "myolegs.xml"


@dataclass(frozen=True)
class MyoLegsConfig:
    """The walking task's reward, termination and reset."""

    forward_weight: float = param(1.0, "weight of the forward velocity, per m/s", ge=0.0)
    healthy_reward: float = param(1.0, "reward per env step while standing", ge=0.0)
    effort_weight: float = param(0.1, "weight of the mean squared activation", ge=0.0)
    min_height: float = param(0.7, "pelvis height below which the episode ends, m", ge=0.0)
    reset_noise: float = param(0.01, "uniform noise on the joint angles at reset, rad", ge=0.0)
    frame_skip: int = param(10, "physics steps per env step", ge=1)

    def __post_init__(self) -> None:
        validate(self)


class MyoLegsWalk(gym.Env[np.ndarray, np.ndarray]):
    """The MyoLegs walking task (module docstring).

    Args:
        model_path: the MJCF file (default :func:`default_model`).
        config: the task's settings.
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012

    def __init__(self, model_path: str | Path | None = None, config: MyoLegsConfig | None = None):
        path = Path(model_path) if model_path is not None else default_model()
        if not path.is_file():
            raise ConfigError(
                f"the MyoLegs model {path} does not exist; set HOMEOKINESIS_MODELS to the "
                "folder holding myo_sim/"
            )
        self.cfg = config or MyoLegsConfig()
        self.model = mujoco.MjModel.from_xml_path(str(path))
        self.data = mujoco.MjData(self.model)
        m = self.model
        if not (m.actuator_dyntype == mujoco.mjtDyn.mjDYN_MUSCLE).all():
            raise ConfigError(f"{path}: not every actuator is a muscle")
        self._pelvis = m.body("pelvis").id
        self._forward = np.array([0.0, -1.0])
        self.dt = m.opt.timestep * self.cfg.frame_skip
        n_obs = (m.nq - 2) + m.nv + m.na
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n_obs,), np.float64)
        lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
        self.action_space = gym.spaces.Box(lo.copy(), hi.copy(), dtype=np.float64)
        self._joint_q = np.arange(7, m.nq)  # every qpos entry but the free root's 7

    def _obs(self) -> np.ndarray:
        d = self.data
        return np.concatenate([d.qpos[2:], d.qvel, d.act])

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        m, d = self.model, self.data
        mujoco.mj_resetDataKeyframe(m, d, 0)
        noise = self.cfg.reset_noise
        d.qpos[self._joint_q] += self.np_random.uniform(-noise, noise, self._joint_q.size)
        mujoco.mj_forward(m, d)
        return self._obs(), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        m, d, c = self.model, self.data, self.cfg
        np.clip(action, self.action_space.low, self.action_space.high, out=d.ctrl)
        before = d.xpos[self._pelvis, :2].copy()
        mujoco.mj_step(m, d, nstep=c.frame_skip)
        pelvis = d.xpos[self._pelvis]
        v = float((pelvis[:2] - before) @ self._forward) / self.dt
        effort = float(np.mean(d.act**2))
        terminated = bool(pelvis[2] < c.min_height)
        healthy = 0.0 if terminated else c.healthy_reward
        reward = c.forward_weight * v + healthy - c.effort_weight * effort
        info = {"forward_velocity": v, "effort": effort, "pelvis_height": float(pelvis[2])}
        return self._obs(), reward, terminated, False, info


def register() -> None:
    """Register :data:`ENV_ID` with Gymnasium (once)."""
    if ENV_ID not in gym.registry:
        gym.register(
            id=ENV_ID,
            entry_point="homeokinesis.rl.myolegs:MyoLegsWalk",
            max_episode_steps=MAX_EPISODE_STEPS,
        )
