"""The contract between a robot and the experiment runner.

A robot adds its bodies to a shared :class:`mujoco.MjSpec` (several robots may live in
one world), then, after the world is compiled, resolves every name it needs to indices
once (:meth:`Robot.bind`). In the hot loop it only copies numbers between MuJoCo's
``data`` and preallocated arrays. Controllers never see any of this: they get sensor
vectors and return motor vectors in [-1, 1].
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import mujoco
import numpy as np


class Robot(ABC):
    """One agent's body in a MuJoCo world.

    Attributes:
        prefix: name prefix of every element this robot adds (unique per world).
        n_sensors: length of the sensor vector given to the controller.
        n_motors: length of the motor vector the controller returns.
        observable_names: names of the robot observables logged each step.
        joint_names: names of the motor channels, in motor order.
        segment_body_ids: ids of the robot's bodies (set by :meth:`bind`).
    """

    prefix: str
    n_sensors: int
    n_motors: int
    observable_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    segment_body_ids: np.ndarray

    @abstractmethod
    def attach(self, spec: mujoco.MjSpec) -> None:
        """Add this robot's bodies, joints, actuators and sensors to ``spec``."""

    @abstractmethod
    def bind(self, model: mujoco.MjModel) -> None:
        """Resolve every element name to its index in the compiled ``model``."""

    @abstractmethod
    def read_sensors(self, data: mujoco.MjData, out: np.ndarray) -> None:
        """Write the sensor vector, ``out: (n_sensors,)``, from the current state."""

    @abstractmethod
    def write_motors(self, data: mujoco.MjData, y: np.ndarray) -> None:
        """Apply the motor vector ``y: (n_motors,)`` in [-1, 1] to ``data.ctrl``."""

    @abstractmethod
    def observe(self, data: mujoco.MjData, out: np.ndarray) -> None:
        """Write the logged observables, ``out: (len(observable_names),)``."""

    def start_state(self, data: mujoco.MjData) -> None:
        """Put this robot's part of a fresh ``data`` into its start state (default: the
        compiled model's own, ``qpos0`` at rest). The world computes the rest after."""
        return

    def linear_io(self, data: mujoco.MjData) -> tuple[np.ndarray, float, np.ndarray, float] | None:
        """For robots with x = src / divisor and dst = y * gain on arrays of ``data``:
        (src view, divisor, dst view, gain), so the runner can fuse a step into one
        compiled call. None (the default): use read_sensors and write_motors."""
        return None

    @property
    def sensor_names(self) -> tuple[str, ...]:
        """Names of the sensor channels, without the prefix, in sensor order (default:
        by number, ``x0``, ``x1``, ... as the run's log columns are named)."""
        return tuple(f"x{i}" for i in range(self.n_sensors))

    def sensor_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)``, each ``(n_sensors,)``: bounds no sensor value leaves (default
        -inf..inf: no finite bound is known)."""
        return np.full(self.n_sensors, -np.inf), np.full(self.n_sensors, np.inf)

    def centre(self, data: mujoco.MjData) -> np.ndarray:
        """The point a scripted move places, (3,) world coordinates, m (default: the mean
        of the robot's body positions ``segment_body_ids``)."""
        return data.xpos[self.segment_body_ids].mean(axis=0)

    # The hot loop logs only the raw observables and derives the rest once per log chunk,
    # vectorised over its rows; a robot with nothing to derive keeps these defaults.
    @property
    def n_raw_observables(self) -> int:
        """How many leading observables :meth:`observe_raw` writes."""
        return len(self.observable_names)

    def observe_raw(self, data: mujoco.MjData, out: np.ndarray) -> None:
        """Write the first ``n_raw_observables`` observables (the rest are derived)."""
        self.observe(data, out)

    def complete_observables(self, block: np.ndarray) -> None:
        """Fill the derived observables of ``block: (rows, len(observable_names))`` in place."""
        return  # nothing derived by default
