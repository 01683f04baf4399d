"""The stamper scenarios: the corner and the pull back happen, and are measured."""

import dataclasses
import json

import numpy as np

from homeokinesis.analysis.finish import finish
from homeokinesis.analysis.logs import read_stream
from homeokinesis.robots.stamper import CORNER
from homeokinesis.run import rundir
from homeokinesis.run.config import scenario


def test_corner_scenario_moves_the_robot_and_the_sensors_see_the_walls(tmp_path):
    base = scenario("stamper")
    corner, back = base.events
    cfg = dataclasses.replace(
        base,
        steps=3000,
        chunk_steps=1000,
        checkpoint_every=3000,
        events=(dataclasses.replace(corner, step=1000), dataclasses.replace(back, step=2000)),
    )
    sim = rundir.create(cfg, tmp_path / "st")
    sim.run(cfg.steps)
    finish(tmp_path / "st")
    sig = read_stream(tmp_path / "st", "signals")
    xy = np.column_stack((sig["stamper0/trunk_x"], sig["stamper0/trunk_y"]))
    assert np.hypot(*(xy[1100] - CORNER)) < 0.4  # in the corner
    assert np.hypot(*xy[2100]) < 0.3  # back in free space near the start
    d = np.minimum(sig["stamper0/ir_left_distance"], sig["stamper0/ir_right_distance"])
    # the rays hit the walls, closer than the floor (at rest: 4.4 cm against 10 cm)
    assert np.median(d[1050:2000]) < np.median(d[50:1000]) - 0.02
    assert np.median(d[2100:3000]) > np.median(d[1050:2000]) + 0.02
    metrics = json.loads((tmp_path / "st" / "metrics.json").read_text())
    for key in (
        "oscillation_onset_step",
        "dominant_frequency",
        "rocking_amplitude",
        "displacement",
        "calm_steps_after_corner",
        "reonset_step_after_corner",
        "calm_steps_after_back",
        "reonset_step_after_back",
    ):
        assert key in metrics
    assert metrics["event_steps"] == [1000, 2000]
    eig = metrics["eigenfrequency"]
    assert 1.0 < eig["roll_hz"] < 3.0 and 1.0 < eig["pitch_hz"] < 3.0
    assert (tmp_path / "st" / "plots" / "figure2.svg").stat().st_size > 10_000
    assert (tmp_path / "st" / "plots" / "figure3.svg").stat().st_size > 10_000
