"""Example II of the paper reproduced: the default snake over five seeds (slow).

Targets (issue 3): motion after a quiet phase within 5 000 steps; off-diagonal C grows
after onset while the self-coupling stays dominant; bounded parameters, no lasting
saturation, flips below 5 %; the covered area grows; the snake sits up often and jumps.
"""

import numpy as np
import pytest

from homeokinesis.analysis.logs import read_stream
from homeokinesis.analysis.metrics import ONSET_THRESHOLD
from homeokinesis.sweeps.sweep import run_seeds

SEEDS = (0, 1, 2, 3, 4)
STEPS = 200_000


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("snake5")
    results = run_seeds("snake", list(SEEDS), root, steps=STEPS, workers=2)
    for seed, m in zip(SEEDS, results):
        x = read_stream(root / f"seed{seed}", "signals", [f"snake0/x{i}" for i in range(5)])
        m["first_100_mean_abs_x"] = float(
            np.mean([np.abs(x[f"snake0/x{i}"][:100]).mean() for i in range(5)])
        )
    return results


@pytest.mark.slow
def test_motion_sets_in_after_a_quiet_phase(runs):
    for m in runs:
        assert m["first_100_mean_abs_x"] < ONSET_THRESHOLD  # quiet at first
        assert m["motion_onset_step"] is not None
        assert 100 <= m["motion_onset_step"] <= 5000, m["motion_onset_step"]


@pytest.mark.slow
def test_off_diagonal_c_grows_while_self_coupling_stays_dominant(runs):
    for m in runs:
        off = m["c_offdiag_mean_abs"]
        assert off["after_onset"] > off["before_onset"]
        assert m["c_diag_mean"]["end"] > off["end"]
        assert m["c_self_coupling_dominant_fraction"] > 0.5


@pytest.mark.slow
def test_parameters_stay_bounded_and_active(runs):
    for m in runs:
        assert m["nonfinite_params"] == 0
        assert m["param_abs_max"]["C"] < 10 and m["param_abs_max"]["A"] < 10
        assert m["saturation_fraction_max"] < 0.05
        assert m["flip_fraction"] < 0.05
        assert m["mujoco_warnings"] == {}


@pytest.mark.slow
def test_centre_covers_an_ever_larger_region(runs):
    for m in runs:
        assert m["center_area_165000"] > 5 * m["center_area_10000"]
        areas = [g["area"] for g in m["center_area_growth"]]
        assert areas == sorted(areas)


@pytest.mark.slow
def test_snake_sits_up_often_and_jumps(runs):
    for m in runs:
        assert m["sit_up_count"] >= 100
    assert sum(m["jump_count"] >= 1 for m in runs) >= 4
