"""Onset, activity, chatter, liveness and MuJoCo resets against known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from homeokinesis.analysis import behaviour as B
from homeokinesis.analysis.metrics import (
    compute_metrics,
    flip_fraction,
    last_quiet_step,
    motion_onset_step,
    path_length,
)
from homeokinesis.analysis.stamper import onset_in, sustained_onset_in

from .conftest import MODEL_RESET_STEP, write_model_run


def speed(active: list[tuple[int, int]], n: int) -> np.ndarray:
    """(n, 1): 0.5 in the given [a, b) row ranges, 0.02 elsewhere."""
    x = np.full(n, 0.02)
    for a, b in active:
        x[a:b] = 0.5
    return x[:, None]


# --- the onset: activity that stays up ------------------------------------------------------


def test_a_quiet_dip_late_moves_the_last_quiet_step_but_not_the_onset():
    # window k holds the moving rows of k..k+99; it is active with at least 28 of them
    # (0.02 + 0.0048 n > 0.15): from k = 928 on, up to k = 2472 (28 rows before the dip
    # at 2500), and again from 2628 (28 rows after it ends at 2700)
    t = np.arange(6000)
    x = speed([(1000, 2500), (2700, 6000)], 6000)
    assert motion_onset_step(t, x) == 928  # 1 545 active windows: more than the stretch
    assert last_quiet_step(t, x) == 2628  # the old meaning: the end of the last quiet spell


def test_a_burst_shorter_than_the_stretch_is_no_onset():
    t = np.arange(6000)
    x = speed([(1000, 1500), (3000, 6000)], 6000)  # 545 active windows, then quiet
    assert motion_onset_step(t, x) == 2928
    assert last_quiet_step(t, x) == 2928


def test_the_stretch_may_end_with_the_run_and_a_quiet_end_has_none():
    t = np.arange(6000)
    assert motion_onset_step(t, speed([(5500, 6000)], 6000)) == 5428  # up to the end
    # quiet at the end: the old meaning has none, the first stretch still counts
    x = speed([(1000, 3000)], 6000)
    assert motion_onset_step(t, x) == 928
    assert last_quiet_step(t, x) is None
    assert motion_onset_step(t, speed([(1000, 1500)], 6000)) is None


def test_the_onset_is_never_after_the_last_quiet_step():
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = 5000
        cuts = np.sort(rng.choice(n, size=6, replace=False))
        x = speed([(int(a), int(b)) for a, b in cuts.reshape(-1, 2)], n)
        onset, quiet = motion_onset_step(np.arange(n), x), last_quiet_step(np.arange(n), x)
        if quiet is not None:
            assert onset is not None and onset <= quiet


def test_the_stretch_is_counted_in_steps_with_log_every():
    # log_every = 2: windows of 50 rows, a stretch of 500 windows (1 000 steps)
    steps = np.arange(0, 12000, 2)
    x = np.where((steps < 1000) | ((steps >= 1800) & (steps < 2800)), 0.02, 0.5)[:, None]
    # a window is active with 14 of its 50 rows moving; rows 500-899 move: windows
    # 464..886, 423 < 500, no onset there; rows from 1400 on: windows from 1364 (step 2728)
    assert motion_onset_step(steps, x, log_every=2) == 2728
    assert last_quiet_step(steps, x, log_every=2) == 2728


def test_onset_and_last_quiet_rows_of_masks():
    act = np.array([0, 1, 1, 0, 1, 1, 1, 0, 1, 1], bool)
    assert B.onset_row(act, 3) == 4
    assert B.onset_row(act, 2) == 1
    assert B.onset_row(act, 4) == 8  # the last run reaches the end
    assert B.last_quiet_row(act) == 8
    assert B.last_quiet_row(np.ones(4, bool)) == 0 and B.onset_row(np.ones(4, bool), 9) == 0
    assert B.last_quiet_row(act[:-2]) is None and B.onset_row(np.zeros(5, bool), 1) is None


def test_activity_shares_and_liveness():
    steps = np.arange(12000)
    active = np.zeros(12000 - 99, bool)
    active[:3000] = True
    got = B.activity_metrics(steps, active, 1)
    assert got["onset"] == 0 and got["last_quiet"] is None
    assert got["active_fraction"] == pytest.approx(3000 / len(active))
    assert got["end_active_fraction"] == 0.0 and got["dead"] is True
    active[-1] = True  # one active window in the last 5 000 steps: still moving
    got = B.activity_metrics(steps, active, 1)
    assert got["dead"] is False and got["end_active_fraction"] == pytest.approx(1 / 4901)
    assert B.activity_metrics(steps, np.zeros(0, bool), 1)["dead"] is None


# --- the stamper's rocking onset ---------------------------------------------------------------


def test_the_stamper_onset_rocks_for_the_stretch_its_last_quiet_step_to_the_move():
    amp = np.full(20000, 0.4)
    amp[:1500] = 0.02
    amp[6800:6900] = 0.05  # a calm dip
    window, stretch = 100, 1000
    assert sustained_onset_in(amp, 0, 19200, window, stretch) == 1500
    assert onset_in(amp, 0, 19200, window) == 6900  # the old meaning
    amp[2000:2100] = 0.05  # a dip 500 rows after the first rocking: that stretch is too short
    assert sustained_onset_in(amp, 0, 19200, window, stretch) == 2100
    assert sustained_onset_in(amp, 0, 50, window, stretch) is None  # shorter than a window
    amp[19000:] = 0.0
    assert sustained_onset_in(amp, 0, 20000, window, stretch) == 2100
    assert onset_in(amp, 0, 20000, window) is None


# --- chatter, flips and paths across resets --------------------------------------------------


def test_chatter_is_a_sign_change_with_a_jump_over_one():
    y = np.array([[0.4, 0.6], [-0.7, -0.3], [0.2, 0.1], [-0.9, 0.9]])
    # motor 0: 0.4 -> -0.7 (1.1, yes), -0.7 -> 0.2 (0.9, no), 0.2 -> -0.9 (1.1, yes);
    # motor 1: 0.6 -> -0.3 (0.9), -0.3 -> 0.1 (0.4), 0.1 -> 0.9 (no sign change)
    share, per = B.chatter(y)
    assert share == pytest.approx(2 / 6)
    assert per == pytest.approx([2 / 3, 0.0])
    assert B.chatter(np.array([[0.5], [-0.5]]))[0] == 0.0  # a jump of exactly 1 is none
    # the pair across a reset (rows 0 | 1-3), a chatter one, is left out
    share, per = B.chatter(y, np.array([0, 1, 1, 1]))
    assert share == pytest.approx(1 / 4) and per == pytest.approx([1 / 2, 0.0])
    assert math.isnan(B.chatter(y[:1])[0])


def test_flips_and_paths_leave_out_the_pairs_across_a_reset():
    y = np.array([[1.0, 1.0], [-1.0, -1.0], [1.0, 1.0], [1.0, 1.0]])
    assert flip_fraction(y) == pytest.approx(2 / 3)
    assert flip_fraction(y, np.array([0, 0, 1, 1])) == pytest.approx(1 / 2)
    xy = np.array([[0, 0], [3, 4], [0, 0], [0, 1], [np.nan, 0], [0, 2.0]])
    assert path_length(xy) == pytest.approx(5 + 5 + 1 + 1)
    # a reset between rows 1 and 2: that 5 m jump back is no path; the NaN row is skipped
    assert path_length(xy, np.array([0, 0, 1, 1, 1, 1])) == pytest.approx(5 + 1 + 1)


def test_windows_across_a_reset_do_not_count():
    a = np.ones(6)
    m = B.windowed_mean(a, 3, np.array([0, 0, 0, 1, 1, 1]))
    assert np.isnan(m[1:3]).all() and m[0] == 1.0 and m[3] == 1.0


def test_reset_rows_counts_and_the_rows_left_out():
    sig = {"step": np.arange(6), B.RESET_COLUMN: np.array([0, 0, 1, 1, 3, 3]), "a": np.arange(6)}
    assert B.reset_rows(sig).tolist() == [False, False, True, False, True, False]
    assert B.reset_metrics(sig) == {"mujoco_resets": 3, "mujoco_reset_first_step": 2}
    kept = B.without_resets(sig)
    assert kept["a"].tolist() == [0, 1, 3, 5] and kept[B.RESET_COLUMN].tolist() == [0, 0, 1, 3]
    assert B.segments(kept).tolist() == [0, 0, 1, 3]
    plain = {"step": np.arange(3)}
    assert B.reset_metrics(plain) == {"mujoco_resets": 0, "mujoco_reset_first_step": None}
    assert B.without_resets(plain) is plain and B.segments(plain) is None


# --- a model file's run with a MuJoCo reset ----------------------------------------------------


def test_a_model_run_counts_its_reset_and_leaves_it_out(model_run):
    m = compute_metrics(model_run)
    assert m["mujoco_resets"] == 1 and m["mujoco_reset_first_step"] == MODEL_RESET_STEP
    assert m["agents"]["body0"]["mujoco_resets"] == 1
    # joints move from step 1001 (window 977 on); the reset at 3000 breaks that stretch
    # after 1 924 active windows; they start again still and move from 4001 (window 3977)
    assert m["motion_onset_step"] == 977
    assert m["last_quiet_step"] == 3977
    assert m["active_fraction"] == pytest.approx((1924 + 3924) / 7900)
    assert m["end_active_fraction"] == pytest.approx(3924 / 4900)
    assert m["dead"] is False
    # the root walks 2.999 m, is put back, walks 4.998 m: the jump back is no path
    assert m["root_path_length"] == pytest.approx(2.999 + 4.998)
    assert m["root_displacement"] == pytest.approx(4.999)
    assert m["upside_down_fraction"] == pytest.approx(1000 / 7999)
    assert m["off_floor_fraction"] == pytest.approx(6999 / 7999)
    assert m["root_height"]["min"] == pytest.approx(0.05)
    # motor 0 jumps across zero in 100 pairs; the reset row's two are left out
    assert m["chatter_fraction"] == pytest.approx(100 / (2 * 7997))
    assert m["chatter_fraction_max"] == pytest.approx(100 / 7997)
    assert m["chatter_motor"] == "hip"
    assert m["flip_fraction"] == 0.0
    assert m["saturation_fraction_mean"] == 0.0


def test_without_the_reset_the_same_body_moves_from_977_to_the_end(tmp_path):
    m = compute_metrics(write_model_run(tmp_path / "run", reset_at=None))
    assert m["mujoco_resets"] == 0 and m["mujoco_reset_first_step"] is None
    assert m["motion_onset_step"] == m["last_quiet_step"] == 977
    assert m["root_path_length"] == pytest.approx(7.999)
    assert m["off_floor_fraction"] is None  # no lying height recorded
    assert m["chatter_motor"] == "hip"
    assert m["chatter_fraction"] == pytest.approx(100 / (2 * 7999))


def test_a_fixed_base_has_joint_metrics_but_no_posture(tmp_path):
    m = compute_metrics(write_model_run(tmp_path / "run", root_moves=False, lying=0.1))
    for key in ("root_height", "upside_down_fraction", "off_floor_fraction", "root_path_length"):
        assert m[key] is None, key
    assert m["motion_onset_step"] == 977 and m["joint_range_visited_mean"] is not None


def test_a_model_body_is_dead_only_when_its_joints_stop_moving_at_all():
    """A slow walker is alive: the model files' liveness is the joints' range of motion
    over the last DEAD_WINDOW_STEPS, not the 1.5 rad/s of an active window."""
    from homeokinesis.analysis.metrics import DEAD_MOTION, end_motion

    steps = np.arange(12_000)
    agent = {"characterization": {"joints": [{"qpos_column": "qpos7"}, {"qpos_column": "q8"}]}}
    slow = 0.2 * np.sin(steps * 0.01)  # 0.002 rad/s at most: never an active window
    still = np.where(steps < 6000, slow, 0.05)  # moves, then holds still for 6 000 steps
    sig = {"qpos7": slow, "q8": still}
    assert end_motion(agent, sig, steps) == pytest.approx(0.4, rel=1e-3)
    sig = {"qpos7": np.full(12_000, 0.3), "q8": still}
    assert end_motion(agent, sig, steps) == 0.0 < DEAD_MOTION
    assert end_motion({"characterization": {}}, sig, steps) is None
