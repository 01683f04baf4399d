"""Metrics against the known answers of the synthetic runs (see conftest.py)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from homeokinesis.analysis import metrics as M
from homeokinesis.analysis.logs import read_stream
from homeokinesis.analysis.metrics import (
    compute_metrics,
    convex_hull,
    episodes,
    hull_area,
    hull_area_growth,
    last_quiet_step,
    motion_onset_step,
    write_metrics,
)


@pytest.fixture
def snake(snake_run):
    return compute_metrics(snake_run)


def test_motion_onset_by_the_window_rule(snake):
    # window at k holds k - 900 moving rows (|x| 0.5) and the rest quiet (0.02):
    # 0.02 + 0.0048 (k - 900) > 0.15 first and for good at k = 928
    assert snake["motion_onset_step"] == 928
    assert snake["agents"]["snake0"]["motion_onset_step"] == 928
    # moving to the end: the old meaning gives the same step
    assert snake["last_quiet_step"] == 928
    assert snake["active_fraction"] == pytest.approx((11901 - 928) / 11901)
    assert snake["end_active_fraction"] == 1.0 and snake["dead"] is False


def test_motion_onset_edge_cases():
    # each case for the onset (activity up for ONSET_STRETCH_STEPS) and for the last quiet
    # step (the onset's old meaning): they agree where the motion lasts to the end
    t = np.arange(1000)
    for onset in (motion_onset_step, last_quiet_step):
        assert onset(t, np.full((1000, 2), 0.5)) == 0
        assert onset(t, np.full((1000, 2), 0.1)) is None
        assert onset(t[:50], np.full((50, 2), 0.5)) is None  # shorter than a window
        quiet_at_end = np.where(t < 999, 0.5, 0.0)[:, None]
        # the last window (rows 900..999) averages 0.495: still moving
        assert onset(t, quiet_at_end) == 0
        # moving for 500 steps, then still: no stretch of 1 000 steps, and a quiet end
        stops = np.where(t < 500, 0.5, 0.0)[:, None]
        assert onset(t, stops) is None
        # log_every = 2: window of 50 rows; moving from step 1000 (row 500) on
        steps = np.arange(0, 2000, 2)
        x = np.where(steps < 1000, 0.02, 0.5)[:, None]
        # window at row k holds k - 450 moving rows of 50: 0.02 + 0.48 (k - 450) / 50 > 0.15
        # first at k - 450 = 14, row 464, step 928
        assert onset(steps, x, log_every=2) == 928


def test_c_and_a_statistics_around_onset(snake):
    assert snake["c_diag_mean"]["before_onset"] == pytest.approx(0.1)
    assert snake["c_diag_mean"]["after_onset"] == pytest.approx((987 * 1.0 + 13 * 2.0) / 1000)
    assert snake["c_diag_mean"]["end"] == pytest.approx(2.0)
    end_off = (19 * 0.3 + 3.0) / 20
    assert snake["c_offdiag_mean_abs"]["before_onset"] == pytest.approx(0.01)
    assert snake["c_offdiag_mean_abs"]["after_onset"] == pytest.approx(
        (987 * 0.2 + 13 * end_off) / 1000
    )
    assert snake["c_offdiag_mean_abs"]["end"] == pytest.approx(end_off)
    for phase in ("before_onset", "after_onset", "end"):
        assert snake["a_offdiag_mean_abs"][phase] == pytest.approx(0.1)
    # rows 0-3 always dominated by C_ii; row 4 not in the 120 last rows of the 1107 after onset
    assert snake["c_self_coupling_dominant_fraction"] == pytest.approx((4 + 987 / 1107) / 5)


def test_param_health(snake):
    assert snake["nonfinite_params"] == 1
    assert snake["param_abs_max"] == {"C": 3.0, "A": 1.0}
    assert snake["E_median"] == 6000.0


def test_altitude_episodes(snake):
    assert snake["sit_up_count"] == 4
    assert snake["jump_count"] == 2
    assert snake["highest_segment_altitude_max"] == pytest.approx(0.7)
    assert snake["lowest_segment_altitude_max"] == pytest.approx(0.6)


def test_centre_track(snake):
    assert snake["center_path_length"] == pytest.approx(8.0)
    assert snake["center_area_covered"] == pytest.approx(4.0)
    assert snake["center_area_10000"] == pytest.approx(4.0)
    assert snake["center_area_165000"] is None
    assert [g["step"] for g in snake["center_area_growth"]] == [10000, 11999]


def test_saturation_and_flips(snake):
    assert snake["saturation_fraction"] == pytest.approx([0.25, 0.0, 0.0, 0.0, 0.1])
    assert snake["saturation_fraction_max"] == pytest.approx(0.25)
    assert snake["saturation_fraction_mean"] == pytest.approx(0.35 / 5)
    assert snake["flip_fraction"] == pytest.approx(6000 / 11999)


def test_chatter_of_the_snake(snake):
    # every motor value is 0.5 in size but motor 0's every 4th (1.0) and motor 4's every
    # 10th (0.995): a sign change jumps 1.0 (not over 1) unless one of those is in the pair.
    # Motor 0 changes sign at every pair: 2 999 + 3 000 pairs touch a 1.0; motor 4 up to
    # the pair into step 6000: 600 + 600 touch a 0.995; motors 1-3 never jump over 1
    assert snake["chatter_fraction"] == pytest.approx((5999 + 1200) / (5 * 11999))
    assert snake["chatter_fraction_max"] == pytest.approx(5999 / 11999)
    assert snake["chatter_motor"] == "joint0"
    assert snake["mujoco_resets"] == 0 and snake["mujoco_reset_first_step"] is None


def test_episode_rule():
    steps = np.arange(20)
    mask = np.zeros(20, bool)
    mask[2:5] = mask[6:8] = mask[10:20] = True
    assert episodes(mask, steps, min_steps=1) == [(2, 4), (6, 7), (10, 19)]
    assert episodes(mask, steps, min_steps=3) == [(2, 4), (10, 19)]
    # the 1-step gap at 5 is shorter than 2: merged; the 2-step gap at 8-9 is not
    assert episodes(mask, steps, min_steps=1, max_gap_steps=2) == [(2, 7), (10, 19)]
    assert episodes(np.zeros(5, bool), np.arange(5), min_steps=1) == []
    # log_every = 10: each row stands for 10 steps
    assert episodes(mask[:8], steps[:8] * 10, min_steps=30, log_every=10) == [(2, 4)]


def test_hull_of_square_and_growth():
    sq = np.array([[0, 0], [2, 0], [2, 2], [0, 2], [1, 1], [1, 0], [0, 0]], float)
    hull = convex_hull(sq)
    assert len(hull) == 4  # the centre, the edge midpoint and the duplicate are not vertices
    assert hull_area(sq) == pytest.approx(4.0)
    assert hull_area(np.array([[0, 0], [1, 1], [2, 2.0]])) == 0.0
    assert hull_area(np.array([[0, 0], [np.nan, 1], [1, 0], [0, 1.0]])) == pytest.approx(0.5)
    steps = np.arange(5)
    growth = hull_area_growth(steps, sq[:4], [1, 2, 3])
    assert [g["area"] for g in growth] == pytest.approx([0.0, 2.0, 4.0])


def assert_is_hull_of(hull: np.ndarray, points: np.ndarray) -> None:
    """What makes a polygon the convex hull of a point set: its vertices are distinct
    points of the set, it turns left at every vertex, and no point lies to the right of
    any edge. Each edge is then an edge of the hull, counter-clockwise, and distinct
    vertices go round it once."""
    assert len(hull) >= 3
    assert len({tuple(v) for v in hull}) == len(hull)  # once round, not twice
    assert {tuple(v) for v in hull} <= {tuple(q) for q in points}
    start, edge = hull, np.roll(hull, -1, axis=0) - hull
    after = np.roll(edge, -1, axis=0)
    assert (edge[:, 0] * after[:, 1] - edge[:, 1] * after[:, 0] > 0).all()
    rel = points[None, :, :] - start[:, None, :]  # (K, N, 2)
    side = edge[:, None, 0] * rel[..., 1] - edge[:, None, 1] * rel[..., 0]
    # rounding of a cross product of differences: a few eps x |p| x the points' extent
    tol = 64 * np.finfo(float).eps * np.abs(points).max() * np.ptp(points, axis=0).max()
    assert side.min() >= -tol


def test_hull_is_the_convex_hull_of_a_random_walk_and_a_cloud():
    rng = np.random.default_rng(1)
    walk = np.cumsum(rng.normal(size=(20000, 2)), axis=0)
    cloud = rng.uniform(-1, 1, size=(5000, 2))
    grid = np.array([[x, y] for x in range(5) for y in range(5)], float)  # collinear rows
    for pts in (walk, cloud, grid):
        hull = convex_hull(pts)
        assert_is_hull_of(hull, pts)
    assert len(convex_hull(grid)) == 4 and hull_area(grid) == 16.0


def test_entanglement_and_unknown_robot(multi_run):
    m = compute_metrics(multi_run)
    assert set(m["agents"]) == {"snake0", "snake1", "blob0"}
    assert m["entanglement"]["snake0-snake1"] == {
        # every meeting: the merged 300, 150, 100 + 190 (split by the 10-step gap), 200
        "contact_episodes": 5,
        "longest_contact_steps": 300,
        "episodes": 2,
        "total_steps": 500,
        "longest_steps": 300,
        "freed": 1,
        "contact_fraction": pytest.approx(935 / 3000),
    }
    blob = m["agents"]["blob0"]
    assert blob["robot"] == "mystery"
    assert "motion_onset_step" not in blob and "sit_up_count" not in blob
    assert blob["E_median"] == 2.0
    assert blob["param_abs_max"] == {"C": 1.0, "A": 1.0}
    assert 0 <= blob["flip_fraction"] <= 1
    assert m["agents"]["snake1"]["motion_onset_step"] == 928
    assert m["motion_onset_step"] == 928  # the first agent, copied to the top level


def test_write_metrics_is_plain_json_with_nulls(snake_run):
    m = write_metrics(snake_run)
    text = (snake_run / "metrics.json").read_text()
    assert "NaN" not in text
    loaded = json.loads(text)
    assert loaded == m
    assert loaded["center_area_165000"] is None
    assert loaded["thresholds"]["ONSET_THRESHOLD"] == M.ONSET_THRESHOLD


def test_flip_fraction_needs_log_every_1(snake_run):
    meta_path = snake_run / "meta.json"
    meta = json.loads(meta_path.read_text())
    meta["log_every"] = 2
    meta_path.write_text(json.dumps(meta))
    m = compute_metrics(snake_run)
    assert m["flip_fraction"] is None
    assert "log_every = 2" in m["flip_fraction_note"]
    assert m["chatter_fraction"] is None and "log_every = 2" in m["chatter_fraction_note"]
    assert not math.isnan(m["saturation_fraction_max"])


def test_agent_without_controller_params_or_meta_sizes(tmp_path):
    from .conftest import write_run

    t = np.arange(300, dtype=np.int64)
    signals = {"step": t, "bot/x0": np.ones(300), "bot/y0": np.full(300, 0.5)}
    params = {"step": t[::10], "other/C0_0": np.ones(30)}
    meta = {"agents": [{"prefix": "bot", "robot": "wheel"}], "log_every": 1}
    m = compute_metrics(write_run(tmp_path / "r", meta, signals, params, chunk_rows=100))
    assert (m["n_sensors"], m["n_motors"]) == (1, 1)  # counted from the columns
    assert m["param_abs_max"] == {"C": None, "A": None}
    assert m["E_median"] is None and m["flip_fraction"] == 0.0
    assert m["chatter_fraction"] == 0.0 and m["chatter_motor"] is None  # none to name


def test_joint_speed_of_angle_sensors_is_their_difference_scaled():
    # x = q / range sampled every dt: speed / top speed = |dx| range / (dt top)
    t = np.arange(200) * 0.01
    q = 0.5 * np.sin(3.0 * t)  # rad, speed 1.5 cos(3t) rad/s
    rng = 0.8
    x = (q / rng)[:, None]
    speed = M.joint_speed(x, rng / (0.01 * 6.0))
    assert speed[0, 0] == 0.0
    expected = np.abs(1.5 * np.cos(3.0 * t[1:] - 0.015)) / 6.0  # the mid-step speed
    assert np.max(np.abs(speed[1:, 0] - expected)) < 1e-4
    assert M.joint_speed(x, None) is x  # velocity sensors are that already


def test_the_onset_of_an_angle_sensing_snake_uses_its_joint_speed(tmp_path):
    import dataclasses

    from homeokinesis.config import replace_path
    from homeokinesis.run import rundir
    from homeokinesis.run.config import scenario

    cfg = replace_path(scenario("snake"), "body.sensors", "angle")
    cfg = dataclasses.replace(cfg, steps=1500, chunk_steps=500, checkpoint_every=1500)
    sim = rundir.create(cfg, tmp_path / "r")
    sim.run(cfg.steps)
    m = compute_metrics(tmp_path / "r")
    sig = read_stream(tmp_path / "r", "signals")
    x = np.column_stack([sig[f"snake0/x{i}"] for i in range(5)])
    scale = cfg.body.joint_range / (cfg.control_interval * cfg.body.max_speed)
    assert m["motion_onset_step"] == motion_onset_step(sig["step"], M.joint_speed(x, scale))


def _monotone_chain(points: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain on every finite point, without any filter: the reference."""
    p = np.unique(points[np.isfinite(points).all(axis=1)], axis=0)
    if len(p) < 3:
        return p

    def half(seq):
        chain: list = []
        for q in seq:
            while len(chain) >= 2:
                (ox, oy), (ax, ay) = chain[-2], chain[-1]
                if (ax - ox) * (q[1] - oy) - (ay - oy) * (q[0] - ox) > 0:
                    break
                chain.pop()
            chain.append(tuple(q))
        return chain

    lower, upper = half(p.tolist()), half(p.tolist()[::-1])
    return np.array(lower[:-1] + upper[:-1])


def test_the_hull_filter_keeps_every_vertex():
    rng = np.random.default_rng(7)
    clouds = [
        np.cumsum(rng.normal(size=(30_000, 2)), axis=0),  # a track
        rng.integers(-6, 6, size=(5_000, 2)).astype(float),  # a grid: collinear and repeated
        rng.normal(size=(3_000, 2)) * [100.0, 0.01],  # long and thin
        np.column_stack((np.arange(100.0), 2 * np.arange(100.0))),  # a segment
        np.ones((50, 2)),  # one point
    ]
    for pts in clouds:
        np.testing.assert_array_equal(convex_hull(pts), _monotone_chain(pts))
    assert len(convex_hull(np.ones((50, 2)))) == 1 and hull_area(np.ones((50, 2))) == 0.0


def test_read_columns_is_read_stream_from_memory(snake_run):
    from homeokinesis.analysis import cache
    from homeokinesis.errors import HomeokinesisError

    cache.clear()
    part = cache.read_columns(snake_run, "signals", ["snake0/x1", "step", "snake0/x1"])
    assert list(part) == ["step", "snake0/x1"]
    full = cache.read_columns(snake_run, "signals")
    ref = read_stream(snake_run, "signals")
    assert list(full) == list(ref)  # the file's order
    for name, values in ref.items():
        np.testing.assert_array_equal(full[name], values)
    assert np.array_equal(part["snake0/x1"], full["snake0/x1"])
    again = cache.read_columns(snake_run, "signals", ["snake0/y0"])
    assert again["snake0/y0"] is full["snake0/y0"]  # read once, shared
    assert not full["snake0/x1"].flags.writeable  # so no caller changes another's data
    with pytest.raises(HomeokinesisError, match="no column"):
        cache.read_columns(snake_run, "signals", ["snake0/nope"])


def test_metrics_are_the_same_from_the_cache_and_follow_a_changed_chunk(snake_run):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from homeokinesis.analysis import cache

    cache.clear()
    first = compute_metrics(snake_run)
    assert compute_metrics(snake_run) == first  # from memory
    cache.clear()
    assert compute_metrics(snake_run) == first  # from disk again
    assert first["sit_up_count"] == 4

    # rewrite the first chunk in place (same name): the altitudes lie flat in it, so only
    # the two sit-ups of the second chunk are left
    path = snake_run / "timeseries" / "signals-0000000000.parquet"
    table = pq.read_table(path)
    i = table.schema.get_field_index("snake0/altitude_max")
    flat = pa.array(np.full(table.num_rows, 0.1))
    pq.write_table(table.set_column(i, "snake0/altitude_max", flat), path)
    changed = compute_metrics(snake_run)
    assert changed["sit_up_count"] == 2
    cache.clear()
    assert compute_metrics(snake_run) == changed
