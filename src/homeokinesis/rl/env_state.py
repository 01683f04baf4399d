"""The state of a Gymnasium env, its wrappers and its MuJoCo data, to continue it exactly.

Pickling a Gymnasium MuJoCo env does not keep its state (``EzPickle`` rebuilds it from
its constructor's arguments), so a checkpoint stores it in parts:

- for each wrapper and the unwrapped env, its plain attributes: numbers, strings, None,
  NumPy arrays, lists and tuples of scalars, and NumPy generators (their bit generator's
  state): TimeLimit's step count, Monitor's running episode, the env's ``np_random``, our
  wrappers' running ranges. Objects (spaces, models, renderers) are left alone: they are
  rebuilt by the env's constructor.
- for a MuJoCo env (``unwrapped.data``), every array of its ``MjData`` whose size does
  not change with the contacts, and ``time``: the integration state and the quantities
  derived from it, which an env may read before its next ``mj_step`` (e.g. a body's
  position before the step, for a reward), so the next step is the same bit for bit.

An env whose state lives elsewhere (a simulator outside Python, a thread) does not
continue exactly: :func:`restorable` says which envs this covers.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

_SCALARS = (int, float, bool, str, type(None), np.integer, np.floating, np.bool_)


def _plain(value: Any) -> bool:
    if isinstance(value, _SCALARS):
        return True
    if isinstance(value, np.ndarray):
        return value.dtype.kind in "biuf"
    if isinstance(value, list | tuple):
        return all(isinstance(v, _SCALARS) for v in value)
    return False


def _chain(env: gym.Env) -> list[Any]:
    out = [env]
    while hasattr(out[-1], "env") and isinstance(out[-1], gym.Wrapper):
        out.append(out[-1].env)
    return out


def _mjdata(env: gym.Env) -> mujoco.MjData | None:
    data = getattr(env.unwrapped, "data", None)
    return data if isinstance(data, mujoco.MjData) else None


def restorable(env: gym.Env) -> bool:
    """Whether :func:`get_state` captures this env whole: every level is a Python object
    and the simulator, if any, is MuJoCo's (a Gymnasium MuJoCo env, ours)."""
    u = env.unwrapped
    return _mjdata(env) is not None or type(u).__module__.startswith("gymnasium.envs")


def get_state(env: gym.Env) -> dict[str, Any]:
    """The env's state (module docstring): picklable, copies only."""
    levels = []
    for obj in _chain(env):
        attrs = {}
        for k, v in vars(obj).items():
            if isinstance(v, np.random.Generator):
                attrs[k] = ("generator", v.bit_generator.state)
            elif _plain(v):
                attrs[k] = ("value", v.copy() if isinstance(v, np.ndarray) else v)
        levels.append((type(obj).__name__, attrs))
    state: dict[str, Any] = {"levels": levels}
    d = _mjdata(env)
    if d is not None:
        arrays = {}
        for name in dir(d):
            if name.startswith("_"):
                continue
            try:
                v = getattr(d, name)
            except Exception:  # properties that need a context (e.g. plugins)
                continue
            if isinstance(v, np.ndarray) and v.dtype.kind in "biuf":
                arrays[name] = v.copy()
        state["mjdata"] = {"time": d.time, "arrays": arrays}
    return state


def set_state(env: gym.Env, state: dict[str, Any]) -> None:
    """Put :func:`get_state`'s output back into an env built the same way."""
    chain = _chain(env)
    names = [type(o).__name__ for o in chain]
    saved = [name for name, _ in state["levels"]]
    if names != saved:
        raise ValueError(f"env wrappers {names} differ from the checkpoint's {saved}")
    for obj, (_, attrs) in zip(chain, state["levels"]):
        for k, (kind, v) in attrs.items():
            if kind == "generator":
                gen = getattr(obj, k, None)
                if not isinstance(gen, np.random.Generator):
                    gen = np.random.default_rng()
                    setattr(obj, k, gen)
                gen.bit_generator.state = v
            else:
                setattr(obj, k, v.copy() if isinstance(v, np.ndarray) else v)
    d = _mjdata(env)
    if d is not None and "mjdata" in state:
        d.time = state["mjdata"]["time"]
        for name, v in state["mjdata"]["arrays"].items():
            live = getattr(d, name, None)
            # contact-sized arrays (efc_*) differ in size; the next mj_forward remakes them
            if isinstance(live, np.ndarray) and live.shape == v.shape and live.flags.writeable:
                live[...] = v
