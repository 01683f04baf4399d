"""Microseconds per controller step of every rule: the public ``ctrl.step(x, out)``.

Run: .venv/bin/python benchmarks/bench_controller.py [--quick] [--rule R ...] [--json F]

For each rule and n (n sensors = n motors) it times the compiled controller through its
public step, input checks included, in the controller's own closed loop on the linear
plant x' = 0.8 y + noise (so it works in its normal regime); for the paper's rule also a
plain numpy step built from the pure rule (the reference implementation). Then, per
rule, a batch of 256 controllers at n = 5 (serial, the default), once on a quiet machine
and once with a second process keeping one core busy. Each figure is the median of
several repeats measured in the same run, interleaved, since this machine is shared and
noisy. LpzRobots' C++ figures (its facts file, same machine kind) are printed beside.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import platform
import time

import numpy as np

from homeokinesis import Batched, make_controller
from homeokinesis.controllers import RULES
from homeokinesis.controllers.rule import learning_update

# ../shared/reference/lpzrobots-facts.md: one step of its optimised C++ build, us
LPZROBOTS_US = {
    "homeokinetic": {2: 1.71, 5: 17.4, 10: 246, 20: 5214},  # InvertNChannelController
    "sox": {2: 1.36, 5: 2.98, 10: 10.95, 20: 57.3},
    "dep": {2: 0.43, 5: 0.75, 10: 1.96, 20: 8.11},
}


def _inputs(rule: str, n: int, steps: int, seed: int = 0) -> np.ndarray:
    """Sensor vectors from the rule's own closed loop on x' = 0.8 y + noise."""
    rng = np.random.default_rng(seed)
    ctrl = make_controller(rule, n, n, seed=seed)
    x, xs = np.zeros(n), np.empty((steps, n))
    for t in range(steps):
        xs[t] = x
        x = 0.8 * ctrl.step(x) + 0.05 * rng.uniform(-1, 1, n)
    return xs


def _time_steps(step, xs: np.ndarray, out: np.ndarray | None = None) -> float:
    t0 = time.perf_counter()
    if out is None:
        for x in xs:
            step(x)
    else:
        for x in xs:
            step(x, out)
    return (time.perf_counter() - t0) / len(xs) * 1e6


def numpy_reference_step(n: int):
    """A straightforward numpy controller step (learning + control) from the pure rule."""
    C, h, A, b = np.eye(n)[None] * 0.5, np.zeros((1, n)), np.eye(n)[None], np.zeros((1, n))
    state = {"C": C, "h": h, "A": A, "b": b, "x": None, "y": None}

    def step(x: np.ndarray) -> np.ndarray:
        if x.shape != (n,) or not np.isfinite(x).all():
            raise ValueError("bad input")
        if state["x"] is not None:
            out = learning_update(
                state["C"],
                state["h"],
                state["A"],
                state["b"],
                state["x"],
                state["y"],
                x[None],
                eps_c=0.1,
                eps_a=0.1,
            )
            state["C"], state["h"], state["A"], state["b"] = out
        y = np.tanh(state["C"][0] @ x + state["h"][0])
        state["x"], state["y"] = x[None], y[None]
        return y

    return step


def _busy(stop) -> None:
    while not stop.is_set():
        pass


def _batch_us(rule: str, B: int, n: int, repeats: int, steps: int) -> float:
    batch = Batched(rule, B, n, n, seed=0)
    X = np.repeat(_inputs(rule, n, steps)[:, None, :], B, axis=1)
    X += np.random.default_rng(1).uniform(-0.01, 0.01, size=X.shape)
    batch.step(X[0])
    per = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for Xt in X:
            batch.step(Xt)
        per.append((time.perf_counter() - t0) / (len(X) * B) * 1e6)
    return float(np.median(per))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps (smoke run)")
    parser.add_argument("--rule", action="append", choices=list(RULES), help="default: all")
    parser.add_argument("--json", help="also write the results to this JSON file")
    args = parser.parse_args()
    rules = args.rule or list(RULES)
    repeats = 3 if args.quick else 7
    sizes = (2, 5, 10, 20, 50)
    results: dict[str, dict] = {}
    print(f"{platform.processor() or platform.machine()}, numpy {np.__version__}")
    print(f"{'rule':<13} {'n':>3} {'step us':>9} {'LpzRobots us':>13} {'ratio':>7}  numpy ref us")
    for rule in rules:
        for n in sizes:
            steps = (2000 if args.quick else 20000) if n <= 20 else (500 if args.quick else 4000)
            xs = _inputs(rule, n, steps)
            ctrl = make_controller(rule, n, n, seed=0)
            out = np.empty(n)
            ctrl.step(xs[0], out)  # compile / load the cache outside the timing
            ref = numpy_reference_step(n) if rule == "homeokinetic" else None
            ref_xs = xs[: max(200, steps // 20)]
            fast, slow = [], []
            for _ in range(repeats):
                fast.append(_time_steps(ctrl.step, xs, out))
                if ref is not None:
                    slow.append(_time_steps(ref, ref_xs))
            f = float(np.median(fast))
            lpz = LPZROBOTS_US.get(rule, {}).get(n)
            row = {"step_us": f, "lpzrobots_us": lpz}
            line = f"{rule:<13} {n:>3} {f:>9.2f} "
            line += f"{lpz:>13.2f} {lpz / f:>6.1f}x" if lpz else f"{'':>13} {'':>7}"
            if slow:
                row["numpy_reference_us"] = float(np.median(slow))
                line += f"  {row['numpy_reference_us']:.1f}"
            results[f"{rule},n={n}"] = row
            print(line)

    B, n = 256, 5
    print(f"\nbatch of {B} at n = {n}, serial, us per member step (quiet; one core busy)")
    for rule in rules:
        steps = 500 if args.quick else 2000
        quiet = _batch_us(rule, B, n, repeats, steps)
        stop = mp.Event()
        hog = mp.Process(target=_busy, args=(stop,), daemon=True)
        hog.start()
        try:
            busy = _batch_us(rule, B, n, repeats, steps)
        finally:
            stop.set()
            hog.join()
        results[f"{rule},batch={B},n={n}"] = {"quiet_us": quiet, "busy_us": busy}
        print(f"{rule:<13} {quiet:7.3f} ; {busy:7.3f} ({busy / quiet:.2f}x)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)


if __name__ == "__main__":
    main()
