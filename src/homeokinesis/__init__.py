"""homeokinesis: self-organising robot control by the homeokinetic learning rule.

Der, Hesse and Martius, "Rocking Stamper and Jumping Snakes from a Dynamical Systems
Approach to Artificial Life", Adaptive Behavior 14(2), 2006.
"""

from homeokinesis.controllers import (
    Homeokinetic,
    HomeokineticConfig,
    energy,
    energy_batched,
    energy_gradient,
    energy_gradient_batched,
    load_controller,
)
from homeokinesis.controllers.batched import BatchedHomeokinetic
from homeokinesis.errors import ConfigError, HomeokinesisError, ModelError, SensorError

__version__ = "0.1.0"

__all__ = [
    "BatchedHomeokinetic",
    "ConfigError",
    "HomeokinesisError",
    "Homeokinetic",
    "HomeokineticConfig",
    "ModelError",
    "SensorError",
    "__version__",
    "energy",
    "energy_batched",
    "energy_gradient",
    "energy_gradient_batched",
    "load_controller",
]
