"""Gymnasium wrappers for exploration: what DEP senses, and non-finite physics as a truncation.

:class:`DEPSensors` writes the explorer's sensors into ``info["dep_sensors"]`` at every
``reset`` and ``step``, one value per actuator, in the actuators' order; the observation
is left as it is. On a MuJoCo env (``env.unwrapped.model``, ``.data``):

- muscle actuators (dyntype muscle; DEP-RL's input on its muscle bodies): the muscle's
  length ``actuator_length`` rescaled by a running min/max per muscle (over every step
  seen so far, across episodes), plus a force term::

      s_i = 2 (l_i - lmin_i) / (lmax_i - lmin_i) - 1   (0 while lmax_i = lmin_i)
      x_i = s_i + force_scale * f_i,   f_i = -actuator_force_i / F_i

  with F_i the muscle's peak active force (``actuator_gainprm[i, 2]``, which MuJoCo's
  compiler fills in where the model asks for an automatic one), so f_i is about 0 at
  rest and 1 at full active force (muscles pull: MuJoCo's muscle force is negative).
- actuators on joints (hinge or slide): the joint's position rescaled by its range onto
  [-1, 1], or as it is (rad, m) for a joint without a range: the position-like sensor a
  model file's wiring gives DEP.

:class:`NonFiniteTruncation` ends an episode as a *truncation* when the physics goes bad:
a NaN or Inf in the observation or the reward, or (on a MuJoCo env) a new warning of a
bad position, velocity or acceleration (MuJoCo then resets the state itself, so the next
observation would be a silent jump). The step returns the last good observation, reward
0, ``truncated=True`` (``terminated`` as the env said) and ``info["nonfinite"] = True``,
so no NaN reaches the replay buffer, and the episode ends. The buffer then holds that
step as a transition from the last good observation to itself with reward 0, cut off as
a time limit is (bootstrapped, not terminal): a trade-off kept for its simplicity.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from homeokinesis.errors import ConfigError

SENSOR_KINDS = ("auto", "muscle", "joint")
# MuJoCo's warnings of an unstable simulation (it then resets the state itself)
_UNSTABLE = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
)


def _mujoco(env: gym.Env) -> tuple[Any, Any]:
    u = env.unwrapped
    model, data = getattr(u, "model", None), getattr(u, "data", None)
    if not isinstance(model, mujoco.MjModel) or not isinstance(data, mujoco.MjData):
        raise ConfigError(
            f"{type(u).__name__} is not a MuJoCo env (no model/data): DEPSensors reads "
            "actuators; use the explorer's sensors = 'observation' instead"
        )
    return model, data


class DEPSensors(gym.Wrapper):
    """Put the explorer's sensors, (n_actuators,), into ``info["dep_sensors"]``.

    Args:
        env: a MuJoCo env.
        kind: "muscle" (every actuator a muscle), "joint" (every actuator on a hinge or
            slide joint), or "auto": muscle if every actuator is one, else joint.
        force_scale: weight of the normalised muscle force (muscles only).
    """

    def __init__(self, env: gym.Env, kind: str = "auto", force_scale: float = 0.0) -> None:
        super().__init__(env)
        if kind not in SENSOR_KINDS:
            raise ConfigError(f"sensor kind {kind!r} is not valid; choose one of {SENSOR_KINDS}")
        if not (np.isfinite(force_scale) and force_scale >= 0):
            raise ConfigError(f"force_scale must be a finite number >= 0, got {force_scale}")
        model, self._data = _mujoco(env)
        muscle = model.actuator_dyntype == mujoco.mjtDyn.mjDYN_MUSCLE
        if kind == "auto":
            kind = "muscle" if muscle.all() else "joint"
        self.kind = kind
        self.force_scale = float(force_scale)
        nu = model.nu
        if kind == "muscle":
            if not muscle.all():
                raise ConfigError(
                    f"{int((~muscle).sum())} of the {nu} actuators are not muscles; "
                    "use kind='joint' or 'auto'"
                )
            self._fmax = np.abs(model.actuator_gainprm[:, 2]).copy()
            self._fmax[self._fmax == 0] = 1.0
            self.lmin = np.full(nu, np.inf)
            self.lmax = np.full(nu, -np.inf)
        else:
            jt = mujoco.mjtTrn.mjTRN_JOINT
            if not (model.actuator_trntype == jt).all():
                raise ConfigError(
                    "kind 'joint' needs every actuator on a joint; this model has tendon, "
                    "site or body actuators (kind 'muscle' for muscles)"
                )
            joints = model.actuator_trnid[:, 0]
            kinds = (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE)
            if not np.isin(model.jnt_type[joints], kinds).all():
                raise ConfigError("kind 'joint' reads hinge or slide joints only")
            self._qadr = model.jnt_qposadr[joints].copy()
            limited = model.jnt_limited[joints].astype(bool)
            lo, hi = model.jnt_range[joints, 0], model.jnt_range[joints, 1]
            ok = limited & (hi > lo)
            self._centre = np.where(ok, (hi + lo) / 2, 0.0)
            self._half = np.where(ok, (hi - lo) / 2, 1.0)
        self.n_sensors = nu

    def sensors(self) -> np.ndarray:
        """The sensors of the current state, (n_actuators,) (a new array)."""
        d = self._data
        if self.kind == "joint":
            return (d.qpos[self._qadr] - self._centre) / self._half
        length = d.actuator_length
        if np.isfinite(length).all():  # a NaN state must not spoil the running range
            np.minimum(self.lmin, length, out=self.lmin)
            np.maximum(self.lmax, length, out=self.lmax)
        span = self.lmax - self.lmin
        s = np.zeros(len(span))
        np.divide(2.0 * (length - self.lmin), span, out=s, where=span > 0)
        s[span > 0] -= 1.0
        if self.force_scale:
            s += self.force_scale * (-d.actuator_force / self._fmax)
        return s

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        info["dep_sensors"] = self.sensors()
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["dep_sensors"] = self.sensors()
        return obs, reward, terminated, truncated, info


class NonFiniteTruncation(gym.Wrapper):
    """End the episode as a truncation on non-finite physics (module docstring)."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        u = env.unwrapped
        data = getattr(u, "data", None)
        self._data = data if isinstance(data, mujoco.MjData) else None
        self._last_obs: Any = None
        self.truncations = 0

    def _badqacc(self) -> int:
        """MuJoCo's count of bad position, velocity and acceleration warnings so far."""
        if self._data is None:
            return 0
        w = self._data.warning
        return sum(int(w[k].number) for k in _UNSTABLE)

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._last_obs = np.copy(obs)
        self._warnings = self._badqacc()
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        warnings = self._badqacc()
        bad = warnings > self._warnings or not (np.isfinite(obs).all() and np.isfinite(reward))
        self._warnings = warnings
        if bad:
            self.truncations += 1
            info["nonfinite"] = True
            for key, value in list(info.items()):  # e.g. dep_sensors of the bad state
                if isinstance(value, np.ndarray) and not np.isfinite(value).all():
                    info[key] = np.nan_to_num(value, nan=0.0, posinf=0.0, neginf=0.0)
            # a truncation (no NaN reaches the buffer), unless the env ended the episode
            # itself on that step: then it stays a termination
            return np.copy(self._last_obs), 0.0, bool(terminated), True, info
        self._last_obs = np.copy(obs)
        return obs, reward, terminated, truncated, info
