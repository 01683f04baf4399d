"""The explorer: one batched controller of any rule, stepped once per env step for all envs.

The explorer sees one sensor vector per env, x: (B, n_sensors), and returns y: (B, n_motors)
in [-1, 1], the *scaled* action (SB3's replay buffer form; SB3 maps it onto the action
space's bounds). Its sensors come from either

- the observation (``"observation"``): flattened, entries with finite Box bounds mapped
  linearly onto [-1, 1], the others as they are; or
- the env's info (``"info"``): ``info["dep_sensors"]``, written by
  :class:`homeokinesis.rl.wrappers.DEPSensors` (muscle lengths, or actuated joint angles).

Every env's controller is a member of one :class:`homeokinesis.controllers.batched.Batched`,
so B envs cost one compiled call. The time spent in those calls is counted
(:attr:`Explorer.seconds`), for DEP's share of a run's wall time.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from homeokinesis.controllers.batched import Batched
from homeokinesis.controllers.registry import load_controller
from homeokinesis.errors import ConfigError, HomeokinesisError

SENSOR_SOURCES = ("observation", "info")
INFO_KEY = "dep_sensors"


def observation_scaling(low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centre, half) per entry mapping finite bounds onto [-1, 1]; (0, 1) where unbounded."""
    low = np.asarray(low, dtype=np.float64).reshape(-1)
    high = np.asarray(high, dtype=np.float64).reshape(-1)
    ok = np.isfinite(low) & np.isfinite(high) & (high > low)
    centre, half = np.zeros(low.size), np.ones(low.size)
    centre[ok] = (high[ok] + low[ok]) / 2
    half[ok] = (high[ok] - low[ok]) / 2
    return centre, half


class Explorer:
    """B controllers of one rule behind one batched step.

    Args:
        controller: the rule's settings (any rule's config dataclass).
        n_envs: B.
        n_sensors, n_motors: per env.
        seed: root seed of the members (member r: the r-th child of ``SeedSequence(seed)``).
        centre, half: (n_sensors,) each: x = (raw - centre) / half; None: raw as it is.
    """

    def __init__(
        self,
        controller: Any,
        n_envs: int,
        n_sensors: int,
        n_motors: int,
        *,
        seed: int,
        centre: np.ndarray | None = None,
        half: np.ndarray | None = None,
    ) -> None:
        self.rule = controller.rule
        # compile the batched step first, on a throwaway batch: the time measured below is
        # the explorer's running cost, not numba's one-off compilation
        t0 = time.perf_counter()
        Batched(controller.rule, 1, n_sensors, n_motors, seed=0, config=controller).step(
            np.zeros((1, n_sensors))
        )
        self.compile_seconds = time.perf_counter() - t0
        self.batch = Batched(
            controller.rule, n_envs, n_sensors, n_motors, seed=seed, config=controller
        )
        self.n_envs, self.n_sensors, self.n_motors = n_envs, n_sensors, n_motors
        self._centre = None if centre is None else np.asarray(centre, dtype=np.float64)
        self._half = None if half is None else np.asarray(half, dtype=np.float64)
        self._x = np.empty((n_envs, n_sensors))
        self.seconds = 0.0  # wall time inside the controller's calls
        self.calls = 0

    def step(self, raw: np.ndarray, rows: np.ndarray | None = None) -> np.ndarray:
        """Learn and act for every env (or those where ``rows`` (B,) is True; the others'
        controllers stay as they were): raw sensors (B, n_sensors) -> y (B, n_motors)."""
        t0 = time.perf_counter()
        x = self._x
        if self._centre is None:
            x[:] = raw
        else:
            np.subtract(raw, self._centre, out=x)
            np.divide(x, self._half, out=x)
        y = self.batch.step(x) if rows is None else self.batch.step_members(x, rows)
        self.seconds += time.perf_counter() - t0
        self.calls += 1
        return y

    def save(self, folder: Path) -> list[Path]:
        """Store every member with its controller's ``save`` (member-RR.npz); return the files."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        paths = []
        for r in range(self.n_envs):
            p = folder / f"member-{r:02d}.npz"
            self.batch.member(r).save(p)
            paths.append(p)
        return paths

    def load(self, folder: Path) -> None:
        """Continue from the members :meth:`save` stored in ``folder``, bit for bit.

        Raises:
            HomeokinesisError: a file is missing, damaged, or of another rule or size.
        """
        members = []
        for r in range(self.n_envs):
            p = Path(folder) / f"member-{r:02d}.npz"
            if not p.exists():
                raise HomeokinesisError(f"{p}: missing (the explorer has {self.n_envs} members)")
            members.append(
                load_controller(p, rule=self.rule, n_sensors=self.n_sensors, n_motors=self.n_motors)
            )
        _restore(self.batch, members)


def _restore(batch: Batched, members: list[Any]) -> None:
    """Put the members' states into the batch's rows.

    Batched offers ``member(r)`` to read a row but nothing to write one, so this reaches
    into its state arrays (``_buf``, ``_ist``), through each member's public
    ``kernel()``; a ``Batched.from_members`` would make this public (reported).
    """
    for r, m in enumerate(members):
        k = m.kernel()
        if k is None or k.buf.shape != batch._buf[r].shape or k.ist.shape != batch._ist[r].shape:
            raise ConfigError(f"explorer member {r} does not fit the batch's layout")
        batch._buf[r] = k.buf
        batch._ist[r] = k.ist
