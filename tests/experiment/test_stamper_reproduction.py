"""Example I, the parts reproduced: the stamper over five seeds (slow).

Checked: quiet first, then rocking in free space for every seed; rocking near the
body's free-swing eigenfrequency (within a factor of 1.5); H compensating the positive
sensor mean; no lasting saturation; put into the corner: a calm phase, then rocking
again. Not reproduced: the calm phase after the pull back (the README says why, as
measured).
"""

import numpy as np
import pytest

from homeokinesis.analysis.logs import read_stream
from homeokinesis.analysis.stamper import OSC_THRESHOLD, window_amplitude
from homeokinesis.experiment.config import CORNER_STEP
from homeokinesis.experiment.sweep import run_seeds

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


@pytest.mark.slow
def test_no_lasting_saturation_and_bounded(runs):
    for m in runs:
        assert m["saturation_fraction_max"] < 0.15
        assert m["nonfinite_params"] == 0
        assert m["mujoco_warnings"] == {}
