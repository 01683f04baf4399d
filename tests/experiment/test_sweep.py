"""Sweeps: grid times seeds, the results table, failures, Ctrl-C, resume, both backends."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from homeokinesis.cli import main
from homeokinesis.errors import ConfigError
from homeokinesis.run.config import build_config
from homeokinesis.storage.files import load_pickle
from homeokinesis.sweeps.cli import summary_lines
from homeokinesis.sweeps.sweep import (
    FIXED_COLUMNS,
    TABLE_NAME,
    THREAD_ENV,
    Progress,
    flat_metrics,
    parse_grid_arg,
    parse_seeds,
    plan,
    read_table,
    run_name,
    run_sweep,
    setting_value,
    sweep_options,
    write_table,
)
from homeokinesis.sweeps.table import _plain_array

STEPS = 300
# gravity the physics cannot take: MuJoCo resets the state in step 0 (a real blow-up),
# which stops the run (on_physics_reset = "stop")
GRID = {"world.gravity": ["-9.81", "-1e308"]}
OK, BAD = "world.gravity=-9.81,seed0", "world.gravity=-1e+308,seed0"


def _rows(out: Path) -> dict[str, dict]:
    return {r["run"]: r for r in read_table(out)}


# --- what a sweep is ---------------------------------------------------------------------


def test_seeds_and_grid_arguments_parse_like_the_cli_says():
    assert parse_seeds("0-3,7") == [0, 1, 2, 3, 7]
    assert parse_seeds([4, 2]) == [4, 2]
    for bad in ("a", "1-", "0,0", [-1], []):
        with pytest.raises(ConfigError):
            parse_seeds(bad)
    assert parse_grid_arg("controller.eps_c=0.05, 0.1,0.2") == (
        "controller.eps_c",
        ["0.05", "0.1", "0.2"],
    )
    # commas inside brackets, braces and quotes do not split
    assert parse_grid_arg('events.0.pos=[1.0, 2.0],[3.0, -4.0],"a,b"')[1] == [
        "[1.0, 2.0]",
        "[3.0, -4.0]",
        '"a,b"',
    ]
    for bad in ("controller.eps_c", "=1,2", "controller.eps_c=1,,2"):
        with pytest.raises(ConfigError, match="--grid"):
            parse_grid_arg(bad)


def test_a_config_files_sweep_table_gives_seeds_and_grid():
    file = {
        "steps": 100,
        "sweep": {
            "seeds": "0-2",
            "grid": {"controller.eps_c": [0.1, 0.2], "snake": {"max_speed": [4]}},
        },
    }
    rest, seeds, grid = sweep_options(file)
    assert rest == {"steps": 100} and seeds == [0, 1, 2]
    assert grid == {"controller.eps_c": ["0.1", "0.2"], "snake.max_speed": ["4"]}
    with pytest.raises(ConfigError, match="seeds and grid"):
        sweep_options({"sweep": {"seed": 1}})
    with pytest.raises(ConfigError, match="list"):
        sweep_options({"sweep": {"grid": {"controller.eps_c": 0.1}}})


def test_the_plan_is_the_product_of_the_grids_times_the_seeds_all_validated():
    points = plan(
        "snake",
        seeds=[0, 1],
        grid={"controller.eps_c": ["0.05", "0.1"], "snake.max_speed": ["4", "6"]},
        steps=STEPS,
    )
    assert [p.name for p in points[:3]] == [
        "controller.eps_c=0.05,snake.max_speed=4.0,seed0",
        "controller.eps_c=0.05,snake.max_speed=4.0,seed1",
        "controller.eps_c=0.05,snake.max_speed=6.0,seed0",
    ]
    assert len(points) == 8 and len({p.name for p in points}) == 8
    last = points[-1].cfg
    assert (last.controller.eps_c, last.body.max_speed, last.seed, last.steps) == (
        0.1,
        6.0,
        1,
        STEPS,
    )
    assert setting_value(last, "snake.max_speed") == setting_value(last, "body.max_speed") == 6.0
    assert [p.name for p in plan("snake", seeds=[3], steps=STEPS)] == ["seed3"]
    with pytest.raises(ConfigError, match="grid point controller.eps_c=oops"):
        plan("snake", seeds=[0], grid={"controller.eps_c": ["0.1", "oops"]})
    with pytest.raises(ConfigError, match="also fixed"):
        plan(
            "snake", seeds=[0], grid={"snake.max_speed": ["4"]}, settings=[("body.max_speed", "5")]
        )
    with pytest.raises(ConfigError, match="--seeds"):
        plan("snake", seeds=[0], grid={"seed": ["1"]})
    with pytest.raises(ConfigError, match="same run"):  # 4 and 4.0 are one config
        plan("snake", seeds=[0], grid={"snake.max_speed": ["4", "4.0"]})


def test_a_bad_grid_value_stops_the_sweep_before_it_begins(tmp_path):
    with pytest.raises(ConfigError, match="controller.eps_c"):
        run_sweep("snake", tmp_path / "s", seeds=[0], grid={"controller.eps_c": ["0.1", "-1"]})
    assert not (tmp_path / "s").exists()
    assert (
        main(["sweep", "snake", "--grid", "controller.nope=1", "--out", str(tmp_path / "c")]) == 2
    )
    assert not (tmp_path / "c").exists()


def test_folder_names_are_safe_and_distinct():
    assert run_name([("a.b", 0.05), ("c", True)], 2) == "a.b=0.05,c=true,seed2"
    one, two = run_name([("p", [2.0, -2.0])], 0), run_name([("p", [2.0, 2.0])], 0)
    assert one != two and "/" not in one and " " not in one and "[" not in one
    assert len(run_name([("k" * 80, "v" * 300)], 1)) < 255


def test_flat_metrics_keeps_every_scalar_once():
    m = {
        "run": {"rows": 10},
        "agents": {"a": {"x": 1, "y": {"z": 2.0}}, "b": {"x": 3}},
        "x": 1,
        "y": {"z": 2.0},
        "lst": [1, 2],
        "robot": "snake",
        "none": None,
    }
    assert flat_metrics(m) == {
        "run.rows": 10,
        "agents.b.x": 3,
        "x": 1,
        "y.z": 2.0,
        "robot": "snake",
        "none": None,
    }


def test_the_table_is_rewritten_atomically_and_keeps_column_types(tmp_path):
    rows = [
        {"run": "a", "k": 0.1, "seed": 0, "status": "ok", "m": 3, "s": 1.5},
        {"run": "b", "k": 0.2, "seed": 1, "status": "failed", "error": "E: x", "s": "text"},
        # an error naming a file whose name is not UTF-8 (os.fsdecode's surrogate escape)
        {"run": "c", "k": 0.3, "seed": 2, "status": "failed", "error": "E: /a/\udcff"},
    ]
    write_table(tmp_path, rows, ["k"])
    table = pq.read_table(tmp_path / TABLE_NAME)
    assert table.column_names[:2] == ["run", "k"]
    assert table.column_names[2 : 2 + len(FIXED_COLUMNS)] == list(FIXED_COLUMNS)
    assert table.schema.field("seed").type == pa.int64()
    assert table.schema.field("s").type == pa.string()  # no common type: TOML text
    assert [r["error"] for r in read_table(tmp_path)] == [None, "E: x", "E: /a/\\udcff"]
    assert [p.name for p in tmp_path.iterdir()] == [TABLE_NAME]  # no temporary left


scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**64), max_value=2**64),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(),
    st.text(st.characters(codec=None, categories=["Cs"]), min_size=1),  # lone surrogates
    st.lists(st.floats(allow_nan=False), max_size=2),  # not plain: pa.array's
)


@settings(max_examples=300, deadline=None, database=None)
@given(st.one_of(st.lists(scalars, max_size=8), st.lists(st.one_of(st.none(), st.text()))))
def test_a_plain_column_is_what_pa_array_makes(values):
    got = _plain_array(values)
    try:
        want = pa.array(values)
    except (pa.ArrowException, TypeError, ValueError, OverflowError):
        assert got is None  # pa.array's refusal is write_table's cue for TOML text
        return
    if got is None:  # not plain (bools and ints, lists): write_table hands it to pa.array
        kinds = {type(v) for v in values} - {type(None)}
        assert len(kinds) > 1 or not kinds <= {bool, int, float, str}
        return
    got.validate(full=True)
    assert got.type == want.type
    # NaN != NaN: compare the texts of the values
    assert [repr(v) for v in got.to_pylist()] == [repr(v) for v in want.to_pylist()]


def test_a_sweep_imports_neither_pandas_nor_pyarrow_dataset(tmp_path):
    # 0.3-0.5 s and 0.4 s at their import, in the sweep's process, where --workers 1 runs
    pytest.importorskip("pandas")  # without it installed the test would say nothing
    code = f"""
import sys
from homeokinesis.sweeps.sweep import run_sweep
for seeds in ([0], [0, 1]):  # the second reads the table of the first (a resume)
    result = run_sweep("snake", {str(tmp_path)!r}, seeds=seeds, steps=200, progress=False,
                       report=False)
assert [r["status"] for r in result.rows] == ["ok", "ok"], result.rows
print(sorted(m for m in ("pandas", "pyarrow.dataset") if m in sys.modules))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split("\n")[-2] == "[]"
    assert len(read_table(tmp_path)) == 2


def test_progress_prints_plain_lines_in_a_pipe(capsys):
    bar = Progress(4, reused=2, every=0.0)
    bar.update(done=1, failed=1, running=2)
    bar.close()
    err = capsys.readouterr().err
    assert "4 runs to do (2 done before)" in err
    assert "1/4 runs done, 1 failed, 2 running" in err and "left" in err


def test_the_summary_gives_mean_and_spread_per_grid_point():
    rows = [
        {"k": 0.1, "seed": 0, "status": "ok", "m": 1.0},
        {"k": 0.1, "seed": 1, "status": "ok", "m": 3.0},
        {"k": 0.2, "seed": 0, "status": "failed", "m": None},
        {"k": 0.2, "seed": 1, "status": "ok", "m": None},
    ]
    lines = summary_lines(["k"], rows, (("metric", "m"),))
    assert lines[0] == "k | runs ok | failed | metric"
    assert lines[2] == "0.1 | 2 | 0 | 2 ± 1.41"
    assert lines[3] == "0.2 | 1 | 1 | -"
    seeds_only = summary_lines([], rows[:2], (("metric", "m"),))
    assert seeds_only[0] == "seed | metric | status"
    assert seeds_only[-2:] == ["mean | 2 | ", "sd | 1.41 | "]


# --- failures, resume, Ctrl-C --------------------------------------------------------------


def test_a_failed_run_is_recorded_and_the_sweep_goes_on_then_resumes(tmp_path, capsys):
    out, file = tmp_path / "s", tmp_path / "sweep.toml"
    file.write_text(
        f'steps = {STEPS}\n[sweep]\nseeds = [0]\n[sweep.grid]\n"world.gravity" = [-9.81, -1e308]\n'
    )
    common = ["--workers", "1", "--out", str(out), "--quiet"]
    assert main(["sweep", "snake", "--config", str(file), *common]) == 1  # a run failed
    stdout = capsys.readouterr().out
    assert stdout.splitlines()[0].startswith("world.gravity | runs ok | failed | onset")
    rows = _rows(out)
    ok, bad = rows[OK], rows[BAD]
    assert ok["status"] == "ok" and ok["error"] is None and ok["steps_done"] == STEPS
    assert ok["world.gravity"] == -9.81 and bad["world.gravity"] == -1e308
    assert isinstance(ok["motion_onset_step"], int | None) and ok["run.rows"] == STEPS
    assert bad["status"] == "failed" and bad["steps_done"] < STEPS and bad["run.rows"] is None
    assert bad["error"].startswith(
        "PhysicsReset: MuJoCo reset the simulation during control step 0"
    )
    assert "Traceback" in bad["traceback"]
    assert (out / BAD / "error.txt").read_text() == bad["traceback"]
    assert (out / "report.html").is_file() and (out / BAD / "report.html").is_file()
    pd = pytest.importorskip("pandas")
    assert list(pd.read_parquet(out / TABLE_NAME)["status"]) == ["ok", "failed"]

    # the same sweep again, from the command line: nothing to do (a failure is
    # deterministic)
    args = ["sweep", "snake", "--seeds", "0", "--steps", str(STEPS), *common]
    assert main([*args, "--grid", "world.gravity=-9.81,-1e308"]) == 1
    assert _rows(out) == rows
    # a new grid value: only the new point runs
    assert main([*args, "--grid", "world.gravity=-9.81,-1e308,-5"]) == 1
    again = _rows(out)
    assert again[OK] == ok and again["world.gravity=-5.0,seed0"]["status"] == "ok"
    # --retry-failed redoes the failed one only
    assert main([*args, "--grid", "world.gravity=-9.81,-1e308", "--retry-failed"]) == 1
    retried = _rows(out)
    assert retried[BAD]["wall_time_s"] != bad["wall_time_s"] and retried[OK] == ok
    assert list(retried)[:2] == [OK, BAD]
    assert "world.gravity=-5.0,seed0" in retried  # the earlier grid's run stays

    # other settings into the same folder: refused before anything runs
    with pytest.raises(ConfigError, match="other settings.*steps: 300 -> 400"):
        run_sweep("snake", out, seeds=[0], grid=GRID, steps=400, workers=1)


def _interrupt_when_running(dirs: list[Path]) -> threading.Thread:
    """SIGINT to this process (the driver only) once every run in ``dirs`` has begun."""

    def fire() -> None:
        deadline = time.monotonic() + 120
        while not all((d / "meta.json").exists() for d in dirs) and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.3)
        os.kill(os.getpid(), signal.SIGINT)

    thread = threading.Thread(target=fire, daemon=True)
    thread.start()
    return thread


@pytest.fixture
def default_ctrl_c():
    """Ctrl-C as a terminal gives it (KeyboardInterrupt), whatever handler an earlier test
    in this process left installed (Ray's, say)."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


def test_ctrl_c_stops_a_local_pool_cleanly_and_the_sweep_resumes(tmp_path, default_ctrl_c):
    out, steps = tmp_path / "s", 20_000
    thread = _interrupt_when_running([out / "seed0", out / "seed1"])
    result = run_sweep("snake", out, seeds=[0, 1], steps=steps, workers=2, progress=False)
    thread.join()
    assert result.interrupted
    for row in result.rows:
        assert row["status"] == "interrupted" and 0 < row["steps_done"] < steps
        assert (out / row["run"] / "checkpoints" / f"step-{row['steps_done']:010d}").is_dir()
    assert [r["status"] for r in read_table(out)] == ["interrupted", "interrupted"]
    # resume (of seed 0 only, to be quick): it is done again, from the start
    again = run_sweep("snake", out, seeds=[0], steps=steps, workers=1, progress=False)
    assert not again.interrupted and again.ran == 1
    table = [(r["run"], r["status"], r["steps_done"]) for r in read_table(out)]
    assert table == [("seed0", "ok", steps), ("seed1", "interrupted", result.rows[1]["steps_done"])]


def _worker_state() -> dict:
    """What a worker reports of itself (runs in the worker)."""
    import sys

    from threadpoolctl import threadpool_info

    return {
        "env": {k: os.environ.get(k) for k in THREAD_ENV},
        "blas_threads": {i["num_threads"] for i in threadpool_info()},
        "parent": os.getppid(),
        "numba_kernels_loaded": "homeokinesis.controllers.kernel" in sys.modules,
    }


@pytest.mark.parametrize("fork", [True, False], ids=["forked-here", "fork-server"])
def test_local_workers_are_single_threaded_warm_and_the_environment_is_restored(fork, monkeypatch):
    from homeokinesis.sweeps import backends

    monkeypatch.setattr(backends, "_can_fork", lambda: fork)
    before = {k: os.environ.get(k) for k in THREAD_ENV}
    pool = backends._Pool(2, rules=["homeokinetic"])
    try:
        states = [pool._pool.submit(_worker_state).result() for _ in range(4)]
    finally:
        pool.close()
    assert {k: os.environ.get(k) for k in THREAD_ENV} == before
    for state in states:
        assert state["env"] == THREAD_ENV
        assert state["blas_threads"] <= {1}  # every BLAS library found runs on one thread
        assert state["numba_kernels_loaded"]  # forked after the warm-up
        # forked from this process, or from the fork server (a child of this process)
        assert (state["parent"] == os.getpid()) is fork


def test_workers_are_forked_here_only_while_no_other_thread_runs():
    from homeokinesis.sweeps.backends import _can_fork

    # other tests may leave threads of their own (Ray's, Rerun's) in this process
    alone = threading.active_count() == 1
    assert _can_fork() is alone
    release = threading.Event()
    other = threading.Thread(target=release.wait)
    other.start()
    try:
        assert not _can_fork()
    finally:
        release.set()
        other.join()
    assert _can_fork() is alone


# --- both backends give the same runs --------------------------------------------------


@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def _same_run_directory(a: Path, b: Path) -> None:
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    for rel in files:
        x, y = a / rel, b / rel
        if rel.suffix == ".parquet":
            assert pq.read_table(x).equals(pq.read_table(y)), rel
        elif rel.suffix == ".npz":  # zip members carry their write time
            with np.load(x) as p, np.load(y) as q:
                assert sorted(p) == sorted(q) and all(np.array_equal(p[k], q[k]) for k in p)
        elif rel.suffix == ".pkl":  # MjData's pickle holds its scratch arena too
            m, n = load_pickle(x), load_pickle(y)
            for field in ("time", "qpos", "qvel", "act", "ctrl", "qacc_warmstart"):
                assert np.array_equal(getattr(m, field), getattr(n, field)), (rel, field)
        elif rel.name == "manifest.json":  # lists the hashes of the files above
            m, n = json.loads(x.read_text()), json.loads(y.read_text())
            for entries in (m["files"], n["files"]):
                for path, entry in entries.items():
                    if Path(path).suffix in (".pkl", ".npz") or Path(path).name == "meta.json":
                        entry.pop("sha256"), entry.pop("size")
            assert m == n
        elif rel.name == "meta.json":
            m, n = json.loads(x.read_text()), json.loads(y.read_text())
            assert m.pop("started") and n.pop("started")
            assert m == n
        elif rel.name not in ("report.html", "run.lock"):  # start time, pid
            assert x.read_bytes() == y.read_bytes(), rel


@pytest.mark.slow
def test_local_and_ray_backends_give_the_same_run_directories_and_rows(tmp_path, ray_cluster):
    kw = dict(seeds=[0, 1], grid={"controller.eps_c": ["0.05", "0.2"]}, steps=STEPS)
    kw |= dict(workers=2, progress=False)
    local = run_sweep("snake", tmp_path / "local", **kw)
    shared = run_sweep("snake", tmp_path / "ray", backend="ray", **kw)
    # a cluster without a shared filesystem: the tasks return their files
    sent = run_sweep("snake", tmp_path / "sent", backend="ray", shared_fs=False, **kw)
    assert not (tmp_path / "ray" / ".sweep-token").exists()

    def rows(result):
        return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in result.table]

    for result in (local, shared, sent):
        assert [r["status"] for r in result.table] == ["ok"] * 4, [r["error"] for r in result.table]
    assert rows(local) == rows(shared) == rows(sent)
    for name in (p.name for p in local.points):
        _same_run_directory(tmp_path / "local" / name, tmp_path / "ray" / name)
        _same_run_directory(tmp_path / "local" / name, tmp_path / "sent" / name)
    # and a failure on Ray is a row too
    failing = run_sweep(
        "snake",
        tmp_path / "ray-failed",
        seeds=[0],
        grid={"world.gravity": ["-1e308"]},
        steps=STEPS,
        backend="ray",
        progress=False,
    )
    assert failing.failed[0]["error"].startswith(
        "PhysicsReset: MuJoCo reset the simulation during control step 0"
    )
    assert (tmp_path / "ray-failed" / failing.failed[0]["run"] / "error.txt").is_file()


def test_a_sweeps_runs_match_a_single_run(tmp_path):
    """A sweep's run is the run `homeokinesis run` makes of the same config."""
    from homeokinesis.run import rundir

    result = run_sweep("snake", tmp_path / "s", seeds=[1], steps=STEPS, workers=1, progress=False)
    cfg = build_config("snake", steps=STEPS, seed=1)
    rundir.create(cfg, tmp_path / "single").run(STEPS)
    for stream in ("signals", "params"):
        name = f"{stream}-0000000000.parquet"
        a = pq.read_table(tmp_path / "s" / result.rows[0]["run"] / "timeseries" / name)
        assert a.equals(pq.read_table(tmp_path / "single" / "timeseries" / name))


def test_the_sweep_command_draws_plots_unless_told_not_to(monkeypatch, tmp_path):
    from homeokinesis.sweeps import sweep

    seen = []

    def fake(*args, **kwargs):
        seen.append(kwargs["plots"])
        raise ConfigError("stop here")

    monkeypatch.setattr(sweep, "run_sweep", fake)
    base = ["sweep", "snake", "--steps", "10", "--seeds", "0", "--out", str(tmp_path / "s")]
    assert main(base) == 2 and main([*base, "--no-plots"]) == 2
    assert seen == [True, False]
