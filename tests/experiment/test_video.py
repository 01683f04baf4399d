"""Videos are rendered offscreen from the logged states."""

import dataclasses
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import imageio.v2 as imageio
import mujoco
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from homeokinesis.analysis.report import render_report
from homeokinesis.cli import main
from homeokinesis.controllers import RULES
from homeokinesis.errors import HomeokinesisError
from homeokinesis.run import rundir
from homeokinesis.run.config import build_config, scenario
from homeokinesis.run.runner import Simulation
from homeokinesis.watch.clips import Clip, plan_clips, video_path, write_video
from homeokinesis.watch.video import (
    FollowCamera,
    FrameRenderer,
    agent_roots,
    render_video,
    smooth_both_ways,
    strip_height,
)

FAR = 100.0  # m: where the snake is late in a long run (it reaches 100 m by step 60 000)


@pytest.fixture(scope="module")
def snake_run(tmp_path_factory):
    cfg = dataclasses.replace(scenario("snake"), steps=300, chunk_steps=100, checkpoint_every=300)
    out = tmp_path_factory.mktemp("video") / "snake"
    rundir.create(cfg, out).run(cfg.steps)
    return out


def moved(run, dst, dx):
    """A copy of ``run`` whose free joints' logged x is shifted by ``dx`` m."""
    shutil.copytree(run, dst)
    sim = Simulation(rundir.read_config(dst), None)
    m = sim.model
    cols = [f"qpos{m.jnt_qposadr[j]}" for j in range(m.njnt) if m.jnt_type[j] == 0]
    for path in (dst / "timeseries").glob("signals-*.parquet"):
        table = pq.read_table(path)
        for c in cols:
            i = table.column_names.index(c)
            table = table.set_column(i, c, pa.array(table.column(c).to_numpy() + dx))
        pq.write_table(table, path)
    # the logs are edited on purpose: drop the manifest that would (rightly) flag them
    (dst / "manifest.json").unlink(missing_ok=True)
    return dst


def frames(path):
    return [np.asarray(f) for f in imageio.get_reader(path)]


def test_video_from_logged_states(snake_run, tmp_path):
    path = render_video(
        snake_run, out=tmp_path / "v.mp4", seconds=2.8, speed=2.0, fps=5, width=96, height=64
    )
    video = frames(path)
    assert len(video) == 7  # 2.8 s simulated at 2x: 1.4 s of video
    assert video[0].shape == (64, 96, 3)
    assert video[0].std() > 1.0  # not a blank image


@pytest.mark.parametrize("name", ["snake", "stamper"])
@pytest.mark.parametrize("rule", sorted(RULES))
def test_a_video_renders_for_every_rule_on_every_robot(name, rule, tmp_path):
    cfg = build_config(name, settings=[("controller.rule", rule)])
    cfg = dataclasses.replace(cfg, steps=200, chunk_steps=100, checkpoint_every=200)
    sim = rundir.create(cfg, tmp_path / "r")
    sim.run(cfg.steps)
    path = render_video(tmp_path / "r", seconds=1.0, speed=1.0, fps=5, width=64, height=48)
    video = frames(path)
    assert len(video) == 5 and video[-1].std() > 1.0


def picture(cfg, qpos, *, width=160, height=120, hide=()):
    """(colour (h, w, 3), segmentation (h, w, 2): geom id, object type) of one state."""
    sim = Simulation(cfg, None)
    model, data = sim.model, sim.data
    for g in hide:
        model.geom_rgba[g, 3] = 0.0
    view = FollowCamera(
        model,
        agent_roots(model, [a.prefix for a in cfg.agents]),
        distance=cfg.world.camera_distance,
        elevation=cfg.world.camera_elevation,
        azimuth=cfg.world.camera_azimuth,
        aspect=width / height,
    )
    lookat, distance = view.path(data, qpos[None], frame_dt=0.04)
    with FrameRenderer(model, data, width=width, height=height, view=view) as r:
        r.fit_scenery(distance, lookat)
        colour = r.render(qpos, lookat[0], distance[0], out=np.empty((height, width, 3), np.uint8))
        r.renderer.enable_segmentation_rendering()
        seg = r.renderer.render()
    return colour, seg, model, distance[0]


def robot_geoms(model, prefix):
    return [g for g in range(model.ngeom) if model.geom(g).name.startswith(f"{prefix}/")] or [
        g for g in range(model.ngeom) if model.geom_bodyid[g] > 0
    ]


def test_far_away_the_robot_is_in_the_middle_on_a_shadowed_checker_floor():
    cfg = scenario("snake")
    sim = Simulation(cfg, None)
    qpos = sim.data.qpos.copy()
    qpos[0] += FAR  # the snake's free joint
    qpos[2] += 0.5  # in the air, so that its shadow is not hidden below it
    colour, seg, model, _ = picture(cfg, qpos)
    h, w = seg.shape[:2]
    is_geom = seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM
    snake = robot_geoms(model, "snake0")
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    on_robot = is_geom & np.isin(seg[..., 0], snake)
    on_floor = is_geom & (seg[..., 0] == floor)
    assert on_robot.sum() > 100
    rows, cols = np.nonzero(on_robot)
    assert abs(rows.mean() - h / 2) < 0.15 * h and abs(cols.mean() - w / 2) < 0.15 * w
    # the floor fills the picture around the robot, with its checker texture
    assert on_floor.sum() > 0.8 * (~on_robot).sum()
    floor_grey = colour[on_floor].mean(1)
    assert floor_grey.mean() > 40  # lit, not the dark bottom of the skybox
    assert np.percentile(floor_grey, 90) - np.percentile(floor_grey, 10) > 15
    # and the robot casts a shadow on it
    bare, bare_seg, _, _ = picture(cfg, qpos, hide=snake)
    both = on_floor & (bare_seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM) & (bare_seg[..., 0] == floor)
    darker = colour[both].astype(int).sum(1) < bare[both].astype(int).sum(1) - 30
    assert darker.sum() > 30


def test_two_agents_far_apart_are_both_in_view():
    cfg = scenario("snake-cage")
    sim = Simulation(cfg, None)
    qpos = sim.data.qpos.copy()
    frees = [sim.model.jnt_qposadr[j] for j in range(sim.model.njnt) if sim.model.jnt_type[j] == 0]
    qpos[frees[1]] += 12.0  # the second snake 12 m away along x
    _, seg, model, distance = picture(cfg, qpos)
    assert distance > cfg.world.camera_distance  # backed away to fit them both
    is_geom = seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM
    for prefix in ("snake0", "snake1"):
        mine = is_geom & np.isin(seg[..., 0], robot_geoms(model, prefix))
        assert mine.sum() > 20, prefix
        rows, cols = np.nonzero(mine)  # wholly inside the picture
        assert rows.min() > 0 and cols.min() > 0
        assert rows.max() < seg.shape[0] - 1 and cols.max() < seg.shape[1] - 1


def test_a_late_video_shows_the_robot_and_the_floor(snake_run, tmp_path):
    far = moved(snake_run, tmp_path / "far", FAR)
    kw = {"seconds": 1.0, "speed": 1.0, "fps": 2, "width": 96, "height": 64, "start": 100}
    last = frames(render_video(far, out=tmp_path / "far.mp4", **kw))[-1].astype(int)
    near = frames(render_video(snake_run, out=tmp_path / "near.mp4", **kw))[-1].astype(int)
    # the camera and the scenery follow: 100 m away looks as it did near the origin
    assert np.abs(last - near).mean() < 12
    centre = last[20:44, 32:64]
    green = (centre[..., 1] > centre[..., 0] + 30) & (centre[..., 1] > centre[..., 2] + 30)
    assert green.sum() > 10  # the snake is in the middle
    assert last[40:].mean() > 40  # floor below it, not the dark skybox


def test_the_overlay_writes_step_time_and_sensor_traces(snake_run, tmp_path):
    kw = {"seconds": 1.0, "speed": 1.0, "fps": 2, "width": 160, "height": 120, "start": 100}
    plain = frames(render_video(snake_run, out=tmp_path / "plain.mp4", label=False, **kw))
    over = frames(render_video(snake_run, out=tmp_path / "over.mp4", overlay=True, **kw))
    strip = strip_height(120)
    assert strip % 8 == 0 and strip >= 32
    assert len(over) == len(plain) == 2
    assert over[0].shape == (120 + strip, 160, 3)
    a, b = plain[-1].astype(int), over[-1][:120].astype(int)
    assert np.abs(a[:15, :60] - b[:15, :60]).mean() > 10  # the label, top left
    assert np.abs(a[60:, 80:] - b[60:, 80:]).mean() < 4  # the rest of the picture as it was
    traces = over[-1][120:].astype(int)
    assert traces.std() > 10  # coloured lines on the dark strip
    assert np.abs(over[0][120:].astype(int) - traces).mean() > 1  # the window moves


def test_smoothing_both_ways_has_no_lag():
    t = np.linspace(0, 10, 501)[:, None]
    ramp = smooth_both_ways(2.0 * t, alpha=0.1)
    np.testing.assert_allclose(ramp[100:-100], 2.0 * t[100:-100], atol=1e-4)
    step = smooth_both_ways((t > 5).astype(float), alpha=0.2)
    assert np.all(np.diff(step[:, 0]) >= 0) and abs(step[250, 0] - 0.5) < 0.1
    np.testing.assert_array_equal(smooth_both_ways(t, alpha=1.0), t)


SMALL = {"fps": 20, "width": 96, "height": 64}


def test_clips_at_the_documented_moments_joined_where_they_overlap():
    moments = [("start", 0, 0.0), ("onset", 450, 0.25), ("middle", 100_000, 0.5)]
    moments += [("end", 200_000, 1.0), ("set_param eps_c at step 150000", 150_000, 0.25)]
    clips = plan_clips(moments, last_step=199_999, clip_steps=1000, max_steps=12_000)
    assert clips == [
        Clip(("start", "onset"), 0, 1200),  # the onset's clip starts 250 steps before it
        Clip(("middle",), 99_500, 100_500),
        Clip(("set_param eps_c at step 150000",), 149_750, 150_750),
        Clip(("end",), 199_000, 200_000),
    ]
    # too many events for the budget: the clips shrink, then events are thinned evenly
    many = moments[:4] + [(f"ev{k}", 10_000 * k, 0.25) for k in range(1, 16)]
    clips = plan_clips(many, last_step=199_999, clip_steps=1000, max_steps=1400, min_clip_steps=200)
    assert sum(c.last - c.first for c in clips) <= 1400
    names = [m for c in clips for m in c.moments]
    assert names[:2] == ["start", "onset"] and {"middle", "end"} <= set(names)
    events = [int(n[2:]) for n in names if n.startswith("ev")]
    assert events == [1, 8, 15]  # the first, the middle and the last of 15
    # a short run: one clip holding every moment
    [one] = plan_clips(moments[:4], last_step=299, clip_steps=1000, max_steps=12_000)
    assert one == Clip(("start", "onset", "middle", "end"), 0, 300)


def test_the_default_video_shows_the_whole_run_and_records_what(snake_run, tmp_path):
    path = render_video(snake_run, out=tmp_path / "v.mp4", clip_seconds=0.5, **SMALL)
    record = json.loads((tmp_path / "v.mp4.json").read_text())
    assert record["video"] == "v.mp4"
    assert [(c["moments"], c["first_step"], c["last_step"]) for c in record["clips"]] == [
        (["start"], 0, 50),
        (["middle"], 125, 175),
        (["end"], 250, 300),
    ]
    video = frames(path)
    assert len(video) == record["frames"] == 15  # 0.5 s at 2x and 20 fps: 5 a clip
    assert record["shows"].startswith("It shows the run in 3 clips: start (steps 0-50")
    # the label names the clip: the frames of the start and the end differ there
    assert np.abs(video[0][:12].astype(int) - video[-1][:12].astype(int)).mean() > 3


def digest(path):
    return [hashlib.sha256(f.tobytes()).hexdigest() for f in frames(path)]


@pytest.mark.slow  # two fresh interpreters load MuJoCo and the run: 5-16 s here
def test_the_video_is_the_same_whatever_the_worker_count(snake_run, tmp_path):
    kw = {"clip_seconds": 1.0, "overlay": True, **SMALL}
    one = render_video(snake_run, out=tmp_path / "one.mp4", workers=1, **kw)
    two = render_video(snake_run, out=tmp_path / "two.mp4", workers=2, **kw)
    assert len(digest(one)) == 30
    assert digest(one) == digest(two)
    assert one.read_bytes() == two.read_bytes()


def test_a_new_video_never_takes_an_existing_ones_place(tmp_path):
    assert video_path(tmp_path) == tmp_path / "video.mp4"
    (tmp_path / "video.mp4").write_bytes(b"old")
    assert video_path(tmp_path) == tmp_path / "video-2.mp4"
    (tmp_path / "video-2.mp4").write_bytes(b"old")
    assert video_path(tmp_path) == tmp_path / "video-3.mp4"
    assert video_path(tmp_path, overwrite=True) == tmp_path / "video.mp4"
    with pytest.raises(HomeokinesisError, match="exists; --overwrite replaces it"):
        video_path(tmp_path, tmp_path / "video-2.mp4")
    assert video_path(tmp_path, tmp_path / "video-2.mp4", overwrite=True).name == "video-2.mp4"
    with pytest.raises(HomeokinesisError, match="an .mp4 file"):
        video_path(tmp_path, tmp_path / "clip.avi")


def test_a_failure_mid_render_leaves_the_old_video_and_no_temporary_file(tmp_path):
    out = tmp_path / "video.mp4"
    write_video(out, [np.zeros((16, 16, 3), np.uint8)] * 3, fps=5, record={"shows": "old"})
    before = out.read_bytes(), (tmp_path / "video.mp4.json").read_text()

    def failing():
        for k in range(10):
            if k == 4:
                raise KeyboardInterrupt
            yield np.full((16, 16, 3), 200, np.uint8)

    with pytest.raises(KeyboardInterrupt):
        write_video(out, failing(), fps=5, record={"shows": "new"})
    assert (out.read_bytes(), (tmp_path / "video.mp4.json").read_text()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["video.mp4", "video.mp4.json"]
    # a temporary folder left by a process that is gone (SIGKILL) goes with the next one
    stale = tmp_path / ".video.mp4.999999999.part"
    stale.mkdir()
    (stale / "video.mp4").write_bytes(b"half")
    write_video(out, [np.zeros((16, 16, 3), np.uint8)] * 2, fps=5)
    assert not stale.exists() and len(frames(out)) == 2


def test_ctrl_c_during_a_render_keeps_the_video_there(snake_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(snake_run, run)
    args = ["--seconds", "1", "--speed", "1", "--fps", "10", "--width", "96", "--height", "64"]
    assert main(["video", str(run), *args]) == 0
    before = (run / "video.mp4").read_bytes()
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2] / "src")}
    # slow motion: 3 s of the run (all 300 steps) as 12 s of video, 300 frames, so the
    # render is still going when the signal comes even on a busy machine
    long = ["--seconds", "3", "--speed", "0.25", "--fps", "25", "--width", "320", "--height", "240"]
    long += ["--workers", "2", "--quiet"]  # the workers are stopped too
    proc = subprocess.Popen(
        [sys.executable, "-m", "homeokinesis.cli", "video", str(run), "--overwrite", *long],
        env=env,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while not list(run.glob(".video.mp4.*.part/video.mp4")) and time.monotonic() < deadline:
        time.sleep(0.05)  # until the encoder has started on the new video
    assert proc.poll() is None, proc.stderr.read()
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1].startswith("homeokinesis: stopped")
    assert (run / "video.mp4").read_bytes() == before
    assert not list(run.glob(".*.part"))


def test_the_video_command_keeps_a_video_and_the_report_says_what_it_shows(snake_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(snake_run, run)
    args = ["--seconds", "1", "--speed", "1", "--fps", "5", "--width", "64", "--height", "48"]
    assert main(["video", str(run), *args]) == 0
    first = (run / "video.mp4").read_bytes()
    assert main(["video", str(run), "--start", "100", *args]) == 0
    assert (run / "video.mp4").read_bytes() == first  # kept
    assert len(frames(run / "video-2.mp4")) == 5
    assert main(["video", str(run), "--out", str(run / "video.mp4"), *args]) == 2  # refused
    assert main(["video", str(run), "--start", "100", "--overwrite", *args]) == 0
    assert (run / "video.mp4").read_bytes() != first
    page = render_report(run)
    assert "It shows steps 100-200, 1-2 s of the run, at 1x speed (1 s of video)." in page


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--speed", "0"], "video speed must be positive, got 0.0"),
        (["--start", "-5"], "video start must be at least 0, got -5"),
        (["--workers", "0"], "video workers must be at least 1, got 0"),
        (["--start", "99999"], "no logged steps from step 99999 on (the log ends at 299)"),
        (["--out", "x.avi"], "a video is an .mp4 file"),
    ],
)
def test_bad_video_settings_are_refused_in_one_line(snake_run, args, message, capsys):
    assert main(["video", str(snake_run), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err
    assert not list(snake_run.glob("*.mp4"))
