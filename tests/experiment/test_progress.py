"""The progress display: a tqdm bar in a terminal, plain lines in files and pipes."""

import fcntl
import io
import os
import select
import struct
import subprocess
import sys
import termios

import pytest

from homeokinesis.run.progress import ProgressBar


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


@pytest.mark.parametrize("compiling", [None, 12.0])
def test_a_terminal_gets_a_live_tqdm_bar(compiling):
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    with os.fdopen(slave, "w") as tty:
        with ProgressBar(5000, stream=tty, compiling=compiling) as show:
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
    # the bar starts once compiled, from the step reached then
    assert ("compiling the controller (once, about 12 s)" in text) == (compiling is not None)
    assert ("compiled in" in text) == (compiling is not None)


def test_stderr_redirected_to_a_pipe_gets_plain_lines():
    code = (
        "from homeokinesis.run.progress import progress_bar\n"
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


def test_compilation_is_announced_and_left_out_of_the_rate_and_time_left():
    out, clock = io.StringIO(), Clock()
    show = ProgressBar(200_000, stream=out, interval=5.0, clock=clock, compiling=15.0)
    assert out.getvalue() == "compiling the controller (once, about 15 s) ...\n"
    clock.t = 11.0  # the first 1000 steps took the compilation
    show(1000)
    assert show.compiled_in == 11.0
    for step in range(2000, 200_001, 1000):
        clock.t = 11.0 + (step - 1000) / 10_000  # then 10 000 steps/s
        show(step)
    lines = out.getvalue().splitlines()
    assert lines[1] == "compiled in 11 s"
    assert lines[2] == "step 51 000/200 000 (26 %), 10 000 steps/s, 15 s left"
    assert lines[-1] == (
        "step 200 000/200 000 (100 %), 10 000 steps/s, done in 31 s (11 s of it compiling)"
    )


def test_frames_are_counted_in_frames_with_a_decimal_rate():
    out, clock = io.StringIO(), Clock()
    show = ProgressBar(400, stream=out, interval=5.0, clock=clock, unit="frame")
    clock.t = 6.0
    show(21)
    assert out.getvalue() == "frame 21/400 (5 %), 3.5 frames/s, 1 min 48 s left\n"


COUNTER = """
import numba

@numba.njit(cache=True)
def twice(x):
    return 2 * x
"""


def test_a_kernel_needs_compiling_until_numba_caches_it(tmp_path):
    (tmp_path / "kern.py").write_text(COUNTER)
    code = (
        "import sys; sys.path.insert(0, sys.argv[1])\n"
        "from kern import twice\n"
        "from homeokinesis.run.progress import needs_compiling\n"
        "before = needs_compiling(twice)\n"
        "twice(2.0)\n"
        "print(before, needs_compiling(twice))\n"
    )

    def ask() -> str:
        run = subprocess.run(
            [sys.executable, "-c", code, str(tmp_path)],
            capture_output=True,
            text=True,
            timeout=120,
            check=True,
        )
        return run.stdout.strip()

    assert ask() == "True False"  # a cold cache: compiled here, then known
    assert ask() == "False False"  # the next process finds it on disk


def test_the_controllers_compile_estimate(monkeypatch):
    import numba

    from homeokinesis.controllers.base import Kernel
    from homeokinesis.run.progress import COMPILE_SECONDS, compile_estimate

    @numba.njit  # no cache: compiled in every process, until it is called
    def step_one(x):
        return x + 1

    class Ctrl:
        def kernel(self):
            return Kernel(step_one, None, None, None)

    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    monkeypatch.setattr(os, "getloadavg", lambda: (0.5, 0.5, 0.5))
    assert compile_estimate([Ctrl(), Ctrl()]) == COMPILE_SECONDS
    monkeypatch.setattr(os, "getloadavg", lambda: (8.0, 3.0, 1.0))  # busy: 4 a core
    assert compile_estimate([Ctrl()]) == 4 * COMPILE_SECONDS
    step_one(1)
    assert compile_estimate([Ctrl()]) is None
    assert compile_estimate([]) is None
