"""Many controllers of one rule stepped in one call (a leading batch axis).

Every member is an independent controller with the same rule, dimensions and settings;
its state is a row of one (B, size) array, so one compiled call steps them all. Member
r starts exactly as ``make_controller(rule, n, m, seed=child_seed_r, ...)`` would, with
child seeds spawned from ``seed``, and continues exactly as that controller would.

By default the members run one after another on the calling thread: numba's threads
collapse when another process holds a core (measured: 31 us per member with 2 threads
against 1.05 us with 1, with a second busy process on a 2-core machine). ``threads``
> 1 spreads them over numba's thread pool, for a machine with cores to spare.
"""

from __future__ import annotations

from typing import Any

import numba as nb
import numpy as np

from homeokinesis.controllers.base import NONFINITE_INPUT, KernelController, as_real_array
from homeokinesis.controllers.fused import batch_step
from homeokinesis.controllers.registry import make_controller
from homeokinesis.errors import ConfigError, HomeokinesisError, SensorError


class Batched:
    """B independent controllers of one rule, stepped together.

    Args:
        rule: the registered rule ("homeokinetic", "sox", "dep").
        batch: B, number of controllers.
        n_sensors, n_motors: dimensions of each.
        seed: root seed; member r uses the r-th child of ``SeedSequence(seed)``.
        threads: numba threads to spread the members over (1: serial, the default).
        config, **settings: settings shared by all (as for ``make_controller``).
    """

    def __init__(
        self,
        rule: str,
        batch: int,
        n_sensors: int,
        n_motors: int,
        *,
        seed: int | None = 0,
        threads: int = 1,
        config: Any = None,
        **settings: Any,
    ) -> None:
        if isinstance(batch, bool) or not isinstance(batch, int) or batch <= 0:
            raise ConfigError(f"batch must be a positive integer, got {batch!r}")
        if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
            raise ConfigError(f"threads must be a positive integer, got {threads!r}")
        if threads > nb.config.NUMBA_NUM_THREADS:
            raise ConfigError(
                f"threads = {threads} exceeds numba's {nb.config.NUMBA_NUM_THREADS} threads"
            )
        children = np.random.SeedSequence(seed).spawn(batch)
        self._seeds = [int(c.generate_state(1, dtype=np.uint64)[0]) for c in children]
        members = [
            make_controller(rule, n_sensors, n_motors, seed=s, config=config, **settings)
            for s in self._seeds
        ]
        first = members[0]
        if not isinstance(first, KernelController):
            raise ConfigError(f"rule {rule!r} has no compiled state to batch")
        self._template: KernelController = first
        # each member's seed and generator after its initial draws (a step draws nothing):
        # a copy of member r carries both, so that what it saves is the same every time
        self._rng_states = [m._rng.bit_generator.state for m in members]
        self.rule = rule
        self.config = first.config
        self.batch = batch
        self.threads = threads
        self.n_sensors = first.n_sensors
        self.n_motors = first.n_motors
        kernels = [c.kernel() for c in members]
        self._buf = np.stack([k.buf for k in kernels])
        self._ist = np.stack([k.ist for k in kernels])
        self._par = first.kernel().par.copy()
        self._skip = bool(getattr(self.config, "skip_nonfinite", False))
        self._xshape = (batch, self.n_sensors)
        self._codes = np.zeros(batch, dtype=np.int64)
        cls = type(first)
        cached = getattr(cls, "batch_step_threads" if threads > 1 else "batch_step", None)
        self._run_kernel = batch_step(cls.step_one, threads > 1) if cached is None else cached

    def params(self) -> dict[str, np.ndarray]:
        """Read-only views of every member's matrices: name -> (B, *shape)."""
        out = {}
        for name, view in self._template.params().items():
            off = self._template._layout[name][0]
            v = self._buf[:, off : off + view.size].reshape((self.batch, *view.shape))
            v.flags.writeable = False
            out[name] = v
        return out

    def __getattr__(self, name: str) -> np.ndarray:
        # C, h, A, ... as (B, ...) arrays, for the rules' own matrix names
        if name.startswith("_"):
            raise AttributeError(name)
        params = self.params()
        if name in params:
            return params[name]
        raise AttributeError(f"{type(self).__name__} has no attribute {name!r}")

    def _run(self, X: Any, learn: bool) -> np.ndarray:
        if type(X) is not np.ndarray or X.dtype != np.float64 or X.shape != self._xshape:
            X = as_real_array(X, self._xshape, "sensor batch")
        Y = np.empty((self.batch, self.n_motors))
        if self.threads > 1:
            previous = nb.get_num_threads()
            nb.set_num_threads(self.threads)
        try:
            status, row = self._run_kernel(
                self._buf, self._ist, self._par, X, Y, learn, self._skip, self._codes
            )
        finally:
            if self.threads > 1:
                nb.set_num_threads(previous)
        if status == NONFINITE_INPUT:
            raise SensorError(
                f"sensor batch row {row} has NaN or Inf: {X[row].tolist()}; nothing changed"
            )
        return Y

    def step(self, X: np.ndarray) -> np.ndarray:
        """Learn and act for every member: X (B, n_sensors) -> Y (B, n_motors)."""
        return self._run(X, True)

    def step_members(self, X: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Learn and act for the members where ``rows`` (B,) is True: X (B, n_sensors) ->
        Y (B, n_motors). The other members keep their state as it was (their rows of Y are
        what they would have sent, for nothing to apply): e.g. the envs of a vectorised
        RL run whose episode the policy runs alone."""
        rows = np.asarray(rows, dtype=bool)
        if rows.all():
            return self.step(X)
        keep = ~rows
        buf, ist = self._buf[keep], self._ist[keep]  # copies (boolean indexing)
        Y = self.step(X)
        self._buf[keep] = buf
        self._ist[keep] = ist
        return Y

    def step_no_learning(self, X: np.ndarray) -> np.ndarray:
        """Act with frozen parameters: X (B, n_sensors) -> Y (B, n_motors)."""
        return self._run(X, False)

    def member(self, r: int) -> KernelController:
        """A standalone copy of member r (same state; continues as the batch would)."""
        if not 0 <= r < self.batch:
            raise HomeokinesisError(f"member {r} out of range 0-{self.batch - 1}")
        t = self._template
        c = type(t)._blank(self.n_sensors, self.n_motors, self.config, seed=self._seeds[r])
        c._buf[:] = self._buf[r]
        c._ist[:] = self._ist[r]
        c._rng.bit_generator.state = self._rng_states[r]
        return c


class BatchedHomeokinetic(Batched):
    """B independent paper-rule controllers (``Batched("homeokinetic", ...)``)."""

    def __init__(self, batch: int, n_sensors: int, n_motors: int, **kwargs: Any) -> None:
        super().__init__("homeokinetic", batch, n_sensors, n_motors, **kwargs)
