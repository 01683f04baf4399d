"""homeokinesis: self-organising robot control by the homeokinetic learning rule.

Der, Hesse and Martius, "Rocking Stamper and Jumping Snakes from a Dynamical Systems
Approach to Artificial Life", Adaptive Behavior 14(2), 2006.
"""

import os as _os

# MuJoCo picks its OpenGL backend when it is first imported. Without a display, offscreen
# rendering (videos) needs EGL; choose it before anything of ours imports mujoco. An
# explicit MUJOCO_GL, or a display, is left alone.
if "MUJOCO_GL" not in _os.environ and not (
    _os.environ.get("DISPLAY") or _os.environ.get("WAYLAND_DISPLAY")
):
    _os.environ["MUJOCO_GL"] = "egl"

from homeokinesis._version import __version__
from homeokinesis.controllers import (
    Controller,
    Homeokinetic,
    HomeokineticConfig,
    energy,
    energy_batched,
    energy_gradient,
    energy_gradient_batched,
    from_lpzrobots,
    load_controller,
    make_controller,
)
from homeokinesis.controllers.batched import Batched, BatchedHomeokinetic
from homeokinesis.errors import (
    ConfigError,
    HomeokinesisError,
    ModelError,
    SensorError,
)

__all__ = [
    "Batched",
    "BatchedHomeokinetic",
    "ConfigError",
    "Controller",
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
    "from_lpzrobots",
    "load_controller",
    "make_controller",
]
