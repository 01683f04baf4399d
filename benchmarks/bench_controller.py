"""Microseconds per controller step: the public ``ctrl.step(x)`` with its input checks.

Run: .venv/bin/python benchmarks/bench_controller.py [--quick]

For each n (n sensors = n motors) it times the compiled controller, a plain numpy
step built from the pure rule (the reference implementation) and, at n = 5, a batch of
256 controllers in one call. Each figure is the median of several repeats measured in
the same run, interleaved, since this machine is shared and noisy. The closed loop is
a synthetic linear plant so the controller works in its normal regime.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

from homeokinesis import BatchedHomeokinetic, Homeokinetic
from homeokinesis.controllers.rule import learning_update


def _inputs(n: int, steps: int, seed: int = 0) -> np.ndarray:
    """A stream of sensor vectors from the controller's own closed loop on x' = 0.8 y."""
    rng = np.random.default_rng(seed)
    ctrl = Homeokinetic(n, n, seed=seed)
    x, xs = np.zeros(n), np.empty((steps, n))
    for t in range(steps):
        xs[t] = x
        x = 0.8 * ctrl.step(x) + 0.05 * rng.uniform(-1, 1, n)
    return xs


def _time_steps(step, xs: np.ndarray) -> float:
    t0 = time.perf_counter()
    for x in xs:
        step(x)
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer steps (smoke run)")
    parser.add_argument("--json", help="also write the results to this JSON file")
    args = parser.parse_args()
    repeats = 3 if args.quick else 7
    sizes = (2, 5, 10, 20, 50)
    results: dict[str, dict] = {}
    print(f"{platform.processor() or platform.machine()}, numpy {np.__version__}")
    print(f"{'n':>4} {'compiled us':>12} {'numpy ref us':>13} {'ratio':>7}")
    for n in sizes:
        steps = (2000 if args.quick else 20000) if n <= 20 else (500 if args.quick else 4000)
        xs = _inputs(n, steps)
        ctrl = Homeokinetic(n, n, seed=0)
        ctrl.step(xs[0])  # compile / load cache outside the timing
        ref = numpy_reference_step(n)
        ref_xs = xs[: max(200, steps // 20)]
        fast, slow = [], []
        for _ in range(repeats):
            fast.append(_time_steps(ctrl.step, xs))
            slow.append(_time_steps(ref, ref_xs))
        f, s = float(np.median(fast)), float(np.median(slow))
        results[f"n={n}"] = {"compiled_us": f, "numpy_reference_us": s, "ratio": s / f}
        print(f"{n:>4} {f:>12.2f} {s:>13.1f} {s / f:>6.0f}x")

    B, n = 256, 5
    batch = BatchedHomeokinetic(B, n, n, seed=0)
    X = np.repeat(_inputs(n, 2000)[:, None, :], B, axis=1)
    X += np.random.default_rng(1).uniform(-0.01, 0.01, size=X.shape)
    batch.step(X[0])
    per = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for Xt in X:
            batch.step(Xt)
        per.append((time.perf_counter() - t0) / (len(X) * B) * 1e6)
    pb = float(np.median(per))
    results["batch=256,n=5"] = {"us_per_controller_step": pb}
    print(f"batch of {B} at n={n}: {pb:.3f} us per controller step ({pb * B:.0f} us per call)")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=2)


if __name__ == "__main__":
    main()
