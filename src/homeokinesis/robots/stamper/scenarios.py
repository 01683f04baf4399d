"""The stamper's scenarios (Section 3): free space (Figure 2), and put into a corner and
pulled back (Figure 3)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from homeokinesis.robots.stamper.config import StamperConfig
from homeokinesis.worlds.arena import Obstacle, WorldConfig

# The corner of the stamper scenario: two perpendicular walls meeting at CORNER, away from
# the start. Placed CORNER_DISTANCE from the corner along the diagonal, facing into it, the
# two infrared rays hit the walls 4.4 cm away (value 0.82) instead of the floor 10 cm
# away (0.59), and the trunk does not touch the walls at rest (measured; a closer
# placement touches them).
CORNER = (4.0, 4.0)
CORNER_DISTANCE = 0.26
_WALL_LENGTH, _WALL_THICKNESS, _WALL_HEIGHT = 1.5, 0.05, 0.3

# The paper's Figure 3 runs to about 1000 time units with the corner at 640 and the pull
# back at 870; we keep those proportions over 30 000 control steps (300 s at 10 ms).
STAMPER_STEPS = 30_000
CORNER_STEP = 19_200  # 0.64 of the run
BACK_STEP = 26_100  # 0.87 of the run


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


def _stamper_free() -> Any:
    # Section 3, Figure 2: free space, small random C with det L > 0 (re-drawn otherwise)
    from homeokinesis.controllers import HomeokineticConfig
    from homeokinesis.run.config import Placement, RunConfig

    return RunConfig(
        scenario="stamper-free",
        body=StamperConfig(),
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


def _stamper() -> Any:
    # Section 3, Figure 3: rocking in free space, put into a corner, pulled back
    from homeokinesis.run.config import Event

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
