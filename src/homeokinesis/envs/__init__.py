"""Gymnasium environments of our robots, and any learning rule as a policy.

Importing this module registers (:func:`register_envs`):

==============================  ===============  ==========================================
id                              scenario         observation / action
==============================  ===============  ==========================================
``homeokinesis/Snake-v0``       "snake"          5 joint velocities / 5 velocity servos
``homeokinesis/SnakeCage-v0``   "snake-cage"     snake0's 5 then snake1's 5 / the same order
``homeokinesis/Stamper-v0``     "stamper-free"   2 IR values (left, right) / 2 pole servos
==============================  ===============  ==========================================

each with ``max_episode_steps=10_000`` control steps (100 s at 10 ms). Keywords of
``gymnasium.make`` go to :class:`HomeokinesisEnv`: ``config`` (a RunConfig),
``settings`` (dotted keys), ``reward`` ("none" or "forward"), ``render_mode``
("rgb_array"), ``width``, ``height``; ``max_episode_steps`` to Gymnasium.

``gymnasium.make("homeokinesis.envs:homeokinesis/Snake-v0")`` imports this module
itself (Gymnasium's ``module:id`` form), without an import in user code.

    >>> import gymnasium
    >>> import homeokinesis.envs
    >>> env = gymnasium.make("homeokinesis/Snake-v0")
    >>> policy = homeokinesis.envs.SelfOrganizingPolicy.for_env(env, seed=0)
"""

from __future__ import annotations

try:
    import gymnasium
except ImportError as exc:  # an optional dependency: say how to get it
    raise ImportError(
        "homeokinesis.envs needs Gymnasium: pip install 'homeokinesis[gym]' "
        "(or pip install 'gymnasium>=1.0,<2')"
    ) from exc

from homeokinesis.envs.policy import OBS_SCALES, SelfOrganizingPolicy
from homeokinesis.envs.robot_env import (
    REWARDS,
    ActionError,
    HomeokinesisEnv,
    motor_names,
    sensor_bounds,
    sensor_names,
)

MAX_EPISODE_STEPS = 10_000
"""Default episode length of the registered ids, control steps."""

ENV_IDS: dict[str, str] = {
    "homeokinesis/Snake-v0": "snake",
    "homeokinesis/SnakeCage-v0": "snake-cage",
    "homeokinesis/Stamper-v0": "stamper-free",
}
"""Registered env id -> the scenario it is made from."""


def register_envs() -> None:
    """Register :data:`ENV_IDS` with Gymnasium (ids already registered are left alone)."""
    for env_id, name in ENV_IDS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point="homeokinesis.envs.robot_env:HomeokinesisEnv",
            kwargs={"scenario": name},
            max_episode_steps=MAX_EPISODE_STEPS,
        )


register_envs()

__all__ = [
    "ENV_IDS",
    "MAX_EPISODE_STEPS",
    "OBS_SCALES",
    "REWARDS",
    "ActionError",
    "HomeokinesisEnv",
    "SelfOrganizingPolicy",
    "motor_names",
    "register_envs",
    "sensor_bounds",
    "sensor_names",
]
