"""DEP, differential extrinsic plasticity (Der & Martius 2015): LpzRobots' and DEP-RL's."""

from homeokinesis.controllers.dep.controller import DEP, LPZROBOTS, DEPConfig, deprl_settings

__all__ = ["DEP", "LPZROBOTS", "DEPConfig", "deprl_settings"]
