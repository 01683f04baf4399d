"""Changing a setting while a run goes on: ``homeokinesis set DIR controller.eps_c=0.05``.

The requester writes ``DIR/control/request-*.json`` (atomically); the running process
looks for requests every 1000 control steps (a listener of the Simulation, so the hot
loop does not change), applies each between two steps with the controllers'
``set_param``, records it as a ``set_param`` event at that step in its config and in
``config.toml`` (so resuming, or re-running from the config, replays the change at the
same step, bit for bit), and answers with ``DIR/control/reply-*.json``. Only settings
that ``set_param`` events accept can change; the check is made before the request is
sent, and again by the running process.
"""

from __future__ import annotations

import dataclasses
import errno
import fcntl
import json
import os
import time
import uuid
from pathlib import Path
from typing import Any

from homeokinesis.config import parse_value, to_mapping
from homeokinesis.errors import ConfigError, HomeokinesisError

CONTROL_DIR = "control"
LOCK_NAME = "run.lock"  # the run directory's writer lock (storage/lock.py)


def run_is_going_on(run_dir: Path) -> bool:
    """True when a process holds the writer lock of ``run_dir`` (a run or a resume)."""
    path = Path(run_dir) / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        return exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES)
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


def _event(cfg: Any, key: str, value: Any, agent: str, step: int) -> Any:
    """The set_param event of ``key = value``, validated against ``cfg``."""
    from homeokinesis.run.config import Event

    name = key.removeprefix("controller.")
    if "." in name or not name:
        raise ConfigError(
            f"{key}: only the controller's settings can change during a run "
            "(controller.NAME, e.g. controller.eps_c)"
        )
    if agent and agent not in [a.prefix for a in cfg.agents]:
        valid = ", ".join(a.prefix for a in cfg.agents)
        raise ConfigError(f"--agent {agent!r} is not an agent of this run; agents: {valid}")
    cfg._check_set_param(Event(step=step, kind="set_param", target=name), value=False)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{key} = {value!r}: a set_param change takes a number")
    event = Event(step=step, kind="set_param", agent=agent, target=name, value=float(value))
    cfg._check_set_param(event)
    return event


def request(
    run_dir: Path, key: str, value_text: str, *, agent: str = "", timeout: float = 30.0
) -> int:
    """Ask the run going on in ``run_dir`` to set ``key``; the step it was applied at.

    Raises:
        ConfigError: the setting cannot change during a run, or the value is not valid.
        HomeokinesisError: no run is going on in ``run_dir``, or it did not answer.
    """
    from homeokinesis.run.config import read_config

    run_dir = Path(run_dir)
    deadline = time.monotonic() + timeout
    # a run that is starting holds its lock a moment before its config.toml is written
    while not (run_dir / "config.toml").exists() and time.monotonic() < deadline:
        if not run_is_going_on(run_dir):
            break
        time.sleep(0.02)
    cfg = read_config(run_dir)
    _event(cfg, key, parse_value(value_text), agent, 0)  # refuse before sending
    if not run_is_going_on(run_dir):
        raise HomeokinesisError(
            f"no run is going on in {run_dir}; a setting of a finished run changes with "
            f"`homeokinesis resume {run_dir}` after adding a set_param event to its config"
        )
    folder = run_dir / CONTROL_DIR
    folder.mkdir(exist_ok=True)
    name = f"{time.time_ns():020d}-{uuid.uuid4().hex[:8]}"
    tmp = folder / f".request-{name}.tmp"
    tmp.write_text(json.dumps({"key": key, "value": value_text, "agent": agent}))
    os.replace(tmp, folder / f"request-{name}.json")
    reply = folder / f"reply-{name}.json"
    while time.monotonic() < deadline:
        if reply.exists():
            return _answer_of(reply)
        if not run_is_going_on(run_dir):
            # it may have answered and ended between the two looks
            if reply.exists():
                return _answer_of(reply)
            break
        time.sleep(0.05)
    (folder / f"request-{name}.json").unlink(missing_ok=True)
    raise HomeokinesisError(
        f"the run in {run_dir} did not take the change (it looks every 1000 control "
        "steps; it may have ended)"
    )


def _answer_of(reply: Path) -> int:
    """The step of a run's reply (removed once read); ConfigError if it refused."""
    answer = json.loads(reply.read_text())
    reply.unlink()
    if not answer.get("ok"):
        raise ConfigError(answer.get("error") or "the run refused the change")
    return int(answer["step"])


class ControlListener:
    """Applies the requests of ``homeokinesis set`` to a running Simulation."""

    def __init__(self, sim: Any) -> None:
        self.sim = sim
        self.folder = Path(sim.run_dir) / CONTROL_DIR

    def __call__(self, signal_rows: Any, param_rows: Any) -> None:
        if not self.folder.is_dir():
            return
        for path in sorted(self.folder.glob("request-*.json")):
            self._answer(path)

    def _answer(self, path: Path) -> None:
        from homeokinesis.storage.tomlfile import to_toml

        sim = self.sim
        name = path.name.removeprefix("request-").removesuffix(".json")
        try:
            ask = json.loads(path.read_text())
            step = sim.step
            event = _event(sim.cfg, ask["key"], parse_value(ask["value"]), ask["agent"], step)
            for a in sim.agents:
                if not event.agent or a.prefix == event.agent:
                    a.controller.set_param(event.target, event.value)
            # before the scripted events of the same step: that is the order it was applied
            # in here (they come at the start of the step), and the order a replay keeps
            events = [e for e in sim.cfg.events if e.step < step]
            events += [event, *(e for e in sim.cfg.events if e.step >= step)]
            sim.cfg = dataclasses.replace(sim.cfg, events=tuple(events))
            config = Path(sim.run_dir) / "config.toml"
            tmp = config.with_name(".config.toml.tmp")
            tmp.write_text(to_toml(to_mapping(sim.cfg)))
            os.replace(tmp, config)
            answer: dict[str, Any] = {"ok": True, "step": step}
        except (HomeokinesisError, ValueError, KeyError) as exc:
            answer = {"ok": False, "error": str(exc)}
        tmp = self.folder / f".reply-{name}.tmp"
        tmp.write_text(json.dumps(answer))
        os.replace(tmp, self.folder / f"reply-{name}.json")
        path.unlink(missing_ok=True)


def attach(sim: Any) -> None:
    """Let ``homeokinesis set`` reach ``sim`` (a Simulation writing a run directory)."""
    if sim.run_dir is not None:
        sim.listeners.append(ControlListener(sim))
