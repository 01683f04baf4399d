"""Learning rules behind one controller interface. Pure numpy and numba: never import MuJoCo.

:func:`make_controller` builds any registered rule, :func:`load_controller` reads back any
saved controller, :func:`from_lpzrobots` ports an LpzRobots setup.
"""

from homeokinesis.controllers.base import Controller, Kernel
from homeokinesis.controllers.homeokinetic import Homeokinetic, HomeokineticConfig
from homeokinesis.controllers.registry import (
    RULES,
    from_lpzrobots,
    load_controller,
    make_controller,
    rule_config,
)
from homeokinesis.controllers.rule import (
    energy,
    energy_batched,
    energy_gradient,
    energy_gradient_batched,
)

__all__ = [
    "RULES",
    "Controller",
    "Homeokinetic",
    "HomeokineticConfig",
    "Kernel",
    "energy",
    "energy_batched",
    "energy_gradient",
    "energy_gradient_batched",
    "from_lpzrobots",
    "load_controller",
    "make_controller",
    "rule_config",
]
