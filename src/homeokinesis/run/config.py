"""The configuration of a run, and the named scenarios (``homeokinesis list``).

A run is one world with one or more agents, each a robot with its own controller and
wiring, stepped for ``steps`` control steps, with scripted events at given steps.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from homeokinesis.config import (
    TAG,
    field_names,
    from_mapping,
    param,
    parse_value,
    replace_path,
    to_mapping,
    validate,
)
from homeokinesis.controllers import HomeokineticConfig
from homeokinesis.controllers.registry import RULES, rule_config
from homeokinesis.errors import ConfigError, HomeokinesisError
from homeokinesis.storage.layout import is_run_dir
from homeokinesis.storage.tomlfile import load_config_file
from homeokinesis.wiring import NoiseConfig, WiringConfig
from homeokinesis.worlds.arena import Obstacle, WorldConfig
from homeokinesis.worlds.registry import robot_entry, robots, scenarios

# The settings of any registered rule; the `rule` field says which (a tagged union).
ControllerConfig = typing.Union[tuple(r.config for r in RULES.values())]  # noqa: UP007
# The settings of any registered body; the `robot` field says which (a tagged union).
BodyConfig = typing.Union[tuple(r.config for r in robots().values())]  # noqa: UP007
#: What a run does when the simulator resets its own state (RunConfig.on_physics_reset).
PHYSICS_RESET_ACTIONS = ("stop", "continue")
EVENT_KINDS = ("move_body", "set_param", "add_obstacle", "remove_obstacle", "move_obstacle")


@dataclass(frozen=True)
class Placement:
    """Where one agent starts."""

    prefix: str = param("snake0", "the agent's name; prefixes all its model elements")
    pos: tuple[float, float] | None = param(
        None, "start position of its centre (x, y), m; unset: the robot config's start_pos"
    )
    yaw: float | None = param(None, "start heading, rad; unset: the robot config's start_yaw")

    def __post_init__(self) -> None:
        validate(self)
        if not self.prefix or "/" in self.prefix or "-" in self.prefix:
            raise ConfigError(f"agent prefix must be a name without '/' or '-': {self.prefix!r}")


@dataclass(frozen=True)
class Event:
    """A scripted change at a given control step (applied before that step's control).

    Kinds and the fields each uses:
    - ``move_body``: put agent ``agent`` at ``pos`` (x, y; its height kept) with heading
      ``yaw``, at rest.
    - ``set_param``: set controller setting ``target`` of agent ``agent`` (all agents if
      empty) to ``value``.
    - ``add_obstacle`` / ``move_obstacle``: a box ``target`` at ``pos`` (x, y, z) with
      half-sizes ``size``; ``remove_obstacle``: take box ``target`` away.
    """

    step: int = param(0, "control step at which it happens", ge=0)
    kind: str = param("set_param", "what happens", choices=EVENT_KINDS)
    agent: str = param("", "the agent it concerns (move_body, set_param)")
    target: str = param("", "the controller setting (set_param) or obstacle name")
    value: float = param(0.0, "the new value (set_param)")
    pos: tuple[float, ...] = param((0.0, 0.0, 0.0), "position, m: (x, y) or (x, y, z)")
    yaw: float = param(0.0, "heading, rad (move_body)")
    size: tuple[float, float, float] = param((0.1, 0.1, 0.1), "box half-sizes, m")

    def __post_init__(self) -> None:
        validate(self)
        if self.kind in ("set_param", "add_obstacle", "move_obstacle", "remove_obstacle"):
            if not self.target:
                raise ConfigError(f"event {self.kind} at step {self.step} needs a target")
        if self.kind == "move_body" and not self.agent:
            raise ConfigError(f"event move_body at step {self.step} needs an agent")
        if self.kind in ("add_obstacle", "move_obstacle") and len(self.pos) != 3:
            raise ConfigError(f"event {self.kind} at step {self.step}: pos must be (x, y, z)")
        if self.kind == "move_body" and len(self.pos) < 2:
            raise ConfigError(f"event move_body at step {self.step}: pos must be (x, y)")


@dataclass(frozen=True)
class RunConfig:
    """Everything that defines a run. Same config and seed: same run, bit for bit."""

    scenario: str = param("snake", "the scenario this config was made from (informative)")
    steps: int = param(200_000, "control steps to run", ge=1)
    seed: int = param(0, "seed of the run's one random generator", ge=0)
    control_interval: float = param(
        0.01, "time between controller steps, s; an integer multiple of world.timestep", gt=0.0
    )
    log_every: int = param(1, "log signals every k-th control step", ge=1)
    param_log_every: int = param(
        10, "log the controller's matrices (its params()) every k-th control step", ge=1
    )
    chunk_steps: int = param(10_000, "control steps per Parquet chunk file", ge=1)
    checkpoint_every: int = param(
        50_000,
        "control steps between the checkpoints kept for good (one is also taken at step 0 "
        "and at every chunk boundary)",
        ge=1,
    )
    keep_checkpoints: int = param(
        3,  # run.runner.KEEP_CHECKPOINTS
        "the newest checkpoints kept (one is taken at every chunk boundary); those at "
        "multiples of checkpoint_every are kept as well",
        ge=1,
    )
    learn: bool = param(True, "learn (False: the controllers act with frozen parameters)")
    on_physics_reset: str = param(
        "stop",
        "when the simulator resets its state itself (MuJoCo does when the physics go "
        "unstable): 'stop' the run there, saved up to that step, or 'continue' (each reset "
        "is counted in the mujoco_resets column and physics_events.jsonl, and the "
        "behaviour metrics leave its step out)",
        choices=PHYSICS_RESET_ACTIONS,
    )
    world: WorldConfig = param(default_factory=WorldConfig, help="physics and scenery")
    body: BodyConfig = param(
        default_factory=lambda: robot_entry("snake").config(),
        help="the body of every agent; body.robot picks the robot (homeokinesis list)",
    )
    controller: ControllerConfig = param(
        default_factory=HomeokineticConfig,
        help="the controller of every agent; controller.rule picks the learning rule",
    )
    wiring: WiringConfig = param(
        default_factory=WiringConfig, help="noise between robot and controller"
    )
    agents: tuple[Placement, ...] = param(
        default_factory=lambda: (Placement(),), help="the agents and where they start"
    )
    events: tuple[Event, ...] = param(default_factory=tuple, help="scripted events")

    def __post_init__(self) -> None:
        validate(self)
        ratio = self.control_interval / self.world.timestep
        if not math.isfinite(ratio) or ratio > 1e9:
            raise ConfigError(
                f"control_interval = {self.control_interval} s is {ratio:.3g} physics steps of "
                f"world.timestep = {self.world.timestep} s; at most 1e9 per control step"
            )
        if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
            raise ConfigError(
                f"control_interval = {self.control_interval} s must be an integer multiple of "
                f"world.timestep = {self.world.timestep} s (ratio {ratio:.6g})"
            )
        if self.checkpoint_every % self.chunk_steps:
            raise ConfigError(
                f"checkpoint_every = {self.checkpoint_every} must be a multiple of "
                f"chunk_steps = {self.chunk_steps} (checkpoints close a log chunk)"
            )
        for every in ("log_every", "param_log_every"):
            if self.chunk_steps % getattr(self, every):
                raise ConfigError(f"chunk_steps must be a multiple of {every}")
        prefixes = [a.prefix for a in self.agents]
        if not prefixes or len(set(prefixes)) != len(prefixes):
            raise ConfigError(f"agents need distinct prefixes, got {prefixes}")
        entry = robot_entry(self.robot)
        if len(self.agents) > 1 and not entry.multi_agent:
            raise ConfigError(f"robot {self.robot!r} takes one agent, got {len(self.agents)}")
        if any(a.pos is not None or a.yaw is not None for a in self.agents):
            body, default = self.body, type(self.body)()
            if not hasattr(body, "start_pos"):
                raise ConfigError(
                    f"agents[].pos/yaw: robot {self.robot!r} has no start position to set"
                )
            if (body.start_pos, body.start_yaw) != (default.start_pos, default.start_yaw):
                raise ConfigError(
                    "body.start_pos/start_yaw would be overridden by agents[].pos/yaw; "
                    "set the start in one place only"
                )
        if entry.check is not None:
            entry.check(self)
        obstacles = {o.name for o in self.world.obstacles}
        for e in self.events:
            if e.agent and e.agent not in prefixes:
                raise ConfigError(
                    f"event at step {e.step}: unknown agent {e.agent!r}; "
                    f"agents: {', '.join(prefixes)}"
                )
            if e.kind in ("move_obstacle", "remove_obstacle") and e.target not in obstacles | {
                x.target for x in self.events if x.kind == "add_obstacle"
            }:
                raise ConfigError(f"event at step {e.step}: no obstacle {e.target!r}")
            if e.kind == "set_param":
                self._check_set_param(e)

    def _check_set_param(self, e: Event, *, value: bool = True) -> None:
        """A set_param event names a setting the rule can change during a run, and (with
        ``value``) its value is valid for it (as the rule's settings validate it)."""
        rule = self.controller.rule
        fixed = getattr(RULES[rule].controller, "fixed_settings", frozenset())
        names = [f.name for f in dataclasses.fields(self.controller) if f.name != TAG]
        can = [n for n in names if n not in fixed]
        where = f"event set_param at step {e.step}"
        if e.target not in names:
            raise ConfigError(
                f"{where}: unknown setting {e.target!r} of rule {rule!r}; valid: {', '.join(can)}"
            )
        if e.target in fixed:
            raise ConfigError(
                f"{where}: {e.target} of rule {rule!r} cannot change during a run (it sizes "
                f"the state or is used only at the start); these can: {', '.join(can)}"
            )
        if not value:
            return
        field = next(f for f in dataclasses.fields(self.controller) if f.name == e.target)
        new: Any = e.value
        if typing.get_type_hints(type(self.controller))[field.name] is int:
            if new != int(new):
                raise ConfigError(f"{where}: {e.target} takes an integer, got {new}")
            new = int(new)
        try:
            dataclasses.replace(self.controller, **{e.target: new})
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None

    def late_events(self) -> list[Event]:
        """The scripted events at or after the run's last step: they will not happen."""
        return [e for e in self.events if e.step >= self.steps]

    @property
    def robot(self) -> str:
        """The name of the body in use (``body.robot``)."""
        return self.body.robot

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return round(self.control_interval / self.world.timestep)


def _scenario_table() -> dict[str, tuple[Callable[[], RunConfig], str]]:
    return {name: (sc.make, sc.description) for name, (_, sc) in scenarios().items()}


#: Every registered scenario: {name: (make, description)}; each robot registers its own.
SCENARIOS: dict[str, tuple[Callable[[], RunConfig], str]] = _scenario_table()


def parse_forms() -> list[str]:
    """What else a scenario argument may be, one phrase per robot that parses one."""
    return [e.parse_help for e in robots().values() if e.parse is not None and e.parse_help]


def scenario(name: str, *, rule: str | None = None) -> RunConfig:
    """The default config of a named scenario, with the learning rule ``rule`` if given.

    ``name`` may also be what a robot parses (the path of an MJCF file, ``gym:ENV-ID``).

    A rule other than the scenario's own gets that rule's defaults, then the robot's
    settings for it (its entry's ``rule_defaults``).

    Raises:
        ConfigError: unknown scenario or rule, listing the valid ones.
    """
    if name in SCENARIOS:
        cfg = SCENARIOS[name][0]()
    else:
        found = (e.parse(name) for e in robots().values() if e.parse is not None)
        cfg = next((c for c in found if c is not None), None)
        if cfg is None:
            raise ConfigError(
                f"unknown scenario {name!r}; valid: {', '.join(SCENARIOS)}, or "
                + ", or ".join(parse_forms())
            )
    if rule is not None and rule != cfg.controller.rule:
        cfg = dataclasses.replace(cfg, controller=rule_config(rule))
        for path, value in robot_entry(cfg.robot).defaults_for(rule, cfg.body).items():
            cfg = set_setting(cfg, path, value)
    return cfg


def _merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), dict) else v
    return out


def upgrade_mapping(mapping: Mapping[str, Any]) -> dict[str, Any]:
    """A config mapping of an older version in today's form: the robot used to be a
    top-level ``robot`` with one table per robot (``[snake]``, ``[stamper]``, ``[model]``);
    it is now the ``[body]`` table with ``robot`` in it."""
    out = dict(mapping)
    robot = out.get("robot")
    if isinstance(robot, str) and "body" not in out:
        del out["robot"]
        body = out.pop(robot, {})
        for name in robots():
            out.pop(name, None)
        out["body"] = {**(body if isinstance(body, Mapping) else {}), "robot": robot}
    return out


def upgrade_run_mapping(mapping: Mapping[str, Any]) -> dict[str, Any]:
    """A run directory's config.toml (which holds every setting) of an older version in
    today's form: :func:`upgrade_mapping`, and a model file's run from before motors were
    mapped by their actuator kind (its [body] has no ``motors``) keeps the wiring it ran
    with (every ctrlrange, no keyframe, no servos), so that it resumes as it ran."""
    out = upgrade_mapping(mapping)
    body = out.get("body")
    if isinstance(body, Mapping) and body.get("robot") == "model" and "motors" not in body:
        out["body"] = {**body, "motors": "ctrlrange", "keyframe": "none", "torque_servo": "off"}
    return out


def _replace_body(cfg: RunConfig, key: str, value: Any) -> RunConfig:
    """``cfg`` with ``body.{key}`` set. A body that records a file's SHA-256 (a model
    file) gets the new file's own with a new ``path``, instead of refusing it as changed."""
    body = cfg.body
    if key == "path" and "sha256" in field_names(type(body)):
        try:
            body = dataclasses.replace(body, path=str(value), sha256="")
        except ConfigError as exc:
            text = str(exc)
            raise ConfigError(text if text.startswith("body.") else f"body.{text}") from None
        return dataclasses.replace(cfg, body=body)
    return replace_path(cfg, f"body.{key}", value)


def set_setting(cfg: RunConfig, key: str, value: Any) -> RunConfig:
    """``cfg`` with the dotted setting ``key`` set to ``value`` (already parsed).

    ``body.*`` are the body's settings; ``ROBOT.*`` with the run's robot's name (e.g.
    ``snake.max_speed`` in a snake run, ``gym.kwargs.NAME``) is the same as ``body.*``.
    A mapping-valued setting takes one entry as ``KEY.NAME`` (``body.kwargs.NAME``).

    Raises:
        ConfigError: unknown setting or bad value, naming it and what is valid.
    """
    head, _, rest = key.partition(".")
    if rest and head != "body" and head in robots():
        if head != cfg.robot:
            raise ConfigError(
                f"{key!r}: this run's robot is {cfg.robot!r}, not {head!r}; its settings are "
                f"body.* (or {cfg.robot}.*)"
            )
        head = "body"
    if head != "body" or not rest:
        return replace_path(cfg, key, value)
    name, _, entry = rest.partition(".")
    current = getattr(cfg.body, name, None)
    if entry and isinstance(current, Mapping):
        return _replace_body(cfg, name, {**current, entry: value})
    return _replace_body(cfg, rest, value)


def canonical_key(key: str) -> str:
    """A setting's path with the robot's alias resolved (``snake.x`` is ``body.x``)."""
    head, _, rest = key.partition(".")
    return f"body.{rest}" if rest and head != "body" and head in robots() else key


def setting_value(cfg: RunConfig, key: str) -> Any:
    """The effective value of the dotted setting ``key`` in ``cfg`` (tuples as lists)."""
    value: Any = cfg
    for part in canonical_key(key).split("."):
        if dataclasses.is_dataclass(value):
            value = getattr(value, part)
        elif isinstance(value, Mapping):
            value = value[part]
        else:
            value = value[int(part)]
    return to_mapping(value) if dataclasses.is_dataclass(value) else _plain(value)


def _plain(value: Any) -> Any:
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def build_config(
    name: str,
    *,
    file: Mapping[str, Any] | None = None,
    settings: list[tuple[str, str]] = (),
    **fields: Any,
) -> RunConfig:
    """A scenario's config with a TOML file's settings, then ``--set`` pairs, then fields.

    The learning rule is picked first (``controller.rule`` from ``settings``, else from
    ``file``), so the scenario's settings for that rule are the base the rest changes.

    Args:
        name: scenario name.
        file: the mapping of a TOML config file (same names as config.toml).
        settings: (dotted key, value text) pairs, as ``--set key=value``.
        **fields: top-level fields (e.g. steps, seed); None values are skipped.
    """
    rule = None
    file = upgrade_mapping(file) if file else file
    controller = (file or {}).get("controller")
    if isinstance(controller, Mapping) and TAG in controller:
        rule = controller[TAG]
    for key, value in settings:
        if key == f"controller.{TAG}":
            rule = parse_value(value)
    if rule is not None and (not isinstance(rule, str) or rule not in RULES):
        raise ConfigError(
            f"controller.{TAG} = {rule!r} is not valid; choose one of: "
            + ", ".join(repr(r) for r in RULES)
        )
    cfg = scenario(name, rule=rule)
    base = cfg
    if file:
        cfg = from_mapping(RunConfig, _merge(to_mapping(cfg), upgrade_mapping(file)))
    for key, value in settings:
        cfg = set_setting(cfg, key, parse_value(value))
    for key, value in fields.items():
        if value is not None:
            cfg = replace_path(cfg, key, value)
    if rule is not None and cfg.body != base.body:
        cfg = _body_rule_defaults(cfg, base, rule, given={k for k, _ in settings} | _keys(file))
    return cfg


def _keys(mapping: Mapping[str, Any] | None, prefix: str = "") -> set[str]:
    """The dotted keys of a nested mapping's leaves."""
    out: set[str] = set()
    for k, v in (mapping or {}).items():
        if isinstance(v, Mapping):
            out |= _keys(v, f"{prefix}{k}.")
        else:
            out.add(f"{prefix}{k}")
    return out


def _body_rule_defaults(cfg: RunConfig, base: RunConfig, rule: str, given: set[str]) -> RunConfig:
    """A rule's settings that depend on the body, for the body the settings ended with
    (``--set body.path=...``, a sweep over bodies), not the scenario's: each that differs
    between the two bodies and was not given explicitly takes the final body's value,
    or the rule's own default where the final body brings none."""
    entry = robot_entry(cfg.robot)
    if entry.name != robot_entry(base.robot).name:
        return cfg
    before, after = entry.defaults_for(rule, base.body), entry.defaults_for(rule, cfg.body)
    plain = to_mapping(rule_config(rule))
    for key in dict.fromkeys([*before, *after]):
        if key in given or before.get(key) == after.get(key):
            continue
        if key in after:
            cfg = set_setting(cfg, key, after[key])
        elif key.startswith("controller.") and key[len("controller.") :] in plain:
            cfg = set_setting(cfg, key, plain[key[len("controller.") :]])
    return cfg


__all__ = [
    "EVENT_KINDS",
    "PHYSICS_RESET_ACTIONS",
    "SCENARIOS",
    "BodyConfig",
    "ControllerConfig",
    "Event",
    "NoiseConfig",
    "Obstacle",
    "Placement",
    "RunConfig",
    "build_config",
    "parse_forms",
    "scenario",
    "set_setting",
    "upgrade_mapping",
]


def read_config(run_dir: Path) -> RunConfig:
    """The effective config stored in a run directory.

    Raises:
        HomeokinesisError: there is no config.toml, or it is empty (a run's never is).
        ConfigError: it is not valid TOML or not a valid configuration.
    """
    run_dir = Path(run_dir)
    path = run_dir / "config.toml"
    if not path.exists():
        if is_run_dir(run_dir):
            raise HomeokinesisError(
                f"{path} is missing: {run_dir} holds a run whose config.toml was removed; "
                f"put it back (each checkpoint's state.json holds the configuration, "
                f"under 'config')"
            )
        raise HomeokinesisError(f"{run_dir} is not a run directory (no config.toml)")
    mapping = load_config_file(path)
    if not mapping:
        raise HomeokinesisError(
            f"{path} is empty: it should hold every setting of the run; put them back "
            f"(each checkpoint's state.json holds the configuration, under 'config')"
        )
    return from_mapping(RunConfig, upgrade_run_mapping(mapping))
