"""Many homeokinetic controllers stepped in one call (a leading batch axis).

Every member is an independent controller with the same dimensions and settings; its
state is a row of one (B, size) array, so one compiled call steps them all. Member r
starts exactly as ``Homeokinetic(n, m, seed=child_seed_r, ...)`` would, with child
seeds spawned from ``seed``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from homeokinesis.controllers import kernel as K
from homeokinesis.controllers.homeokinetic import Homeokinetic, HomeokineticConfig
from homeokinesis.errors import ConfigError, SensorError


class BatchedHomeokinetic:
    """B independent homeokinetic controllers, stepped together.

    Args:
        batch: B, number of controllers.
        n_sensors, n_motors: dimensions of each.
        config, **overrides: settings shared by all (see :class:`HomeokineticConfig`).
        seed: root seed; member r uses the r-th child of ``SeedSequence(seed)``.
    """

    def __init__(
        self,
        batch: int,
        n_sensors: int,
        n_motors: int,
        *,
        config: HomeokineticConfig | None = None,
        seed: int | None = 0,
        **overrides: Any,
    ) -> None:
        if isinstance(batch, bool) or not isinstance(batch, int) or batch <= 0:
            raise ConfigError(f"batch must be a positive integer, got {batch!r}")
        children = np.random.SeedSequence(seed).spawn(batch)
        members = [
            Homeokinetic(
                n_sensors,
                n_motors,
                config=config,
                seed=int(c.generate_state(1, dtype=np.uint64)[0]),
                **overrides,
            )
            for c in children
        ]
        first = members[0]
        self.config = first.config
        self.batch = batch
        self.n_sensors = first.n_sensors
        self.n_motors = first.n_motors
        self._layout = first._layout
        self._buf = np.stack([c._buf for c in members])
        self._ist = np.stack([c._ist for c in members])
        self._par = first._par.copy()
        self._xshape = (batch, self.n_sensors)

    def _view(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        off, size = self._layout[name]
        v = self._buf[:, off : off + size].reshape((self.batch, *shape))
        v.flags.writeable = False
        return v

    @property
    def C(self) -> np.ndarray:
        """(B, m, n) controller matrices (read-only)."""
        return self._view("C", (self.n_motors, self.n_sensors))

    @property
    def h(self) -> np.ndarray:
        """(B, m) controller biases (read-only)."""
        return self._view("h", (self.n_motors,))

    @property
    def A(self) -> np.ndarray:
        """(B, n, m) world models (read-only)."""
        return self._view("A", (self.n_sensors, self.n_motors))

    @property
    def b(self) -> np.ndarray:
        """(B, n) world model biases (read-only)."""
        return self._view("b", (self.n_sensors,))

    def _run(self, X: Any, learn: bool) -> np.ndarray:
        if type(X) is not np.ndarray or X.dtype != np.float64 or X.shape != self._xshape:
            X = np.ascontiguousarray(X, dtype=np.float64)
            if X.shape != self._xshape:
                raise SensorError(
                    f"sensor batch must have shape {self._xshape}, got {X.shape}; nothing changed"
                )
        status, row, Y = K.step_batch(self._buf, self._ist, self._par, X, learn)
        if status == K.NONFINITE_INPUT:
            raise SensorError(
                f"sensor batch row {row} has NaN or Inf: {X[row].tolist()}; nothing changed"
            )
        return Y

    def step(self, X: np.ndarray) -> np.ndarray:
        """Learn and act for every member: X (B, n_sensors) -> Y (B, n_motors)."""
        return self._run(X, True)

    def step_no_learning(self, X: np.ndarray) -> np.ndarray:
        """Act with frozen parameters: X (B, n_sensors) -> Y (B, n_motors)."""
        return self._run(X, False)

    def member(self, r: int) -> Homeokinetic:
        """A standalone copy of member r (same state; continues as the batch would)."""
        c = Homeokinetic._blank(self.n_sensors, self.n_motors, self.config, seed=None)
        c._buf[:] = self._buf[r]
        c._ist[:] = self._ist[r]
        return c
