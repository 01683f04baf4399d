"""Test-wide setup."""

import os

# MuJoCo picks its OpenGL backend at its first import; some test modules import mujoco
# before homeokinesis (which makes the same choice), so choose EGL here, first.
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"
