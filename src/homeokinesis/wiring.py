"""The wiring between a robot and its controller: sensor and motor noise.

Noise drives the parameter dynamics (the model error xi is what E is made of), so it
is part of the experiment, seeded from the run's generator. Kinds, with strength s:

- ``white-uniform``: s * U(-1, 1)
- ``white-normal``:  s * N(0, 1)
- ``coloured-uniform``: m <- m + sqrt(tau) * s * U(-1, 1) - tau * m; the value added is m
- ``none``
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from homeokinesis.config import param, validate

NOISE_KINDS = ("none", "white-uniform", "white-normal", "coloured-uniform")


@dataclass(frozen=True)
class NoiseConfig:
    """One noise source."""

    kind: str = param("white-uniform", "the noise's kind", choices=NOISE_KINDS)
    strength: float = param(0.05, "s: its strength (amplitude)", ge=0.0)
    tau: float = param(0.05, "tau of coloured noise (0 < tau <= 1; 1 is white)", gt=0.0, le=1.0)

    def __post_init__(self) -> None:
        validate(self)


@dataclass(frozen=True)
class WiringConfig:
    """Noise added between robot and controller."""

    sensor_noise: NoiseConfig = param(
        default_factory=NoiseConfig, help="noise added to every sensor value"
    )
    motor_noise: NoiseConfig = param(
        default_factory=lambda: NoiseConfig(kind="none"), help="noise added to every motor value"
    )

    def __post_init__(self) -> None:
        validate(self)


class Noise:
    """A seeded noise source writing into a preallocated vector.

    Args:
        size: length of the noise vector.
        config: kind, strength and tau.
        rng: the generator to draw from (a child of the run's generator).
    """

    def __init__(self, size: int, config: NoiseConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.rng = rng
        self.value = np.zeros(size)  # the last noise vector (coloured: its state m)
        self._u = np.empty(size)
        self._s = config.strength
        self._kind = config.kind
        self._root_tau = math.sqrt(config.tau)

    def sample(self) -> np.ndarray:
        """Draw the next noise vector into ``self.value`` and return it (no allocation)."""
        kind, u, val = self._kind, self._u, self.value
        if kind == "white-uniform":
            self.rng.random(out=u)
            np.multiply(u, 2.0 * self._s, out=val)
            val -= self._s
        elif kind == "white-normal":
            self.rng.standard_normal(out=u)
            np.multiply(u, self._s, out=val)
        elif kind == "coloured-uniform":
            self.rng.random(out=u)
            tau = self.config.tau
            # m += sqrt(tau) s (2u - 1) - tau m
            u *= 2.0 * self._root_tau * self._s
            u -= self._root_tau * self._s
            val *= 1.0 - tau
            val += u
        return val

    def state(self) -> dict[str, Any]:
        """Everything needed to continue the stream bit for bit."""
        return {"rng": self.rng.bit_generator.state, "value": self.value.tolist()}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state returned by :meth:`state`."""
        self.rng.bit_generator.state = state["rng"]
        self.value[:] = state["value"]


class Controller(Protocol):
    """What the wiring needs of a controller (every learning rule provides this)."""

    n_sensors: int
    n_motors: int

    def step(self, x: np.ndarray) -> np.ndarray: ...

    def set_sent_motors(self, y_sent: np.ndarray) -> None: ...


class Wiring:
    """Adds sensor noise before the controller and motor noise after it.

    With motor noise the controller is told the values actually sent, so its model error
    xi = x_{t+1} - A y_sent - b sees them.
    """

    def __init__(
        self,
        controller: Controller,
        config: WiringConfig,
        rng: np.random.Generator,
    ) -> None:
        self.controller = controller
        self.config = config
        sensor_rng, motor_rng = rng.spawn(2)
        self.sensor_noise = Noise(controller.n_sensors, config.sensor_noise, sensor_rng)
        self.motor_noise = Noise(controller.n_motors, config.motor_noise, motor_rng)
        self._noisy_x = np.zeros(controller.n_sensors)
        self._has_sensor_noise = config.sensor_noise.kind != "none"
        self._has_motor_noise = config.motor_noise.kind != "none"

    def step(self, x: np.ndarray, *, learn: bool = True) -> np.ndarray:
        """Sensor vector x: (n_sensors,) -> motor vector sent: (n_motors,)."""
        if self._has_sensor_noise:
            np.add(x, self.sensor_noise.sample(), out=self._noisy_x)
            x = self._noisy_x
        ctrl = self.controller
        y = ctrl.step(x) if learn else ctrl.step_no_learning(x)  # type: ignore[attr-defined]
        if self._has_motor_noise:
            y = y + self.motor_noise.sample()
            np.clip(y, -1.0, 1.0, out=y)
            ctrl.set_sent_motors(y)
        return y

    def state(self) -> dict[str, Any]:
        """Noise states, for checkpoints."""
        return {"sensor": self.sensor_noise.state(), "motor": self.motor_noise.state()}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state`."""
        self.sensor_noise.set_state(state["sensor"])
        self.motor_noise.set_state(state["motor"])
