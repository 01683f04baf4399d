"""Control steps per second of the default snake with logging on, beside bare physics.

Run: .venv/bin/python benchmarks/bench_loop.py [--steps N] [--repeats R]

Both are measured in the same process, interleaved, on the same compiled model: the
bare loop is ``mj_step(model, data, nstep=substeps)`` alone; the closed loop is the
runner's hot loop (sensors, noise, controller, motors, logging into Parquet chunks,
physics). Medians over the repeats.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from homeokinesis.experiment.config import scenario
from homeokinesis.experiment.runner import Simulation


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000, help="control steps per repeat")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--scenario", default="snake")
    args = parser.parse_args()
    cfg = dataclasses.replace(
        scenario(args.scenario),
        steps=args.steps * (args.repeats + 1),
        checkpoint_every=10**9,
        chunk_steps=10_000,
    )
    with tempfile.TemporaryDirectory() as tmp:
        sim = Simulation(cfg, Path(tmp))
        sim.run(args.steps)  # warm-up: compile, and let the snake come alive
        bare = Simulation(cfg, None)
        bare.data = mujoco.MjData(sim.model)
        mujoco.mj_copyData(bare.data, sim.model, sim.data)
        loop_t, bare_t = [], []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            sim.run(sim.step + args.steps)
            loop_t.append((time.perf_counter() - t0) / args.steps)
            m, d, k = sim.model, bare.data, cfg.substeps
            t0 = time.perf_counter()
            for _ in range(args.steps):
                mujoco.mj_step(m, d, nstep=k)
            bare_t.append((time.perf_counter() - t0) / args.steps)
    lo, ba = float(np.median(loop_t)), float(np.median(bare_t))
    print(
        f"scenario {args.scenario}: {cfg.substeps} physics steps of {cfg.world.timestep} s "
        f"per control step"
    )
    print(f"bare physics : {1 / ba:10,.0f} control steps/s ({ba * 1e6:6.1f} us)")
    print(f"closed loop  : {1 / lo:10,.0f} control steps/s ({lo * 1e6:6.1f} us), logging on")
    print(
        f"ratio        : {ba / lo:.2f} of bare speed; controller+logging = "
        f"{(lo - ba) / ba:.2f} of physics time"
    )
    print(f"200 000 steps: about {200_000 * lo:.1f} s")


if __name__ == "__main__":
    main()
