"""Run directories: create one, record provenance, run, resume.

Layout and columns: docs/run-directory.md.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import errno
import json
import platform
import re
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from homeokinesis._version import __version__
from homeokinesis.config import to_mapping
from homeokinesis.errors import ConfigError, HomeokinesisError
from homeokinesis.run.checkpoints import (
    config_differences,
    config_mapping,
    describe_differences,
    latest_checkpoint,
    read_state,
)
from homeokinesis.run.config import RunConfig, read_config
from homeokinesis.run.interrupts import Interrupted, signal_name
from homeokinesis.run.runner import Simulation
from homeokinesis.storage import manifest
from homeokinesis.storage.files import WriteError, remove_quietly, write_atomic
from homeokinesis.storage.layout import RUN_FILES, clear_but_lock, is_run_dir, undo_claim
from homeokinesis.storage.lock import RunLock, command_line
from homeokinesis.storage.meta import git_revision
from homeokinesis.storage.tomlfile import to_toml
from homeokinesis.worlds.base import sensor_names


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
                "sensor_names": list(sensor_names(a.robot)),
                "observable_names": list(a.robot.observable_names),
                # e.g. the stamper's free-swing eigenfrequencies (controller off)
                "characterization": sim.world.characterize(i),
            }
            for i, a in enumerate(sim.agents)
        ],
        "events": [to_mapping(e) for e in cfg.events],
        "signal_columns": sim.signal_columns,
        "param_columns": sim.param_columns,
        "config": config_mapping(cfg),
    }


def create(cfg: RunConfig, out: Path, *, overwrite: bool = False) -> Simulation:
    """Claim the run directory ``out``, write config, model, provenance and the
    checkpoint at step 0; return the sim, holding the directory's lock.

    All or nothing: if anything fails (or Ctrl-C comes) before it returns, what it wrote
    is removed again, so the same command can simply be run again.

    Args:
        cfg: the run's configuration.
        out: the run directory: new, or empty.
        overwrite: replace a run of ours that is there (not one in progress).

    Raises:
        HomeokinesisError: ``out`` is a file, cannot be made, holds a run (or a run is
            being written there, naming its process), or holds anything else.
        WriteError: the disk is full (nothing is kept).
    """
    out = Path(out)
    lock, created = _claim(out, overwrite=overwrite)
    try:
        # first: whoever sees the directory locked (`homeokinesis set`) finds the config
        write_atomic(out / "config.toml", to_toml(to_mapping(cfg)))
        sim = Simulation(cfg, out)
        sim.lock = lock
        description = sim.model_xml()
        listed = [out / "meta.json"]
        if description is not None:
            write_atomic(out / "model.xml", description)
            listed.append(out / "model.xml")
        write_atomic(out / "meta.json", json.dumps(_meta(cfg, sim), indent=2))
        sim.manifest.add({path: {} for path in listed})
        sim.checkpoint()  # step 0: whatever happens next, the run can be continued
    except BaseException as exc:
        undo_claim(out, lock, created=created)
        if isinstance(exc, KeyboardInterrupt):
            signum = getattr(exc, "signum", signal.SIGINT)
            raise Interrupted(
                signum,
                f"{signal_name(signum)} during start-up: nothing of the run was kept in {out}",
            ) from None
        if isinstance(exc, WriteError):
            raise WriteError(
                exc.path,
                exc.cause,
                after="Nothing of the run was kept; "
                + ("free some space, then " if exc.disk_full else "fix that, then ")
                + "run the same command again",
            ) from None
        raise
    return sim


def _claim(out: Path, *, overwrite: bool) -> tuple[RunLock, bool]:
    """Make ``out`` if needed and claim it for a new run; (its lock, whether made here)."""
    if out.exists() and not out.is_dir():
        raise HomeokinesisError(f"--out {out} is a file, not a directory; choose another --out")
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        above = next(p for p in out.parents if p.exists())
        raise HomeokinesisError(
            f"cannot make the run directory {out}: {above} is a file; choose another --out"
        ) from None
    except OSError as exc:
        raise _unwritable(out, exc) from None
    lock = RunLock(out, "run")
    content = sorted(p.name for p in out.iterdir())
    if not content:
        try:
            lock.claim()
        except PermissionError as exc:
            raise _unwritable(out, exc) from None
        except OSError as exc:
            if exc.errno == errno.EROFS:
                raise _unwritable(out, exc) from None
            raise
        return lock, created
    if not any(name in content for name in RUN_FILES):
        shown = ", ".join(content[:5]) + (
            f" and {len(content) - 5} more" if len(content) > 5 else ""
        )
        raise HomeokinesisError(
            f"{out} is not empty and is not a run directory (it holds {shown}); choose an "
            "empty or new --out"
        )
    lock.acquire()  # refused, naming the process, if a run or resume is writing it
    abandoned = not _has_progress(out)
    if not (abandoned or overwrite):
        lock.release(restore=True)
        missing = "" if "config.toml" in content else " (its config.toml is missing)"
        raise HomeokinesisError(
            f"{out} already holds a run{missing}; choose another --out, or continue it with "
            f"`homeokinesis resume {out}`"
        )
    clear_but_lock(out)  # a start that was killed before its first checkpoint, or overwrite
    return lock, False


def _has_progress(run_dir: Path) -> bool:
    """Whether a run directory holds log chunks or a checkpoint (more than a start)."""
    if any((run_dir / "timeseries").glob("*-*.parquet")):
        return True
    return any(p.name.startswith("step-") for p in (run_dir / "checkpoints").glob("step-*"))


def _unwritable(out: Path, exc: OSError) -> HomeokinesisError:
    above = next((p for p in (out, *out.parents) if p.exists()), out)
    reason = "read-only file system" if exc.errno == errno.EROFS else exc.strerror or str(exc)
    return HomeokinesisError(
        f"cannot make the run directory {out}: {above} is not writable ({reason}); "
        "choose another --out"
    )


def execute(
    sim: Simulation,
    until: int,
    *,
    finish: Callable[[Path], Any] | None,
    progress: bool = True,
) -> Simulation:
    """Run ``sim`` to step ``until`` with a progress bar, then ``finish(run_dir)``.

    ``finish`` makes what is computed from the files at the end (the CLI passes
    :func:`homeokinesis.analysis.finish.finish`: metrics, plots and report; None: nothing).
    It is given, not imported: analysis sits above the run (docs/architecture.md). The run
    directory stays locked until it has returned.

    Raises:
        Interrupted: a signal while the metrics and plots are made (the run is saved),
            or a second one while the run was being saved.
        WriteError: a file of the run could not be written (what is saved is said).
    """
    from homeokinesis.run import control
    from homeokinesis.run.progress import progress_bar

    control.attach(sim)  # `homeokinesis set DIR key=value` reaches the run
    controllers = [a.controller for a in sim.agents]  # says so if they compile first
    show = progress_bar(until, sim.step, controllers=controllers) if progress else None
    sim.keep_lock = True
    try:
        try:
            sim.run(until, progress=show)
        finally:
            if show is not None:
                show.close()  # run() reports every 1000 steps: the bar may not be at its end
        if sim.interrupted:
            print(
                f"\ninterrupted at step {sim.step} ({signal_name(sim.stop_signal or 2)}): "
                "logs and a checkpoint are written; continue with "
                f"`homeokinesis resume {sim.run_dir}`",
                file=sys.stderr,
            )
        try:
            if finish is not None:
                finish(sim.run_dir)
        except KeyboardInterrupt as exc:
            signum = getattr(exc, "signum", signal.SIGINT)
            raise Interrupted(
                signum,
                f"{signal_name(signum)} while making the metrics, plots and report: the run "
                f"is saved up to step {sim.step}; `homeokinesis plot {sim.run_dir}` makes them",
            ) from None
        except OSError as exc:
            path = getattr(exc, "filename", None) or sim.run_dir
            raise WriteError(
                Path(path),
                getattr(exc, "cause", exc),
                after=f"The run is saved up to step {sim.step}; the metrics, plots and report "
                f"are not: `homeokinesis plot {sim.run_dir}` makes them",
            ) from None
    finally:
        sim.keep_lock = False
        if sim.lock is not None:
            sim.lock.release()
    return sim


def resume(run_dir: Path, *, steps: int | None = None) -> Simulation:
    """Continue a run from its newest intact checkpoint, to ``steps`` (default: its
    config's); return the sim, holding the directory's lock.

    Before anything changes in the directory: every log chunk and checkpoint is checked
    against the manifest (size and SHA-256); the newest checkpoint whose files are
    intact and whose logs before it are intact is chosen, and each one passed over is
    named (on stderr); config.toml must agree with the configuration stored in it. Only
    then are config.toml (with ``steps``) and meta.json updated and the logs after the
    checkpoint removed (they are written again, the same bits). With no checkpoint at
    all the run starts again from step 0.

    Raises:
        HomeokinesisError: not a run directory; in use (naming the process); config.toml
            missing, empty or differing from the checkpoint's (naming the settings); the
            run is complete and ``steps`` does not extend it.
    """
    run_dir = Path(run_dir)
    if not is_run_dir(run_dir):
        what = "does not exist" if not run_dir.exists() else "is not a run directory"
        raise HomeokinesisError(f"{run_dir} {what}; `homeokinesis resume` takes a run directory")
    lock = RunLock(run_dir, "resume")
    lock.acquire()  # refused, naming the process, while a run or resume writes it
    try:
        plan = _plan_resume(run_dir, steps)
    except KeyboardInterrupt as exc:
        lock.release(restore=True)
        signum = getattr(exc, "signum", signal.SIGINT)
        raise Interrupted(
            signum, f"{signal_name(signum)} before the resume started: {run_dir} is unchanged"
        ) from None
    except BaseException:
        lock.release(restore=True)
        raise
    sim = plan.sim
    sim.lock = lock
    for note in plan.notes:
        print(f"resume: {note}", file=sys.stderr)
    try:
        _start_resume(plan, steps)
    except BaseException:
        lock.release()
        raise
    return sim


@dataclasses.dataclass
class _Plan:
    sim: Simulation
    cfg: RunConfig
    files: dict[str, Any] | None  # the manifest's entries (None: a run without one)
    notes: list[str]


def _plan_resume(run_dir: Path, steps: int | None) -> _Plan:
    """Choose the checkpoint and build the sim; changes nothing in the directory."""
    cfg = read_config(run_dir)
    if steps is not None:
        cfg = dataclasses.replace(cfg, steps=steps)
    try:
        files = manifest.load(run_dir)
    except manifest.ManifestError as exc:
        raise HomeokinesisError(
            f"{exc}; move it away to resume without checking the files against it"
        ) from None
    notes: list[str] = []
    broken_at, broken = _first_damage(run_dir, files)
    if broken:
        notes.append(broken)
    sim = None
    for step, folder, entries in _checkpoints(run_dir, files):
        if broken_at is not None and step > broken_at:
            notes.append(f"the checkpoint at step {step} is passed over: logs before it are bad")
            continue
        bad = [p for rel, e in entries.items() if (p := manifest.problem(run_dir, rel, e))]
        if files is not None and _straddled(files, step):
            bad.append("it does not end a log chunk")
        if bad:
            notes.append(f"the checkpoint at step {step} is damaged: {bad[0]}")
            continue
        try:
            state = read_state(folder)
        except HomeokinesisError as exc:
            notes.append(f"the checkpoint at step {step} is damaged: {exc}")
            continue
        _check_agreement(run_dir, cfg, state, f"the checkpoint at step {step}")
        candidate = Simulation(cfg, run_dir)
        try:
            candidate.restore(folder, discard=False)
        except HomeokinesisError:
            raise
        except Exception as exc:  # a run without a manifest: the files cannot be checked
            notes.append(f"the checkpoint at step {step} cannot be read ({exc!r}); it is damaged")
            continue
        sim = candidate
        if notes:
            notes.append(f"continuing from the checkpoint at step {step}, the newest intact one")
        break
    if sim is None:
        meta = _intact_meta(run_dir, files)
        if meta is not None and "config" in meta:
            _check_agreement(run_dir, cfg, {"config": meta["config"], "step": 0}, "meta.json")
        sim = Simulation(cfg, run_dir)
        notes.append("no intact checkpoint: the run starts again from step 0 (same bits)")
    if files is not None:
        listed = {run_dir / rel for rel, e in files.items() if "stream" in e}
        for path in sorted((run_dir / "timeseries").glob("*-*.parquet")):
            first = path.name.rsplit("-", 1)[-1].split(".")[0]
            if path not in listed and first.isdigit() and int(first) < sim.step:
                raise HomeokinesisError(
                    f"{path} is not in the manifest: it was not written by this run; move "
                    "it away, then resume"
                )
    if sim.step >= cfg.steps:
        if steps is not None:
            raise HomeokinesisError(
                f"--steps {steps} does not extend {run_dir}: it stands at step {sim.step}; "
                f"pass more than {sim.step}"
            )
        raise HomeokinesisError(
            f"{run_dir} is complete ({sim.step} of {cfg.steps} steps); pass --steps to extend it"
        )
    return _Plan(sim=sim, cfg=cfg, files=files, notes=notes)


def _first_damage(run_dir: Path, files: dict[str, Any] | None) -> tuple[int | None, str]:
    """The first control step whose logs are missing or damaged (None: none), and why."""
    if files is None:
        return None, ""
    worst: tuple[int, str] | None = None
    for stream in ("signals", "params"):
        expected = 0
        for rel, e in manifest.chunks(files, stream):
            first, end = e["steps"]
            if first != expected:
                why = f"the {stream} of steps {expected}-{first - 1} are not listed in the manifest"
                at = expected
            elif p := manifest.problem(run_dir, rel, e):
                why, at = p, first
            else:
                expected = end
                continue
            if worst is None or at < worst[0]:
                worst = (at, why)
            break
    if worst is None:
        return None, ""
    return worst[0], f"{worst[1]}; it is written again from an earlier checkpoint"


def _checkpoints(run_dir: Path, files: dict[str, Any] | None):
    """(step, folder, {path: entry}) of the listed checkpoints (or, for a run without a
    manifest, the checkpoint folders), newest first."""
    root = run_dir / "checkpoints"
    if files is not None:
        listed = manifest.checkpoints(files)
        for step in sorted(listed, reverse=True):
            yield step, root / f"step-{step:010d}", listed[step]
        return
    found = [p for p in root.glob("step-*") if re.fullmatch(r"step-\d+", p.name)]
    for folder in sorted(found, reverse=True):
        yield int(folder.name[5:]), folder, {}


def _straddled(files: dict[str, Any], step: int) -> bool:
    """Whether a listed chunk holds rows both before and at or after ``step``."""
    for e in files.values():
        logged = e.get("logged")
        if logged is not None and logged[0] < step <= logged[1]:
            return True
    return False


def _check_agreement(run_dir: Path, cfg: RunConfig, state: dict, what: str) -> None:
    differ = config_differences(cfg, state)
    if differ:
        raise ConfigError(
            f"{run_dir / 'config.toml'} does not agree with the configuration {what} was "
            f"written with: {describe_differences(differ)}. A checkpoint continues only its "
            "own configuration: put config.toml back as it was, or start a new run with "
            "these settings (another --out)"
        )


def _intact_meta(run_dir: Path, files: dict[str, Any] | None) -> dict | None:
    path = run_dir / "meta.json"
    entry = (files or {}).get("meta.json")
    if entry is not None and manifest.problem(run_dir, "meta.json", entry):
        return None
    try:
        meta = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return meta if isinstance(meta, dict) else None


def _start_resume(plan: _Plan, steps: int | None) -> None:
    """The resume really starts: bring the directory to the chosen checkpoint's step."""
    sim, cfg, run_dir = plan.sim, plan.cfg, plan.sim.run_dir
    step = sim.step
    if steps is not None:
        write_atomic(run_dir / "config.toml", to_toml(to_mapping(cfg)))
    root = run_dir / "checkpoints"
    later = [
        p for p in root.glob("*step-*") if not (p.name.startswith("step-") and p.name[5:].isdigit())
    ]
    later += [p for p in root.glob("step-*") if p.name[5:].isdigit() and int(p.name[5:]) > step]
    sim.manifest.remove(lambda rel, e: e.get("checkpoint", -1) <= step)
    for path in later:
        remove_quietly(path)
    sim.discard_logs_from(step)
    if plan.files is None:
        _adopt(sim)
    meta = _intact_meta(run_dir, plan.files)
    if meta is None:  # damaged or missing (a start killed before it was written)
        meta = _meta(cfg, sim)
        description = sim.model_xml()
        if description is not None:
            write_atomic(run_dir / "model.xml", description)
            sim.manifest.add({run_dir / "model.xml": {}})
    meta["steps"] = cfg.steps
    resumed = {"step": step, "at": _now(), "command": command_line()}
    meta["resumed"] = [*meta.get("resumed", []), resumed]
    write_atomic(run_dir / "meta.json", json.dumps(meta, indent=2))
    sim.manifest.add({run_dir / "meta.json": {}})
    if latest_checkpoint(run_dir) is None:
        sim.checkpoint()


def _adopt(sim: Simulation) -> None:
    """List the kept files of a run written before manifests existed."""
    from homeokinesis.storage.reading import read_chunk

    run_dir = sim.run_dir
    found: dict[Path, dict] = {}
    for stream in ("signals", "params"):
        paths = sorted((run_dir / "timeseries").glob(f"{stream}-*.parquet"))
        starts = [int(p.name.split("-", 1)[1].split(".")[0]) for p in paths]
        for i, path in enumerate(paths):
            logged = read_chunk(path, ["step"])["step"]
            end = starts[i + 1] if i + 1 < len(paths) else sim.step
            facts = {"stream": stream, "rows": len(logged), "steps": [starts[i], end]}
            found[path] = {**facts, "logged": [int(logged[0]), int(logged[-1])]}
    for folder in (run_dir / "checkpoints").glob("step-*"):
        for f in folder.iterdir():
            found[f] = {"checkpoint": int(folder.name[5:])}
    for name in ("model.xml", "meta.json"):
        if (run_dir / name).is_file():
            found[run_dir / name] = {}
    sim.manifest.add(found)
    for writer in (sim.signals, sim.params):
        writer.start_step = sim.step


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
