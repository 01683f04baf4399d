"""The ``homeokinesis`` command line. Parsing only: the work is done by the modules."""

from __future__ import annotations

import argparse
import sys

import numpy as np

from homeokinesis.errors import HomeokinesisError


def _demo(args: argparse.Namespace) -> int:
    """The controller alone on a synthetic linear plant x' = 0.8 y + noise."""
    from homeokinesis import Homeokinetic

    n = args.n
    rng = np.random.default_rng(args.seed)
    ctrl = Homeokinetic(n, n, seed=args.seed, init="small-random", init_c_scale=0.02)
    x = np.zeros(n)
    print(f"{'step':>7} {'E':>10} {'|xi|':>8} {'rho(L)':>7} {'max|C|':>7}")
    for t in range(args.steps):
        y = ctrl.step(x)
        x = 0.8 * y + 0.05 * rng.uniform(-1, 1, n)
        if (t + 1) % max(1, args.steps // 10) == 0:
            i = ctrl.inspect()
            print(
                f"{t + 1:>7} {i['E']:>10.4g} {i['xi_norm']:>8.4f} "
                f"{i['L_spectral_radius']:>7.3f} {np.abs(i['C']).max():>7.3f}"
            )
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    p = argparse.ArgumentParser(
        prog="homeokinesis",
        description="Self-organising robot control by the homeokinetic rule (Der et al. 2006).",
    )
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="the controller on a synthetic linear plant")
    d.add_argument("--steps", type=int, default=20000)
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--n", type=int, default=5, help="sensors = motors")
    d.set_defaults(func=_demo)
    return p


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except HomeokinesisError as exc:
        print(f"homeokinesis: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
