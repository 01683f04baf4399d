"""The one controller interface, and the compiled-state base class every rule builds on.

Whatever the learning rule, a controller sees sensor vectors x: (n_sensors,) and returns
motor vectors y: (n_motors,) in [-1, 1]. The runner, the wiring, logs, checkpoints and
analysis use only :class:`Controller`; none of them knows a rule's name or internals.

Every rule here keeps its whole state in three flat arrays (``buf`` float64, ``ist``
int64, ``par`` float64 settings) stepped by one numba-compiled function

    step_one(buf, ist, par, x, y_out, learn) -> status     (OK, NONFINITE_INPUT, SKIPPED_INPUT)

:class:`KernelController` implements the interface over that convention once: input
checks, read-only views of named blocks, stats, save and load, set_param. A rule
subclass supplies its config class, its block layout, its kernel and its initial state.
The compiled step is offered to the runner through :meth:`Controller.kernel`, so a fused
fast path (sensors, noise, controller, motors in one call) works for any rule.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, ClassVar, NamedTuple, Protocol, runtime_checkable

import numpy as np

from homeokinesis.config import from_mapping, to_mapping
from homeokinesis.errors import ConfigError, HomeokinesisError, SensorError

# step status codes, shared by every rule's kernel
OK = 0
NONFINITE_INPUT = 1  # input rejected: nothing changed
SKIPPED_INPUT = 2  # non-finite input skipped (skip_nonfinite): motors held, counter raised

FILE_FORMAT = 1


class Kernel(NamedTuple):
    """A controller's compiled step and the state arrays it works on (live, not copies)."""

    step_one: Any  # numba dispatcher: step_one(buf, ist, par, x, y_out, learn) -> int
    buf: np.ndarray
    ist: np.ndarray
    par: np.ndarray


@runtime_checkable
class Controller(Protocol):
    """What every learning rule offers. Shapes: x (n_sensors,), y (n_motors,)."""

    rule: ClassVar[str]
    n_sensors: int
    n_motors: int
    config: Any

    def step(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Learn and act (in the rule's own order): sensors x_t -> motors y_t."""
        ...

    def step_no_learning(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Act with frozen parameters; histories still advance."""
        ...

    def set_sent_motors(self, y_sent: np.ndarray) -> None:
        """The motor values really sent at the last step (e.g. with motor noise)."""
        ...

    def params(self) -> dict[str, np.ndarray]:
        """Read-only live views of the rule's matrices by name (C, h, and its model)."""
        ...

    def stats(self) -> dict[str, float]:
        """The rule's diagnostics of its last step (e.g. E, xi_norm)."""
        ...

    def stats_names(self) -> tuple[str, ...]:
        """Names of :meth:`stats_view`'s entries, fixed for the controller's life."""
        ...

    def stats_view(self) -> np.ndarray:
        """Read-only live view of the stats, in the order of :meth:`stats_names`."""
        ...

    def inspect(self) -> dict[str, Any]:
        """Stats, counters and copies of the parameters, for humans and logs."""
        ...

    def set_param(self, name: str, value: Any) -> None:
        """Change a setting at run time, validated (shape-fixing ones are refused)."""
        ...

    def save(self, path: str | Path) -> None:
        """Store the complete state; :func:`load_controller` continues bit for bit."""
        ...

    def kernel(self) -> Kernel | None:
        """The compiled step and its state, for a fused fast path; None if there is none."""
        ...

    def raise_for_status(self, status: int, x: np.ndarray) -> None:
        """Turn a kernel status into the error the public step would raise."""
        ...


def make_layout(blocks: list[tuple[str, int]]) -> dict[str, tuple[int, int]]:
    """Offsets and sizes of named blocks laid out one after another in ``buf``."""
    out: dict[str, tuple[int, int]] = {}
    off = 0
    for name, size in blocks:
        out[name] = (off, size)
        off += size
    out["_total"] = (off, 0)
    return out


def check_dims(n_sensors: Any, n_motors: Any) -> tuple[int, int]:
    """(n, m) as ints, or a ConfigError naming the bad one."""
    for name, val in (("n_sensors", n_sensors), ("n_motors", n_motors)):
        if isinstance(val, bool) or not isinstance(val, int | np.integer) or val <= 0:
            raise ConfigError(f"{name} must be a positive integer, got {val!r}")
    return int(n_sensors), int(n_motors)


class KernelController:
    """The interface implemented over (buf, ist, par) and a compiled ``step_one``.

    Subclasses set the class attributes and implement :meth:`_setup` (allocate with
    :meth:`_allocate`, then write the initial state) and :meth:`_par_from_config`.

    Class attributes:
        rule: the registry name of the rule.
        config_class: the frozen settings dataclass.
        step_one: the compiled step.
        param_blocks: name -> shape function (n, m) -> shape, for :meth:`params`;
            each name is also a block of the layout.
        stats_block: name of the layout block holding the stats.
        stats_fields: names of the stats entries, in order.
        fixed_settings: settings :meth:`set_param` refuses (they fix the state's shape
            or were only used at construction).
        ist_t, ist_skipped, ist_rejected: indices in ``ist`` of the step counter, of the
            count of skipped non-finite inputs and of rejected updates.
    """

    rule: ClassVar[str] = ""
    config_class: ClassVar[type] = object
    step_one: ClassVar[Any] = None
    param_blocks: ClassVar[dict[str, Any]] = {}
    stats_block: ClassVar[str] = "stats"
    stats_fields: ClassVar[tuple[str, ...]] = ()
    fixed_settings: ClassVar[frozenset[str]] = frozenset()
    ist_t: ClassVar[int] = 0
    ist_skipped: ClassVar[int] = -1
    ist_rejected: ClassVar[int] = -1

    def __init__(
        self,
        n_sensors: int,
        n_motors: int,
        *,
        config: Any = None,
        seed: int | None = 0,
        **overrides: Any,
    ) -> None:
        n, m = check_dims(n_sensors, n_motors)
        base = to_mapping(config) if config is not None else {}
        self.config = from_mapping(self.config_class, {**base, **overrides})
        self.n_sensors, self.n_motors = n, m
        self.seed = seed
        self._rng = np.random.default_rng(seed)
        self._xshape = (n,)
        self._yshape = (m,)
        self._init_state()

    # ---- for subclasses --------------------------------------------------------------
    def _init_state(self) -> None:
        """Allocate (via :meth:`_allocate`) and write the initial state."""
        raise NotImplementedError

    def _par_from_config(self, cfg: Any) -> np.ndarray:
        """The float64 settings vector ``par`` of a config."""
        raise NotImplementedError

    def _allocate(self, layout: dict[str, tuple[int, int]], ist_size: int) -> None:
        self._layout = layout
        self._buf = np.zeros(layout["_total"][0])
        self._ist = np.zeros(ist_size, dtype=np.int64)
        self._par = self._par_from_config(self.config)

    def _block(self, name: str) -> np.ndarray:
        off, size = self._layout[name]
        return self._buf[off : off + size]

    def _view(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        v = self._block(name).reshape(shape)
        v.flags.writeable = False
        return v

    def _set_block(self, name: str, value: Any, shape: tuple[int, ...]) -> None:
        """Write an initial matrix, checked for shape and finiteness."""
        value = np.asarray(value, dtype=np.float64)
        if value.shape != shape:
            raise ConfigError(f"{name} must have shape {shape}, got {value.shape}")
        if not np.all(np.isfinite(value)):
            raise ConfigError(f"{name} has NaN or Inf entries")
        self._block(name)[:] = value.ravel()

    # ---- the interface ---------------------------------------------------------------
    @property
    def t(self) -> int:
        """Number of steps taken (including skipped ones)."""
        skipped = self._ist[self.ist_skipped] if self.ist_skipped >= 0 else 0
        return int(self._ist[self.ist_t] + skipped)

    def params(self) -> dict[str, np.ndarray]:
        n, m = self.n_sensors, self.n_motors
        return {name: self._view(name, shape(n, m)) for name, shape in self.param_blocks.items()}

    def stats_names(self) -> tuple[str, ...]:
        return self.stats_fields

    def stats_view(self) -> np.ndarray:
        off = self._layout[self.stats_block][0]
        v = self._buf[off : off + len(self.stats_fields)]
        v.flags.writeable = False
        return v

    def stats(self) -> dict[str, float]:
        return {k: float(v) for k, v in zip(self.stats_fields, self.stats_view())}

    def inspect(self) -> dict[str, Any]:
        out: dict[str, Any] = {"rule": self.rule, "t": self.t, **self.stats()}
        out.update({k: v.copy() for k, v in self.params().items()})
        return out

    def kernel(self) -> Kernel | None:
        return Kernel(type(self).step_one, self._buf, self._ist, self._par)

    def _check(self, x: Any) -> np.ndarray:
        arr = np.asarray(x)
        if np.iscomplexobj(arr):
            raise SensorError("sensor vector is complex; give real numbers; nothing changed")
        try:
            arr = np.ascontiguousarray(arr, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise SensorError(f"sensor vector is not numeric ({exc}); nothing changed") from None
        if arr.shape != self._xshape:
            raise SensorError(
                f"sensor vector must have shape {self._xshape}, got {arr.shape}; nothing changed"
            )
        return arr

    @property
    def skipped_steps(self) -> int:
        """Steps whose non-finite input was skipped (skip_nonfinite)."""
        return int(self._ist[self.ist_skipped]) if self.ist_skipped >= 0 else 0

    @property
    def rejected_updates(self) -> int:
        """Learning steps not applied because their update was not finite."""
        return int(self._ist[self.ist_rejected]) if self.ist_rejected >= 0 else 0

    def _sent_motors(self, y_sent: Any) -> tuple[np.ndarray, int]:
        """(y_sent as float64 (n_motors,), steps taken) for :meth:`set_sent_motors`, or an
        error naming the problem; nothing is written here."""
        y = np.asarray(y_sent)
        if np.iscomplexobj(y):
            raise SensorError("sent motor vector is complex")
        y = np.asarray(y, dtype=np.float64)
        if y.shape != (self.n_motors,) or not np.all(np.isfinite(y)):
            raise SensorError(f"sent motor vector must be finite with shape ({self.n_motors},)")
        t = int(self._ist[self.ist_t])
        if t == 0:
            raise HomeokinesisError("set_sent_motors before the first step")
        return y, t

    def raise_for_status(self, status: int, x: np.ndarray) -> None:
        if status == NONFINITE_INPUT:
            bad = np.flatnonzero(~np.isfinite(x)).tolist()
            raise SensorError(
                f"sensor vector has NaN or Inf at indices {bad}: {np.asarray(x).tolist()}; "
                "nothing changed (set skip_nonfinite=True to hold the motors and skip such "
                "steps)"
            )

    def step(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Learn and act: x (n_sensors,) -> y (n_motors,), into ``out`` if given.

        Raises:
            SensorError: wrong shape, not real, or NaN/Inf (unless skip_nonfinite);
                no state changed.
        """
        # the common case inline: this is the hot path of every experiment
        if (
            out is not None
            and type(x) is np.ndarray
            and x.dtype == np.float64
            and x.shape == self._xshape
            and out.shape == self._yshape
            and out.dtype == np.float64
        ):
            status = type(self).step_one(self._buf, self._ist, self._par, x, out, True)
            if status:
                self.raise_for_status(status, x)
            return out
        return self._step(x, out, True)

    def step_no_learning(self, x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Act with the parameters frozen; the histories still advance."""
        return self._step(x, out, False)

    def _step(self, x: Any, out: np.ndarray | None, learn: bool) -> np.ndarray:
        if type(x) is not np.ndarray or x.dtype != np.float64 or x.shape != self._xshape:
            x = self._check(x)
        if out is None:
            out = np.empty(self.n_motors)
        elif out.shape != self._yshape or out.dtype != np.float64:
            raise HomeokinesisError(f"out must be a float64 array of shape ({self.n_motors},)")
        status = type(self).step_one(self._buf, self._ist, self._par, x, out, learn)
        if status:
            self.raise_for_status(status, x)
        return out

    def set_param(self, name: str, value: Any) -> None:
        """Change a setting at run time, validated; the state is unchanged on error."""
        if name in self.fixed_settings:
            raise ConfigError(f"{name} cannot change after construction; make a new controller")
        self.config = from_mapping(self.config_class, {**to_mapping(self.config), name: value})
        self._par[:] = self._par_from_config(self.config)
        self._after_set_param()

    def _after_set_param(self) -> None:
        """Hook for settings mirrored in ``ist`` (e.g. skip_nonfinite)."""

    # ---- persistence -----------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """Store the complete state (parameters, histories, counters, random stream)."""
        meta = {
            "format": FILE_FORMAT,
            "rule": self.rule,
            "class": type(self).__name__,
            "n_sensors": self.n_sensors,
            "n_motors": self.n_motors,
            "seed": self.seed,
            "config": to_mapping(self.config),
            "rng": self._rng.bit_generator.state,
        }
        with open(path, "wb") as f:
            np.savez(f, buf=self._buf, ist=self._ist, meta=np.array(json.dumps(meta)))

    @classmethod
    def _blank(cls, n_sensors: int, n_motors: int, config: Any, seed: int | None) -> Any:
        """A controller whose state is about to be overwritten: no init draws are made."""
        ctrl = cls.__new__(cls)
        n, m = check_dims(n_sensors, n_motors)
        ctrl.config = config
        ctrl.n_sensors, ctrl.n_motors = n, m
        ctrl.seed = seed
        ctrl._rng = np.random.default_rng(seed)
        ctrl._xshape, ctrl._yshape = (n,), (m,)
        ctrl._allocate(ctrl._layout_for(config), ctrl._ist_size())
        return ctrl

    def _layout_for(self, cfg: Any) -> dict[str, tuple[int, int]]:
        """The block layout of this controller's dimensions under ``cfg``."""
        raise NotImplementedError

    def _ist_size(self) -> int:
        raise NotImplementedError

    def _check_loaded(self) -> None:
        """Hook: reject a loaded state that is inconsistent (dimensions in ``ist``)."""

    @classmethod
    def from_saved(cls, meta: dict[str, Any], buf: np.ndarray, ist: np.ndarray, source: str) -> Any:
        """Rebuild from the contents of a saved file (see :func:`load_controller`)."""
        config = from_mapping(cls.config_class, meta["config"])
        ctrl = cls._blank(meta["n_sensors"], meta["n_motors"], config, meta["seed"])
        if buf.shape != ctrl._buf.shape or ist.shape != ctrl._ist.shape:
            raise HomeokinesisError(
                f"{source}: saved controller state does not match its configuration"
            )
        if buf.dtype != np.float64 or ist.dtype != np.int64:
            raise HomeokinesisError(f"{source}: saved controller state has the wrong types")
        ctrl._buf[:] = buf
        ctrl._ist[:] = ist
        ctrl._check_loaded()
        ctrl._rng.bit_generator.state = meta["rng"]
        return ctrl


def read_saved(path: str | Path) -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
    """(meta, buf, ist) of a file written by :meth:`KernelController.save`."""
    try:
        with np.load(path, allow_pickle=False) as f:
            meta = json.loads(str(f["meta"]))
            buf = f["buf"].copy()
            ist = f["ist"].copy()
    except (OSError, ValueError, KeyError) as exc:
        raise HomeokinesisError(f"{path}: not a controller file ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FILE_FORMAT:
        raise HomeokinesisError(f"{path}: unknown controller file format")
    return meta, buf, ist
