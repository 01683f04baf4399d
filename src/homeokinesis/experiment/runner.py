"""Deprecated: moved to :mod:`homeokinesis.run.runner` (the old path goes in 0.3)."""

from homeokinesis._moved import alias

alias(
    __name__,
    "homeokinesis.run.runner",
    extras={
        "SAME_AS_BEFORE": "homeokinesis.run.checkpoints:SAME_AS_BEFORE",
        "latest_checkpoint": "homeokinesis.run.checkpoints:latest_checkpoint",
    },
)
