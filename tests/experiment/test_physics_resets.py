"""MuJoCo's own resets of an unstable simulation: detected, counted, logged, obeyed."""

import dataclasses
import json
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

from homeokinesis.analysis.logs import read_stream
from homeokinesis.cli import main
from homeokinesis.errors import ConfigError
from homeokinesis.run import rundir
from homeokinesis.run.config import build_config, scenario
from homeokinesis.run.runner import PHYSICS_EVENTS, RESETS_COLUMN, PhysicsReset, Simulation

# A 1 kg ball on a spring of 1.01e6 N/m: omega dt = 2.01 at the world's 2 ms step, past
# the explicit spring's limit of 2, so a 1e-9 m offset grows 1.1-fold per physics step
# until MuJoCo finds a huge acceleration (at control step 28, measured) and resets the
# state, which then grows again (every 28-29 steps). Stable at a 0.5 ms step.
GROWING = """<mujoco model="grow">
  <worldbody>
    <body name="ball" pos="0 0 1">
      <joint name="spring" type="slide" axis="1 0 0" stiffness="1010000" springref="1e-9"/>
      <geom type="sphere" size="0.05" mass="1" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator><motor joint="spring" gear="1e-9" ctrlrange="-1 1"/></actuator>
</mujoco>
"""
FIRST_RESET = 28


@pytest.fixture
def growing(tmp_path) -> str:
    path = tmp_path / "grow.xml"
    path.write_text(GROWING)
    return str(path)


def events(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / PHYSICS_EVENTS).read_text().splitlines()]


def test_stop_ends_the_run_at_the_reset_with_one_line_and_the_logs_before_it(
    growing, tmp_path, capsys
):
    out = tmp_path / "run"
    args = ["run", growing, "--steps", "200", "--out", str(out), "--quiet"]
    assert main([*args, "--set", "chunk_steps=10", "--set", "checkpoint_every=10"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    # the run directory's name, then one line: no traceback, no warning line
    assert len(err) == 2 and err[0] == f"run directory: {out}", err
    line = err[1]
    assert line.startswith(
        f"homeokinesis: error: MuJoCo reset the simulation during control step {FIRST_RESET} "
    )
    for part in (
        "mjWARN_BADQACC",
        "DOF 0, joint body0/spring",
        "most likely the physics step (0.002 s) is too large",
        f"The run stopped at step {FIRST_RESET + 1}.",
        f"the logs of steps 0-{FIRST_RESET} and a checkpoint at step 20",
        "--set on_physics_reset=continue",
        "--set world.timestep=0.0005",
        f"homeokinesis resume {out}",
    ):
        assert part in line, part
    sig = read_stream(out, "signals")
    assert sig["step"][-1] == FIRST_RESET  # the last row is the state before the reset
    assert sig[RESETS_COLUMN].dtype == np.int64 and not sig[RESETS_COLUMN].any()
    assert np.all(np.diff(sig["time"]) > 0)
    [event] = events(out)
    assert event["step"] == FIRST_RESET and event["action"] == "stop"
    assert event["kind"] == "mujoco_reset" and event["resets"] == 1
    assert event["warnings"] == {"mjWARN_BADQACC": 1}
    assert event["time_after"] < event["time_before"]
    assert json.loads((out / "mujoco_warnings.json").read_text()) == {"mjWARN_BADQACC": 1}


def test_continue_counts_every_reset_in_the_column_and_the_events(growing, tmp_path):
    cfg = dataclasses.replace(scenario(growing), steps=150, on_physics_reset="continue")
    out = tmp_path / "run"
    sim = rundir.create(cfg, out)
    sim.run(150)
    sig = read_stream(out, "signals")
    resets = sig[RESETS_COLUMN]
    found = events(out)
    assert [e["step"] for e in found] == [28, 56, 85, 113, 142]
    assert [e["resets"] for e in found] == [1, 2, 3, 4, 5]
    assert sim.world.physics_resets == 5 and resets[-1] == 5
    # the count rises in the row after each reset's step, where the time goes back
    rises = np.flatnonzero(np.diff(resets)) + 1
    assert sig["step"][rises].tolist() == [e["step"] + 1 for e in found]
    assert np.flatnonzero(np.diff(sig["time"]) < 0).tolist() == (rises - 1).tolist()
    # MuJoCo's counter says 1 after each reset; the run's says 5
    assert sim.data.warning.number[int(mujoco.mjtWarning.mjWARN_BADQACC)] == 1
    assert json.loads((out / "mujoco_warnings.json").read_text()) == {"mjWARN_BADQACC": 5}


def test_a_stopped_run_resumed_with_continue_is_the_run_that_continued(growing, tmp_path):
    base = dict(steps=120, chunk_steps=10, checkpoint_every=10)
    straight = tmp_path / "straight"
    cfg = dataclasses.replace(scenario(growing), **base, on_physics_reset="continue")
    rundir.create(cfg, straight).run(120)

    stopped = tmp_path / "stopped"
    sim = rundir.create(dataclasses.replace(cfg, on_physics_reset="stop"), stopped)
    with pytest.raises(PhysicsReset):
        sim.run(120)
    sim.lock.release()
    toml = (stopped / "config.toml").read_text()
    assert 'on_physics_reset = "stop"' in toml
    (stopped / "config.toml").write_text(toml.replace('"stop"', '"continue"'))
    resumed = rundir.resume(stopped)
    assert resumed.step == 20 and resumed.world.physics_resets == 0
    resumed.run(120)
    a, b = read_stream(straight, "signals"), read_stream(stopped, "signals")
    assert a.keys() == b.keys()
    for column in a:
        np.testing.assert_array_equal(a[column], b[column], err_msg=column)
    assert events(stopped) == events(straight)  # the stop's record was replaced


def test_resume_restores_the_count(growing, tmp_path):
    cfg = dataclasses.replace(
        scenario(growing),
        steps=100,
        chunk_steps=10,
        checkpoint_every=10,
        on_physics_reset="continue",
    )
    out = tmp_path / "run"
    first = rundir.create(cfg, out)
    first.run(70)  # resets at 28 and 56; a checkpoint at 70
    first.lock.release()
    again = rundir.resume(out, steps=100)
    assert again.step == 70 and again.world.physics_resets == 2
    again.run(100)
    straight = tmp_path / "straight"
    rundir.create(cfg, straight).run(100)
    a, b = read_stream(straight, "signals"), read_stream(out, "signals")
    np.testing.assert_array_equal(a[RESETS_COLUMN], b[RESETS_COLUMN])
    np.testing.assert_array_equal(a["time"], b["time"])
    assert events(out) == events(straight)
    assert [e["step"] for e in events(out)] == [28, 56, 85]


def test_a_bad_state_in_the_first_physics_step_is_a_reset_though_the_time_looks_right(
    growing,
):
    """A reset in the first physics step of a control step from t = 0 ends that step
    at the time it would have reached anyway: the bad-state warning tells."""
    sim = Simulation(scenario(growing), None)
    world, data = sim.world, sim.data
    step = world.stepper()
    data.qvel[:] = np.nan  # mj_checkVel resets before the first physics step
    assert step() is True
    assert data.time == pytest.approx(sim.cfg.substeps * sim.cfg.world.timestep)
    assert world.physics_resets == 1
    assert world.last_reset["warnings"] == {"mjWARN_BADQVEL": 1}
    assert world.last_reset["where"] == "DOF 0, joint body0/spring"
    assert step() is False  # the reset state is healthy again
    data.qpos[:] = np.inf  # mj_checkPos, later in a run
    assert step() is True and world.physics_resets == 2
    assert world.last_reset["warnings"] == {"mjWARN_BADQPOS": 1}
    assert world.last_reset["where"] == "qpos 0, joint body0/spring"
    assert world.last_reset["time_after"] < world.last_reset["time_before"]


def test_a_mujoco_environment_s_reset_is_counted_but_not_its_episodes():
    cfg = build_config("gym:InvertedPendulum-v5", steps=200)
    sim = Simulation(cfg, None)
    world = sim.world
    step = world.stepper()
    for _ in range(1000):  # with no action the pole falls: the env resets its episodes
        assert not step()
        if world._episode == 2:
            break
    assert world._episode == 2 and world.physics_resets == 0
    world.env.unwrapped.data.qvel[:] = np.nan
    assert step() is True
    assert world.physics_resets == 1
    assert world.last_reset["warnings"] == {"mjWARN_BADQVEL": 1}


@pytest.mark.parametrize("name", ["snake", "snake-cage", "stamper"])
def test_no_reset_is_seen_in_a_healthy_run(name):
    cfg = dataclasses.replace(scenario(name), steps=3000)
    sim = Simulation(cfg, None)
    sim.run(3000)
    assert sim.world.physics_resets == 0 and sim.physics_events == []


def test_the_dep_snake_sees_no_reset(tmp_path):
    cfg = build_config("snake", settings=[("controller.rule", "dep")], steps=3000)
    out = tmp_path / "run"
    rundir.create(cfg, out).run(3000)
    assert not read_stream(out, "signals", [RESETS_COLUMN])[RESETS_COLUMN].any()
    assert not (out / PHYSICS_EVENTS).exists()


def test_on_physics_reset_takes_stop_or_continue():
    with pytest.raises(ConfigError, match=re.escape("on_physics_reset")) as info:
        build_config("snake", settings=[("on_physics_reset", "ignore")])
    assert "'stop'" in str(info.value) and "'continue'" in str(info.value)
