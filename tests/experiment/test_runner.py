"""The runner: determinism, resume, killed runs, events, run directories."""

import copy
import dataclasses
import json
import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import pyarrow.parquet as pq
import pytest

from homeokinesis.analysis.logs import read_stream
from homeokinesis.config import from_mapping
from homeokinesis.errors import ConfigError
from homeokinesis.run import rundir
from homeokinesis.run.checkpoints import latest_checkpoint
from homeokinesis.run.config import Event, Placement, RunConfig, scenario
from homeokinesis.run.runner import Simulation
from homeokinesis.storage.files import ZSTD_MAGIC, load_pickle
from homeokinesis.storage.tomlfile import load_config_file
from homeokinesis.worlds.arena import Obstacle


def small(name="snake", **kw):
    base = dict(steps=1200, chunk_steps=300, checkpoint_every=600, param_log_every=10)
    base.update(kw)
    return dataclasses.replace(scenario(name), **base)


def read_all(run_dir: Path, stream: str) -> dict[str, np.ndarray]:
    files = sorted((run_dir / "timeseries").glob(f"{stream}-*.parquet"))
    tables = [pq.read_table(f) for f in files]
    return {c: np.concatenate([t[c].to_numpy() for t in tables]) for c in tables[0].column_names}


def run_to_end(cfg: RunConfig, out: Path) -> Simulation:
    sim = rundir.create(cfg, out)
    sim.run(cfg.steps)
    return sim


def test_control_interval_must_be_a_multiple_of_the_time_step():
    with pytest.raises(ConfigError, match="integer multiple"):
        dataclasses.replace(scenario("snake"), control_interval=0.005 * 1.5)


def test_same_seed_same_run_bit_for_bit(tmp_path):
    a = read_all(run_to_end(small(), tmp_path / "a").run_dir, "signals")
    b = read_all(run_to_end(small(), tmp_path / "b").run_dir, "signals")
    c = read_all(run_to_end(small(seed=1), tmp_path / "c").run_dir, "signals")
    assert a.keys() == b.keys()
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=True), k
    assert not np.array_equal(a["snake0/y0"], c["snake0/y0"])


def test_resume_equals_the_uninterrupted_run(tmp_path):
    full = run_to_end(small(), tmp_path / "full")
    part = run_to_end(small(steps=600), tmp_path / "part")
    assert latest_checkpoint(part.run_dir).name == "step-0000000600"
    sim = rundir.resume(part.run_dir, steps=1200)
    assert sim.step == 600
    sim.run(1200)
    for stream in ("signals", "params"):
        x, y = read_all(full.run_dir, stream), read_all(part.run_dir, stream)
        for k in x:
            assert np.array_equal(x[k], y[k], equal_nan=True), (stream, k)
    for name in ("C", "A", "h", "b"):
        assert np.array_equal(
            getattr(full.agents[0].controller, name), getattr(sim.agents[0].controller, name)
        )


def test_checkpoints_hold_mjdata_compressed_and_plain_pickles_still_load(tmp_path):
    part = run_to_end(small(steps=600), tmp_path / "part")
    pkl = latest_checkpoint(part.run_dir) / "mjdata.pkl"
    assert pkl.read_bytes()[:4] == ZSTD_MAGIC
    assert pkl.stat().st_size < 200_000  # 1.57 MB as a plain pickle
    plain = tmp_path / "plain.pkl"  # as earlier versions wrote it
    plain.write_bytes(pickle.dumps(part.world.data))
    model = part.world.model
    for data in (load_pickle(pkl), load_pickle(plain)):
        live = copy.deepcopy(part.world.data)
        for _ in range(3):  # the same state, and the same next steps
            for field in ("time", "qpos", "qvel", "act", "qacc_warmstart", "ctrl", "sensordata"):
                assert np.array_equal(getattr(data, field), getattr(live, field)), field
            mujoco.mj_step(model, data)
            mujoco.mj_step(model, live)
    assert live.time > part.world.data.time


def test_resume_from_a_middle_checkpoint_rewrites_later_chunks(tmp_path):
    full = run_to_end(small(), tmp_path / "full")
    reference = read_all(full.run_dir, "signals")
    # pretend the run was killed after 1200 steps but only the step-600 checkpoint survived
    for ck in (full.run_dir / "checkpoints").glob("step-*"):
        if ck.name != "step-0000000600":
            for f in ck.iterdir():
                f.unlink()
            ck.rmdir()
    sim = rundir.resume(full.run_dir)
    sim.run(1200)
    again = read_all(full.run_dir, "signals")
    for k in reference:
        assert np.array_equal(reference[k], again[k], equal_nan=True), k


def test_run_directory_records_everything(tmp_path):
    sim = run_to_end(small(), tmp_path / "r")
    d = sim.run_dir
    cfg = from_mapping(RunConfig, load_config_file(d / "config.toml"))
    assert cfg == small()
    model = mujoco.MjModel.from_xml_string((d / "model.xml").read_text())
    assert model.nq == sim.model.nq
    meta = json.loads((d / "meta.json").read_text())
    for key in ("homeokinesis", "mujoco", "numpy", "python", "git_revision", "agents"):
        assert key in meta
    assert meta["mujoco"] == mujoco.__version__
    sig = read_all(d, "signals")
    assert np.array_equal(sig["step"], np.arange(1200))
    assert sig["step"].dtype == np.int64
    assert set(meta["signal_columns"]) == set(sig)
    # the derived observables equal those computed from the segment centres
    z = np.stack([sig[f"snake0/seg{i}_z"] for i in range(6)], axis=1)
    assert np.array_equal(sig["snake0/altitude_max"], z.max(axis=1))
    assert np.allclose(sig["snake0/center_z"], z.mean(axis=1))
    par = read_all(d, "params")
    assert np.array_equal(par["step"], np.arange(0, 1200, 10))
    assert sim.mujoco_warnings() == {}, "MuJoCo warned during the run"
    assert json.loads((d / "mujoco_warnings.json").read_text()) == {}


def test_logged_sensors_and_motors_are_the_controllers(tmp_path):
    cfg = small(steps=300, chunk_steps=300, checkpoint_every=300)
    cfg = dataclasses.replace(
        cfg,
        wiring=dataclasses.replace(
            cfg.wiring, sensor_noise=dataclasses.replace(cfg.wiring.sensor_noise, kind="none")
        ),
    )
    sim = run_to_end(cfg, tmp_path / "r")
    sig = read_all(sim.run_dir, "signals")
    # with no noise, y_t = tanh(C x_t + h) with the parameters before learning at t+1;
    # check the last step against the controller's final state
    ctrl = sim.agents[0].controller
    x_last = np.array([sig[f"snake0/x{i}"][-1] for i in range(5)])
    y_last = np.array([sig[f"snake0/y{i}"][-1] for i in range(5)])
    np.testing.assert_allclose(y_last, np.tanh(ctrl.C @ x_last + ctrl.h), rtol=1e-12)


def test_events_move_set_and_obstacles(tmp_path):
    events = (
        Event(step=100, kind="move_body", agent="snake0", pos=(4.0, 5.0), yaw=1.0),
        Event(step=150, kind="set_param", target="eps_c", value=0.0),
        Event(
            step=200, kind="add_obstacle", target="box", pos=(4.0, 5.0, 0.5), size=(0.2, 0.2, 0.5)
        ),
        Event(step=250, kind="remove_obstacle", target="box"),
    )
    cfg = small(steps=300, chunk_steps=300, checkpoint_every=300, events=events)
    sim = rundir.create(cfg, tmp_path / "r")
    g = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, "box")
    assert sim.model.geom_contype[g] == 0  # hidden until added
    sim.run(101)
    centre = sim.data.xpos[sim.agents[0].robot.segment_body_ids].mean(axis=0)
    assert np.allclose(centre[:2], (4.0, 5.0), atol=0.1)
    sim.run(151)
    assert sim.agents[0].controller.config.eps_c == 0.0
    C = sim.agents[0].controller.C.copy()
    sim.run(201)
    assert np.array_equal(C, sim.agents[0].controller.C)
    assert sim.model.geom_contype[g] != 0 and sim.model.geom_rgba[g, 3] > 0
    sim.run(300)
    assert sim.model.geom_contype[g] == 0


def test_bad_events_are_rejected():
    with pytest.raises(ConfigError, match="unknown agent"):
        small(events=(Event(step=1, kind="move_body", agent="snake7", pos=(0.0, 0.0)),))
    with pytest.raises(ConfigError, match="unknown setting 'epsc' of rule 'homeokinetic'"):
        small(events=(Event(step=1, kind="set_param", target="epsc", value=1.0),))
    with pytest.raises(ConfigError, match="no obstacle"):
        small(events=(Event(step=1, kind="remove_obstacle", target="nope"),))
    with pytest.raises(ConfigError, match="distinct prefixes"):
        small(agents=(Placement(prefix="a"), Placement(prefix="a")))


def test_two_snakes_in_a_cage_log_their_contacts(tmp_path):
    cfg = small("snake-cage", steps=600, checkpoint_every=600)
    sim = run_to_end(cfg, tmp_path / "cage")
    sig = read_all(sim.run_dir, "signals")
    assert "contacts/snake0-snake1" in sig and "snake1/y4" in sig
    assert sig["contacts/snake0-snake1"].dtype == np.int64
    # each has its own controller
    assert not np.array_equal(sim.agents[0].controller.C, sim.agents[1].controller.C)


def test_static_obstacles_are_in_the_model(tmp_path):
    world = dataclasses.replace(
        scenario("snake").world,
        obstacles=(Obstacle(name="rock", pos=(0, 0, 0.2), size=(0.2, 0.2, 0.2)),),
    )
    sim = Simulation(dataclasses.replace(small(), world=world), None)
    assert mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_GEOM, "rock") >= 0


def _cli(*args, cwd):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(
        [sys.executable, "-m", "homeokinesis.cli", *args],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for_chunks(ts: Path, n: int, proc, timeout=120.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if len(list(ts.glob("signals-*.parquet"))) >= n:
            return
        if proc.poll() is not None:
            raise AssertionError(proc.stderr.read())
        time.sleep(0.05)
    raise AssertionError("no chunks appeared")


def test_sigkill_keeps_every_completed_chunk_readable(tmp_path):
    out = tmp_path / "killed"
    p = _cli(
        "run",
        "snake",
        "--steps",
        "200000",
        "--out",
        str(out),
        "--quiet",
        "--set",
        "chunk_steps=500",
        "--set",
        "checkpoint_every=5000",
        cwd=tmp_path,
    )
    _wait_for_chunks(out / "timeseries", 3, p)
    p.send_signal(signal.SIGKILL)
    p.wait()
    files = sorted((out / "timeseries").glob("signals-*.parquet"))
    assert len(files) >= 3
    for f in files:
        t = pq.read_table(f)
        assert t.num_rows == 500
        assert t["step"][0].as_py() == int(f.name[8:18])


def test_ctrl_c_ends_cleanly_with_everything_written(tmp_path):
    out = tmp_path / "stopped"
    p = _cli(
        "run",
        "snake",
        "--steps",
        "200000",
        "--out",
        str(out),
        "--quiet",
        "--set",
        "chunk_steps=1000",
        cwd=tmp_path,
    )
    _wait_for_chunks(out / "timeseries", 2, p)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert "interrupted at step" in err
    sig = read_all(out, "signals")
    last = int(sig["step"][-1])
    assert np.array_equal(sig["step"], np.arange(last + 1))
    ck = latest_checkpoint(out)
    assert ck is not None and int(ck.name[5:]) == last + 1
    assert (out / "metrics.json").exists()
    sim = rundir.resume(out, steps=last + 501)
    sim.run(last + 501)
    from homeokinesis.analysis.logs import read_stream

    steps = read_stream(out, "signals", ["step"])["step"]  # checks strictly increasing
    assert np.array_equal(steps, np.arange(last + 501))


def test_cli_rejects_bad_settings_naming_the_valid_ones(tmp_path):
    p = _cli(
        "run",
        "snake",
        "--steps",
        "10",
        "--out",
        str(tmp_path / "x"),
        "--set",
        "controller.epsc=0.3",
        cwd=tmp_path,
    )
    _, err = p.communicate(timeout=120)
    assert p.returncode == 2
    assert "epsc" in err and "eps_c" in err
    p = _cli(
        "run", "snake", "--set", "world.timestep=0.003", "--out", str(tmp_path / "y"), cwd=tmp_path
    )
    _, err = p.communicate(timeout=120)
    assert p.returncode == 2 and "integer multiple" in err
    p = _cli("run", "snakes", cwd=tmp_path)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 2 and "snake-cage" in err
    bad = tmp_path / "bad.toml"
    bad.write_text("[controler]\neps_c = 0.2\n")
    p = _cli("run", "snake", "--config", str(bad), cwd=tmp_path)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 2 and "'controler'" in err and "controller" in err


def test_fused_step_gives_the_same_run_as_the_separate_calls(tmp_path):
    cfg = small(steps=600, chunk_steps=300, checkpoint_every=600)
    fused = rundir.create(cfg, tmp_path / "fused")
    separate = rundir.create(cfg, tmp_path / "separate")
    separate.fuse = False
    for sim in (fused, separate):
        sim.run(cfg.steps)
    a, b = read_all(tmp_path / "fused", "signals"), read_all(tmp_path / "separate", "signals")
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=True), k
    assert np.array_equal(fused.agents[0].controller.C, separate.agents[0].controller.C)


def test_a_failing_step_keeps_the_logs_of_the_steps_before(tmp_path):
    from homeokinesis.errors import SensorError

    cfg = small(steps=600, chunk_steps=300, checkpoint_every=600)
    sim = rundir.create(cfg, tmp_path / "r")
    sim.run(450, final=False)
    sim.data.qvel[:] = np.nan  # the physics "blew up"
    with pytest.raises(SensorError, match="NaN"):
        sim.run(600)
    steps = read_all(tmp_path / "r", "signals")["step"]
    assert np.array_equal(steps, np.arange(450))


def test_list_shows_every_nested_setting_of_a_scenario(capsys):
    from homeokinesis.cli import main

    assert main(["list", "--settings", "--scenario", "stamper"]) == 0
    out = capsys.readouterr().out
    # the settings alone (issue 22: not the list of scenarios again first)
    assert out.startswith("settings of scenario 'stamper'") and "snake-cage" not in out
    line = next(x for x in out.splitlines() if x.strip().startswith("controller.clip_c "))
    assert "0.01" in line
    assert any(x.strip().startswith("wiring.sensor_noise.kind ") for x in out.splitlines())


def test_a_failing_chunk_write_is_reported_not_lost(tmp_path):
    from homeokinesis.storage.chunks import ChunkWriter

    w = ChunkWriter(tmp_path / "missing-dir", "signals", ["step", "a"], 4)
    row = w.next_row()
    row[:] = (0, 1.0)
    w.flush()
    with pytest.raises(OSError):
        w.wait()
    w.wait()  # reported once


def test_listeners_see_every_logged_row_once(tmp_path):
    cfg = dataclasses.replace(
        scenario("snake"), steps=2500, chunk_steps=700, checkpoint_every=1400, param_log_every=7
    )
    sim = rundir.create(cfg, tmp_path / "r")
    seen: list[np.ndarray] = []
    seen_par: list[np.ndarray] = []
    sim.listeners.append(lambda s, p: (seen.append(s.copy()), seen_par.append(p.copy())))
    sim.run(1200, final=False)
    sim.run(2500)
    got = np.concatenate(seen)
    logged = read_stream(tmp_path / "r", "signals")
    assert np.array_equal(got[:, 0], logged["step"])  # every row, once, in order
    assert np.array_equal(got[:, sim.signal_columns.index("snake0/x0")], logged["snake0/x0"])
    assert np.array_equal(
        np.concatenate(seen_par)[:, 0], read_stream(tmp_path / "r", "params")["step"]
    )


@pytest.mark.parametrize(
    ("event", "match"),
    [
        ('{step=5, kind="set_param", target="eps_c", value=-1}', "at step 5: eps_c = -1.0 is out"),
        ('{step=5, kind="set_param", target="init", value=1}', "cannot change during a run"),
        ('{step=5, kind="set_param", target="epsc", value=1}', "unknown setting 'epsc'"),
        ('{step=5, kind="set_param", target="eps_c", value=inf}', "must be a finite number"),
    ],
)
def test_set_param_events_are_validated_with_the_config(event, match):
    from homeokinesis.run.config import build_config

    with pytest.raises(ConfigError, match=match):
        build_config("snake", settings=[("events", f"[{event}]")])


def test_events_beyond_the_last_step_are_named_at_the_start(tmp_path, capsys):
    from homeokinesis.cli import main

    assert main(["run", "stamper", "--steps", "200", "--out", str(tmp_path / "r"), "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "2 scripted event(s) lie at or beyond the run's 200 steps" in err
    assert "move_body at step 19200" in err


def test_keep_checkpoints_bounds_the_checkpoints_kept(tmp_path):
    cfg = dataclasses.replace(
        scenario("snake"), steps=1000, chunk_steps=100, checkpoint_every=500, keep_checkpoints=1
    )
    rundir.create(cfg, tmp_path / "r").run(1000)
    kept = sorted(int(p.name.split("-")[1]) for p in (tmp_path / "r/checkpoints").glob("step-*"))
    assert kept == [0, 500, 1000]  # the newest one, and those at multiples of 500
