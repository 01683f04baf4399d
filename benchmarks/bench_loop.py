"""Control steps per second of the default snake with logging on, beside bare physics.

Run: .venv/bin/python benchmarks/bench_loop.py [--steps N] [--repeats R] [--rule R ...]

Both are measured in the same process, interleaved, on the same compiled model and the
same trajectory: each repeat first runs the runner's hot loop (sensors, noise,
controller, motors, logging into Parquet chunks, physics) for N control steps, then
replays the motor commands it sent through bare ``mj_step(model, data, nstep=k)`` from
the same starting state, so both loops see the same contacts. Medians over repeats.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from homeokinesis.analysis.logs import read_stream
from homeokinesis.controllers import RULES
from homeokinesis.run.config import build_config
from homeokinesis.run.runner import Simulation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10_000, help="control steps per repeat")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--scenario", default="snake")
    parser.add_argument(
        "--rule", action="append", choices=list(RULES), help="learning rule(s); default all"
    )
    args = parser.parse_args()
    for rule in args.rule or list(RULES):
        measure(args, rule)


def measure(args: argparse.Namespace, rule: str) -> None:
    """Time the closed loop of ``rule`` against bare physics on its own trajectory."""
    base = build_config(args.scenario, settings=[("controller.rule", rule)])
    cfg = dataclasses.replace(
        base,
        steps=args.steps * (args.repeats + 1),
        checkpoint_every=10**9 // base.chunk_steps * base.chunk_steps,
    )
    if args.steps % cfg.chunk_steps:
        raise SystemExit(f"--steps must be a multiple of chunk_steps = {cfg.chunk_steps}")
    with tempfile.TemporaryDirectory() as tmp:
        sim = Simulation(cfg, Path(tmp))
        sim.run(args.steps, final=False)  # warm-up: compile, and let the snake come alive
        model, k = sim.model, cfg.substeps
        replay = mujoco.MjData(model)
        loop_t, bare_t = [], []
        for _ in range(args.repeats):
            mujoco.mj_copyData(replay, model, sim.data)
            start = sim.step
            t0 = time.perf_counter()
            sim.run(start + args.steps, final=False)  # its chunks are flushed inside
            loop_t.append((time.perf_counter() - t0) / args.steps)
            sim.wait_for_logs()  # not timed: the writer thread may still hold the chunk
            ctrl = _sent_commands(Path(tmp), sim, start, args.steps)
            t0 = time.perf_counter()
            for t in range(args.steps):
                replay.ctrl[:] = ctrl[t]
                mujoco.mj_step(model, replay, nstep=k)
            bare_t.append((time.perf_counter() - t0) / args.steps)
            if not np.array_equal(replay.qpos, sim.data.qpos):
                raise SystemExit("replay diverged from the closed loop: not the same trajectory")
    lo, ba = float(np.median(loop_t)), float(np.median(bare_t))
    print(
        f"scenario {args.scenario}, rule {rule}: {k} physics steps of {cfg.world.timestep} s "
        f"per control step; {args.repeats} repeats of {args.steps} steps, same trajectory"
    )
    print(f"bare physics : {1 / ba:10,.0f} control steps/s ({ba * 1e6:6.1f} us)")
    print(f"closed loop  : {1 / lo:10,.0f} control steps/s ({lo * 1e6:6.1f} us), logging on")
    print(
        f"ratio        : {ba / lo:.2f} of bare speed; controller + logging = "
        f"{(lo - ba) / ba:.2f} of physics time ({(lo - ba) * 1e6:.1f} us per step)"
    )
    print(f"200 000 steps: about {200_000 * lo:.1f} s in the loop")


def _sent_commands(run_dir: Path, sim: Simulation, start: int, steps: int) -> np.ndarray:
    """The data.ctrl values of steps [start, start + steps), from the logged motors."""
    log = read_stream(run_dir, "signals")
    rows = np.flatnonzero((log["step"] >= start) & (log["step"] < start + steps))
    scratch = mujoco.MjData(sim.model)
    out = np.empty((len(rows), sim.model.nu))
    for t, r in enumerate(rows):
        for a in sim.agents:  # the robot's own mapping from motor values to data.ctrl
            y = np.array([log[f"{a.prefix}/y{i}"][r] for i in range(a.robot.n_motors)])
            a.robot.write_motors(scratch, y)
        out[t] = scratch.ctrl
    return out


if __name__ == "__main__":
    main()
