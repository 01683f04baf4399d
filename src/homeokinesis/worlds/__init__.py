"""Worlds: what a body lives in and how it plugs in, behind one interface.

- :mod:`.base`: the World interface the run steps (``World``, ``Body``, ``AgentIO``);
- :mod:`.robot`: the contract of a body of a MuJoCo world (``Robot``);
- :mod:`.registry`: every body and world kind, registered once (``RobotEntry``);
- :mod:`.arena`: the MuJoCo scene around the bodies, assembled with MjSpec (floor,
  lights, cage, obstacles);
- :mod:`.mujoco`: the World over that scene (``MujocoWorld``).
"""

from homeokinesis.worlds.base import Body, World

__all__ = ["Body", "World"]
