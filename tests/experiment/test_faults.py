"""Faults of a run directory (issue 12): each reproducer of the issue, and what it gives now.

Stale or foreign content, two writers, damaged or missing files, config.toml edits, a
full disk (a small tmpfs where the tests run as root, else a write that raises ENOSPC),
signals at every stage. A continued run must equal an uninterrupted one, column by column.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from homeokinesis.analysis.logs import has_stream, read_meta, read_stream
from homeokinesis.cli import main
from homeokinesis.errors import ConfigError, HomeokinesisError
from homeokinesis.run import checkpoints, rundir, runner
from homeokinesis.run.config import scenario
from homeokinesis.run.interrupts import Interrupted
from homeokinesis.storage import manifest
from homeokinesis.storage.files import WriteError
from homeokinesis.storage.lock import InUseError


def small(**kw):
    base = dict(steps=1200, chunk_steps=300, checkpoint_every=600, param_log_every=10)
    base.update(kw)
    return dataclasses.replace(scenario("snake"), **base)


def finished(cfg, out: Path) -> Path:
    sim = rundir.create(cfg, out)
    sim.run(cfg.steps)
    return out


def snapshot(run_dir: Path) -> dict[str, bytes]:
    """Every file under ``run_dir`` with its bytes (to show that nothing changed)."""
    return {
        p.relative_to(run_dir).as_posix(): p.read_bytes()
        for p in sorted(run_dir.rglob("*"))
        if p.is_file()
    }


def assert_same_logs(a: Path, b: Path) -> None:
    for stream in ("signals", "params"):
        x, y = read_stream(a, stream), read_stream(b, stream)
        assert x.keys() == y.keys()
        for k in x:
            assert np.array_equal(x[k], y[k], equal_nan=True), (stream, k)


def no_leftovers(run_dir: Path) -> None:
    """No temporary or empty file remains (a half-written chunk, checkpoint, meta.json)."""
    for p in run_dir.rglob("*"):
        assert ".tmp" not in p.name, p
        if p.is_file() and p.name != "run.lock":
            assert p.stat().st_size > 0, p


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The uninterrupted 1200-step run every continued run is compared with."""
    return finished(small(), tmp_path_factory.mktemp("ref") / "full")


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


def _wait_for(predicate, proc, timeout=120.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if predicate():
            return
        if proc is not None and proc.poll() is not None:
            raise AssertionError(proc.stderr.read())
        time.sleep(0.02)
    raise AssertionError("timed out")


# ---- claiming a directory ---------------------------------------------------------------


def test_a_copied_run_without_config_toml_is_refused_by_run_and_resume(tmp_path, reference):
    # the issue: cp -a RUN X; rm X/config.toml; run ... --out X mixed two seeds' logs
    x = tmp_path / "x"
    shutil.copytree(reference, x)
    (x / "config.toml").unlink()
    before = snapshot(x)
    with pytest.raises(
        HomeokinesisError, match=r"already holds a run \(its config.toml is missing"
    ):
        rundir.create(small(seed=1, steps=5000), x)
    with pytest.raises(HomeokinesisError, match=r"config.toml is missing"):
        rundir.resume(x)
    assert snapshot(x) == before


def test_a_directory_with_other_content_is_refused(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my notes")
    assert main(["run", "snake", "--steps", "10", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "is not empty and is not a run directory (it holds notes.txt)" in err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_two_runs_started_at_the_same_moment_one_wins(tmp_path):
    out = tmp_path / "race"
    barrier = threading.Barrier(2)
    results: dict[int, object] = {}

    def start(seed: int) -> None:
        cfg = small(seed=seed, steps=300)
        barrier.wait()
        try:
            results[seed] = rundir.create(cfg, out)
        except HomeokinesisError as exc:
            results[seed] = exc

    threads = [threading.Thread(target=start, args=(s,)) for s in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    winners = [s for s, r in results.items() if isinstance(r, runner.Simulation)]
    assert len(winners) == 1, results
    loser = results[1 - winners[0]]
    assert isinstance(loser, InUseError) and f"pid {os.getpid()}" in str(loser)
    sim = results[winners[0]]
    sim.run(300)
    assert rundir.read_config(out).seed == winners[0]  # config.toml and logs of one run
    ref = finished(small(seed=winners[0], steps=300), tmp_path / "ref")
    assert_same_logs(ref, out)


def test_a_start_killed_before_its_first_checkpoint_can_be_run_again(tmp_path):
    out = tmp_path / "killed-start"
    out.mkdir()
    (out / "run.lock").write_text('{"pid": 1}')  # claimed, then SIGKILLed
    (out / "config.toml").write_text("steps = 300\n")
    finished(small(steps=300), out)
    assert len(read_stream(out, "signals")["step"]) == 300


def test_resume_of_a_run_that_is_still_going_is_refused_then_continues_after_sigkill(tmp_path):
    out = tmp_path / "going"
    p = _cli(
        "run", "snake", "--steps", "200000", "--out", str(out), "--quiet",
        "--set", "chunk_steps=500",
        cwd=tmp_path,
    )  # fmt: skip
    try:
        _wait_for(
            lambda: (
                checkpoints.latest_checkpoint(out)
                not in (None, out / "checkpoints/step-0000000000")
            ),
            p,
        )
        with pytest.raises(
            InUseError, match=rf"is in use: pid {p.pid} on .*homeokinesis run snake"
        ):
            rundir.resume(out, steps=100_000)
    finally:
        p.send_signal(signal.SIGKILL)  # before the default first checkpoint (50 000 steps)
        p.wait()
    newest = int(checkpoints.latest_checkpoint(out).name[5:])
    assert 0 < newest < 50_000
    sim = rundir.resume(out, steps=newest + 600)
    assert sim.step == newest
    sim.run(newest + 600)
    no_leftovers(out)
    ref = finished(small(steps=newest + 600), tmp_path / "ref")
    assert_same_logs(ref, out)


# ---- damaged and missing files ---------------------------------------------------------------


def test_a_chunk_deleted_from_the_middle_is_named_and_written_again(tmp_path, reference, capsys):
    out = tmp_path / "gap"
    shutil.copytree(reference, out)
    (out / "timeseries" / "signals-0000000300.parquet").unlink()
    with pytest.raises(
        HomeokinesisError, match=r"signals-0000000300.parquet \(steps 300-599\) is missing"
    ):
        read_stream(out, "signals", ["snake0/x0"])
    assert main(["plot", str(out)]) == 2
    assert "signals-0000000300.parquet (steps 300-599) is missing" in capsys.readouterr().err
    sim = rundir.resume(out)
    notes = capsys.readouterr().err
    assert "passed over" in notes and "continuing from the checkpoint at step 0" in notes
    sim.run(1200)
    assert_same_logs(reference, out)


def test_a_truncated_chunk_is_named_with_its_steps(tmp_path, reference):
    out = tmp_path / "cut"
    shutil.copytree(reference, out)
    path = out / "timeseries" / "params-0000000600.parquet"
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(
        HomeokinesisError,
        match=r"params-0000000600.parquet \(steps 600-899\) is truncated: 100 bytes",
    ):
        read_stream(out, "params")
    with pytest.raises(HomeokinesisError, match="is truncated"):
        has_stream(out, "params")  # damaged is not absent: plot must not leave it out
    (out / "manifest.json").unlink()  # a run without a manifest: pyarrow's error, named
    with pytest.raises(
        HomeokinesisError, match=r"chunk .*params-0000000600.parquet cannot be read, it is damaged"
    ):
        read_stream(out, "params")


def test_a_chunk_altered_in_place_is_found_by_its_sha256(tmp_path, reference):
    out = tmp_path / "altered"
    shutil.copytree(reference, out)
    path = out / "timeseries" / "signals-0000000900.parquet"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(
        HomeokinesisError, match=r"signals-0000000900.parquet \(steps 900-1199\) has been altered"
    ):
        read_stream(out, "signals", ["snake0/y0"])
    read_stream(out, "signals", ["snake0/y0"], verify=False)  # sizes only: not noticed


def test_the_writers_digests_spare_a_second_hash_and_an_altered_chunk_is_still_found(
    tmp_path, monkeypatch
):
    out = finished(small(steps=600), tmp_path / "run")
    hashed = []
    real = manifest.sha256_file
    monkeypatch.setattr(manifest, "sha256_file", lambda p: hashed.append(p) or real(p))
    read_stream(out, "signals", ["snake0/y0"])  # verified against the manifest
    assert hashed == []  # the process that wrote the chunks hashed them as it wrote them
    # the first chunk, written 300 steps and a checkpoint before the run ended
    path = out / "timeseries" / "signals-0000000000.parquet"
    before = path.stat()
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    # same size, and the old mtime put back (as touch -r or cp -p would): the ctime tells
    os.utime(path, ns=(before.st_atime_ns, before.st_mtime_ns))
    with pytest.raises(HomeokinesisError, match="signals-0000000000.parquet .* altered"):
        read_stream(out, "signals", ["snake0/y0"])
    assert path in hashed


def test_a_flipped_bit_in_the_newest_checkpoint_falls_back_to_an_intact_one(
    tmp_path, reference, capsys
):
    part = finished(small(steps=900), tmp_path / "part")
    ckpt = checkpoints.latest_checkpoint(part)
    assert ckpt.name == "step-0000000900"
    pkl = ckpt / "mjdata.pkl"
    data = bytearray(pkl.read_bytes())
    data[len(data) // 3] ^= 0x10
    pkl.write_bytes(bytes(data))
    sim = rundir.resume(part, steps=1200)
    notes = capsys.readouterr().err
    assert "the checkpoint at step 900 is damaged" in notes and "mjdata.pkl" in notes
    assert "continuing from the checkpoint at step 600" in notes
    assert sim.step == 600 and not ckpt.exists()
    sim.run(1200)
    assert_same_logs(reference, part)


def test_a_damaged_meta_json_is_named(tmp_path, reference):
    out = tmp_path / "meta"
    shutil.copytree(reference, out)
    (out / "meta.json").write_text("")
    with pytest.raises(HomeokinesisError, match=r"meta.json is missing|meta.json is truncated"):
        read_meta(out)
    (out / "manifest.json").unlink()
    with pytest.raises(HomeokinesisError, match=r"meta.json is empty"):
        read_meta(out)
    (out / "meta.json").write_text("{not json")
    with pytest.raises(HomeokinesisError, match=r"meta.json is damaged: not valid JSON"):
        read_meta(out)


def test_resume_refuses_a_chunk_file_the_run_did_not_write(tmp_path, reference):
    out = tmp_path / "foreign"
    shutil.copytree(reference, out)
    stray = out / "timeseries" / "signals-0000000150.parquet"
    shutil.copy(out / "timeseries" / "signals-0000000300.parquet", stray)
    before = snapshot(out)
    with pytest.raises(
        HomeokinesisError, match=r"signals-0000000150.parquet is not in the manifest"
    ):
        rundir.resume(out, steps=1500)
    assert snapshot(out) == before
    with pytest.raises(HomeokinesisError, match=r"not written by this run"):
        read_stream(out, "signals")


def test_a_run_written_before_manifests_resumes_and_gets_one(tmp_path, reference):
    part = finished(small(steps=600), tmp_path / "old")
    (part / "manifest.json").unlink()
    (part / "run.lock").unlink(missing_ok=True)  # a run before 2026-12-24 kept it
    sim = rundir.resume(part, steps=1200)
    assert sim.step == 600
    sim.run(1200)
    assert_same_logs(reference, part)
    listed = manifest.load(part)
    assert len(manifest.chunks(listed, "signals")) == 4 and 1200 in manifest.checkpoints(listed)


# ---- resume trusts nothing -----------------------------------------------------------------


def test_resume_refuses_an_empty_config_toml_and_changes_nothing(tmp_path, capsys):
    out = finished(small(steps=600), tmp_path / "r")
    (out / "config.toml").write_text("")
    before = snapshot(out)
    assert main(["resume", str(out), "--steps", "1200", "--quiet"]) == 2
    assert "config.toml is empty" in capsys.readouterr().err
    assert snapshot(out) == before


def test_resume_refuses_an_edited_setting_naming_it(tmp_path):
    out = finished(small(steps=600), tmp_path / "r")
    path = out / "config.toml"
    path.write_text(path.read_text().replace("eps_c = 0.1\n", "eps_c = 0.2\n"))
    before = snapshot(out)
    with pytest.raises(ConfigError, match=r"controller.eps_c = 0.2 here, 0.1 in the checkpoint"):
        rundir.resume(out, steps=1200)
    assert snapshot(out) == before


def test_resume_steps_that_do_not_extend_the_run_change_nothing(tmp_path):
    out = finished(small(steps=600), tmp_path / "r")
    before = snapshot(out)
    with pytest.raises(HomeokinesisError, match=r"--steps 500 does not extend .* step 600"):
        rundir.resume(out, steps=500)
    with pytest.raises(HomeokinesisError, match=r"is complete \(600 of 600 steps\)"):
        rundir.resume(out)
    assert snapshot(out) == before


# ---- no dead ends ----------------------------------------------------------------------------


def test_a_run_that_fails_mid_run_says_what_is_saved_and_resumes(tmp_path, reference, monkeypatch):
    out = tmp_path / "failed"
    sim = rundir.create(small(), out)
    real = runner.Simulation._apply_event

    def broken_world(self, e):
        raise HomeokinesisError("the obstacle could not be placed")

    sim.events_at[700] = ["a scripted event"]
    monkeypatch.setattr(runner.Simulation, "_apply_event", broken_world)
    with pytest.raises(HomeokinesisError, match="could not be placed") as info:
        sim.run(1200)
    note = " ".join(info.value.__notes__)
    assert "The run stopped at step 700" in note and "checkpoint at step 600" in note
    assert f"`homeokinesis resume {out}` continues from step 600" in note
    monkeypatch.setattr(runner.Simulation, "_apply_event", real)
    sim = rundir.resume(out)
    sim.run(1200)
    assert_same_logs(reference, out)


def _fail_writes_after(monkeypatch, n: int) -> None:
    """Make the n-th and later Parquet writes fail with ENOSPC (the disk is full)."""
    real = pq.write_table
    calls = [0]

    def write_table(table, where, **kw):
        calls[0] += 1
        if calls[0] >= n:
            raise OSError(errno.ENOSPC, "No space left on device", str(where))
        return real(table, where, **kw)

    monkeypatch.setattr(pq, "write_table", write_table)


def test_disk_full_mid_run_says_what_is_saved_and_the_continued_run_is_the_same(
    tmp_path, reference, monkeypatch, capsys
):
    out = tmp_path / "full"
    sim = rundir.create(small(), out)
    _fail_writes_after(monkeypatch, 5)  # chunks 0 and 300 of both streams go through
    with pytest.raises(WriteError) as info:
        sim.run(1200)
    text = str(info.value)
    assert info.value.disk_full
    assert "cannot write" in text and "timeseries/" in text and "free)" in text
    assert "Saved in" in text and "checkpoint at step 600" in text
    assert f"`homeokinesis resume {out}` continues from step 600" in text
    no_leftovers(out)
    monkeypatch.undo()  # space freed
    assert main(["resume", str(out), "--quiet"]) == 0
    assert_same_logs(reference, out)


@contextlib.contextmanager
def small_disk(where: Path, size: str):
    """A tmpfs of ``size`` at ``where`` (as root), unmounted afterwards."""
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a small tmpfs needs root (the ENOSPC hook tests run anyway)")
    where.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)], capture_output=True
    )
    if done.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode().strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True)


def test_a_really_full_disk_mid_run_then_freed(tmp_path, reference, capsys):
    with small_disk(tmp_path / "disk", "700k") as disk:  # the run needs about 1.1 MB
        out = disk / "run"
        settings = tmp_path / "small.toml"
        settings.write_text("chunk_steps = 300\ncheckpoint_every = 600\nparam_log_every = 10\n")
        code = main(["run", "snake", "--out", str(out), "--quiet", "--steps", "1200",
                     "--config", str(settings)])  # fmt: skip
        err = capsys.readouterr().err
        assert code == 2, err
        line = [x for x in err.splitlines() if x.startswith("homeokinesis: error")]
        assert len(line) == 1 and "disk full" in line[0] and "Traceback" not in err
        assert "Saved in" in line[0] and f"homeokinesis resume {out}" in line[0]
        no_leftovers(out)
        subprocess.run(["mount", "-o", "remount,size=64m", str(disk)], check=True)
        assert main(["resume", str(out), "--quiet"]) == 0, capsys.readouterr().err
        assert_same_logs(reference, out)


def test_a_disk_too_full_to_start_keeps_nothing(tmp_path, capsys):
    with small_disk(tmp_path / "disk", "64k") as disk:
        out = disk / "run"
        code = main(["run", "snake", "--out", str(out), "--quiet", "--steps", "300"])
        err = capsys.readouterr().err
        assert code == 2 and "disk full" in err and "Nothing of the run was kept" in err
        assert not out.exists()


def test_a_disk_full_at_start_via_the_write_hook_keeps_nothing(tmp_path, monkeypatch):
    import homeokinesis.storage.files as storage

    real = storage.os.replace

    def replace(src, dst):
        if str(dst).endswith("meta.json"):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(storage.os, "replace", replace)
    with pytest.raises(WriteError, match=r"meta.json: disk full .*Nothing of the run was kept"):
        rundir.create(small(steps=300), tmp_path / "r")
    assert not (tmp_path / "r").exists()


# ---- messages, not tracebacks ----------------------------------------------------------------


def test_an_out_that_is_a_file_or_in_a_read_only_place(tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    assert main(["run", "snake", "--steps", "10", "--out", str(tmp_path / "f"), "--quiet"]) == 2
    assert "is a file, not a directory" in capsys.readouterr().err
    assert main(["run", "snake", "--steps", "10", "--out", str(tmp_path / "f" / "r")]) == 2
    assert "is a file" in capsys.readouterr().err
    ro = tmp_path / "ro"
    ro.mkdir()
    if os.geteuid() == 0:
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(ro)])
        if done.returncode:
            pytest.skip("cannot mount a read-only tmpfs")
    else:
        ro.chmod(0o555)
    try:
        assert main(["run", "snake", "--steps", "10", "--out", str(ro / "r"), "--quiet"]) == 2
        err = capsys.readouterr().err
        assert f"{ro} is not writable" in err and "choose another --out" in err
    finally:
        if os.geteuid() == 0:
            subprocess.run(["umount", "-l", str(ro)])
        ro.chmod(0o755)


def test_buffers_too_large_for_memory_are_a_setting_error(tmp_path, monkeypatch):
    cfg = dataclasses.replace(
        scenario("snake"), steps=10**13, chunk_steps=10**12, checkpoint_every=10**12
    )
    with pytest.raises(
        ConfigError, match=r"chunk_steps = 1000000000000: the log buffers would take .* TB"
    ):
        rundir.create(cfg, tmp_path / "r")
    assert not (tmp_path / "r").exists()
    # a chunk longer than the run takes only the run's rows
    sim = rundir.create(
        small(steps=300, chunk_steps=600_000, checkpoint_every=600_000), tmp_path / "s"
    )
    assert sim.signals.buffer.shape[0] == 300
    sim.run(300)


def test_ctrl_c_during_start_up_keeps_nothing(tmp_path, monkeypatch, capsys):
    def interrupt(*args, **kw):
        raise KeyboardInterrupt

    monkeypatch.setattr(rundir, "_meta", interrupt)
    out = tmp_path / "r"
    assert main(["run", "snake", "--steps", "10", "--out", str(out), "--quiet"]) == 130
    assert (
        f"Ctrl-C during start-up: nothing of the run was kept in {out}" in capsys.readouterr().err
    )
    assert not out.exists()


def test_a_signal_while_plotting_is_a_message_and_its_exit_status(
    tmp_path, reference, monkeypatch, capsys
):
    import homeokinesis.analysis.plots as plots

    out = tmp_path / "plotted"
    shutil.copytree(reference, out)
    monkeypatch.setattr(
        plots, "make_plots", lambda d, fmt="svg": os.kill(os.getpid(), signal.SIGTERM)
    )
    assert main(["plot", str(out)]) == 143
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # main put it back
    assert "Traceback" not in capsys.readouterr().err
    sim = rundir.create(small(steps=300), tmp_path / "r")
    sim.run(300, final=False)
    with pytest.raises(
        Interrupted, match="while making the metrics, plots and report.*homeokinesis plot"
    ):
        rundir.execute(
            sim, 300, finish=lambda d: (_ for _ in ()).throw(KeyboardInterrupt), progress=False
        )
    assert not sim.lock.held


def test_sigterm_exits_143_and_a_second_ctrl_c_still_saves(tmp_path):
    args = ("run", "snake", "--steps", "200000", "--quiet", "--set", "chunk_steps=500")
    term, twice = tmp_path / "term", tmp_path / "twice"
    procs = [_cli(*args, "--out", str(out), cwd=tmp_path) for out in (term, twice)]
    for out, p in zip((term, twice), procs):
        _wait_for(lambda out=out: any((out / "timeseries").glob("signals-*.parquet")), p)
    procs[0].send_signal(signal.SIGTERM)
    procs[1].send_signal(signal.SIGINT)
    procs[1].send_signal(signal.SIGINT)
    (_, err_term), (_, err_twice) = (p.communicate(timeout=120) for p in procs)
    assert procs[0].returncode == 143, err_term
    assert "interrupted at step" in err_term and "SIGTERM" in err_term
    assert procs[1].returncode == 130, err_twice
    assert "Traceback" not in err_twice and f"homeokinesis resume {twice}" in err_twice
    last = int(read_stream(twice, "signals", ["step"])["step"][-1])
    assert checkpoints.latest_checkpoint(twice).name == f"step-{last + 1:010d}"
    no_leftovers(twice)


# ---- bounded disk ----------------------------------------------------------------------------


def test_the_newest_checkpoints_and_those_at_checkpoint_every_are_kept(tmp_path):
    out = finished(small(steps=3000), tmp_path / "r")
    kept = sorted(int(p.name[5:]) for p in (out / "checkpoints").glob("step-*"))
    assert kept == [0, 600, 1200, 1800, 2400, 2700, 3000]
    listed = sorted(manifest.checkpoints(manifest.load(out)))
    assert listed == kept
    state = json.loads((out / "checkpoints" / "step-0000003000" / "state.json").read_text())
    assert state["config"]["seed"] == 0 and state["config"]["steps"] == 3000


def test_the_console_scripts_run_ends_without_teardown_and_loses_nothing(tmp_path):
    """`homeokinesis run` as its own process ends with os._exit once done (cli._exit_now):
    every file of the run is there, complete, and what it printed reached the pipe (block
    buffered, not a terminal) before the process ended."""
    out = tmp_path / "r"
    args = ["run", "snake", "--steps", "300", "--quiet", "--out", str(out)]
    proc = subprocess.run(
        [sys.executable, "-m", "homeokinesis.cli", *args],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert f"report: {out / 'report.html'}" in proc.stderr
    assert json.loads((out / "metrics.json").read_text())["run"]["last_step"] == 299
    assert len(list((out / "plots").glob("*.svg"))) >= 5
    assert (out / "report.html").read_text().rstrip().endswith("</html>")
    assert read_stream(out, "signals")["step"][-1] == 299
    assert not (out / "run.lock").exists()


def test_main_called_by_code_keeps_its_process(tmp_path):
    """main() called by a program (not the console script) returns, and the program's
    own clean-up runs after it."""
    args = ["run", "snake", "--steps", "50", "--quiet", "--out", str(tmp_path / "r")]
    script = f"from homeokinesis.cli import main\nprint('after main', main({args!r}))\n"
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "after main 0" in proc.stdout
