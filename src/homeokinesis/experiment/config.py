"""The configuration of a run, and the named scenarios (``homeokinesis list``).

A run is one world with one or more agents, each a robot with its own controller and
wiring, stepped for ``steps`` control steps, with scripted events at given steps.
"""

from __future__ import annotations

import dataclasses
import math
import os
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from homeokinesis.config import (
    TAG,
    from_mapping,
    param,
    parse_value,
    replace_path,
    to_mapping,
    validate,
)
from homeokinesis.controllers import HomeokineticConfig
from homeokinesis.controllers.registry import RULES, rule_config
from homeokinesis.errors import ConfigError
from homeokinesis.robots.model_file import ModelConfig, inspect_model
from homeokinesis.robots.snake import SnakeConfig
from homeokinesis.robots.stamper import StamperConfig
from homeokinesis.robots.world import Obstacle, WorldConfig
from homeokinesis.wiring import NoiseConfig, WiringConfig

ROBOTS = ("snake", "stamper", "model")

# The settings of any registered rule; the `rule` field says which (a tagged union).
ControllerConfig = typing.Union[tuple(r.config for r in RULES.values())]  # noqa: UP007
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
    robot: str = param("snake", "the robot of every agent", choices=ROBOTS)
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
    checkpoint_every: int = param(50_000, "control steps between checkpoints", ge=1)
    learn: bool = param(True, "learn (False: the controllers act with frozen parameters)")
    world: WorldConfig = param(default_factory=WorldConfig, help="physics and scenery")
    snake: SnakeConfig = param(default_factory=SnakeConfig, help="the snake's body")
    stamper: StamperConfig = param(default_factory=StamperConfig, help="the rocking stamper's body")
    model: ModelConfig = param(
        default_factory=ModelConfig,
        help="a MuJoCo model file as the body (robot = 'model'; `homeokinesis run FILE.xml`)",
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
        if any(a.pos is not None or a.yaw is not None for a in self.agents):
            body, default = self.body, type(self.body)()
            if (body.start_pos, body.start_yaw) != (default.start_pos, default.start_yaw):
                raise ConfigError(
                    f"{self.robot}.start_pos/start_yaw would be overridden by "
                    "agents[].pos/yaw; set the start in one place only"
                )
        if self.robot == "model":
            self._check_model()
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
                names = [f.name for f in dataclasses.fields(self.controller) if f.name != TAG]
                if e.target not in names:
                    raise ConfigError(
                        f"event at step {e.step}: unknown setting {e.target!r} of rule "
                        f"{self.controller.rule!r}; valid: {', '.join(names)}"
                    )

    def _check_model(self) -> None:
        if not self.model.path:
            raise ConfigError(
                "robot = 'model' needs model.path, the MJCF file of the body "
                "(or run the file itself: homeokinesis run FILE.xml)"
            )
        info = inspect_model(self.model)
        for e in self.events:
            if e.kind == "move_body" and not info.free_root:
                joints = ", ".join(f"{n} ({t})" for n, t in info.root_joints) or "none"
                raise ConfigError(
                    f"event move_body at step {e.step}: {Path(info.path).name} is not "
                    f"free-floating (its root body {info.root_body} has the joints {joints}, "
                    "not a free joint), so it cannot be moved; move_body needs a model whose "
                    "root body has a free joint"
                )

    @property
    def body(self) -> SnakeConfig | StamperConfig | ModelConfig:
        """The config of the robot in use (``snake``, ``stamper`` or ``model``)."""
        return getattr(self, self.robot)

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return round(self.control_interval / self.world.timestep)


def _snake() -> RunConfig:
    # The paper's snake: 6 segments of 1 m on a plane, centre starting at (-3, 0) (Fig. 8).
    # Section 4: A diagonal (the servo makes x_{t+1} ~ y_t, so gain 1), C diagonal with
    # small random entries (0.05-0.15, well below the critical ~1). Every update is
    # clipped to 0.005 per element and step: at the start L is small and the gradient
    # huge, so the clip sets the pace. With LpzRobots' 0.1 every element of C jumped by
    # the full clip in noise-driven directions in the first steps (off-diagonals of
    # 0.1-0.2 before any motion); with 0.005 the diagonal grows steadily to its critical
    # value and motion sets in after 370-460 steps (paper: about 500, Figure 6), while
    # the off-diagonals stay small until then and grow after onset. Measured over seeds
    # 0-4 in the issue 3 note (0.01: onset 335-389, one seed's off-diagonals larger
    # before onset than after).
    return RunConfig(
        scenario="snake",
        controller=HomeokineticConfig(
            init="diagonal", init_c_scale=0.1, clip_c=0.005, clip_h=0.005
        ),
    )


def _snake_cage() -> RunConfig:
    # two snakes in a walled cage, each with its own controller (paper, Section 4)
    base = _snake()
    return dataclasses.replace(
        base,
        scenario="snake-cage",
        world=dataclasses.replace(base.world, cage_half_size=5.0),
        agents=(
            Placement(prefix="snake0", pos=(0.0, -1.5), yaw=0.0),
            Placement(prefix="snake1", pos=(0.0, 1.5), yaw=math.pi),
        ),
    )


# The corner of the stamper scenario: two perpendicular walls meeting at CORNER, away from
# the start. Placed CORNER_DISTANCE from the corner along the diagonal, facing into it, the
# two infrared rays hit the walls 4.4 cm away (value 0.82) instead of the floor 10 cm
# away (0.59), and the trunk does not touch the walls at rest (measured; a closer
# placement touches them).
CORNER = (4.0, 4.0)
CORNER_DISTANCE = 0.26
_WALL_LENGTH, _WALL_THICKNESS, _WALL_HEIGHT = 1.5, 0.05, 0.3


def _corner_walls() -> tuple[Obstacle, ...]:
    cx, cy = CORNER
    half_l, half_t, half_h = _WALL_LENGTH / 2, _WALL_THICKNESS / 2, _WALL_HEIGHT / 2
    return (
        Obstacle(
            name="corner_wall_a",
            pos=(cx - half_l, cy + half_t, half_h),
            size=(half_l, half_t, half_h),
        ),
        Obstacle(
            name="corner_wall_b",
            pos=(cx + half_t, cy - half_l, half_h),
            size=(half_t, half_l, half_h),
        ),
    )


def _stamper_free() -> RunConfig:
    # Section 3, Figure 2: free space, small random C with det L > 0 (re-drawn otherwise)
    return RunConfig(
        scenario="stamper-free",
        robot="stamper",
        steps=STAMPER_STEPS,
        agents=(Placement(prefix="stamper0"),),
        world=WorldConfig(obstacles=_corner_walls(), camera_distance=1.6),
        # Updates clipped to 0.01 per element and step (issue 4 note, seeds 0-4): with
        # LpzRobots' 0.1 two of five seeds pinned a pole at its limit (a servo saturated
        # in 61-82 % of the steps) and never rocked for good; with 0.01 all five rock,
        # near the eigenfrequency, with no lasting saturation; 0.005 lost one seed again.
        controller=HomeokineticConfig(
            init="small-random", init_c_scale=0.1, clip_c=0.01, clip_h=0.01
        ),
    )


# The paper's Figure 3 runs to about 1000 time units with the corner at 640 and the pull
# back at 870; we keep those proportions over 30 000 control steps (300 s at 10 ms).
STAMPER_STEPS = 30_000
CORNER_STEP = 19_200  # 0.64 of the run
BACK_STEP = 26_100  # 0.87 of the run


def _stamper() -> RunConfig:
    # Section 3, Figure 3: rocking in free space, put into a corner, pulled back
    d = CORNER_DISTANCE / math.sqrt(2)
    base = _stamper_free()
    return dataclasses.replace(
        base,
        scenario="stamper",
        events=(
            Event(
                step=CORNER_STEP,
                kind="move_body",
                agent="stamper0",
                pos=(CORNER[0] - d, CORNER[1] - d),
                yaw=math.pi / 4,
            ),
            Event(step=BACK_STEP, kind="move_body", agent="stamper0", pos=(0.0, 0.0), yaw=0.0),
        ),
    )


def is_model_path(name: str) -> bool:
    """True when a scenario argument names a model file rather than a scenario."""
    return name not in SCENARIOS and (
        name.lower().endswith(".xml") or os.sep in name or Path(name).exists()
    )


#: The controller of a model-file run: the paper rule as in the snake scenario (A = I,
#: C diagonal with small entries, updates clipped to 0.005 per step), a start that suits
#: any body whose sensor i answers motor i (the default wiring pairs each actuator with
#: its joint's velocity). Measured with Gymnasium's ant, half_cheetah and swimmer, seeds
#: 0-2, 50 000 steps each: all come alive (motion onset at steps 0-26, 63-80 and
#: 256-415), no MuJoCo warnings, finite parameters (max |C| 1.1-6.4), flips 0.08-0.19 %.
MODEL_CONTROLLER = HomeokineticConfig(init="diagonal", init_c_scale=0.1, clip_c=0.005, clip_h=0.005)

#: Settings for particular model files, by the file's SHA-256 (only that exact file gets
#: them: an edited copy is another model), as ``(file name, {dotted path: value})``,
#: applied by :func:`model_scenario` before any --set. Empty: the three Gymnasium models
#: measured all come alive with the defaults (MODEL_CONTROLLER).
MODEL_DEFAULTS: dict[str, tuple[str, dict[str, Any]]] = {}


def model_scenario(path: str) -> RunConfig:
    """The run of the MJCF file ``path`` as the body of one agent, ``body0``.

    The default controller (:data:`MODEL_CONTROLLER`), the file's own settings if it is
    in :data:`MODEL_DEFAULTS`, and a tracking camera at a distance that fits the body.

    Raises:
        ConfigError: the file is missing, not MJCF, has no actuators, ... (ModelConfig).
    """
    model = ModelConfig(path=path)
    info = inspect_model(model)
    camera = round(min(20.0, max(1.5, 3.5 * info.extent)), 2)
    cfg = RunConfig(
        scenario=f"model-{Path(model.path).stem}",
        robot="model",
        model=model,
        agents=(Placement(prefix="body0"),),
        world=WorldConfig(camera_distance=camera),
        controller=MODEL_CONTROLLER,
    )
    for key, value in MODEL_DEFAULTS.get(model.sha256, ("", {}))[1].items():
        cfg = replace_path(cfg, key, value)
    return cfg


SCENARIOS: dict[str, tuple[Callable[[], RunConfig], str]] = {
    "snake": (_snake, "the paper's snake (Sec. 4, Figs. 5-8) on a plane"),
    "snake-cage": (_snake_cage, "two snakes in a walled cage, each with its own controller"),
    "stamper": (_stamper, "the rocking stamper (Sec. 3, Fig. 3): free space, a corner, back"),
    "stamper-free": (_stamper_free, "the rocking stamper in free space (Sec. 3, Fig. 2)"),
}


# Each robot's settings for each rule other than the scenario's own (the paper rule's
# are in the scenario functions above), as dotted paths of the run's settings; chosen
# and measured as the README says.
RULE_DEFAULTS: dict[tuple[str, str], dict[str, Any]] = {
    # Sox on the snake: LpzRobots' defaults (C = I from the start) bring it alive at once.
    # Sox on the stamper: with LpzRobots' defaults both motors saturate (65-86 % of the
    # steps, seeds 0-1) and it never rocks: the extended model's S learns the slow IR
    # signals' persistence (x' ~ S x), L = A g' C + S is then S's and C grows unchecked
    # with h (|C| ~ 3, h ~ -6). Without the extended model, C starting at 0.1 I and
    # updates clipped to 0.005 (the paper rule's 0.01 saturated a motor in 4 of 5 seeds)
    # it rocks near the eigenfrequency (README table).
    ("stamper", "sox"): {
        "controller.extended_model": False,
        "controller.init_feedback_strength": 0.1,
        "controller.clip_controller": 0.005,
    },
    # DEP learns from sensor velocities and wants position-like sensors and position
    # servos (Der & Martius 2015): x = joint angle / range, y = target angle / range.
    # Measured (README): with LpzRobots' timedist 1 the white sensor noise, whose
    # step-to-step differences are anti-correlated, drove the diagonal of C negative
    # (-0.92..-0.97) and the motors into a period-2 flip (43-54 % of the steps); at
    # timedist 2 those differences are uncorrelated and the snake comes alive. Sensor
    # noise 0.05: with 0.1 one seed of five was thrown into the air by its own whipping
    # (55 km, MuJoCo's BADQACC) within 200 000 steps; with 0.05 none; 0.02 left one of
    # two seeds flipping. kp 1000, kd 50: with the position servo's 3000 and 100 it flung
    # itself higher (segments 3.9-7.5 m up, seeds 0-4) and with noise 0.1 was thrown off.
    ("snake", "dep"): {
        "snake.sensors": "angle",
        "snake.servo": "position",
        "snake.kp": 1000.0,
        "snake.kd": 50.0,
        "controller.timedist": 2.0,
        "wiring.sensor_noise.strength": 0.05,
    },
}


def scenario(name: str, *, rule: str | None = None) -> RunConfig:
    """The default config of a named scenario, with the learning rule ``rule`` if given.

    ``name`` may also be the path of an MJCF file (:func:`model_scenario`).

    A rule other than the scenario's own gets that rule's defaults, then the robot's
    settings for it (:data:`RULE_DEFAULTS`).

    Raises:
        ConfigError: unknown scenario or rule, listing the valid ones.
    """
    if is_model_path(name):
        cfg = model_scenario(name)
    elif name not in SCENARIOS:
        raise ConfigError(
            f"unknown scenario {name!r}; valid: {', '.join(SCENARIOS)}, or the path of a "
            "MuJoCo model file (.xml)"
        )
    else:
        cfg = SCENARIOS[name][0]()
    if rule is not None and rule != cfg.controller.rule:
        cfg = dataclasses.replace(cfg, controller=rule_config(rule))
        for path, value in RULE_DEFAULTS.get((cfg.robot, rule), {}).items():
            cfg = replace_path(cfg, path, value)
    return cfg


def _merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, Mapping) and isinstance(out.get(k), dict) else v
    return out


def _replace_model(cfg: RunConfig, key: str, value: Any) -> RunConfig:
    """``cfg`` with ``model.{key}`` set; another ``path`` gets its own SHA-256. The
    errors of ModelConfig name their setting (``model.path: ...``) already."""
    try:
        if key == "path":
            model = dataclasses.replace(cfg.model, path=str(value), sha256="")
        else:
            model = replace_path(cfg.model, key, value)
    except ConfigError as exc:
        text = str(exc)
        raise ConfigError(text if text.startswith("model.") else f"model.{text}") from None
    return dataclasses.replace(cfg, model=model)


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
    controller = (file or {}).get("controller")
    if isinstance(controller, Mapping) and TAG in controller:
        rule = controller[TAG]
    for key, value in settings:
        if key == f"controller.{TAG}":
            rule = parse_value(value)
    if rule is not None and rule not in RULES:
        raise ConfigError(
            f"controller.{TAG} = {rule!r} is not valid; choose one of: "
            + ", ".join(repr(r) for r in RULES)
        )
    cfg = scenario(name, rule=rule)
    if file:
        cfg = from_mapping(RunConfig, _merge(to_mapping(cfg), file))
    for key, value in settings:
        if key.startswith("model."):
            cfg = _replace_model(cfg, key.removeprefix("model."), parse_value(value))
            continue
        cfg = replace_path(cfg, key, parse_value(value))
    for key, value in fields.items():
        if value is not None:
            cfg = replace_path(cfg, key, value)
    return cfg


__all__ = [
    "EVENT_KINDS",
    "MODEL_DEFAULTS",
    "RULE_DEFAULTS",
    "SCENARIOS",
    "ControllerConfig",
    "Event",
    "ModelConfig",
    "NoiseConfig",
    "Obstacle",
    "Placement",
    "RunConfig",
    "build_config",
    "is_model_path",
    "model_scenario",
    "scenario",
]
