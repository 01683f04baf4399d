"""The progress display: a tqdm bar in a terminal, plain lines in files and pipes."""

import fcntl
import io
import os
import select
import struct
import subprocess
import sys
import termios

from homeokinesis.experiment.progress import ProgressBar


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_plain_lines_every_interval_without_carriage_returns():
    out, clock = io.StringIO(), Clock()
    show = ProgressBar(200_000, stream=out, interval=5.0, clock=clock)
    for step in range(1000, 200_001, 1000):
        clock.t = step / 15_000  # 15 000 steps/s
        show(step)
    text = out.getvalue()
    lines = text.splitlines()
    assert "\r" not in text and text.endswith("\n")
    assert len(lines) == 3  # at 5 s, 10 s and the end (13.3 s)
    assert lines[0] == "step 75 000/200 000 (38 %), 15 000 steps/s, 8 s left"
    assert lines[-1].startswith("step 200 000/200 000 (100 %), 15 000 steps/s, done in 13 s")
    assert show.closed


def test_close_shows_the_last_step_once():
    out, clock = io.StringIO(), Clock()
    show = ProgressBar(10_000, 2000, stream=out, clock=clock)
    clock.t = 1.0
    show(3000)  # not yet 5 s: no line
    assert out.getvalue() == ""
    show.close()
    show.close()
    show(4000)  # closed: ignored
    assert out.getvalue() == "step 3 000/10 000 (30 %), 1 000 steps/s, 7 s left\n"


def test_a_terminal_gets_a_live_tqdm_bar():
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    with os.fdopen(slave, "w") as tty:
        with ProgressBar(5000, stream=tty) as show:
            assert show.live
            for step in range(1000, 5001, 1000):
                show(step)
    text = ""
    while select.select([master], [], [], 0.5)[0]:
        try:
            chunk = os.read(master, 10_000)
        except OSError:  # Linux: EIO once the other end is closed and all is read
            break
        if not chunk:
            break
        text += chunk.decode()
    os.close(master)
    assert "\r" in text and "5.00k/5.00k" in text


def test_stderr_redirected_to_a_pipe_gets_plain_lines():
    code = (
        "from homeokinesis.experiment.progress import progress_bar\n"
        "show = progress_bar(5000, interval=0.0)\n"
        "for step in range(1000, 5001, 1000):\n"
        "    show(step)\n"
    )
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True
    )
    lines = run.stderr.splitlines()
    assert "\r" not in run.stderr
    assert [line.split(" (")[0] for line in lines] == [f"step {k} 000/5 000" for k in range(1, 6)]
