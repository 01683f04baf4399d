"""Learning rules. Pure numpy and numba: never import MuJoCo here."""

from homeokinesis.controllers.homeokinetic import (
    Homeokinetic,
    HomeokineticConfig,
    load_controller,
)
from homeokinesis.controllers.rule import (
    energy,
    energy_batched,
    energy_gradient,
    energy_gradient_batched,
)

__all__ = [
    "Homeokinetic",
    "HomeokineticConfig",
    "energy",
    "energy_batched",
    "energy_gradient",
    "energy_gradient_batched",
    "load_controller",
]
