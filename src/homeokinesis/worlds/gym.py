"""Deprecated: moved to :mod:`homeokinesis.robots.gym.world` (the old path goes in 0.3)."""

from homeokinesis._moved import alias

alias(
    __name__,
    "homeokinesis.robots.gym.world",
    extras={
        "render_gym_video": "homeokinesis.watch.gym_video:render_gym_video",
    },
)
