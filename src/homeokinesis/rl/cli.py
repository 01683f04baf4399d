"""The ``homeokinesis rl`` command: train SB3's SAC or TD3 with self-organised exploration.

Kept apart from :mod:`homeokinesis.cli` (which adds it with :func:`add_parser`); nothing
heavy (torch, SB3) is imported until the command runs.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import signal
import sys
from pathlib import Path
from typing import Any

from homeokinesis.errors import HomeokinesisError


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add the ``rl`` subcommand to the CLI's subparsers ``sub``."""
    r = sub.add_parser(
        "rl",
        help="train SAC/TD3 (Stable-Baselines3) with DEP-RL's exploration; a run directory",
        description="Train an off-policy agent on a Gymnasium env, exploring with a "
        "self-organising controller (DEP by default) as DEP-RL does, and write a run "
        "directory (config.toml, meta.json, curves/*.parquet, checkpoints, report.html). "
        "`--resume DIR` continues one from its last checkpoint. Needs "
        "pip install 'homeokinesis[rl]'. See docs/rl.md.",
    )
    r.add_argument(
        "env", nargs="?", help="Gymnasium env id, e.g. Ant-v5, homeokinesis/MyoLegsWalk-v0"
    )
    r.add_argument("--algo", choices=("sac", "td3"), help="the algorithm (default sac)")
    r.add_argument(
        "--scheme",
        choices=("init_explore", "det_switch", "stoch_switch", "dep_only", "none"),
        help="who acts when (default stoch_switch, the paper's; none: no explorer)",
    )
    r.add_argument("--rule", help="the explorer's learning rule (default dep, DEP-RL's variant)")
    r.add_argument("--steps", type=int, help="env steps (default 100000; with --resume: new total)")
    r.add_argument("--seed", type=int, help="seed of the run (default 0)")
    r.add_argument("--out", help="run directory (default runs/rl-ENV-SCHEME-seedS-TIME)")
    r.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="change a setting, e.g. explore.intervention_proba=0.001 (repeatable)",
    )
    r.add_argument("--config", help="a TOML file of settings (applied before --set)")
    r.add_argument("--resume", metavar="DIR", help="continue the run in DIR")
    r.add_argument("--quiet", action="store_true", help="no progress lines")
    r.set_defaults(func=command)
    return r


def build_config(args: argparse.Namespace) -> Any:
    """The RLConfig of the arguments (ConfigError: one line naming the bad setting)."""
    import dataclasses

    from homeokinesis.config import from_mapping, parse_value, replace_path
    from homeokinesis.controllers.registry import rule_config
    from homeokinesis.rl.config import RLConfig
    from homeokinesis.storage.tomlfile import load_config_file

    cfg = from_mapping(RLConfig, load_config_file(Path(args.config)) if args.config else {})
    top = {
        k: v
        for k, v in (("env", args.env), ("algo", args.algo), ("steps", args.steps))
        if v is not None
    }
    if args.seed is not None:
        top["seed"] = args.seed
    cfg = dataclasses.replace(cfg, **top)
    if args.rule is not None:
        controller = rule_config(args.rule, **({"variant": "deprl"} if args.rule == "dep" else {}))
        cfg = dataclasses.replace(
            cfg, explore=dataclasses.replace(cfg.explore, controller=controller)
        )
    if args.scheme is not None:
        cfg = replace_path(cfg, "explore.scheme", args.scheme)
    for item in args.set or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise HomeokinesisError(f"--set needs key=value, got {item!r}")
        cfg = replace_path(cfg, key.strip(), parse_value(value.strip()))
    return cfg


def command(args: argparse.Namespace) -> int:
    """Run (or resume) and print where the run directory is."""
    try:
        from homeokinesis.rl import run as rl_run
    except ImportError as exc:
        raise HomeokinesisError(
            f"the rl command needs the rl extra ({exc.name} is missing): "
            "pip install 'homeokinesis[rl]'"
        ) from None
    if args.resume:
        if args.env or args.algo or args.scheme or args.rule or args.set or args.config:
            raise HomeokinesisError(
                "--resume takes its settings from the run directory; give only --steps"
            )
        run = rl_run.resume(Path(args.resume), steps=args.steps)
        print(
            f"resuming {args.resume} at step {run.model.num_timesteps} of {run.cfg.steps}",
            file=sys.stderr,
        )
    else:
        if not args.env:
            raise HomeokinesisError("give an env id (e.g. Ant-v5), or --resume DIR")
        cfg = build_config(args)
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        name = cfg.env.replace("/", "-")
        out = Path(args.out or f"runs/rl-{name}-{cfg.explore.scheme}-seed{cfg.seed}-{stamp}")
        run = rl_run.create(cfg, out)
        print(f"run directory: {out}", file=sys.stderr)
    try:
        run.train(progress=not args.quiet)
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (Interrupted)
        from homeokinesis.rl.run import latest_checkpoint
        from homeokinesis.run.interrupts import Interrupted, signal_name

        signum = getattr(exc, "signum", signal.SIGINT)
        ckpt = latest_checkpoint(run.out)
        where = f"its last checkpoint is {ckpt.name}" if ckpt else "it has no checkpoint yet"
        raise Interrupted(
            signum,
            f"stopped by {signal_name(signum)} at step {run.model.num_timesteps}; {where}; "
            f"continue with `homeokinesis rl --resume {run.out}`",
        ) from None
    finally:
        run.close()
    print(f"report: {run.out / 'report.html'}", file=sys.stderr)
    return 0
