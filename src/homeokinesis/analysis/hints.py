"""What a run's metrics say is wrong with it, each with what to try: the summary's hints.

A pure function of ``metrics.json`` (:func:`hints`); the CLI prints the lines after a
run's summary. A hint is given for

- MuJoCo resets (``mujoco_resets`` > 0): the simulation went unstable and was reset;
- chatter (``chatter_fraction`` above CHATTER_MAX, 5 % of the (step, motor) pairs);
- saturation most of the time (``saturation_fraction_mean`` above SATURATION_MOST, half
  of the (step, motor) pairs);
- a dead body (``dead``: no active 100-step window, mean joint speed above 0.15 of the
  top speed, in the last DEAD_WINDOW_STEPS = 5 000 steps).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from homeokinesis.analysis.behaviour import DEAD_WINDOW_STEPS
from homeokinesis.analysis.metrics import CHATTER_MAX, ONSET_THRESHOLD, SATURATION_MOST
from homeokinesis.analysis.stamper import OSC_THRESHOLD


@dataclass(frozen=True)
class Hint:
    """One line of the summary: what is wrong (``severe``: shown in red) and what to try."""

    kind: str  # "resets", "chatter", "saturation" or "dead"
    text: str
    severe: bool = False


def hints(metrics: dict[str, Any]) -> list[Hint]:
    """The hints of a run, from its ``metrics.json`` (a dict): resets first, then per agent
    (named when the run has several) chatter, saturation and a dead body."""
    out: list[Hint] = []
    resets = metrics.get("mujoco_resets") or 0
    if resets:
        first = metrics.get("mujoco_reset_first_step")
        at = f", the first by step {first}" if first is not None else ""
        out.append(
            Hint(
                "resets",
                f"MuJoCo reset the simulation {resets} time(s){at}: the physics went unstable "
                "(the behaviour metrics leave those steps out). Try a smaller world.timestep "
                f"or weaker motors{_motor_knob(metrics)}.",
                severe=True,
            )
        )
    agents = metrics.get("agents") or {"": metrics}
    for prefix, m in agents.items():
        who = f"{prefix}: " if len(agents) > 1 else ""
        out += [Hint(h.kind, who + h.text, h.severe) for h in _agent_hints(m)]
    return out


def _agent_hints(m: dict[str, Any]) -> list[Hint]:
    out = []
    chat = m.get("chatter_fraction")
    if chat is not None and chat > CHATTER_MAX:
        worst = m.get("chatter_motor")
        most = f" (most: {worst}, {_pct(m.get('chatter_fraction_max'))})" if worst else ""
        out.append(
            Hint(
                "chatter",
                f"chatter: the motors jump across zero in {_pct(chat)} of the (step, motor) "
                f"pairs{most}, above {_pct(CHATTER_MAX)}. Try a smaller motor amplitude"
                f"{_motor_knob(m)}, {_dep(m)} or a smaller world.timestep.",
            )
        )
    sat = m.get("saturation_fraction_mean")
    if sat is not None and sat > SATURATION_MOST:
        out.append(
            Hint(
                "saturation",
                f"saturated: |y| > 0.99 in {_pct(sat)} of the (step, motor) pairs, most of the "
                "time. Try a smaller controller.init_c_scale or controller.eps_c, or a "
                f"smaller motor amplitude{_motor_knob(m)}.",
            )
        )
    if m.get("dead"):
        if m.get("robot") == "stamper":
            how = f"its rocking amplitude at or below {OSC_THRESHOLD} throughout"
        else:
            how = (
                f"no 100-step window with its mean joint speed above {ONSET_THRESHOLD} of "
                "the top speed"
            )
        if m.get("robot") == "model":
            knobs = "stronger motors (model.motor_scale), a smaller model.speed (larger sensor "
            knobs += "values)"
        else:
            knobs = "a larger controller.init_c_scale"
        out.append(
            Hint(
                "dead",
                f"dead: the body did not move in the last {DEAD_WINDOW_STEPS} steps ({how}). "
                f"Try {knobs} or more sensor noise (wiring.sensor_noise.strength).",
            )
        )
    return out


#: Per robot, the setting that scales its motors' amplitude.
_MOTOR_KNOBS = {
    "model": "model.motor_scale",
    "stamper": "body.max_angle",
    "snake": "body.max_speed",
}
#: Per robot, the settings that give it joint position sensors.
_POSITION_SENSORS = {"model": "model.sensors=joint_position", "snake": "body.sensors=angle"}


def _motor_knob(m: dict[str, Any]) -> str:
    knob = _MOTOR_KNOBS.get(str(m.get("robot")))
    return f" ({knob})" if knob else ""


def _dep(m: dict[str, Any]) -> str:
    sensors = _POSITION_SENSORS.get(str(m.get("robot")))
    if sensors is None:
        return "the DEP rule (--set controller.rule=dep)"
    return f"joint position sensors for DEP (--set controller.rule=dep --set {sensors})"


def _pct(v: Any) -> str:
    return "?" if v is None else f"{100 * float(v):.1f} %"


def hint_lines(metrics: dict[str, Any], *, color: bool) -> list[str]:
    """The hints as summary lines; severe ones in red when ``color`` (a terminal)."""
    red, reset = "\033[31m", "\033[0m"
    return [f"{red}{h.text}{reset}" if color and h.severe else h.text for h in hints(metrics)]
