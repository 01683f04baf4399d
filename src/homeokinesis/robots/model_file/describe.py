"""What a run of a model file wires and keeps, in words: :func:`describe_wiring`, what
``homeokinesis list --model FILE`` prints."""

from __future__ import annotations

import dataclasses
from typing import Any

from homeokinesis.robots.model_file.registration import ROBOT
from homeokinesis.robots.model_file.wiring import ModelConfig, ModelInfo, inspect_model


def _why(config: ModelConfig, info: ModelInfo, rule: str, run: Any = None) -> list[str]:
    """Why the wiring is as it is, for ``list --model``: the choices made by kind and
    those the rule brings (:data:`ROBOT`'s ``rule_defaults``), each with the value in
    force where a setting of the run (``--set``, ``--config``) replaced it."""
    out = []
    kinds = sorted({mo.kind for mo in info.motors})
    out.append(
        "why: motors by their kind (" + ", ".join(kinds) + "): position targets about the "
        "start pose, torque scaled to the body (or a servo over it), muscle activations, "
        "thrust about hover (robots/actuators.py)"
    )
    if config.sensors == "auto":
        out.append(
            "why: sensors 'auto': a position actuator's or a muscle's by position, a torque "
            "motor's (servoed or not) or a thruster's by rate"
        )
    if rule == "homeokinetic":  # the paper rule as model files start it
        from homeokinesis.controllers import HomeokineticConfig
        from homeokinesis.robots.model_file.registration import _model_controller

        base, plain = _model_controller(), HomeokineticConfig()
        keys = [f.name for f in dataclasses.fields(base)]
        said = ", ".join(
            f"{k} = {getattr(base, k)!r}{_replaced(run, f'controller.{k}', getattr(base, k))}"
            for k in keys
            if getattr(base, k) != getattr(plain, k)
        )
        out.append(
            f"why: model files start the paper rule with {said} (the snake's start, its "
            "sensors smoothed, learning on ln E: robots/model_file/registration.py)"
        )
    own = ROBOT.defaults_for(rule, config)
    if own:
        said = ", ".join(f"{k} = {v!r}{_replaced(run, k, v)}" for k, v in own.items())
        out.append(f"why: rule {rule} brings {said} (see robots/model_file/registration.py ROBOT)")
    return out


def _replaced(run: Any, key: str, brought: Any) -> str:
    """`` (set to V)`` where the run config ``run`` holds another value at ``key``."""
    from homeokinesis.run.config import setting_value

    if run is None:
        return ""
    value = setting_value(run, key)
    return "" if value == brought else f" (set to {value!r})"


def describe_wiring(config: ModelConfig, run: Any = None) -> list[str]:
    """Lines saying what a run of ``config`` wires and keeps (``homeokinesis list --model``);
    with the run config ``run``, the physics and control interval in force too."""
    info = inspect_model(config)
    lines = [f"model {info.path} ({info.model_name or 'unnamed'}), sha256 {config.sha256}"]
    lines.append(
        f"motors ({len(info.motors)}, body.motors = {config.motors!r}, amplitude "
        f"{config.amplitude:g}): ctrl = offset + gain * y, y in [-1, 1]"
    )
    for i, mo in enumerate(info.motors):
        lines.append(
            f"  y{i:<3} {mo.name:<20} {mo.kind:<8} {mo.transmission} {mo.target:<18} "
            f"{mo.rule}{'' if mo.gear in (0, 1) else f', gear {mo.gear:g}'}"
        )
    lines.append(f"sensors ({len(info.sensors)}, body.sensors = {config.sensors!r}):")
    for i, s in enumerate(info.sensors):
        what = f"{s.source} of {s.obj} {s.element}"
        lines.append(f"  x{i:<3} {s.name:<20} {what:<36} scale: {s.rule}")
    root = ", ".join(f"{n} ({t})" for n, t in info.root_joints) or "no joints"
    lines.append(
        f"root body: {info.root_body} (body.root), joints: {root}; "
        + (
            "free-floating (move_body events work)"
            if info.free_root
            else "not free-floating (move_body events are refused)"
        )
    )
    lines.append(
        "start: "
        + (
            f"keyframe {info.keyframe} (body.keyframe = {config.keyframe!r})"
            if info.keyframe is not None
            else f"the model's default pose (body.keyframe = {config.keyframe!r})"
        )
    )
    if info.uses_model_floor:
        names = ", ".join(n or "(unnamed)" for n in info.model_floor)
        lines.append(f"floor: the model's ({names}); the world.floor_* settings do not apply")
    elif info.model_floor:
        lines.append("floor: the world's (body.floor = 'world' removes the model's)")
    else:
        lines.append("floor: the world's (the model has none)")
    lines.append(
        f"mass {info.total_mass:.4g} kg in {len(info.body_masses)} bodies; the file's physics: "
        f"timestep {info.model_timestep:g} s, integrator {info.model_integrator}, gravity "
        f"{list(info.model_gravity)}"
    )
    if run is not None:
        w = run.world
        lines.append(
            f"physics in force: timestep {w.timestep:g} s, integrator {w.integrator}, gravity "
            f"{w.gravity:g} m/s^2; control every {run.substeps} physics steps "
            f"({run.substeps * w.timestep:g} s); rule {run.controller.rule}"
        )
        lines += _why(config, info, run.controller.rule, run)
    if info.kept_options:
        kept = ", ".join(f"{k}={v}" for k, v in info.kept_options)
        lines.append(f"kept from the file's options: {kept}")
    return lines
