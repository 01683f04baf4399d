"""A Gymnasium environment as the body: ``homeokinesis run gym:ENV-ID``.

Its registry entry; the wiring of the env's spaces is :mod:`.env`, the world that steps
it :mod:`.world` (the module docstring of :mod:`.env` says what a run of an env does).
"""

from __future__ import annotations

from typing import Any

from homeokinesis.errors import ConfigError
from homeokinesis.robots.gym.env import PREFIX, GymConfig, gym_scenario, inspect_env
from homeokinesis.worlds.registry import RobotEntry


def _parse(argument: str) -> Any:
    if not argument.startswith(PREFIX):
        return None
    env_id = argument[len(PREFIX) :]
    if not env_id:
        raise ConfigError("gym: needs an environment id, e.g. gym:Ant-v5")
    return gym_scenario(env_id)


def _check(cfg: Any) -> None:
    inspect_env(cfg.body)  # the env exists, its spaces suit, the indices are in range
    for e in cfg.events:
        if e.kind != "set_param":
            raise ConfigError(
                f"event {e.kind} at step {e.step}: a Gymnasium environment takes only "
                "set_param events (it owns its own scene)"
            )


def _world(cfg: Any) -> Any:
    from homeokinesis.robots.gym.world import GymWorld  # gymnasium only when a run needs it

    return GymWorld(cfg)


ROBOT = RobotEntry(
    name="gym",
    description="a Gymnasium environment with Box spaces (`homeokinesis run gym:ENV-ID`)",
    config=GymConfig,
    world=_world,
    parse=_parse,
    parse_help="gym:ENV-ID, a registered Gymnasium environment (e.g. gym:Ant-v5)",
    check=_check,
    metrics="homeokinesis.robots.gym.world:gym_metrics",
    metric_columns="homeokinesis.robots.gym.world:gym_metric_columns",
    video="homeokinesis.watch.gym_video:render_gym_video",
    summary=(
        ("episodes", "episodes"),
        ("mean length", "episode_length_mean"),
        ("mean return", "episode_return_mean"),
        ("reward/step", "reward_per_step"),
        ("flip", "flip_fraction"),
        ("sat max", "saturation_fraction_max"),
        ("nonfinite", "nonfinite_params"),
    ),
    multi_agent=False,
)
