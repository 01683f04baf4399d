"""The registry entry of a model file's body (:data:`ROBOT`): its scenario from a file's
path, the check of a run config, the defaults a rule brings, its metrics and columns."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from homeokinesis.errors import ConfigError
from homeokinesis.robots.model_file.constants import CONTROL_INTERVAL
from homeokinesis.robots.model_file.robot import ModelFile
from homeokinesis.robots.model_file.wiring import ModelConfig, inspect_model
from homeokinesis.worlds.registry import RobotEntry


def is_model_path(name: str) -> bool:
    """True when a scenario argument names a model file rather than a scenario."""
    return name.lower().endswith(".xml") or os.sep in name or Path(name).exists()


def _model_controller() -> Any:
    # The paper rule as in the snake scenario (A = I, C diagonal with small entries,
    # updates clipped to 0.005 per step), a start that suits any body whose sensor i
    # answers motor i (the default wiring pairs each actuator with its own joint or
    # length). The sensors smoothed over 2 steps (s4avg): unsmoothed, the motors of
    # bodies that answer within a step or two chattered (sign changes with a jump > 1:
    # skydio_x2 21.7 %, myo_sim hand 8.9 % and legs 10.3 %, the myo elbow 7.6 %, 20 000
    # steps, seed 0); smoothed 1.2 %, 0 %, 0.2 % and 0 % (10 000 steps), and the go2
    # 3.3 % -> 0.1 %, still standing and walking.
    # The gradient of ln(E + e0), not of E (error_scaling "log"): a body whose loop runs
    # into saturation (dm_control's walker, torque motors sensed by their velocities)
    # makes the prediction error jump by orders of magnitude, and with it the C updates,
    # which kept it bang-bang (5.6-5.9 % of (step, motor) pairs flipping with a jump > 1,
    # 63 % saturated); scaled, 1.0-1.3 % and 6-8 %, still walking 134-160 m. Over the 16
    # models of docs/real-robots.md (20 000 steps, seeds 0-2) no cell got worse than 5 %
    # and most moved more (go2 active 98 % instead of 85-89 %, the hopper 239-250 m
    # instead of 157-193 m); dm_control's cheetah 101-107 m instead of 115-128 m.
    from homeokinesis.controllers import HomeokineticConfig

    return HomeokineticConfig(
        init="diagonal",
        init_c_scale=0.1,
        clip_c=0.005,
        clip_h=0.005,
        s4avg=2,
        error_scaling="log",
    )


#: Settings for particular model files, by the file's SHA-256 (only that exact file gets
#: them: an edited copy is another model), as ``(file name, {dotted path: value})``,
#: applied by :func:`model_scenario` before any --set. Empty: the three Gymnasium models
#: measured all come alive with the defaults.
MODEL_DEFAULTS: dict[str, tuple[str, dict[str, Any]]] = {}


def model_scenario(path: str) -> Any:
    """The run of the MJCF file ``path`` as the body of one agent, ``body0``.

    The default controller (the paper rule, as the snake's), the file's own settings if
    it is in :data:`MODEL_DEFAULTS`, and a tracking camera at a distance that fits the
    body.

    Raises:
        ConfigError: the file is missing, not MJCF, has no actuators, ... (ModelConfig).
    """
    from homeokinesis.run.config import Placement, RunConfig, set_setting
    from homeokinesis.worlds.arena import WorldConfig

    model = ModelConfig(path=path)
    info = inspect_model(model)
    camera = round(min(20.0, max(1.5, 3.5 * info.extent)), 2)
    # the file's physics: its timestep, integrator and gravity (its other options are
    # kept by attach); the control interval is the nearest whole number of its steps to
    # the runs' 0.01 s
    timestep = info.model_timestep
    substeps = max(1, round(CONTROL_INTERVAL / timestep))
    cfg = RunConfig(
        scenario=f"model-{Path(model.path).stem}",
        body=model,
        agents=(Placement(prefix="body0"),),
        world=WorldConfig(
            camera_distance=camera,
            timestep=timestep,
            integrator=info.model_integrator,
            gravity=info.model_gravity[2],
        ),
        control_interval=substeps * timestep,
        controller=_model_controller(),
    )
    for key, value in MODEL_DEFAULTS.get(model.sha256, ("", {}))[1].items():
        cfg = set_setting(cfg, key, value)
    return cfg


def _parse(argument: str) -> Any:
    return model_scenario(argument) if is_model_path(argument) else None


def _check(cfg: Any) -> None:
    """A run config's model: a file is given, and scripted moves need a free root."""
    if not cfg.body.path:
        raise ConfigError(
            "robot 'model' needs body.path, the MJCF file of the body "
            "(or run the file itself: homeokinesis run FILE.xml)"
        )
    info = inspect_model(cfg.body)
    for e in cfg.events:
        if e.kind == "move_body" and not info.free_root:
            joints = ", ".join(f"{n} ({t})" for n, t in info.root_joints) or "none"
            raise ConfigError(
                f"event move_body at step {e.step}: {Path(info.path).name} is not "
                f"free-floating (its root body {info.root_body} has the joints {joints}, "
                "not a free joint), so it cannot be moved; move_body needs a model whose "
                "root body has a free joint"
            )


def _mujoco_world(cfg: Any) -> Any:
    from homeokinesis.worlds.mujoco import MujocoWorld

    return MujocoWorld(cfg)


def _dep_defaults(body: ModelConfig) -> dict[str, Any]:
    """What DEP brings to a model file's run.

    DEP learns from the sensors' velocities and wants position-like sensors and position
    targets (Der & Martius 2015), as the snake's DEP does: joint angles and tendon lengths
    by their ranges, and servos over torque motors. timedist 2 as the snake's, for the same
    reason: at 1 the shadow hand's motors flipped sign with a jump > 1 at 30.8 % of (step,
    motor) pairs and saturated 86 %, at 2 0.3 % and 0.2 % (3 000 steps, seed 0).

    A body moved by muscles gets synboost 3 (DEP's C scaled 3 times, not 5): at 5 the
    myo_sim hand's activations flipped with a jump > 1 at 5.4-5.6 % of (step, muscle)
    pairs and saturated 12-13 %, at 3 2.1 % and 1.1 %; the elbow 1.4 % -> 0.2 %, the legs
    2.0 % -> 0.3 %, each still moving (20 000 steps, seeds 0-2, docs/real-robots.md). As
    a default for every body it cost others (the swimmer stopped): muscles only.
    """
    out: dict[str, Any] = {
        "body.sensors": "position",
        "body.torque_servo": "on",
        "controller.timedist": 2.0,
    }
    kinds = [m.kind for m in inspect_model(body).motors] if body.path else []
    if kinds and kinds.count("muscle") * 2 > len(kinds):
        out["controller.synboost"] = 3.0
    return out


ROBOT = RobotEntry(
    name="model",
    description="any MuJoCo model file (MJCF) as the body (`homeokinesis run FILE.xml`)",
    config=ModelConfig,
    world=_mujoco_world,
    # only the first agent keeps the model's own floor
    make_body=lambda config, prefix, index: ModelFile(config, prefix=prefix, keep_floor=index == 0),
    parse=_parse,
    parse_help="the path of a MuJoCo model file (.xml)",
    check=_check,
    rule_defaults={
        "dep": _dep_defaults,
        # Sox with its sensors smoothed over 2 steps: unsmoothed it chattered on the
        # shadow hand (13.7 %) and the go2 (7.9 %), or rolled the go2 onto its back
        # (87 %); smoothed 0 % chatter, and the go2 on its back 24 % (20 000 steps, seed 0)
        "sox": {"controller.s4avg": 2},
    },
    metrics="homeokinesis.analysis.metrics:model_run_metrics",
    metric_columns="homeokinesis.analysis.metrics:model_metric_columns",
    thresholds="homeokinesis.analysis.metrics:MODEL_THRESHOLDS",
    summary=(
        ("onset", "motion_onset_step"),
        ("displacement", "root_displacement"),
        ("path", "root_path_length"),
        ("area", "root_area_covered"),
        ("height mean", "root_height.mean"),
        ("upside down", "upside_down_fraction"),
        ("range visited", "joint_range_visited_mean"),
        ("flip", "flip_fraction"),
        ("sat max", "saturation_fraction_max"),
        ("nonfinite", "nonfinite_params"),
        ("max |C|", "param_abs_max.C"),
        ("warnings", "mujoco_warnings_total"),
    ),
)
