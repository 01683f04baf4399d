"""The world interface: what the one hot loop needs from whatever is below the controllers.

A world holds one or more agents' bodies. Per control step the runner, for each agent,
reads its sensor vector, steps its controller and writes its motor vector (the callables
of :meth:`World.io`), logs what the world shows (:meth:`World.logger`), then advances
the world by one control step (:meth:`World.stepper`). The callables are built once per
call of ``Simulation.run`` (a restored checkpoint may replace the simulator's state
objects), so the loop itself does no look-ups.

Implementations: :class:`homeokinesis.worlds.mujoco.MujocoWorld` (our robots and any
MJCF file, several agents in one MuJoCo world) and
:class:`homeokinesis.robots.gym.world.GymWorld` (a Gymnasium environment).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np


class Body(Protocol):
    """One agent's body as the runner sees it (a robot, or an environment's agent).

    Attributes:
        prefix: the agent's name; its log columns are ``{prefix}/...``.
        n_sensors, n_motors: lengths of its sensor and motor vectors.
        joint_names: names of its motor channels, in motor order.
        sensor_names: names of its sensor channels, in sensor order (read through
            :func:`sensor_names`, which numbers them for a body without it).
        observable_names: names of what is logged of it each step.
        n_raw_observables: how many leading observables the world writes per step (the
            rest are derived per log chunk by :meth:`complete_observables`).
    """

    prefix: str
    n_sensors: int
    n_motors: int
    joint_names: tuple[str, ...]
    sensor_names: tuple[str, ...]
    observable_names: tuple[str, ...]

    @property
    def n_raw_observables(self) -> int: ...

    def complete_observables(self, block: np.ndarray) -> None: ...


def sensor_names(body: Body) -> tuple[str, ...]:
    """A body's sensor channel names (unprefixed): its own ``sensor_names``, or by number
    (``x0``, ``x1``, ...) for a body of a world written before bodies named them."""
    names = getattr(body, "sensor_names", None)
    return tuple(names) if names is not None else tuple(f"x{i}" for i in range(body.n_sensors))


# (read sensors into x, write motors from y, linear wiring for the fused path or None)
AgentIO = tuple[
    Callable[[np.ndarray], None],
    Callable[[np.ndarray], None],
    tuple[np.ndarray, float, np.ndarray, float] | None,
]


class World(ABC):
    """The simulator of a run, behind the one interface the runner uses.

    Attributes:
        bodies: one :class:`Body` per agent, in the config's agent order.
        columns: the world's own logged columns, after the agents' (e.g. contacts
            between agents, ``qpos0``... for videos).
        supports_fused: whether ``io`` may offer linear wiring for one compiled call.
    """

    bodies: list[Body]
    columns: list[str]

    @abstractmethod
    def io(self, index: int, *, fuse: bool) -> AgentIO:
        """Agent ``index``'s sensor reader ``read(x)``, motor writer ``write(y)`` (y in
        [-1, 1]) and, with ``fuse`` and where the body allows, its linear wiring
        ``(src, divisor, dst, gain)``: x = src / divisor, dst = y * gain."""

    @abstractmethod
    def stepper(self) -> Callable[[], bool | None]:
        """A call that advances the world by one control step; it returns True when the
        simulator reset its own state during that step (then :attr:`physics_resets` has
        counted it and :attr:`last_reset` describes it), else False or None."""

    @abstractmethod
    def logger(
        self, time: np.ndarray, observables: list[np.ndarray], world: np.ndarray
    ) -> Callable[[], None]:
        """A call that writes, for the current state, the simulated time into
        ``time: (1,)``, agent i's raw observables into ``observables[i]`` and the world's
        columns into ``world: (len(columns),)``."""

    @property
    def physics_resets(self) -> int:
        """How many times the simulator reset its own state so far (MuJoCo does when the
        physics go unstable: a NaN, Inf or huge position, velocity or acceleration),
        counted by :meth:`stepper` and kept by :meth:`save` / :meth:`load`; 0 for a world
        that cannot reset."""
        return 0

    @property
    def last_reset(self) -> dict[str, Any] | None:
        """The last of them, or None: ``time_before``, ``time_after`` (the simulated time
        at the start and the end of its control step, s), ``warnings`` (the simulator's
        warning counters right after it, by name), ``where`` (e.g. the joint of the
        bad acceleration, or None) and ``timestep`` (the physics step, s)."""
        return None

    @abstractmethod
    def apply_event(self, event: Any) -> None:
        """Apply a scripted event other than ``set_param`` (moves, obstacles)."""

    @abstractmethod
    def save(self, folder: Path) -> None:
        """Write the world's state into a checkpoint folder (bit-for-bit continuation).

        Raises:
            HomeokinesisError: the world's state cannot be saved (say why).
        """

    @abstractmethod
    def load(self, folder: Path, step: int) -> None:
        """Restore the state :meth:`save` wrote at control step ``step``."""

    def warnings(self) -> dict[str, int]:
        """The simulator's warning counters that are not zero, by name."""
        return {}

    def description(self) -> str | None:
        """The world as a model file (MJCF text for MuJoCo), stored as model.xml."""
        return None

    def characterize(self, index: int) -> dict[str, Any]:
        """Facts about agent ``index``'s body for meta.json (e.g. its wiring)."""
        return {}

    def close(self) -> None:  # noqa: B027 (most worlds hold nothing to release)
        """Release what the world holds (an environment, a renderer)."""
