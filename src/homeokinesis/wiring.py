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

import numba as nb
import numpy as np

from homeokinesis.config import param, validate

NOISE_KINDS = ("none", "white-uniform", "white-normal", "coloured-uniform")


@dataclass(frozen=True)
class NoiseConfig:
    """One noise source."""

    kind: str = param("white-uniform", "the noise's kind", choices=NOISE_KINDS)
    # 0.1: the noise strength LpzRobots uses in most of its simulations
    strength: float = param(0.1, "s: its strength (amplitude)", ge=0.0)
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


@nb.njit(cache=True)
def _coloured(u: np.ndarray, m: np.ndarray, root_tau: float, tau: float, s: float) -> None:
    """In place: u[t] <- m_t, with m_t = m_{t-1} + sqrt(tau) s (2 u_t - 1) - tau m_{t-1}."""
    for t in range(u.shape[0]):
        for i in range(u.shape[1]):
            m[i] = m[i] + root_tau * s * (2.0 * u[t, i] - 1.0) - tau * m[i]
            u[t, i] = m[i]


class Noise:
    """A seeded noise source.

    Noise is drawn in blocks of ``block`` steps (one generator call per block, not one
    per step); the stream depends only on the seed, and :meth:`state` holds everything
    needed to continue it bit for bit.

    Args:
        size: length of the noise vector.
        config: kind, strength and tau.
        rng: the generator to draw from (a child of the run's generator).
        block: steps drawn at once.
    """

    def __init__(
        self, size: int, config: NoiseConfig, rng: np.random.Generator, block: int = 256
    ) -> None:
        self.config = config
        self.rng = rng
        self.size = size
        self._block = np.zeros((block, size))
        self._next = block  # row of the next sample; == block: draw a new block
        self._m = np.zeros(size)  # coloured noise state after the current block

    def _refill(self) -> None:
        cfg, blk = self.config, self._block
        if cfg.kind == "white-uniform":
            self.rng.random(out=blk)
            blk *= 2.0 * cfg.strength
            blk -= cfg.strength
        elif cfg.kind == "white-normal":
            self.rng.standard_normal(out=blk)
            blk *= cfg.strength
        elif cfg.kind == "coloured-uniform":
            self.rng.random(out=blk)
            _coloured(blk, self._m, math.sqrt(cfg.tau), cfg.tau, cfg.strength)
        else:
            blk[:] = 0.0
        self._next = 0

    def sample(self) -> np.ndarray:
        """The next noise vector, (size,): a view, valid until the next call."""
        if self._next == len(self._block):
            self._refill()
        row = self._block[self._next]
        self._next += 1
        return row

    def state(self) -> dict[str, Any]:
        """Everything needed to continue the stream bit for bit."""
        return {
            "rng": self.rng.bit_generator.state,
            "block": self._block.tolist(),
            "next": self._next,
            "m": self._m.tolist(),
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state returned by :meth:`state`."""
        self.rng.bit_generator.state = state["rng"]
        self._block[:] = state["block"]
        self._next = int(state["next"])
        self._m[:] = state["m"]


class Controller(Protocol):
    """What the wiring needs of a controller (every learning rule provides this)."""

    n_sensors: int
    n_motors: int

    def step(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray: ...

    def step_no_learning(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray: ...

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

    def step(self, x: np.ndarray, out: np.ndarray | None = None, learn: bool = True) -> np.ndarray:
        """Sensor vector x: (n_sensors,) -> motor vector sent: (n_motors,), into ``out``.

        With ``learn`` False the controller acts with frozen parameters.
        """
        if self._has_sensor_noise:
            np.add(x, self.sensor_noise.sample(), out=self._noisy_x)
            x = self._noisy_x
        ctrl = self.controller
        y = ctrl.step(x, out) if learn else ctrl.step_no_learning(x, out)
        if self._has_motor_noise:
            y += self.motor_noise.sample()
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
