"""Videos are rendered offscreen from the logged states."""

import dataclasses

import imageio.v2 as imageio
import numpy as np
import pytest

from homeokinesis.controllers import RULES
from homeokinesis.experiment import rundir
from homeokinesis.experiment.config import build_config, scenario
from homeokinesis.experiment.video import render_video


def test_video_from_logged_states(tmp_path):
    cfg = dataclasses.replace(scenario("snake"), steps=300, chunk_steps=100, checkpoint_every=300)
    sim = rundir.create(cfg, tmp_path / "r")
    sim.run(cfg.steps)
    path = render_video(tmp_path / "r", seconds=2.0, speed=1.0, fps=5, width=96, height=64)
    frames = [np.asarray(f) for f in imageio.get_reader(path)]
    assert len(frames) == 10
    assert frames[0].shape == (64, 96, 3)
    assert frames[0].std() > 1.0  # not a blank image


@pytest.mark.parametrize("name", ["snake", "stamper"])
@pytest.mark.parametrize("rule", sorted(RULES))
def test_a_video_renders_for_every_rule_on_every_robot(name, rule, tmp_path):
    cfg = build_config(name, settings=[("controller.rule", rule)])
    cfg = dataclasses.replace(cfg, steps=200, chunk_steps=100, checkpoint_every=200)
    sim = rundir.create(cfg, tmp_path / "r")
    sim.run(cfg.steps)
    path = render_video(tmp_path / "r", seconds=1.0, speed=1.0, fps=5, width=64, height=48)
    frames = [np.asarray(f) for f in imageio.get_reader(path)]
    assert len(frames) == 5 and frames[-1].std() > 1.0
