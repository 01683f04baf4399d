"""Example I, the parts reproduced: the stamper over five seeds (slow).

Checked: quiet first, then rocking in free space for every seed; rocking near the
body's free-swing eigenfrequency (within a factor of 1.5); H compensating the positive
sensor mean; no lasting saturation; put into the corner: a calm phase, then rocking
again, and the calm is the corner's doing: the same move to a spot in free space calms
the robot less. Not reproduced: the calm phase after the pull back (the README says
why, as measured).
"""

import numpy as np
import pytest

from homeokinesis.analysis.logs import read_stream
from homeokinesis.analysis.stamper import OSC_THRESHOLD, window_amplitude
from homeokinesis.robots.stamper import CORNER_STEP
from homeokinesis.sweeps.sweep import run_seeds

SEEDS = (0, 1, 2, 3, 4)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("stamper5")
    results = run_seeds("stamper", list(SEEDS), root, workers=2)
    for seed, m in zip(SEEDS, results):
        x = read_stream(root / f"seed{seed}", "signals", ["stamper0/x0", "stamper0/x1"])
        xs = np.column_stack((x["stamper0/x0"], x["stamper0/x1"]))
        m["first_window_amplitude"] = float(window_amplitude(xs[:100], 100)[0])
    return results


@pytest.mark.slow
def test_small_fluctuations_first_then_rocking(runs):
    for m in runs:
        assert m["first_window_amplitude"] < OSC_THRESHOLD
        assert m["oscillation_onset_step"] is not None
        assert 100 < m["oscillation_onset_step"] < CORNER_STEP


@pytest.mark.slow
def test_rocking_near_the_eigenfrequency(runs):
    for m in runs:
        assert 1 / 1.5 < m["frequency_ratio"] < 1.5


@pytest.mark.slow
def test_h_compensates_the_positive_sensor_mean(runs):
    for m in runs:
        assert min(m["sensor_mean"]) > 0.3
        cx, h = np.array(m["mean_Cx"]), np.array(m["mean_h"])
        # h opposes C x and keeps C x + h near zero: at most half of |C x| is left
        # (measured 0-26 % over seeds 0-9; seed 4 over-compensates one motor)
        assert np.all(np.sign(h) == -np.sign(cx))
        assert np.all(np.abs(cx + h) < 0.5 * np.abs(cx))


@pytest.mark.slow
def test_calm_in_the_corner_then_rocking_again(runs):
    for m in runs:
        assert m["calm_steps_after_corner"] >= 500  # 5 s of calm
        assert m["reonset_step_after_corner"] is not None  # rocking again in the corner


@pytest.fixture(scope="module")
def free_moves(tmp_path_factory):
    # the corner scenario with its first move going to open floor instead of the corner
    root = tmp_path_factory.mktemp("stamper5free")
    return run_seeds("stamper", list(SEEDS), root, settings=[("events.0.pos", "[2.0, -2.0]")])


@pytest.mark.slow
def test_the_calm_is_the_corners_doing_not_the_moves(runs, free_moves):
    calm_free = [m["calm_steps_after_corner"] for m in free_moves]
    # measured: 0 in seeds 0-3; seed 4, which rocks with breaks, 905 (4208 in the corner)
    assert sum(c == 0 for c in calm_free) >= 4
    for corner, free in zip(runs, calm_free, strict=True):
        assert free < corner["calm_steps_after_corner"]


@pytest.mark.slow
def test_no_lasting_saturation_and_bounded(runs):
    for m in runs:
        assert m["saturation_fraction_max"] < 0.15
        assert m["nonfinite_params"] == 0
        assert m["mujoco_warnings"] == {}
