"""Run directories: create one, record provenance, run, resume.

Layout and columns: docs/run-directory.md.
"""

from __future__ import annotations

import datetime as _dt
import json
import platform
import subprocess
import sys
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import tomli_w

from homeokinesis import __version__
from homeokinesis.config import from_mapping, to_mapping
from homeokinesis.errors import ConfigError, HomeokinesisError
from homeokinesis.experiment.config import RunConfig, upgrade_mapping
from homeokinesis.experiment.runner import Simulation, latest_checkpoint


def to_toml(mapping: dict[str, Any]) -> str:
    """Nested dicts (tables), lists of dicts (arrays of tables) and scalars as TOML.

    TOML has no null: a None value is left out of its table and reads back as its
    default, which is None for every optional setting. Written by tomli-w, which writes a
    float as its shortest repr, so every float and int reads back exactly.
    """
    return tomli_w.dumps(_toml_value(mapping))


def _toml_value(v: Any) -> Any:
    """``v`` with None left out of its tables and tuples made lists, for tomli-w."""
    if _is_table(v):
        return {k: _toml_value(x) for k, x in v.items() if x is not None}
    if isinstance(v, list | tuple):
        if any(x is None for x in v):
            raise TypeError(f"cannot write None inside an array to TOML: {v!r}")
        return [_toml_value(x) for x in v]
    return v


def _is_table(v: Any) -> bool:
    return isinstance(v, Mapping)


def load_config_file(path: Path) -> dict[str, Any]:
    """A TOML config file as a mapping (validated later by RunConfig).

    Raises:
        ConfigError: one line naming the file: it does not exist, is a directory, cannot
            be read, is binary or not UTF-8 text, or is not valid TOML.
    """
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"config file {path} does not exist") from None
    except IsADirectoryError:
        raise ConfigError(f"config file {path} is a directory, not a TOML file") from None
    except PermissionError:
        raise ConfigError(f"config file {path} cannot be read: permission denied") from None
    except OSError as exc:
        raise ConfigError(f"config file {path} cannot be read: {exc.strerror or exc}") from None
    if b"\0" in data:
        raise ConfigError(
            f"config file {path} is a binary file (a NUL byte at offset {data.index(0)}), "
            "not a TOML text file"
        )
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"config file {path} is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset "
            f"{exc.start}); TOML files are UTF-8"
        ) from None
    try:
        return tomllib.loads(text)
    except (ValueError, RecursionError) as exc:
        # TOMLDecodeError is a ValueError, as is an integer of more than 4300 digits;
        # the parser recurses once per level of nested arrays
        reason = " ".join(str(exc).split()) or type(exc).__name__
        raise ConfigError(f"config file {path} is not valid TOML: {reason}") from None


def git_revision() -> str | None:
    """The git revision of the package's source tree (with '-dirty'), if it is one."""
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return rev + ("-dirty" if dirty else "")


def _meta(cfg: RunConfig, sim: Simulation) -> dict[str, Any]:
    return {
        "homeokinesis": __version__,
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "git_revision": git_revision(),
        "command": sys.argv,
        "started": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "scenario": cfg.scenario,
        "steps": cfg.steps,
        "seed": cfg.seed,
        "control_interval": cfg.control_interval,
        "timestep": cfg.world.timestep,
        "log_every": cfg.log_every,
        "param_log_every": cfg.param_log_every,
        "agents": [
            {
                "prefix": a.prefix,
                "robot": cfg.robot,
                "n_sensors": a.robot.n_sensors,
                "n_motors": a.robot.n_motors,
                "channel_names": list(a.robot.joint_names),
                "observable_names": list(a.robot.observable_names),
                # e.g. the stamper's free-swing eigenfrequencies (controller off)
                "characterization": sim.world.characterize(i),
            }
            for i, a in enumerate(sim.agents)
        ],
        "events": [to_mapping(e) for e in cfg.events],
        "signal_columns": sim.signal_columns,
        "param_columns": sim.param_columns,
    }


def create(cfg: RunConfig, out: Path, *, overwrite: bool = False) -> Simulation:
    """Make the run directory ``out`` with config, model and provenance; return the sim.

    Raises:
        HomeokinesisError: ``out`` already holds a run and ``overwrite`` is False.
    """
    out = Path(out)
    if (out / "config.toml").exists() and not overwrite:
        raise HomeokinesisError(
            f"{out} already holds a run; choose another --out, or `homeokinesis resume {out}`"
        )
    out.mkdir(parents=True, exist_ok=True)
    sim = Simulation(cfg, out)
    (out / "config.toml").write_text(to_toml(to_mapping(cfg)))
    description = sim.model_xml()
    if description is not None:
        (out / "model.xml").write_text(description)
    (out / "meta.json").write_text(json.dumps(_meta(cfg, sim), indent=2))
    return sim


def read_config(run_dir: Path) -> RunConfig:
    """The effective config stored in a run directory."""
    path = Path(run_dir) / "config.toml"
    if not path.exists():
        raise HomeokinesisError(f"{run_dir} is not a run directory (no config.toml)")
    return from_mapping(RunConfig, upgrade_mapping(load_config_file(path)))


def execute(sim: Simulation, until: int, *, progress: bool = True) -> Simulation:
    """Run ``sim`` to step ``until`` with a progress bar; metrics and plots at the end."""
    from homeokinesis.experiment import control
    from homeokinesis.experiment.progress import progress_bar

    control.attach(sim)  # `homeokinesis set DIR key=value` reaches the run
    show = progress_bar(until, sim.step) if progress else None
    try:
        sim.run(until, progress=show)
    finally:
        if show is not None:
            show.close()  # run() reports every 1000 steps: the bar may not be at its end
    if sim.interrupted:
        print(
            f"\ninterrupted at step {sim.step}: logs and a checkpoint are written; "
            f"continue with `homeokinesis resume {sim.run_dir}`",
            file=sys.stderr,
        )
    finish(sim.run_dir)
    return sim


def finish(run_dir: Path) -> dict[str, Any]:
    """Compute metrics.json, the plots and report.html from the files on disk."""
    from homeokinesis.analysis.metrics import write_metrics
    from homeokinesis.analysis.plots import make_plots
    from homeokinesis.analysis.report import write_report

    metrics = write_metrics(run_dir)
    make_plots(run_dir)
    write_report(run_dir)
    return metrics


def resume(run_dir: Path, *, steps: int | None = None) -> Simulation:
    """Continue a run from its latest checkpoint, to ``steps`` (default: its config's)."""
    run_dir = Path(run_dir)
    cfg = read_config(run_dir)
    ckpt = latest_checkpoint(run_dir)
    if ckpt is None:
        raise HomeokinesisError(f"{run_dir} has no checkpoint to resume from")
    if steps is not None:
        import dataclasses

        cfg = dataclasses.replace(cfg, steps=steps)
        (run_dir / "config.toml").write_text(to_toml(to_mapping(cfg)))
    sim = Simulation(cfg, run_dir)
    sim.restore(ckpt)
    if sim.step >= cfg.steps:
        raise HomeokinesisError(
            f"{run_dir} is complete ({sim.step} of {cfg.steps} steps); pass --steps to extend it"
        )
    return sim
