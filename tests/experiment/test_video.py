"""Videos are rendered offscreen from the logged states."""

import dataclasses

import imageio.v2 as imageio
import numpy as np

from homeokinesis.experiment import rundir
from homeokinesis.experiment.config import scenario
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
