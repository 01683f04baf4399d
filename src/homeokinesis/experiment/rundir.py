"""Deprecated: moved to :mod:`homeokinesis.run.rundir` (the old path goes in 0.3)."""

from homeokinesis._moved import alias

alias(
    __name__,
    "homeokinesis.run.rundir",
    extras={
        "execute": "homeokinesis.experiment:execute",
        "finish": "homeokinesis.analysis.finish:finish",
        "load_config_file": "homeokinesis.storage.tomlfile:load_config_file",
    },
)
