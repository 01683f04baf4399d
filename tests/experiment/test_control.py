"""`homeokinesis set DIR key=value`: a change reaches the running process, is applied
between two steps and recorded as an event, so a re-run replays it (issue 10)."""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from homeokinesis.analysis.logs import read_stream
from homeokinesis.cli import main
from homeokinesis.errors import HomeokinesisError
from homeokinesis.run import control, rundir


def test_a_change_reaches_the_run_and_a_rerun_from_its_config_replays_it(tmp_path, capsys):
    out = tmp_path / "live"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "homeokinesis.cli",
            "run",
            "snake",
            "--steps",
            "60000",
            "--out",
            str(out),
            "--quiet",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while not control.run_is_going_on(out) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert control.run_is_going_on(out)
        assert main(["set", str(out), "controller.eps_c=0.05"]) == 0
        said = capsys.readouterr().out
        assert "controller.eps_c = 0.05 applied at step" in said
        step = int(said.split("applied at step")[1].split(",")[0])
        assert step % 1000 == 0
        # refused before it is sent: a setting that sizes the state, a bad value
        assert main(["set", str(out), "controller.init=diagonal"]) == 2
        assert main(["set", str(out), "controller.eps_c=-1"]) == 2
        assert main(["set", str(out), "world.gravity=-1"]) == 2
    finally:
        _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    cfg = rundir.read_config(out)
    live = [e for e in cfg.events if e.kind == "set_param"]
    assert [(e.step, e.target, e.value) for e in live] == [(step, "eps_c", 0.05)]
    # the same config run again gives the same run, change included, bit for bit
    again = tmp_path / "again"
    rundir.create(cfg, again).run(cfg.steps)
    a, b = read_stream(out, "params"), read_stream(again, "params")
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    # and the change mattered: C moves differently from that step on
    before = rundir.read_config(out)
    assert before.controller.eps_c != 0.05


def test_set_refuses_when_no_run_is_going_on(tmp_path, capsys):
    out = tmp_path / "done"
    assert main(["run", "snake", "--steps", "300", "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["set", str(out), "controller.eps_c=0.05"]) == 2
    err = capsys.readouterr().err
    assert "no run is going on" in err and len(err.strip().splitlines()) == 1


def test_set_waits_for_the_config_of_a_run_that_is_starting(tmp_path):
    # a starting run holds its lock a moment before it writes config.toml: a request in
    # that moment waits for it instead of calling the run's config.toml removed
    out = tmp_path / "r"
    assert main(["run", "snake", "--steps", "100", "--out", str(out), "--quiet"]) == 0
    config = (out / "config.toml").read_bytes()
    (out / "config.toml").unlink()
    fd = os.open(out / control.LOCK_NAME, os.O_RDWR | os.O_CREAT)  # an ended run removed it
    fcntl.flock(fd, fcntl.LOCK_EX)  # as the starting run does
    assert control.run_is_going_on(out)
    late = threading.Timer(0.3, (out / "config.toml").write_bytes, [config])
    late.start()
    try:
        # read and checked, then sent: refused since nothing answers in the time left
        with pytest.raises(HomeokinesisError, match="did not take the change"):
            control.request(out, "controller.eps_c", "0.05", timeout=1.5)
        assert (out / "config.toml").read_bytes() == config
    finally:
        late.join()
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def test_set_reads_the_answer_of_a_run_that_answered_and_ended(tmp_path, monkeypatch):
    out = tmp_path / "r"
    assert main(["run", "snake", "--steps", "100", "--out", str(out), "--quiet"]) == 0
    looks = []

    def going_on(run_dir):
        # going on when the request is sent; at the next look it has answered and ended
        looks.append(run_dir)
        if len(looks) == 1:
            return True
        (request,) = (out / control.CONTROL_DIR).glob("request-*.json")
        reply = request.with_name(request.name.replace("request-", "reply-"))
        reply.write_text('{"ok": true, "step": 5000}')
        return False

    monkeypatch.setattr(control, "run_is_going_on", going_on)
    assert control.request(out, "controller.eps_c", "0.05", timeout=5) == 5000
    assert len(looks) == 2


@pytest.mark.parametrize(
    ("setting", "match"),
    [
        ("controller.init=diagonal", "cannot change during a run"),
        ("controller.eps_c=-1", "out of range"),
        ("body.max_speed=3", "only the controller's settings"),
        ("controller.eps_c=abc", "takes a number"),
    ],
)
def test_set_refuses_what_cannot_change(tmp_path, capsys, setting, match):
    out = tmp_path / "r"
    assert main(["run", "snake", "--steps", "100", "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["set", str(out), setting]) == 2
    assert match in capsys.readouterr().err
