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

The kernels trust their state: they index ``buf`` with the dimensions and offsets in
``ist`` and do no bounds checks (that is what makes them fast). So nothing reaches them
unchecked: :meth:`KernelController.from_saved` checks a file's every integer and its
parameters before building a controller, :meth:`KernelController.set_param` validates
a new setting as the settings class does, and the step checks its input.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any, ClassVar, NamedTuple, Protocol, runtime_checkable

import numpy as np

from homeokinesis.config import TAG, field_names, from_mapping, to_mapping
from homeokinesis.controllers.saved import FILE_FORMAT, one_line
from homeokinesis.errors import ConfigError, HomeokinesisError, SensorError

# step status codes, shared by every rule's kernel
OK = 0
NONFINITE_INPUT = 1  # input rejected: nothing changed
SKIPPED_INPUT = 2  # non-finite input skipped (skip_nonfinite): motors held, counter raised

MAX_COUNT = 2**62
"""Largest step or update count a loaded file may hold (far from int64 overflow)."""

SETTING_LIMIT = 1e6
"""Bound of the gains and rates that have no natural one: far beyond any useful value,
far below where a step's products overflow (at 1e308 they give NaN motors)."""


class Kernel(NamedTuple):
    """A controller's compiled step and the state arrays it works on (live, not copies)."""

    step_one: Any  # numba dispatcher: step_one(buf, ist, par, x, y_out, learn) -> int
    buf: np.ndarray
    ist: np.ndarray
    par: np.ndarray
    # the rule's own compiled and cached fused step (controllers/fused.py), if it has one
    wired: Any = None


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


def as_real_array(x: Any, shape: tuple[int, ...], what: str = "sensor vector") -> np.ndarray:
    """``x`` as a C-contiguous float64 array of ``shape``, or a SensorError.

    Only booleans, integers and real floats are numbers here: complex values are
    refused, not cut to their real part, and strings or objects are not parsed. NaN/Inf
    entries pass (the kernel decides: reject or skip).
    """
    try:
        arr = np.asarray(x)
    except (TypeError, ValueError, OverflowError) as exc:  # ragged lists, odd objects
        raise SensorError(f"{what} is not an array ({one_line(exc)}); nothing changed") from None
    kind = arr.dtype.kind
    if kind == "c":
        raise SensorError(f"{what} is complex; give real numbers; nothing changed")
    if kind not in "biuf":
        raise SensorError(
            f"{what} is not numeric (dtype {arr.dtype}); give real numbers; nothing changed"
        )
    if arr.shape != shape:
        raise SensorError(f"{what} must have shape {shape}, got {arr.shape}; nothing changed")
    return np.ascontiguousarray(arr, dtype=np.float64)


def _not_finite(value: Any) -> bool:
    """Whether a setting's value is a number (or holds one) that is not a finite float64."""
    if isinstance(value, bool | np.bool_):
        return False
    if isinstance(value, int | float | np.integer | np.floating):
        try:
            return not math.isfinite(float(value))
        except OverflowError:  # an int beyond the float range
            return True
    if isinstance(value, tuple | list):
        return any(_not_finite(v) for v in value)
    return False


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else f"{text[:37]}..."


def nonfinite_setting(cfg: Any) -> str | None:
    """The first setting of the dataclass ``cfg`` that is not a finite number, as a
    message, or None. The kernels read settings as float64: inf, NaN and integers beyond
    1.8e308 have no place there."""
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if _not_finite(value):
            return f"{f.name} = {_short(value)}: it must be a finite number"
    return None


class KernelController:
    """The interface implemented over (buf, ist, par) and a compiled ``step_one``.

    Subclasses set the class attributes and implement :meth:`_setup` (allocate with
    :meth:`_allocate`, then write the initial state) and :meth:`_par_from_config`.

    Class attributes:
        rule: the registry name of the rule.
        config_class: the frozen settings dataclass.
        step_one: the compiled step.
        wired_step, batch_step, batch_step_threads (optional): the rule's fused step
            and its Batched steps (serial, threaded), compiled beside step_one so numba
            caches them on disk; without them controllers/fused.py builds each once per
            process.
        param_blocks: name -> shape function (n, m) -> shape, for :meth:`params`;
            each name is also a block of the layout.
        stats_block: name of the layout block holding the stats.
        stats_fields: names of the stats entries, in order.
        fixed_settings: settings :meth:`set_param` refuses (they fix the state's shape
            or were only used at construction).
        state_blocks: the layout blocks carried from step to step (parameters,
            histories, the last output): a loaded file must have them finite. Scratch
            and stats blocks are left out: they may hold NaN/Inf after a rejected step.
        ist_t, ist_skipped, ist_rejected, ist_learned: indices in ``ist`` of the step
            counter, of the counts of skipped non-finite inputs, of rejected updates and
            of learning steps applied (-1: the rule has none).

    Every other slot of ``ist`` is written at allocation from the dimensions and
    settings (:meth:`_fixed_ist_slots`) or has a range (:meth:`_ist_ranges`), so that a
    loaded file can be checked slot by slot.
    """

    rule: ClassVar[str] = ""
    config_class: ClassVar[type] = object
    step_one: ClassVar[Any] = None
    param_blocks: ClassVar[dict[str, Any]] = {}
    stats_block: ClassVar[str] = "stats"
    stats_fields: ClassVar[tuple[str, ...]] = ()
    fixed_settings: ClassVar[frozenset[str]] = frozenset()
    state_blocks: ClassVar[tuple[str, ...]] = ()
    ist_t: ClassVar[int] = 0
    ist_skipped: ClassVar[int] = -1
    ist_rejected: ClassVar[int] = -1
    ist_learned: ClassVar[int] = -1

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
        problem = nonfinite_setting(self.config)
        if problem:  # the kernels read settings as float64
            raise ConfigError(problem)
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
        """Write an initial matrix, checked for type, shape and finiteness."""
        try:
            value = as_real_array(value, shape, name)
        except SensorError as exc:  # an initial matrix is a setting, not a sensor reading
            raise ConfigError(str(exc).removesuffix("; nothing changed")) from None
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
        return Kernel(
            type(self).step_one,
            self._buf,
            self._ist,
            self._par,
            getattr(type(self), "wired_step", None),
        )

    def _check(self, x: Any) -> np.ndarray:
        return as_real_array(x, self._xshape)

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
        y = as_real_array(y_sent, self._yshape, "sent motor vector")
        if not np.all(np.isfinite(y)):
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

    def changeable_settings(self) -> tuple[str, ...]:
        """The settings :meth:`set_param` may change during a run."""
        return tuple(
            name
            for name in field_names(self.config_class)
            if name != TAG and name not in self.fixed_settings
        )

    def set_param(self, name: str, value: Any) -> None:
        """Change a setting at run time, validated exactly as the settings class does.

        The new settings are built with ``dataclasses.replace``, so their own checks
        (types, ranges, choices, cross-checks) decide; a value must also be finite.

        Raises:
            ConfigError: an unknown setting, one that cannot change during a run (it
                sizes the state or was used only at construction), or a value the
                settings refuse; nothing changed then.
        """
        can = ", ".join(self.changeable_settings())
        if name not in field_names(self.config_class):
            raise ConfigError(
                f"unknown setting {name!r} of {self.config_class.__name__}; valid keys that "
                f"can change during a run: {can}"
            )
        if name not in self.changeable_settings():
            raise ConfigError(f"{self._why_fixed(name)}. Settings that can change: {can}")
        if _not_finite(value):  # checked here too: the settings class may let inf through
            raise ConfigError(f"{name} = {_short(value)}: it must be a finite number")
        try:
            config = dataclasses.replace(self.config, **{name: value})
        except ConfigError:
            raise
        except (TypeError, ValueError, OverflowError) as exc:  # e.g. a comparison of odd types
            raise ConfigError(
                f"{name} = {_short(value)} is not valid ({type(exc).__name__}: {one_line(exc)})"
            ) from None
        problem = nonfinite_setting(config)
        if problem:
            raise ConfigError(problem)
        par = self._par_from_config(config)
        if not np.all(np.isfinite(par)):
            raise ConfigError(f"{name} = {_short(value)} gives the kernel a non-finite setting")
        # nothing was written before this point: a refused value leaves the state as it was
        self.config = config
        self._par[:] = par
        self._after_set_param()

    def _why_fixed(self, name: str) -> str:
        """Why :meth:`set_param` refuses the setting ``name`` (not changeable)."""
        return (
            f"{name} cannot change during a run (it sizes the state or was used only at "
            "construction); make a new controller"
        )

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
    def _bare(cls, n: int, m: int, config: Any, seed: int | None) -> Any:
        """A controller with its dimensions and settings but no state arrays yet."""
        ctrl = cls.__new__(cls)
        ctrl.config = config
        ctrl.n_sensors, ctrl.n_motors = n, m
        ctrl.seed = seed
        ctrl._rng = np.random.default_rng(seed)
        ctrl._xshape, ctrl._yshape = (n,), (m,)
        return ctrl

    @classmethod
    def _blank(cls, n_sensors: int, n_motors: int, config: Any, seed: int | None) -> Any:
        """A controller whose state is about to be overwritten: no init draws are made."""
        n, m = check_dims(n_sensors, n_motors)
        ctrl = cls._bare(n, m, config, seed)
        ctrl._allocate(ctrl._layout_for(config), ctrl._ist_size())
        return ctrl

    def _layout_for(self, cfg: Any) -> dict[str, tuple[int, int]]:
        """The block layout of this controller's dimensions under ``cfg``."""
        raise NotImplementedError

    def _ist_size(self) -> int:
        raise NotImplementedError

    def _fixed_ist_slots(self) -> list[int]:
        """Slots of ``ist`` written at allocation from the dimensions and settings
        (dimensions, block offsets, ring sizes, flags): a file must hold the same."""
        raise NotImplementedError

    def _ist_ranges(self) -> list[tuple[int, int, int]]:
        """(slot, lowest, highest) of the other slots of ``ist`` that are not counters."""
        return []

    def _counter_slots(self) -> dict[str, int]:
        slots = {
            "steps": self.ist_t,
            "skipped steps": self.ist_skipped,
            "rejected updates": self.ist_rejected,
            "learning steps": self.ist_learned,
        }
        return {what: i for what, i in slots.items() if i >= 0}

    def _state_problem(self, buf: np.ndarray, ist: np.ndarray) -> str | None:
        """What is wrong with the saved arrays for this freshly allocated controller, or
        None. Its own ``ist`` holds what the dimensions and settings give."""
        fresh = self._ist
        for i in self._fixed_ist_slots():
            if ist[i] != fresh[i]:
                return (
                    f"saved controller state does not match its configuration: ist[{i}] is "
                    f"{ist[i]}, its dimensions and settings give {fresh[i]}"
                )
        counts = {what: int(ist[i]) for what, i in self._counter_slots().items()}
        for what, count in counts.items():
            if not 0 <= count <= MAX_COUNT:
                return f"its count of {what} is {count}, not in [0, {MAX_COUNT}]"
        updates = counts.get("learning steps", 0) + counts.get("rejected updates", 0)
        if updates > counts["steps"]:
            return f"it counts {updates} learning updates in {counts['steps']} steps"
        for i, low, high in self._ist_ranges():
            if not low <= ist[i] <= high:
                return f"ist[{i}] is {ist[i]}, not in [{low}, {high}]"
        # NaN or Inf in a parameter or a history would be stepped on forever
        for name in self.state_blocks:
            if name not in self._layout:
                continue
            off, size = self._layout[name]
            bad = np.flatnonzero(~np.isfinite(buf[off : off + size]))
            if bad.size:
                return f"its {name} has NaN or Inf (entries {bad[:8].tolist()})"
        off, size = self._layout["y"]
        y = buf[off : off + size]
        outside = np.flatnonzero(np.abs(y) > 1.0)
        if outside.size:  # y is what a skipped input holds as the motors
            return (
                f"its last motor output y is outside [-1, 1] (entries {outside[:8].tolist()}: "
                f"{y[outside[:8]].tolist()})"
            )
        return None

    @classmethod
    def from_saved(cls, meta: dict[str, Any], buf: np.ndarray, ist: np.ndarray, source: str) -> Any:
        """Rebuild from the contents of a saved file (see :func:`load_controller`).

        Nothing in the file is trusted, since the kernel indexes without bounds checks:
        the dimensions and settings are validated; ``buf`` and ``ist`` must have the
        sizes they give (checked before anything is allocated); every slot of ``ist``
        must be what they give or in its range; parameters and histories must be
        finite, the last output in [-1, 1]; the random state must be a valid one.

        Raises:
            HomeokinesisError: one line naming ``source`` and what is wrong.
            ConfigError: the saved settings are invalid (naming the file and the key).
        """

        def damaged(what: str) -> HomeokinesisError:
            return HomeokinesisError(f"{source}: damaged controller file: {one_line(what)}")

        missing = [k for k in ("n_sensors", "n_motors", "config", "rng") if k not in meta]
        if missing:
            raise damaged(f"its metadata lacks {', '.join(missing)}")
        try:
            n, m = check_dims(meta["n_sensors"], meta["n_motors"])
        except ConfigError as exc:
            raise damaged(str(exc)) from None
        seed = meta.get("seed")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
            raise damaged(f"its seed must be a non-negative integer or null, got {_short(seed)}")
        if not isinstance(meta["config"], dict):
            raise damaged("its settings are not a table")
        try:
            config = from_mapping(cls.config_class, meta["config"])
            problem = nonfinite_setting(config)
            if problem:
                raise ConfigError(problem)
            ctrl = cls._bare(n, m, config, seed)
            layout = ctrl._layout_for(config)
        except ConfigError as exc:
            raise ConfigError(f"{source}: saved settings: {one_line(exc)}") from None
        except (TypeError, ValueError, OverflowError) as exc:  # e.g. an int beyond float
            raise ConfigError(
                f"{source}: saved settings: {type(exc).__name__}: {one_line(exc)}"
            ) from None
        size, ist_size = layout["_total"][0], ctrl._ist_size()
        # before allocating: forged dimensions could ask for terabytes
        if buf.shape != (size,) or ist.shape != (ist_size,):
            raise damaged(
                f"saved controller state does not match its configuration: buf has "
                f"{buf.size} values and ist {ist.size}, n_sensors = {n}, n_motors = {m} "
                f"and its settings need {size} and {ist_size}"
            )
        if buf.dtype != np.float64 or ist.dtype != np.int64:
            raise damaged("its state arrays have the wrong types")
        ctrl._allocate(layout, ist_size)
        problem = ctrl._state_problem(buf, ist)
        if problem:
            raise damaged(problem)
        ctrl._buf[:] = buf
        ctrl._ist[:] = ist
        try:
            ctrl._rng.bit_generator.state = meta["rng"]
        except (TypeError, ValueError, KeyError, OverflowError) as exc:
            raise damaged(
                f"its random generator state is invalid ({type(exc).__name__}: {exc})"
            ) from None
        return ctrl
