"""Runs of any MuJoCo model file: the CLI, the run directory, SHA-256, resume, sweep."""

import dataclasses
import json
import shutil
import tomllib
from pathlib import Path

import gymnasium
import imageio.v2 as imageio
import numpy as np
import pyarrow.parquet as pq
import pytest

from homeokinesis.cli import main
from homeokinesis.errors import ConfigError
from homeokinesis.robots.model_file import file_sha256
from homeokinesis.run import rundir
from homeokinesis.run.config import Event, build_config, scenario
from homeokinesis.run.runner import Simulation
from homeokinesis.storage.tomlfile import load_config_file
from homeokinesis.sweeps.sweep import run_seeds
from homeokinesis.watch.video import render_video

ASSETS = Path(gymnasium.__file__).parent / "envs" / "mujoco" / "assets"


def gym_model(name: str) -> str:
    return str(ASSETS / f"{name}.xml")


def small(path: str, **kw):
    base = dict(steps=400, chunk_steps=200, checkpoint_every=200)
    base.update(kw)
    return dataclasses.replace(scenario(path), **base)


def read_all(run_dir: Path, stream: str) -> dict[str, np.ndarray]:
    files = sorted((run_dir / "timeseries").glob(f"{stream}-*.parquet"))
    tables = [pq.read_table(f) for f in files]
    return {c: np.concatenate([t[c].to_numpy() for t in tables]) for c in tables[0].column_names}


@pytest.mark.parametrize(("name", "n"), [("ant", 8), ("half_cheetah", 6), ("swimmer", 2)])
def test_a_gymnasium_model_runs_without_warnings_and_stays_finite(name, n):
    sim = Simulation(small(gym_model(name), steps=300), None)
    assert (sim.agents[0].robot.n_motors, sim.agents[0].robot.n_sensors) == (n, n)
    sim.run(300)
    assert sim.mujoco_warnings() == {}
    for value in sim.agents[0].controller.params().values():
        assert np.isfinite(value).all()
    assert np.isfinite(sim.data.qpos).all()


def test_the_cli_writes_a_run_directory_for_a_model_file(tmp_path, capsys):
    path = gym_model("half_cheetah")
    out = tmp_path / "run"
    assert main(["run", path, "--steps", "300", "--out", str(out), "--quiet"]) == 0
    for name in ("config.toml", "model.xml", "meta.json", "metrics.json", "mujoco_warnings.json"):
        assert (out / name).is_file(), name
    cfg = tomllib.loads((out / "config.toml").read_text())
    assert cfg["body"]["robot"] == "model" and cfg["scenario"] == "model-half_cheetah"
    assert cfg["body"]["path"] == str(Path(path).resolve())
    assert cfg["body"]["sha256"] == file_sha256(path)
    assert cfg["body"]["sensors"] == "auto"
    assert "body0/bthigh" in (out / "model.xml").read_text()
    meta = json.loads((out / "meta.json").read_text())
    agent = meta["agents"][0]
    assert agent["robot"] == "model" and agent["channel_names"][0] == "bthigh"
    assert agent["sensor_names"][:2] == ["bthigh", "bshin"]  # their joint velocities
    assert [j["name"] for j in agent["characterization"]["joints"]][:2] == ["bthigh", "bshin"]
    assert "body0/root_x" in meta["signal_columns"]
    metrics = json.loads((out / "metrics.json").read_text())
    for key in (
        "motion_onset_step",
        "root_displacement",
        "root_path_length",
        "root_area_covered",
        "root_height",
        "upside_down_fraction",
        "joint_range_visited",
        "flip_fraction",
        "saturation_fraction",
        "mujoco_warnings",
    ):
        assert key in metrics, key
    assert metrics["mujoco_warnings"] == {} and metrics["nonfinite_params"] == 0
    assert set(metrics["joint_range_visited"]) == {
        "bthigh",
        "bshin",
        "bfoot",
        "fthigh",
        "fshin",
        "ffoot",
    }
    assert list((out / "plots").glob("*.svg"))
    assert "root_displacement" in capsys.readouterr().out


def test_same_seed_same_run_and_the_fused_path_gives_the_same_numbers(tmp_path):
    # the cheetah's wiring is linear (contiguous joints, ctrlrange [-1, 1]): fused steps;
    # the ant's actuators are not in joint order: separate steps
    for name in ("half_cheetah", "ant"):
        cfg = small(gym_model(name), steps=200)
        a = rundir.create(cfg, tmp_path / f"{name}-a")
        a.run(200)
        b = rundir.create(cfg, tmp_path / f"{name}-b")
        b.fuse = False
        b.run(200)
        sa, sb = read_all(a.run_dir, "signals"), read_all(b.run_dir, "signals")
        for k in sa:
            assert np.array_equal(sa[k], sb[k], equal_nan=True), (name, k)


def test_resume_of_a_model_run_equals_the_uninterrupted_one(tmp_path):
    full = rundir.create(small(gym_model("swimmer")), tmp_path / "full")
    full.run(400)
    part = rundir.create(small(gym_model("swimmer"), steps=200), tmp_path / "part")
    part.run(200)
    sim = rundir.resume(tmp_path / "part", steps=400)
    sim.run(400)
    x, y = read_all(tmp_path / "full", "signals"), read_all(tmp_path / "part", "signals")
    for k in x:
        assert np.array_equal(x[k], y[k], equal_nan=True), k


def test_a_changed_model_file_is_refused_on_resume_and_rerun(tmp_path):
    path = tmp_path / "swimmer.xml"
    shutil.copy(gym_model("swimmer"), path)
    out = tmp_path / "r"
    rundir.create(small(str(path), steps=200), out).run(200)
    path.write_text(path.read_text().replace('gear="150.0"', 'gear="100.0"'))
    with pytest.raises(ConfigError, match=r"swimmer\.xml has changed since this run was set up"):
        rundir.resume(out, steps=400)
    file = load_config_file(out / "config.toml")
    with pytest.raises(ConfigError, match="has changed"):
        build_config(str(path), file=file)
    assert main(["resume", str(out), "--steps", "400", "--quiet"]) == 2
    # a new run of the changed file records its new SHA-256
    assert scenario(str(path)).body.sha256 == file_sha256(path)


def test_a_model_files_own_settings_apply_to_that_file_only(tmp_path, monkeypatch):
    from homeokinesis.robots import model_file

    path = tmp_path / "swimmer.xml"
    shutil.copy(gym_model("swimmer"), path)
    monkeypatch.setitem(
        model_file.MODEL_DEFAULTS, file_sha256(path), ("swimmer", {"model.motor_scale": 0.5})
    )
    assert scenario(str(path)).body.motor_scale == 0.5
    assert build_config(str(path), settings=[("model.motor_scale", "0.8")]).body.motor_scale == 0.8
    path.write_text(path.read_text() + "\n")  # another file: not the same SHA-256
    assert scenario(str(path)).body.motor_scale == 1.0


def test_list_model_prints_the_wiring(capsys):
    assert main(["list", "--model", gym_model("ant")]) == 0
    out = capsys.readouterr().out
    assert "motors (8," in out and "sensors (8," in out
    motor = next(line for line in out.splitlines() if line.strip().startswith("y0 "))
    # a torque motor, its torque the ctrlrange's or the body's weight on its lever
    assert "hip_4" in motor and "torque" in motor and "joint" in motor
    assert "body weight x lever" in motor
    sensor = next(line for line in out.splitlines() if line.strip().startswith("x0 "))
    assert "joint_velocity" in sensor and "qdot / 10 rad/s" in sensor
    assert "free-floating" in out
    assert "why: model files start the paper rule with " in out and "error_scaling = 'log'," in out
    # what DEP brings, and where the user's setting replaced it
    assert main(["list", "--model", gym_model("ant"), "--rule", "dep"]) == 0
    why = capsys.readouterr().out.splitlines()[-1]
    assert "rule dep brings body.sensors = 'position', " in why and "set to" not in why
    args = ["--rule", "dep", "--set", "controller.timedist=3", "--set", "body.sensors=velocity"]
    assert main(["list", "--model", gym_model("ant"), *args]) == 0
    why = capsys.readouterr().out.splitlines()[-1]
    assert "body.sensors = 'position' (set to 'velocity')" in why
    assert "controller.timedist = 2.0 (set to 3.0)" in why


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["run", "missing.xml"], "missing.xml does not exist"),
        (["run", "{asset}", "--set", "model.sensors=nose"], "choose one of: 'auto', 'velocity'"),
        (["run", "{asset}", "--set", 'model.sensors=["nose"]'], "has no sensor 'nose'"),
        (["list", "--model", "{readme}"], r"expected a \.xml file"),
        (["run", "snak"], "or the path of a MuJoCo model file"),
    ],
)
def test_bad_input_on_the_command_line_is_one_error_line(tmp_path, capsys, args, match):
    readme = tmp_path / "README.md"
    readme.write_text("not a model")
    argv = [a.format(asset=gym_model("ant"), readme=readme) for a in args]
    assert main([*argv, "--steps", "5"] if argv[0] == "run" else argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith("homeokinesis: error:")
    assert __import__("re").search(match, err), err


def test_move_body_needs_a_free_floating_model(tmp_path):
    move = Event(step=100, kind="move_body", agent="body0", pos=(2.0, 3.0), yaw=1.0)
    with pytest.raises(ConfigError, match="is not free-floating .* rootx"):
        dataclasses.replace(scenario(gym_model("half_cheetah")), events=(move,))
    cfg = dataclasses.replace(small(gym_model("ant"), steps=101), events=(move,))
    sim = Simulation(cfg, None)
    sim.run(101)
    root = sim.data.xpos[sim.agents[0].robot.root_body_id]
    assert np.hypot(root[0] - 2.0, root[1] - 3.0) < 0.2  # placed there, then one step


def test_sweep_and_video_take_a_model_file(tmp_path, capsys):
    path = gym_model("swimmer")
    results = run_seeds(path, [0, 1], tmp_path / "s", steps=200, workers=1)
    assert [r["mujoco_warnings"] for r in results] == [{}, {}]
    assert (
        main(
            [
                "sweep",
                path,
                "--seeds",
                "0",
                "--steps",
                "200",
                "--workers",
                "1",
                "--out",
                str(tmp_path / "cli"),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert out.splitlines()[0].startswith("seed | onset | displacement")
    video = render_video(
        tmp_path / "s" / "seed0", seconds=1.0, speed=1.0, fps=5, width=64, height=48
    )
    frames = [np.asarray(f) for f in imageio.get_reader(video)]
    assert len(frames) == 5 and frames[-1].std() > 1.0


def test_a_checkpoint_from_before_the_new_settings_still_agrees_with_its_config():
    """Settings added later (the floor's contact, the model wiring by actuator kind) are
    not differences when the checkpoint predates them and the config has them at the
    value the older runs behaved as; any other missing setting still is one."""
    from homeokinesis.config import from_mapping
    from homeokinesis.run.checkpoints import config_differences, config_mapping
    from homeokinesis.run.config import RunConfig, upgrade_run_mapping

    cfg = build_config(gym_model("hopper"))
    old = config_mapping(cfg)
    del old["world"]["floor_timeconst"]
    for key in ("motors", "amplitude", "torque_servo", "keyframe"):
        del old["body"][key]
    # what a config.toml of that older run reads as today: its own wiring kept
    now = from_mapping(RunConfig, upgrade_run_mapping(old))
    assert now.body.motors == "ctrlrange" and now.body.keyframe == "none"
    assert config_differences(now, {"config": old, "step": 10}) == []
    del old["body"]["root"]  # the root's choice changed: not the same run's logs
    assert [d[0] for d in config_differences(now, {"config": old, "step": 10})] == ["body.root"]
