"""Deprecated: moved to :mod:`homeokinesis.robots.gym` (the old path goes in 0.3)."""

from homeokinesis._moved import alias

alias(
    __name__,
    "homeokinesis.robots.gym",
    extras={
        "EnvInfo": "homeokinesis.robots.gym.env:EnvInfo",
        "MUJOCO_SENSORS": "homeokinesis.robots.gym.env:MUJOCO_SENSORS",
        "OBS_SCALES": "homeokinesis.robots.gym.env:OBS_SCALES",
        "SENSOR_CHOICES": "homeokinesis.robots.gym.env:SENSOR_CHOICES",
        "make_env": "homeokinesis.robots.gym.env:make_env",
    },
)
