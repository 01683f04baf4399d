"""The Rerun stream of a run, live (attach_live) and replayed (view_run), read back with
Rerun's own dataframe API."""

import dataclasses
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from homeokinesis.analysis.logs import read_meta, read_stream
from homeokinesis.errors import HomeokinesisError
from homeokinesis.run import rundir
from homeokinesis.run.config import Event, build_config

rr = pytest.importorskip("rerun", reason="rerun-sdk is not installed (the [live] extra)")
pytest.importorskip(
    "datafusion", reason="Rerun's dataframe API needs datafusion (rerun-sdk[catalog])"
)

from homeokinesis.watch.live import (  # noqa: E402 (after the skips)
    MATRIX_EVERY,
    AgentColumns,
    Columns,
    attach_live,
    column_layout,
    connect_help,
    view_run,
)

STEPS = 2000
PREFIX = "snake0"
EVENTS = (
    Event(step=500, kind="add_obstacle", target="box", pos=(3.0, 0.0, 0.2), size=(0.2, 0.3, 0.2)),
    Event(step=1500, kind="remove_obstacle", target="box"),
)


def load(path):
    """The recording as an Arrow table, one row per step of the ``step`` timeline."""
    store = rr.chunk.RrdReader(path).stream().collect()
    return store.reader(index="step").to_arrow_table()


def present(table, column):
    """The steps at which ``column`` holds a value."""
    values = table.column(column)
    steps = table.column("step").to_numpy()
    return steps[~np.asarray(values.is_null())]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A 2000-step snake run streamed live into a recording, and the same run replayed."""
    tmp = tmp_path_factory.mktemp("live")
    cfg = dataclasses.replace(build_config("snake", steps=STEPS), events=EVENTS)
    sim = rundir.create(cfg, tmp / "run")
    stream = attach_live(sim, str(tmp / "live.rrd"))
    stream.send_steps = 1500  # one send of two kept blocks during the run, not only at close
    sim.run(cfg.steps)
    stream.close()
    replayed = view_run(tmp / "run")
    return {
        "sim": sim,
        "run_dir": tmp / "run",
        "live": load(tmp / "live.rrd"),
        "replay": load(replayed),
        "replay_path": replayed,
    }


def expected_columns():
    out = [f"/{PREFIX}/sensors/x{i}:Scalars:scalars" for i in range(5)]
    out += [f"/{PREFIX}/motors/y{i}:Scalars:scalars" for i in range(5)]
    out += [f"/{PREFIX}/stats/{s}:Scalars:scalars" for s in ("E", "xi_norm", "v_norm")]
    out += [f"/{PREFIX}/params/{m}:Tensor:data" for m in ("C", "A")]
    out += [f"/{PREFIX}/params/{v}:Scalars:scalars" for v in ("h", "b")]
    for i in range(6):
        geom = f"/world/{PREFIX}/seg{i}_geom"
        out += [f"{geom}:Capsules3D:lengths", f"{geom}:Transform3D:translation"]
    out += ["/world/floor:Boxes3D:half_sizes", "/world/box:Boxes3D:half_sizes"]
    return out


@pytest.mark.parametrize("which", ["live", "replay"])
def test_recording_holds_every_entity_and_a_row_per_logged_step(run, which):
    table = run[which]
    missing = [c for c in expected_columns() if c not in table.column_names]
    assert not missing
    logged = read_stream(run["run_dir"], "signals")
    for name in ("sensors/x0", "motors/y4", "stats/E"):
        steps = present(table, f"/{PREFIX}/{name}:Scalars:scalars")
        assert len(steps) == len(logged["step"]) == STEPS
        assert np.array_equal(steps, logged["step"])
    x3 = table.column(f"/{PREFIX}/sensors/x3:Scalars:scalars").to_pylist()
    assert np.array_equal(np.concatenate(x3), logged[f"{PREFIX}/x3"])


@pytest.mark.parametrize("which", ["live", "replay"])
def test_heat_maps_and_vectors_are_the_logged_params(run, which):
    table = run[which]
    params = read_stream(run["run_dir"], "params")
    steps = table.column("step").to_numpy()
    c_steps = present(table, f"/{PREFIX}/params/C:Tensor:data")
    assert np.array_equal(c_steps, np.arange(0, STEPS, MATRIX_EVERY))
    h_steps = present(table, f"/{PREFIX}/params/h:Scalars:scalars")
    assert np.array_equal(h_steps, params["step"])
    C = table.column(f"/{PREFIX}/params/C:Tensor:data").to_pylist()
    h = table.column(f"/{PREFIX}/params/h:Scalars:scalars").to_pylist()
    for step in (c_steps[3], c_steps[-1]):
        row = int(np.flatnonzero(steps == step)[0])
        p = int(np.flatnonzero(params["step"] == step)[0])
        (tensor,) = C[row]
        assert tensor["shape"] == [5, 5] and tensor["names"] == ["motor", "sensor"]
        want = [params[f"{PREFIX}/C{i}_{j}"][p] for i in range(5) for j in range(5)]
        assert np.array_equal(tensor["buffer"], want)
        assert np.array_equal(h[row], [params[f"{PREFIX}/h{i}"][p] for i in range(5)])


@pytest.mark.parametrize("which", ["live", "replay"])
def test_body_poses_are_the_logged_states(run, which):
    table = run[which]
    sim = run["sim"]
    model, data = sim.model, mujoco.MjData(sim.model)
    logged = read_stream(run["run_dir"], "signals")
    qpos = np.stack([logged[f"qpos{k}"] for k in range(model.nq)], axis=1)
    steps = table.column("step").to_numpy()
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{PREFIX}/seg2_geom")
    column = f"/world/{PREFIX}/seg2_geom:Transform3D"
    pose_steps = present(table, f"{column}:translation")
    # 10 poses a simulated second live, 25 in replay (control_interval 0.01 s)
    every = {"live": 10, "replay": 4}[which]
    assert np.array_equal(pose_steps, np.arange(0, STEPS, every))
    translation = table.column(f"{column}:translation").to_pylist()
    quaternion = table.column(f"{column}:quaternion").to_pylist()
    for step in pose_steps[[0, len(pose_steps) // 2, -1]]:
        row = int(np.flatnonzero(steps == step)[0])
        data.qpos[:] = qpos[int(step)]
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(translation[row][0], data.geom_xpos[g], atol=1e-6)
        rot = np.zeros(9)
        x, y, z, w = quaternion[row][0]
        mujoco.mju_quat2Mat(rot, np.array([w, x, y, z]))
        np.testing.assert_allclose(rot, data.geom_xmat[g], atol=1e-6)


@pytest.mark.parametrize("which", ["live", "replay"])
def test_obstacle_events_show_and_clear_the_box_at_their_steps(run, which):
    table = run[which]
    steps = table.column("step").to_numpy()
    # shown at 500; cleared at 1500 (Rerun's reader gives a cleared component as empty)
    for column, shown in (
        ("Boxes3D:half_sizes", (0.2, 0.3, 0.2)),
        ("Transform3D:translation", (3.0, 0.0, 0.2)),
    ):
        values = table.column(f"/world/box:{column}")
        assert list(present(table, f"/world/box:{column}")) == [500, 1500]
        at = {int(s): values[int(np.flatnonzero(steps == s)[0])].as_py() for s in (500, 1500)}
        np.testing.assert_allclose(at[500][0], shown, rtol=1e-6)
        assert at[1500] == []
    assert list(present(table, "/world/floor:Boxes3D:half_sizes")) == [0]


def test_replay_has_the_same_entities_as_the_live_stream(run):
    live = {c for c in run["live"].column_names if c != "log_time"}
    replay = {c for c in run["replay"].column_names if c != "log_time"}
    assert live == replay
    assert run["replay_path"] == run["run_dir"] / "run.rrd"


def test_sensors_and_motors_are_named_by_their_own_channels(tmp_path):
    """The stamper's sensors are its IR values, its motors the pole's servos: each series
    is named by its own channel, live (from the robot) and replayed (from meta.json)."""
    cfg = build_config("stamper-free", steps=20)
    sim = rundir.create(cfg, tmp_path / "run")
    sim.run(cfg.steps)
    meta = read_meta(tmp_path / "run")
    agent = meta["agents"][0]
    assert agent["sensor_names"] == ["ir_left", "ir_right"]
    assert agent["channel_names"] == ["pole_x", "pole_y"]
    columns = AgentColumns(
        "stamper0",
        2,
        2,
        channel_names=tuple(agent["channel_names"]),
        sensor_names=tuple(agent["sensor_names"]),
    )
    names = column_layout(meta["signal_columns"], meta["param_columns"], [columns]).names
    assert names["stamper0/sensors/x0"] == ["x0 ir_left"]
    assert names["stamper0/motors/y1"] == ["y1 pole_y"]
    # a run directory of before sensor_names: the sensors by number, the motors named
    old = dataclasses.replace(columns, sensor_names=())
    names = column_layout(meta["signal_columns"], meta["param_columns"], [old]).names
    assert "stamper0/sensors/x0" not in names and names["stamper0/motors/y0"] == ["y0 pole_x"]


def test_tensor_columns_match_reruns_own_conversion():
    import pyarrow as pa

    mats = np.random.default_rng(0).normal(size=(3, 5, 4))
    ours = Columns(rr).tensors(mats, ("motor", "sensor"))
    theirs = pa.concat_arrays(
        [
            rr.components.TensorDataBatch(
                rr.TensorData(array=m, dim_names=["motor", "sensor"])
            ).as_arrow_array()
            for m in mats
        ]
    )
    assert ours.type == theirs.type
    assert ours.to_pylist() == theirs.to_pylist()


def test_targets_are_checked(tmp_path, monkeypatch):
    from homeokinesis.run.runner import Simulation

    sim = Simulation(build_config("snake", steps=10), tmp_path / "r")
    with pytest.raises(HomeokinesisError, match=r"serve.*\.rrd"):
        attach_live(sim, "somewhere.txt")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    with pytest.raises(HomeokinesisError, match="needs a display.*--live serve"):
        attach_live(sim, "spawn")
    assert not sim.listeners
    with pytest.raises(HomeokinesisError, match="run directory"):
        attach_live(Simulation(build_config("snake", steps=10), None), "x.rrd")


def test_connect_help_names_the_browser_url_and_the_native_viewer():
    text = connect_help("rerun+http://0.0.0.0:9876/proxy", 9090)
    assert "rerun --connect rerun+http://localhost:9876/proxy" in text
    assert "http://localhost:9090/?url=rerun%2Bhttp%3A%2F%2Flocalhost%3A9876%2Fproxy" in text


def test_a_run_without_live_does_not_import_rerun(tmp_path):
    code = (
        "import sys\n"
        "import homeokinesis.cli, homeokinesis.watch.live\n"
        "from homeokinesis.run.config import build_config\n"
        "from homeokinesis.run.runner import Simulation\n"
        f"Simulation(build_config('snake', steps=1000), {str(tmp_path / 'r')!r}).run(1000)\n"
        "assert 'rerun' not in sys.modules, 'rerun was imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)


SHAPES_XML = """
<mujoco>
  <asset><mesh name="tet" vertex="0 0 0  0.2 0 0  0 0.2 0  0 0 0.2"/></asset>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.1"/>
    <geom name="wall" type="box" size="0.1 1 0.5" pos="2 0 0.5" euler="0 0 30"/>
    <body name="thing" pos="0 0 1">
      <freejoint/>
      <geom name="ball" type="sphere" size="0.1"/>
      <geom name="pill" type="capsule" fromto="0 0 0  0.3 0.2 0.1" size="0.05"/>
      <geom name="egg" type="ellipsoid" size="0.1 0.2 0.3" pos="0 0.3 0"/>
      <geom name="can" type="cylinder" size="0.1 0.2" pos="0.3 0 0" euler="30 0 0"/>
      <geom name="brick" type="box" size="0.1 0.2 0.05" pos="-0.3 0 0"/>
      <geom name="tet" type="mesh" mesh="tet" pos="0 -0.3 0"/>
      <geom name="collision" type="sphere" size="0.1" group="3"/>
    </body>
  </worldbody>
</mujoco>
"""


def quat_rotate(q_xyzw, v):
    rot = np.zeros(9)
    x, y, z, w = q_xyzw
    mujoco.mju_quat2Mat(rot, np.array([w, x, y, z]))
    return rot.reshape(3, 3) @ v


def test_every_geom_type_becomes_a_posed_shape(tmp_path):
    from homeokinesis.watch.live import Bodies, Layout, Sender

    model = mujoco.MjModel.from_xml_string(SHAPES_XML)
    data = mujoco.MjData(model)
    steps = np.arange(20)
    qpos = np.tile(model.qpos0, (len(steps), 1))
    qpos[:, :3] += np.linspace(0, 1, len(steps))[:, None] * [1.0, 0.5, 0.2]  # moves and turns
    angle = np.linspace(0, 2, len(steps))
    qpos[:, 3:7] = np.stack(
        [np.cos(angle / 2), np.sin(angle / 2) * 0.6, 0 * angle, np.sin(angle / 2) * 0.8], 1
    )
    rec = rr.RecordingStream("test", recording_id="shapes")
    rec.save(tmp_path / "shapes.rrd")
    layout = Layout(qpos=np.arange(1, 1 + model.nq))
    sender = Sender(rec, layout, Bodies(model), pose_every=1, matrix_every=1)
    sender.log_static(0)
    sender.send_signals(np.column_stack([steps, qpos]))
    rec.flush()
    rec.disconnect()
    table = load(tmp_path / "shapes.rrd")
    names = table.column_names
    for geom, archetype in [
        ("floor", "Boxes3D"),
        ("wall", "Boxes3D"),
        ("ball", "Ellipsoids3D"),
        ("pill", "Capsules3D"),
        ("egg", "Ellipsoids3D"),
        ("can", "Cylinders3D"),
        ("brick", "Boxes3D"),
        ("tet", "Mesh3D"),
    ]:
        assert any(c.startswith(f"/world/{geom}:{archetype}:") for c in names), geom
    assert not any(c.startswith("/world/collision:") for c in names)  # group 3: not drawn
    static = rr.chunk.RrdReader(tmp_path / "shapes.rrd").stream().collect()
    pill = static.reader(index=None, contents="/world/pill").to_arrow_table()
    length = pill.column("/world/pill:Capsules3D:lengths")[0].as_py()[0]
    offset = pill.column("/world/pill:Capsules3D:translations")[0].as_py()[0]
    for k in (0, 7, 19):
        data.qpos[:] = qpos[k]
        mujoco.mj_kinematics(model, data)
        for geom in ("ball", "pill", "egg", "can", "brick", "tet"):
            g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, geom)
            t = table.column(f"/world/{geom}:Transform3D:translation")[k].as_py()[0]
            q = table.column(f"/world/{geom}:Transform3D:quaternion")[k].as_py()[0]
            np.testing.assert_allclose(t, data.geom_xpos[g], atol=1e-6)
            for axis in np.eye(3):
                want = data.geom_xmat[g].reshape(3, 3) @ axis
                np.testing.assert_allclose(quat_rotate(q, axis), want, atol=1e-6)
        # the capsule's two end centres where MuJoCo's fromto put them
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "pill")
        t = np.array(table.column("/world/pill:Transform3D:translation")[k].as_py()[0])
        q = table.column("/world/pill:Transform3D:quaternion")[k].as_py()[0]
        ends = [t + quat_rotate(q, np.add(offset, (0.0, 0.0, z))) for z in (0.0, length)]
        half = model.geom_size[g, 1] * data.geom_xmat[g].reshape(3, 3)[:, 2]
        np.testing.assert_allclose(ends[0], data.geom_xpos[g] - half, atol=1e-5)
        np.testing.assert_allclose(ends[1], data.geom_xpos[g] + half, atol=1e-5)


def test_the_cli_streams_a_run_to_a_recording_and_replays_a_run_directory(tmp_path):
    from homeokinesis.cli import main

    out, rrd = tmp_path / "run", tmp_path / "live.rrd"
    argv = ["run", "snake", "--steps", "1500", "--out", str(out), "--quiet", "--live", str(rrd)]
    assert main(argv) == 0
    assert rrd.is_file() and rrd.stat().st_size > 0
    assert main(["view", str(out)]) == 0
    assert (out / "run.rrd").is_file()


def test_live_without_a_display_is_refused_before_anything_is_written(tmp_path, monkeypatch):
    from homeokinesis.cli import main

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out = tmp_path / "r"
    assert main(["run", "snake", "--steps", "10", "--out", str(out), "--live"]) == 2
    assert not out.exists()
