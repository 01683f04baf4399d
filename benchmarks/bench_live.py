"""Control steps per second of the default snake's loop with and without a live stream.

Run: .venv/bin/python benchmarks/bench_live.py [--steps N] [--repeats R] [--scenario S]

Two simulations of the same config and seed are stepped side by side in one process:
the same trajectory, bit for bit, so both see the same contacts. Both log into Parquet
chunks as a run does (default logging rates); the second also streams to a ``.rrd``
recording through ``attach_live`` (every sensor, motor and stat per logged row, the
rules' vectors per params row, heat maps and body poses decimated as watch.live says).
Each repeat times N steps of one, then N steps of the other (alternating which goes
first; the writer threads of both and the recording's encoder are idle at each start);
medians over repeats; also the process's CPU time (all threads) per step, which other
processes on the machine disturb less than the wall clock. The stream's cost must stay
under 10 %: ratio >= 0.9.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from homeokinesis.run.config import build_config
from homeokinesis.run.runner import Simulation
from homeokinesis.watch.live import attach_live


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10_000, help="control steps per repeat")
    parser.add_argument("--repeats", type=int, default=11)
    parser.add_argument("--scenario", default="snake")
    args = parser.parse_args()
    base = build_config(args.scenario)
    cfg = dataclasses.replace(
        base,
        steps=args.steps * (args.repeats + 1),
        checkpoint_every=10**9 // base.chunk_steps * base.chunk_steps,
    )
    with tempfile.TemporaryDirectory() as tmp:
        plain = Simulation(cfg, Path(tmp) / "plain")
        live = Simulation(cfg, Path(tmp) / "live")
        stream = attach_live(live, str(Path(tmp) / "live.rrd"))
        in_listener = [0.0]

        def timed(signal_rows: np.ndarray, param_rows: np.ndarray) -> None:
            t0 = time.perf_counter()
            stream(signal_rows, param_rows)
            in_listener[0] += time.perf_counter() - t0

        live.listeners[-1] = timed
        for sim in (plain, live):  # warm-up: compile, let the snake come alive
            sim.run(args.steps, final=False)
        times: dict[str, list[float]] = {"plain": [], "live": []}
        cpu: dict[str, list[float]] = {"plain": [], "live": []}
        listener: list[float] = []
        for r in range(args.repeats):
            order = [("plain", plain), ("live", live)]
            for name, sim in order if r % 2 == 0 else order[::-1]:
                # nothing of one left running in the background while the other is timed
                plain.wait_for_logs()
                live.wait_for_logs()
                stream.rec.flush()
                in_listener[0] = 0.0
                t0, c0 = time.perf_counter(), time.process_time()
                sim.run(sim.step + args.steps, final=False)
                times[name].append((time.perf_counter() - t0) / args.steps)
                cpu[name].append((time.process_time() - c0) / args.steps)
                if name == "live":
                    listener.append(in_listener[0] / args.steps)
        t_flush = time.perf_counter()
        stream.close()
        t_flush = time.perf_counter() - t_flush
        if not np.array_equal(plain.data.qpos, live.data.qpos):
            raise SystemExit("the two simulations diverged: not the same trajectory")
        size = (Path(tmp) / "live.rrd").stat().st_size
        rows = stream.sender.rows
        for sim in (plain, live):  # the writer threads done before the folder goes
            sim.wait_for_logs()
    p, lv = float(np.median(times["plain"])), float(np.median(times["live"]))
    cp, cl = float(np.median(cpu["plain"])), float(np.median(cpu["live"]))
    print(
        f"scenario {args.scenario}: {args.repeats} repeats of {args.steps} steps, same "
        f"trajectory; log_every {cfg.log_every}, param_log_every {cfg.param_log_every}"
    )
    print(f"loop, Parquet logs only : {1 / p:10,.0f} control steps/s ({p * 1e6:6.1f} us)")
    print(f"loop + live .rrd stream : {1 / lv:10,.0f} control steps/s ({lv * 1e6:6.1f} us)")
    print(
        f"ratio                   : {p / lv:.3f} of the medians (must be >= 0.9); the stream "
        f"costs {(lv - p) * 1e6:.1f} us per step"
    )
    print(
        f"CPU time, all threads   : {cp * 1e6:6.1f} us per step without, {cl * 1e6:6.1f} us with "
        f"the stream (ratio {cp / cl:.3f}); in the listener: {np.median(listener) * 1e6:.1f} us "
        "per step"
    )
    print(
        f"recording               : {rows} signal rows, {size / 1e6:.1f} MB "
        f"({size / rows:.0f} B per row); close() took {t_flush:.2f} s"
    )
    if p / lv < 0.9:
        raise SystemExit("the live stream slows the loop by more than 10 %")


if __name__ == "__main__":
    main()
