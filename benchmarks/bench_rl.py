"""DEP-RL's exploration against none: learning curves and final returns over seeds.

Run: PYTHONPATH=src .venv/bin/python benchmarks/bench_rl.py --root runs/bench-rl
[--tasks Ant-v5,homeokinesis/MyoLegsWalk-v0] [--seeds 0,1,2] [--steps 100000]
[--algo sac] [--set KEY=VALUE ...] [--table-only]

For every task x {dep, none} x seed it trains one run directory,
``ROOT/TASK/ARM/seed-S`` (``homeokinesis rl`` with the same settings): ``dep`` explores
with DEP as DEP-RL does (stoch_switch: the policy acts, DEP learns on every step and
takes over with probability 4e-4 for 5 steps; the warm-up is DEP's), ``none`` is the
plain algorithm (its warm-up is SB3's uniform random actions). The same algorithm, the
same budget, the same seeds; evaluations run the policy alone, deterministically.

Resumable: a finished run is skipped, a partial one resumes from its last checkpoint
(bit for bit), so the whole table can be made over several sessions; run the same
command again. ``--table-only`` only reads what is there.

Writes ``ROOT/table.md`` and ``ROOT/table.json`` (per task and arm: seeds done, final
evaluation return mean ± sd over seeds and its 95 % confidence interval (Student's t),
the same of each run's mean evaluation return from step CURVE_FROM on (the curve's level
over training, less noisy than its last point), the explorer's share of the training
wall time) and ``ROOT/curves.png`` (evaluation
return against env steps, mean ± sd over seeds), and prints the table.

The explorer's share of wall time is measured inside each run: the time spent in the
explorer's batched controller calls (sensor scaling included) over the wall time of
SB3's ``learn`` calls (collection, env steps and gradient updates), from summary.json;
the last column adds all else the exploration does per step (the schedule's draw,
reading the sensors, replacing the actions, the episode records).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from homeokinesis.config import parse_value, replace_path
from homeokinesis.controllers.registry import rule_config
from homeokinesis.rl import run as rl_run
from homeokinesis.rl.config import RLConfig

#: DEP settings per task: DEP-RL's MyoLeg walking configuration for the muscle legs
#: (reference: docs/deprl-dep-reference.md), its defaults elsewhere
DEP_SETTINGS = {
    "homeokinesis/MyoLegsWalk-v0": {"kappa": 1169.7, "tau": 40, "bias_rate": 0.002},
}
#: t_{0.975, df} for df = 1..30 (two-sided 95 %); 1.96 beyond
T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179,
        2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064,
        2.060, 2.056, 2.052, 2.048, 2.045, 2.042)  # fmt: skip
ARMS = ("dep", "none")


def run_config(task: str, arm: str, seed: int, args: argparse.Namespace) -> RLConfig:
    cfg = RLConfig(env=task, algo=args.algo, steps=args.steps, seed=seed)
    if arm == "dep":
        controller = rule_config("dep", variant="deprl", **DEP_SETTINGS.get(task, {}))
        cfg = replace_path(cfg, "explore.controller", controller)
        cfg = replace_path(cfg, "explore.scheme", "stoch_switch")
    else:
        cfg = replace_path(cfg, "explore.scheme", "none")
    for item in args.set or []:
        key, _, value = item.partition("=")
        cfg = replace_path(cfg, key.strip(), parse_value(value.strip()))
    return cfg


def run_dir(root: Path, task: str, arm: str, seed: int) -> Path:
    return root / task.replace("/", "-") / arm / f"seed-{seed}"


def finished(d: Path, steps: int) -> bool:
    p = d / "summary.json"
    return p.is_file() and json.loads(p.read_text())["step"] >= steps


def train_all(root: Path, args: argparse.Namespace) -> None:
    for task in args.tasks:
        for seed in args.seeds:
            for arm in ARMS:
                d = run_dir(root, task, arm, seed)
                if finished(d, args.steps):
                    continue
                if rl_run.latest_checkpoint(d) is not None:
                    print(f"resuming {d}", file=sys.stderr)
                    run = rl_run.resume(d, steps=args.steps)
                else:
                    print(f"starting {d}", file=sys.stderr)
                    run = rl_run.create(run_config(task, arm, seed, args), d, overwrite=True)
                try:
                    run.train(progress=not args.quiet)
                finally:
                    run.close()


#: The curve's mean is taken over the evaluations from this step on (after the
#: warm-up and the first learning steps, where both arms still act as at the start)
CURVE_FROM = 15_000


def _final(d: Path) -> tuple[float, float | None, float | None, float | None] | None:
    """(final evaluation mean return, explorer share, exploration share, mean evaluation
    return from CURVE_FROM on, None for a run shorter than that) of a finished run, else
    None."""
    from homeokinesis.rl import curves
    from homeokinesis.rl.report import eval_summary

    p = d / "summary.json"
    if not p.is_file():
        return None
    s = json.loads(p.read_text())
    steps, means = (
        np.asarray(v) for v in eval_summary(curves.read(d / "curves" / "eval.parquet"))[:2]
    )
    return (
        s["final_eval_mean"],
        s["explorer_share_of_train_time"],
        s.get("exploration_share_of_train_time"),
        float(means[steps >= CURVE_FROM].mean()) if (steps >= CURVE_FROM).any() else None,
    )


def _mean_sd_ci(values: np.ndarray) -> tuple[float, float, list[float]]:
    """Mean, sd (ddof 1) and the 95 % confidence interval of the mean (Student's t)."""
    n = len(values)
    sd = float(np.std(values, ddof=1)) if n > 1 else float("nan")
    t = T975[n - 2] if 1 < n <= 31 else 1.96
    half = t * sd / math.sqrt(n) if n > 1 else float("nan")
    mean = float(values.mean())
    return mean, sd, [mean - half, mean + half]


def table(root: Path, args: argparse.Namespace) -> list[dict[str, Any]]:
    rows = []
    for task in args.tasks:
        for arm in ARMS:
            got = [
                f
                for seed in args.seeds
                if finished(d := run_dir(root, task, arm, seed), args.steps)
                and (f := _final(d)) is not None
            ]
            finals = np.array([g[0] for g in got])
            shares = [g[1] for g in got if g[1] is not None]
            overheads = [g[2] for g in got if g[2] is not None]
            n = len(finals)
            row: dict[str, Any] = {"task": task, "arm": arm, "seeds": n, "steps": args.steps}
            if n:
                mean, sd, ci = _mean_sd_ci(finals)
                curve = np.array([g[3] for g in got if g[3] is not None])
                cmean, csd, cci = (
                    _mean_sd_ci(curve) if len(curve) == n else (None, None, [None, None])
                )
                row |= {
                    "final_mean": mean,
                    "final_sd": sd,
                    "ci95": ci,
                    "finals": finals.tolist(),
                    "curve_mean": cmean,
                    "curve_sd": csd,
                    "curve_ci95": cci,
                    "curves": curve.tolist(),
                    "explorer_share": float(np.mean(shares)) if shares else None,
                    "exploration_share": float(np.mean(overheads)) if overheads else None,
                }
            rows.append(row)
    return rows


def markdown(rows: list[dict[str, Any]]) -> str:
    out = [
        "| task | exploration | seeds | steps | final eval return (mean ± sd) | 95 % CI | "
        f"eval return from step {CURVE_FROM} on (mean ± sd) | 95 % CI | "
        "explorer's share of train time | all exploration work's share |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if not r["seeds"]:
            out.append(f"| {r['task']} | {r['arm']} | 0 | {r['steps']} |" + " - |" * 6)
            continue
        share, work = (
            "-" if r[k] is None else f"{100 * r[k]:.2f} %"
            for k in ("explorer_share", "exploration_share")
        )
        lo, hi = r["ci95"]
        clo, chi = r["curve_ci95"]
        level = (
            "- | -"
            if r["curve_mean"] is None
            else f"{r['curve_mean']:.1f} ± {r['curve_sd']:.1f} | [{clo:.1f}, {chi:.1f}]"
        )
        out.append(
            f"| {r['task']} | {r['arm']} | {r['seeds']} | {r['steps']} | "
            f"{r['final_mean']:.1f} ± {r['final_sd']:.1f} | [{lo:.1f}, {hi:.1f}] | {level} | "
            f"{share} | {work} |"
        )
    return "\n".join(out) + "\n"


def figure(root: Path, args: argparse.Namespace) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from homeokinesis.rl import curves
    from homeokinesis.rl.report import eval_summary

    fig, axes = plt.subplots(1, len(args.tasks), figsize=(6 * len(args.tasks), 4), squeeze=False)
    for ax, task in zip(axes[0], args.tasks):
        for arm, color in zip(ARMS, ("tab:orange", "tab:blue")):
            per_seed = []
            for seed in args.seeds:
                rows = curves.read(run_dir(root, task, arm, seed) / "curves" / "eval.parquet")
                if rows:
                    per_seed.append(eval_summary(rows)[:2])
            if not per_seed:
                continue
            n = min(len(s) for s, _ in per_seed)  # the steps all seeds have reached
            steps = per_seed[0][0][:n]
            means = np.array([m[:n] for _, m in per_seed])
            mu, sd = means.mean(axis=0), means.std(axis=0)
            ax.plot(steps, mu, color=color, label=f"{arm} ({len(per_seed)} seeds)")
            ax.fill_between(steps, mu - sd, mu + sd, color=color, alpha=0.2)
        ax.set_title(task)
        ax.set_xlabel("env steps")
        ax.set_ylabel("evaluation return (policy alone)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    path = root / "curves.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--root", required=True, help="the persistent folder of the run dirs")
    p.add_argument("--tasks", default="Ant-v5,homeokinesis/MyoLegsWalk-v0")
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--algo", default="sac", choices=("sac", "td3"))
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="a setting of every run")
    p.add_argument("--table-only", action="store_true")
    p.add_argument("--quiet", action="store_true")
    args = p.parse_args()
    args.tasks = [t for t in args.tasks.split(",") if t]
    args.seeds = [int(s) for s in args.seeds.split(",") if s]
    root = Path(args.root)
    root.mkdir(parents=True, exist_ok=True)
    if not args.table_only:
        train_all(root, args)
    rows = table(root, args)
    text = markdown(rows)
    (root / "table.md").write_text(text)
    (root / "table.json").write_text(json.dumps(rows, indent=1) + "\n")
    print(text)
    print(f"curves: {figure(root, args)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
