"""The registry of bodies: every robot or world kind is registered once, in its own module.

A module of the ``homeokinesis.robots`` package (or of another installed package, through
the ``homeokinesis.robots`` entry-point group) that defines ``ROBOT = RobotEntry(...)``
is a body: its settings class, how its world is built, its scenarios, its settings for
each learning rule, its metrics, plots and summary columns all live in that one entry.
Nothing else names a robot: the run config's ``body`` union, ``homeokinesis list``, the
sweep tables, the metrics and the plots all look the entry up by ``body.robot``.

Metrics and plots are named as ``"module:function"`` and imported only when used, so
that registering a body imports no analysis code (and a run imports no matplotlib).
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any

from homeokinesis.errors import ConfigError

ENTRY_POINT_GROUP = "homeokinesis.robots"


@dataclass(frozen=True)
class Scenario:
    """A named, documented starting configuration (``homeokinesis run NAME``)."""

    name: str
    make: Callable[[], Any]  # () -> RunConfig
    description: str


@dataclass(frozen=True)
class RobotEntry:
    """Everything the rest of the package knows about one kind of body.

    Attributes:
        name: the value of ``body.robot`` in a run's settings.
        description: one line for ``homeokinesis list``.
        config: its settings dataclass; it has a field ``robot`` whose one choice is
            ``name`` (the tag of the run config's ``body`` union).
        world: builds the world of a run, ``world(cfg) -> World``
            (:mod:`homeokinesis.worlds`).
        make_body: for bodies of a MuJoCo world, ``make_body(config, prefix, index) ->
            Robot`` (:class:`homeokinesis.worlds.robot.Robot`), agent ``index``'s body.
        scenarios: its named scenarios.
        parse: ``parse(argument) -> RunConfig | None``: the scenario of an argument
            that is not a scenario name (a model file's path, ``gym:ENV-ID``), else None.
        parse_help: what ``parse`` takes, for messages and ``homeokinesis list``.
        rule_defaults: per learning rule, its settings for that rule as
            ``{dotted path: value}``, applied when a run switches to that rule; or
            ``f(body) -> {dotted path: value}`` where they depend on the body's settings
            (:meth:`defaults_for`).
        check: ``check(cfg)`` raises ConfigError for settings this body cannot run
            (e.g. a scripted move of a body without a free root), at config time.
        metrics: ``"module:function"`` of
            ``function(agent, sig, par, meta, run_dir) -> dict`` giving the body's own
            metrics for one agent (merged over the generic ones); ``sig`` and ``par``
            are the columns of ``metric_columns(agent, names)`` read from the logs.
        metric_columns: ``"module:function"`` of ``function(agent, names) -> list`` of
            the signal columns its metrics read (names: every logged column).
        thresholds: ``"module:NAME"`` of a dict of the thresholds its metrics use.
        speed_scale: ``"module:function"`` of ``function(config mapping) -> float | None``:
            for sensors that are angles, the factor that turns the change of x per step
            into joint speed / top speed (the motion onset is measured on it); None:
            the sensors are speeds already.
        plots: ``"module:function"`` of ``function(agent, run_dir, meta) -> {name:
            Figure}``, its own figures (:class:`homeokinesis.analysis.figure.Figure`,
            written as plots/NAME.svg, or .png or .pdf on demand).
        video: ``"module:function"`` of ``function(run_dir, **options) -> Path``, the
            renderer of ``homeokinesis video`` and ``run --video`` (default: MuJoCo's, from
            the logged ``qpos``).
        summary: (label, dotted metrics.json key) of the columns of the sweep table and
            of the end-of-run summary, in order.
        multi_agent: whether a run may hold several of it.
    """

    name: str
    description: str
    config: type
    world: Callable[..., Any]
    make_body: Callable[[Any, str, int], Any] | None = None
    scenarios: tuple[Scenario, ...] = ()
    parse: Callable[[str], Any] | None = None
    parse_help: str = ""
    rule_defaults: Mapping[str, Mapping[str, Any] | Callable[[Any], Mapping[str, Any]]] = field(
        default_factory=dict
    )
    check: Callable[[Any], None] | None = None
    metrics: str | None = None
    metric_columns: str | None = None
    thresholds: str | None = None
    speed_scale: str | None = None
    plots: str | None = None
    video: str | None = "homeokinesis.watch.video:render_video"
    summary: tuple[tuple[str, str], ...] = ()
    multi_agent: bool = True

    def defaults_for(self, rule: str, body: Any) -> Mapping[str, Any]:
        """The settings this body brings for ``rule`` (``{dotted path: value}``), given the
        run's body settings ``body``."""
        own = self.rule_defaults.get(rule, {})
        return own(body) if callable(own) else own

    def resolve(self, what: str) -> Any:
        """The object a ``"module:name"`` attribute of this entry names (None if unset)."""
        ref = getattr(self, what)
        if ref is None:
            return None
        module, _, name = ref.partition(":")
        return getattr(importlib.import_module(module), name)


def _discover() -> dict[str, RobotEntry]:
    """Every ``ROBOT`` of this package's robot modules, then of installed plugins."""
    # the bodies sit above this layer: found by name, as plugins are
    package = importlib.import_module("homeokinesis.robots")
    found: dict[str, RobotEntry] = {}

    def add(entry: Any, where: str) -> None:
        if not isinstance(entry, RobotEntry):
            raise TypeError(f"{where}: ROBOT must be a RobotEntry, got {type(entry).__name__}")
        if entry.name in found:
            raise TypeError(f"{where}: robot {entry.name!r} is registered twice")
        found[entry.name] = entry

    for info in sorted(pkgutil.iter_modules(package.__path__), key=lambda i: i.name):
        if info.name in package.MOVED:
            continue
        module = importlib.import_module(f"{package.__name__}.{info.name}")
        if hasattr(module, "ROBOT"):
            add(module.ROBOT, module.__name__)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        add(ep.load(), f"entry point {ep.name} ({ep.value})")
    return found


_FOUND: dict[str, RobotEntry] | None = None


def robots() -> dict[str, RobotEntry]:
    """Every registered body, by name, in a stable order (this package's, then plugins').

    Found on the first call, not at import: a robot module imports this one for
    :class:`RobotEntry`, so discovery must not run while one is half imported.
    """
    global _FOUND
    if _FOUND is None:
        _FOUND = _discover()
    return _FOUND


def robot_entry(name: str) -> RobotEntry:
    """The entry of robot ``name``.

    Raises:
        ConfigError: no such robot, listing the registered ones.
    """
    found = robots()
    if name not in found:
        raise ConfigError(f"unknown robot {name!r}; valid: {', '.join(found)}")
    return found[name]


def scenarios() -> dict[str, tuple[RobotEntry, Scenario]]:
    """Every registered scenario, by name, with the robot it belongs to."""
    out: dict[str, tuple[RobotEntry, Scenario]] = {}
    for entry in robots().values():
        for s in entry.scenarios:
            if s.name in out:
                raise TypeError(f"scenario {s.name!r} is registered by two robots")
            out[s.name] = (entry, s)
    return out
