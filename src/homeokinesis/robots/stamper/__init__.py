"""The rocking stamper of Der, Hesse and Martius (2006), Section 3: a roly-poly with a pole.

A squat ellipsoidal trunk (a covered bowl, rounded underneath) rocks and rolls on the
floor; lead ballast low inside keeps its centre of mass far below the centres of
curvature of its bottom, so it rights itself like a roly-poly toy. A pole with a tip
mass stands on top, driven by two position servos about the trunk's x and y axes at the
pole's base. Swinging the pole sideways makes the trunk rock (roll), swinging it to the
front and back makes it pitch; rocking with a suitable phase between the two makes it
waddle over the floor (the paper's "walking").

* motor ``y_i`` in [-1, 1] is the pole's target angle ``y_i * max_angle`` (rad) about
  the trunk's x (``pole_x``) or y (``pole_y``) axis, held by a MuJoCo position servo,
  torque ``clip(kp (y_i max_angle - q_i) - kv qdot_i, +-max_force)``;
* the only sensors are two infrared distance sensors at the front left and front right
  of the trunk's rim, looking down, a little outward and a little forward. Each gives
  ``x = max(0, (ir_range - d) / ir_range) ** ir_exponent`` of the length ``d`` of its
  ray to the nearest geom (floor, wall, obstacle, another robot): 1 touching, 0 at
  ``ir_range`` and beyond (LpzRobots' IR characteristic). ``ir_curve = "inverse"``
  gives a 1/d-like characteristic instead, as a Sharp IR ranger's voltage:
  ``x = (k / (d + k) - c) / (1 - c)`` with ``k = ir_knee`` and ``c = k / (ir_range + k)``,
  also 1 touching and 0 at the range, but steep near the robot and flat far off.

The controller knows nothing else. The trunk's frame has x forward, y left, z up: a
positive roll (``tilt_x``) lifts the left side, a positive pitch (``tilt_y``) lowers the
front. :func:`free_swing_test` measures the body's rocking eigenfrequencies with the
controller off (defaults: roll 1.72 Hz, pitch 2.11 Hz, damping ratios 0.11 and 0.09).

The parts: :mod:`.config` (:class:`StamperConfig`), :mod:`.body` (:class:`Stamper`, built
with MjSpec, and its open-loop measurements) and :mod:`.scenarios` (the paper's runs);
this package's ``ROBOT`` registers the stamper (:mod:`homeokinesis.worlds.registry`).
"""

from __future__ import annotations

from typing import Any

from homeokinesis.robots.stamper.body import Stamper, free_swing_test, sensor_response
from homeokinesis.robots.stamper.config import IR_CURVES, StamperConfig
from homeokinesis.robots.stamper.scenarios import (
    BACK_STEP,
    CORNER,
    CORNER_DISTANCE,
    CORNER_STEP,
    STAMPER_STEPS,
    _stamper,
    _stamper_free,
)
from homeokinesis.worlds.registry import RobotEntry, Scenario

__all__ = [
    "BACK_STEP",
    "CORNER",
    "CORNER_DISTANCE",
    "CORNER_STEP",
    "IR_CURVES",
    "ROBOT",
    "STAMPER_STEPS",
    "Stamper",
    "StamperConfig",
    "free_swing_test",
    "sensor_response",
]


def _mujoco_world(cfg: Any) -> Any:
    from homeokinesis.worlds.mujoco import MujocoWorld

    return MujocoWorld(cfg)


ROBOT = RobotEntry(
    name="stamper",
    description="the paper's rocking stamper (Sec. 3): a roly-poly with a pole, two IR sensors",
    config=StamperConfig,
    world=_mujoco_world,
    make_body=lambda config, prefix, index: Stamper(config, prefix=prefix),
    scenarios=(
        Scenario(
            "stamper",
            _stamper,
            "the rocking stamper (Sec. 3, Fig. 3): free space, a corner, back",
        ),
        Scenario(
            "stamper-free", _stamper_free, "the rocking stamper in free space (Sec. 3, Fig. 2)"
        ),
    ),
    rule_defaults={
        # Sox: with LpzRobots' defaults both motors saturate (65-86 % of the steps, seeds
        # 0-1) and it never rocks: the extended model's S learns the slow IR signals'
        # persistence (x' ~ S x), L = A g' C + S is then S's and C grows unchecked with h
        # (|C| ~ 3, h ~ -6). Without the extended model, C starting at 0.1 I and updates
        # clipped to 0.005 (the paper rule's 0.01 saturated a motor in 4 of 5 seeds) it
        # rocks near the eigenfrequency (docs/stamper.md).
        "sox": {
            "controller.extended_model": False,
            "controller.init_feedback_strength": 0.1,
            "controller.clip_controller": 0.005,
        },
    },
    metrics="homeokinesis.analysis.stamper:stamper_run_metrics",
    metric_columns="homeokinesis.analysis.stamper:stamper_metric_columns",
    thresholds="homeokinesis.analysis.stamper:STAMPER_THRESHOLDS",
    plots="homeokinesis.analysis.stamper:stamper_plots",
    summary=(
        ("onset", "oscillation_onset_step"),
        ("corner calm", "calm_steps_after_corner"),
        ("corner re-onset after", "reonset_delay_after_corner"),
        ("back calm", "calm_steps_after_back"),
        ("back re-onset after", "reonset_delay_after_back"),
        ("dominant Hz", "dominant_frequency"),
        ("ratio to eigen", "frequency_ratio"),
        ("amplitude", "rocking_amplitude"),
        ("displacement", "displacement"),
        ("flip", "flip_fraction"),
        ("sat max", "saturation_fraction_max"),
    ),
)
