"""The learning rules, registered in one place, and the functions that build any of them.

A rule is registered by one :class:`Rule` entry in :data:`RULES` below: its controller
class, its settings class and, where LpzRobots has it, the adapter that turns an
LpzRobots setup into ours. Nothing else in the package lists the rules.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from homeokinesis.config import from_mapping, to_mapping
from homeokinesis.controllers.base import Controller
from homeokinesis.controllers.saved import one_line, read_saved
from homeokinesis.errors import ConfigError, HomeokinesisError

LpzAdapter = Callable[..., tuple[dict[str, Any], dict[str, Any]]]
"""adapter(n_sensors, n_motors, params, conf) -> (settings, constructor keywords)."""


@dataclass(frozen=True)
class Rule:
    """One learning rule: what builds it, what configures it, what ports it."""

    name: str
    controller: type
    config: type
    description: str
    lpzrobots: Mapping[str, LpzAdapter] = field(default_factory=dict)


def _entries() -> list[Rule]:
    # one entry per rule, imported here only (the rule packages do not import this)
    from homeokinesis.controllers import dep, lpz_invertnchannel, sox
    from homeokinesis.controllers.homeokinetic import Homeokinetic, HomeokineticConfig

    return [
        Rule(
            "homeokinetic",
            Homeokinetic,
            HomeokineticConfig,
            "the paper's rule (Der, Hesse, Martius 2006), exact gradient",
            lpzrobots=lpz_invertnchannel.LPZROBOTS,
        ),
        Rule(
            "sox",
            sox.Sox,
            sox.SoxConfig,
            "Sox of The Playful Machine (Der & Martius), as LpzRobots: extended model, act first",
            lpzrobots=sox.LPZROBOTS,
        ),
        Rule(
            "dep",
            dep.DEP,
            dep.DEPConfig,
            "DEP (Der & Martius 2015): C from sensor velocities; LpzRobots' or DEP-RL's variant",
            lpzrobots=dep.LPZROBOTS,
        ),
    ]


RULES: dict[str, Rule] = {r.name: r for r in _entries()}
DEFAULT_RULE = "homeokinetic"


def rule_of(name: str) -> Rule:
    """The registered rule ``name``, or a ConfigError listing the valid ones."""
    if name not in RULES:
        raise ConfigError(f"unknown rule {name!r}; valid rules: {', '.join(RULES)}")
    return RULES[name]


def rule_config(name: str, **settings: Any) -> Any:
    """The validated settings dataclass of rule ``name`` with ``settings`` applied."""
    cls = rule_of(name).config
    return from_mapping(cls, {"rule": name, **settings})


def make_controller(
    rule: str,
    n_sensors: int,
    n_motors: int,
    *,
    seed: int | None = None,
    config: Any = None,
    **settings: Any,
) -> Controller:
    """Build a controller of any registered rule.

    Args:
        rule: "homeokinetic" (the paper's), "sox" or "dep".
        n_sensors, n_motors: dimensions.
        seed: seed of the rule's initial random draws (rules without any ignore it).
        config: a settings dataclass of that rule; ``settings`` override its fields.

    Raises:
        ConfigError: unknown rule or setting, or an invalid value, naming the valid ones.
    """
    entry = rule_of(rule)
    if config is not None:
        if not isinstance(config, entry.config):
            raise ConfigError(
                f"config is a {type(config).__name__}; rule {rule!r} takes {entry.config.__name__}"
            )
        settings = {**to_mapping(config), **settings}
    cfg = rule_config(rule, **{k: v for k, v in settings.items() if k != "rule"})
    return entry.controller(n_sensors, n_motors, config=cfg, seed=seed)


def load_controller(
    path: str | Path,
    *,
    rule: str | None = None,
    n_sensors: int | None = None,
    n_motors: int | None = None,
) -> Controller:
    """Load a controller stored by its ``save``, of whichever rule; it continues bit for bit.

    The file is checked against its own metadata before a controller is built (see
    :meth:`homeokinesis.controllers.base.KernelController.from_saved`): a damaged,
    truncated, edited or foreign file is an error, never a crash or a controller that
    steps on NaN.

    Args:
        path: the file.
        rule, n_sensors, n_motors: if given, what the file must hold. A caller that
            hands the controller's compiled step its own arrays (the fused step of a
            restored run) must check the dimensions: the kernel does not.

    Raises:
        HomeokinesisError: one line naming the file and what is wrong with it
            (ConfigError where its settings are invalid).
    """
    meta, buf, ist = read_saved(path)
    saved = meta.get("rule")
    if saved is None:  # files of format 1 written before there were several rules
        by_class = {r.controller.__name__: r.name for r in RULES.values()}
        cls = meta.get("class")
        saved = by_class.get(cls) if isinstance(cls, str) else None
    if not isinstance(saved, str) or saved not in RULES:
        raise HomeokinesisError(
            f"{path}: unknown controller rule {repr(saved)[:40]}; valid rules: {', '.join(RULES)}"
        )
    try:
        ctrl = RULES[saved].controller.from_saved(meta, buf, ist, str(path))
    except HomeokinesisError:
        raise
    except (KeyError, TypeError, ValueError, IndexError, OverflowError) as exc:
        # a last net: from_saved checks what it reads, so this names a gap in its checks
        raise HomeokinesisError(
            f"{path}: damaged controller file ({type(exc).__name__}: {one_line(exc)})"
        ) from None
    for key, want in (("rule", rule), ("n_sensors", n_sensors), ("n_motors", n_motors)):
        got = getattr(ctrl, key)
        if want is not None and got != want:
            raise HomeokinesisError(f"{path}: the controller has {key} = {got!r}, not {want!r}")
    return ctrl


def from_lpzrobots(
    controller: str,
    n_sensors: int,
    n_motors: int,
    *,
    params: Mapping[str, Any],
    conf: Mapping[str, Any] | None = None,
) -> Controller:
    """Our controller equivalent to an LpzRobots controller and its settings.

    Args:
        controller: the LpzRobots class name, e.g. "Sox", "DEP", "InvertNChannelController".
        n_sensors, n_motors: dimensions.
        params: its parameters by their LpzRobots names (epsC, epsA, urate, ...).
        conf: its configuration struct's fields (initFeedbackStrength, steps4Delay, ...).

    Raises:
        ConfigError: an unknown class, parameter or conf name, or a value we cannot
            honour, naming it.
    """
    adapters = {name: (r, a) for r in RULES.values() for name, a in r.lpzrobots.items()}
    if controller not in adapters:
        raise ConfigError(
            f"unknown LpzRobots controller {controller!r}; supported: {', '.join(adapters)}"
        )
    entry, adapt = adapters[controller]
    settings, keywords = adapt(n_sensors, n_motors, dict(params), dict(conf or {}))
    cfg = rule_config(entry.name, **settings)
    return entry.controller(n_sensors, n_motors, config=cfg, **keywords)
