"""The one hot loop: sensors, wiring (noise), controller, motors, physics, logging.

Per control step t, for every agent: read x_t from the simulator into a preallocated
array, add sensor noise, step the controller (it learns from x_t, then outputs y_t),
add motor noise, write ``data.ctrl``; then copy what is logged into preallocated
buffers and advance the physics by ``substeps`` MuJoCo steps. No rendering or plotting
happens here: videos and plots are made afterwards from the logs.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from homeokinesis.controllers import Controller, load_controller, make_controller
from homeokinesis.controllers.fused import fused_step
from homeokinesis.errors import ConfigError, HomeokinesisError
from homeokinesis.run.checkpoints import (
    CHECKPOINT_FORMAT,
    config_differences,
    config_mapping,
    describe_differences,
    read_state,
)
from homeokinesis.run.config import Event, RunConfig
from homeokinesis.run.interrupts import Interrupted, signal_name
from homeokinesis.storage import manifest
from homeokinesis.storage.chunks import ChunkWriter
from homeokinesis.storage.files import (
    WriteError,
    format_bytes,
    fsync_dir,
    fsync_file,
    is_disk_full,
    remove_quietly,
    write_atomic,
)
from homeokinesis.wiring import Wiring
from homeokinesis.worlds.base import Body, World
from homeokinesis.worlds.registry import robot_entry
from homeokinesis.worlds.robot import Robot

#: A checkpoint is taken at step 0 and at every chunk boundary (about 1 % of a chunk's
#: time, measured: docs/run-directory.md); the newest ``keep_checkpoints`` (a setting,
#: default KEEP_CHECKPOINTS) are kept, and those at multiples of ``checkpoint_every``,
#: the rest are deleted.
KEEP_CHECKPOINTS = 3
#: The log buffers may take at most this share of the memory available at start-up.
LOG_MEMORY_SHARE = 0.5
#: The signals column counting the simulator's own resets so far (int64, cumulative).
RESETS_COLUMN = "mujoco_resets"
#: One line per reset of the simulator (JSON), in the run directory.
PHYSICS_EVENTS = "physics_events.jsonl"
#: What MuJoCo found bad when it reset, by warning (for messages).
_BAD_WHAT = {
    "mjWARN_BADQPOS": "position",
    "mjWARN_BADQVEL": "velocity",
    "mjWARN_BADQACC": "acceleration",
}


class PhysicsReset(HomeokinesisError):
    """The simulator reset its own state (the physics went unstable) and the run's
    ``on_physics_reset`` is ``stop``; the message says what happened, where and why.

    Attributes:
        event: the reset's record (as in ``physics_events.jsonl``; {} if not known).
    """

    event: dict[str, Any] = {}  # noqa: RUF012 (read only; set per instance by of())

    @classmethod
    def of(cls, event: dict[str, Any]) -> PhysicsReset:
        """The error for the reset ``event`` (the message, constructor and pickle as any
        exception's, so that it crosses processes, e.g. a sweep's workers)."""
        exc = cls(reset_message(event))
        exc.event = event
        return exc


@dataclasses.dataclass
class Agent:
    """One robot with its controller and wiring, and its slots in the log rows."""

    prefix: str
    robot: Body  # a Robot in a MuJoCo world
    controller: Controller
    wiring: Wiring
    x: np.ndarray  # (n,) view into the current signals row
    y: np.ndarray  # (m,) view
    stats: np.ndarray  # (k,) view: the controller's stats
    obs: np.ndarray  # (k_raw,) view: the raw observables; the rest is derived per chunk
    obs_cols: slice  # columns of all its observables in the signals row
    ctrl_stats: np.ndarray  # (k,) live view of the controller's stats (stats_view)
    ctrl_params: list[tuple[slice, np.ndarray]]  # params row columns <- flat live views


def make_robot(cfg: RunConfig, index: int) -> Robot:
    """The robot of agent ``index`` of a MuJoCo world, placed as the config says."""
    from homeokinesis.worlds.mujoco import make_robot as make

    return make(cfg, index)


class Simulation:
    """A world with its agents, stepped by :meth:`run`, logging into ``run_dir``.

    Args:
        cfg: the run's configuration.
        run_dir: where logs and checkpoints go (None: no logging, e.g. benchmarks).
    """

    def __init__(self, cfg: RunConfig, run_dir: Path | None = None) -> None:
        self.cfg = cfg
        self.run_dir = Path(run_dir) if run_dir is not None else None
        self.world: World = robot_entry(cfg.robot).world(cfg)
        bodies = self.world.bodies
        self.step = 0
        self.interrupted = False
        self.listeners: list[Callable[[np.ndarray, np.ndarray], None]] = []  # see tap()
        self._tapped = (0, 0)  # rows of the signals and params buffers already tapped
        self.fuse = True  # one compiled call per agent step where robot and controller allow

        # one child seed sequence per agent, split into (controller, wiring)
        pairs = [seq.spawn(2) for seq in np.random.SeedSequence(cfg.seed).spawn(len(bodies))]
        controllers = {
            body.prefix: make_controller(
                cfg.controller.rule,
                body.n_sensors,
                body.n_motors,
                config=cfg.controller,
                seed=int(ctrl_seq.generate_state(1, dtype=np.uint64)[0]),
            )
            for body, (ctrl_seq, _) in zip(bodies, pairs)
        }
        self._build_logs(bodies, controllers)
        self.agents: list[Agent] = []
        for body, (_, wiring_seq) in zip(bodies, pairs):
            ctrl = controllers[body.prefix]
            wiring = Wiring(ctrl, cfg.wiring, np.random.default_rng(wiring_seq))
            self.agents.append(self._agent(body, ctrl, wiring))
        self.events_at: dict[int, list[Event]] = {}
        for e in cfg.events:
            self.events_at.setdefault(e.step, []).append(e)
        # the simulator's resets not yet written to PHYSICS_EVENTS (see _physics_reset)
        self.physics_events: list[dict[str, Any]] = []

    @property
    def model(self) -> mujoco.MjModel:
        """The compiled MuJoCo model (MuJoCo worlds)."""
        return self.world.model

    @property
    def data(self) -> mujoco.MjData:
        """The MuJoCo state (MuJoCo worlds)."""
        return self.world.data

    def _apply_model_event(self, e: Event) -> None:
        self.world.apply_model_event(e)

    # ---- logging layout --------------------------------------------------------------
    def _build_logs(self, robots: list[Body], controllers: dict[str, Controller]) -> None:
        cols = ["step", "time", RESETS_COLUMN]
        pcols = ["step"]
        self._slots: dict[str, dict[str, slice]] = {}
        for r in robots:
            p, n, m = r.prefix, r.n_sensors, r.n_motors
            slots = {}
            ctrl = controllers[p]
            for key, names in (
                ("x", [f"{p}/x{i}" for i in range(n)]),
                ("y", [f"{p}/y{i}" for i in range(m)]),
                ("stats", [f"{p}/{s}" for s in ctrl.stats_names()]),
                ("obs", [f"{p}/{o}" for o in r.observable_names]),
            ):
                slots[key] = slice(len(cols), len(cols) + len(names))
                cols += names
            # a rule's own matrices, by the names its params() gives: C0_1, h2, S1_0, ...
            for name, value in ctrl.params().items():
                start = len(pcols)
                if value.ndim == 1:
                    pcols += [f"{p}/{name}{i}" for i in range(value.shape[0])]
                else:
                    rows, cols_ = value.shape
                    pcols += [f"{p}/{name}{i}_{j}" for i in range(rows) for j in range(cols_)]
                slots[f"param:{name}"] = slice(start, len(pcols))
            self._slots[p] = slots
        self._world_slice = slice(len(cols), len(cols) + len(self.world.columns))
        cols += self.world.columns
        self.signal_columns = cols
        self.param_columns = pcols
        self._row = np.zeros(len(cols))
        cfg = self.cfg
        # checkpoints, the lock and signals (see run, checkpoint, restore)
        self.lock: Any = None  # a rundir RunLock, held while this object writes run_dir
        self.keep_lock = False  # hold it after run(final=True) (rundir.execute releases it)
        self.stop_signal: int | None = None
        self._checkpointed_at: int | None = None
        self._commit: _Commit | None = None
        self.manifest: manifest.Manifest | None = None
        if self.run_dir is not None:
            sig_rows, par_rows = check_log_memory(cfg, len(cols), len(pcols), cfg.steps)
            self.manifest = manifest.Manifest(self.run_dir, manifest.load(self.run_dir))
            ts = self.run_dir / "timeseries"
            ts.mkdir(parents=True, exist_ok=True)
            written = self._chunk_written
            try:
                self.signals = ChunkWriter(
                    ts,
                    "signals",
                    cols,
                    sig_rows,
                    prepare=self._complete_observables,
                    on_written=written,
                )
                self.params = ChunkWriter(ts, "params", pcols, par_rows, on_written=written)
            except MemoryError:
                raise ConfigError(
                    f"chunk_steps = {cfg.chunk_steps}: the log buffers do not fit in memory; "
                    "choose a smaller chunk_steps (the default is 10000)"
                ) from None
        else:
            self.signals = self.params = None

    def _chunk_written(self, path: Path, facts: dict) -> None:
        self.manifest.add({path: facts})

    def _agent(self, robot: Body, ctrl: Controller, wiring: Wiring) -> Agent:
        s = self._slots[robot.prefix]
        return Agent(
            prefix=robot.prefix,
            robot=robot,
            controller=ctrl,
            wiring=wiring,
            x=self._row[s["x"]],
            y=self._row[s["y"]],
            stats=self._row[s["stats"]],
            obs=self._row[s["obs"].start : s["obs"].start + robot.n_raw_observables],
            obs_cols=s["obs"],
            ctrl_stats=ctrl.stats_view(),
            ctrl_params=[(s[f"param:{k}"], v.reshape(-1)) for k, v in ctrl.params().items()],
        )

    # ---- events ----------------------------------------------------------------------
    def _apply_event(self, e: Event) -> None:
        if e.kind == "set_param":
            for a in self.agents:
                if not e.agent or a.prefix == e.agent:
                    a.controller.set_param(e.target, e.value)
        else:
            self.world.apply_event(e)

    # ---- the hot loop ----------------------------------------------------------------
    def run(
        self,
        until: int,
        *,
        progress: Callable[[int], None] | None = None,
        final: bool = True,
    ) -> None:
        """Step from ``self.step`` to control step ``until`` (exclusive), logging.

        At every chunk boundary the chunk is handed to the writer threads and a
        checkpoint is taken (committed once the chunk is on disk). With ``final`` the
        partial log chunk is written and a checkpoint taken at the end; without, the
        buffers carry over to the next call (e.g. for a live view). Ctrl-C (or SIGTERM)
        ends the loop cleanly after the current step: the logs are flushed and a
        checkpoint is written; ``self.interrupted`` is then True and ``self.stop_signal``
        the signal. A second one while that is saved is obeyed once it is saved
        (:class:`Interrupted` is raised then).

        The world's resets of its own state (unstable physics) are counted in the
        ``mujoco_resets`` column and recorded in ``physics_events.jsonl``; with
        ``on_physics_reset = "stop"`` the first ends the run.

        Raises:
            WriteError: a file could not be written (disk full): the message says what
                is saved up to which step and how to continue.
            PhysicsReset: the simulator reset its state and ``on_physics_reset`` is
                ``stop``: the logs up to the step of the reset are written (the message
                says what happened, what is saved and how to go on).
        """
        cfg = self.cfg
        world = self.world
        agents = self.agents
        learn = cfg.learn
        row = self._row
        sig, par = self.signals, self.params
        log_every, param_every = cfg.log_every, cfg.param_log_every
        chunk = cfg.chunk_steps
        events_at = self.events_at
        listeners = self.listeners
        if sig is not None:
            self._hold()
            if until > cfg.steps:  # the buffers are sized for cfg.steps
                rows = check_log_memory(cfg, len(sig.columns), len(par.columns), until)
                sig.reserve(rows[0])
                par.reserve(rows[1])
        # Ctrl-C and SIGTERM only raise a flag, checked between steps, so a step is never
        # cut in half (the logs, the controllers and the world stay at the same step)
        stop = [0]  # the signal that asked to stop (0: none)
        signals_seen = []

        def request_stop(signum: int, frame: Any) -> None:
            stop[0] = stop[0] or signum
            signals_seen.append(signum)

        handlers = {}
        if threading.current_thread() is threading.main_thread():
            for sig_num in (signal.SIGINT, signal.SIGTERM):
                handlers[sig_num] = signal.signal(sig_num, request_stop)
        # every callable the loop makes, built once: the world's state objects are live
        io = [self._agent_step(i, a, learn) for i, a in enumerate(agents)]
        advance = world.stepper()
        log_world = world.logger(row[1:2], [a.obs for a in agents], row[self._world_slice])
        stats = [(a.stats, a.ctrl_stats) for a in agents]
        row[2] = world.physics_resets  # changes only when the world resets (below)
        step = self.step
        ended = True  # the lock is released once the run ends (final, stopped or failed)
        try:
            while step < until and not stop[0]:
                if step in events_at:
                    for e in events_at[step]:
                        self._apply_event(e)
                for agent_step in io:
                    agent_step()
                if sig is not None and step % log_every == 0:
                    row[0] = step
                    log_world()
                    for logged, live in stats:
                        logged[:] = live
                    sig.buffer[sig.rows] = row
                    sig.rows += 1
                if par is not None and step % param_every == 0:
                    prow = par.next_row()
                    prow[0] = step
                    for a in agents:
                        for cols, values in a.ctrl_params:
                            prow[cols] = values
                reset = advance()
                step += 1
                self.step = step
                if reset:  # rare: the count in the log rows changes only here
                    self._physics_reset(step - 1)
                    row[2] = world.physics_resets
                if step % chunk == 0 and sig is not None:
                    self._chunk_boundary()
                if step % 1000 == 0:
                    if progress is not None:
                        progress(step)
                    if listeners:
                        self.tap()
            self.interrupted = bool(stop[0])
            self.stop_signal = stop[0] or None
            ended = final or self.interrupted
            if sig is not None and ended:
                self._save_at_end()  # still under the handlers: a second signal waits for it
        except BaseException as exc:
            # e.g. a robot's NaN sensors: keep every completed step's log on disk
            self.step = step
            ended = True
            if sig is not None:
                self._stop_after_error(exc)
            raise
        finally:
            for sig_num, handler in handlers.items():
                signal.signal(sig_num, handler)
            if ended and self.lock is not None and not self.keep_lock:
                self.lock.release()
        if len(signals_seen) > 1:
            raise Interrupted(
                signals_seen[-1],
                f"{signal_name(signals_seen[-1])} again: stopped at step {self.step} with its "
                f"logs and a checkpoint saved; continue with "
                f"`homeokinesis resume {self.run_dir}`",
            )

    # ---- chunk boundaries, the end, errors -------------------------------------------
    def _hold(self) -> None:
        """Hold the run directory's lock (again) before writing into it."""
        if self.lock is not None and not self.lock.held:
            self.lock.acquire()

    def _chunk_boundary(self) -> None:
        """Hand the chunk to the writers and take a checkpoint, committed in the
        background once the chunk is on disk (the loop does not wait for the disk)."""
        self._join_commit()  # the previous one is long done; raises its error, if any
        self.flush()
        self._write_physics_events()
        self._checkpoint(wait=False)

    def _save_at_end(self) -> None:
        if self._checkpointed_at != self.step:  # at a chunk boundary it is already taken
            self.flush()
            self._checkpoint(wait=True)
        self.wait_for_logs()
        self._write_physics_events()
        self._record_warnings()

    def _stop_after_error(self, exc: BaseException) -> None:
        """After ``exc`` ended the run: keep what can be kept, and say what is saved.

        A write error (disk full) writes nothing more: pending writes are awaited,
        temporary files removed, and a :class:`WriteError` saying what is saved up to
        which step and how to continue replaces ``exc``. Any other error first writes the
        logs of the completed steps and gets a note saying how to go on.
        """
        if isinstance(exc, OSError):
            self._abandon_writes()
            ours = isinstance(exc, WriteError)
            path = exc.path if ours else Path(exc.filename or self.run_dir)
            cause = exc.cause if ours else exc
            raise WriteError(path, cause, after=self._saved_text(exc)) from None
        try:
            self.flush()
            self.wait_for_logs()
            self._write_physics_events()
            if isinstance(exc, PhysicsReset):
                self._record_warnings(quiet=True)
        except OSError as write_exc:
            self._abandon_writes()
            exc.add_note(f"writing its logs failed too: {write_exc}")
        if isinstance(exc, Exception):
            exc.add_note(self._saved_text(exc))

    def _abandon_writes(self) -> None:
        """Await every write in flight, forget its errors, remove temporary files."""
        for writer in (self.signals, self.params):
            writer.abandon()
        if self._commit is not None:
            self._commit.join()
            self._commit = None
        for tmp in (self.run_dir / "timeseries").glob("*.tmp"):
            remove_quietly(tmp)
        for tmp in (self.run_dir / "checkpoints").glob(".tmp-*"):
            remove_quietly(tmp)

    def _saved_text(self, exc: BaseException) -> str:
        """What the run directory holds now and the command to continue, for messages."""
        try:  # what is on disk, not what this object believes
            files = manifest.load(self.run_dir) or {}
        except manifest.ManifestError:
            files = {}
        steps = sorted(manifest.checkpoints(files))
        ends = [  # both streams: the logs are complete up to where the shorter one ends
            max(e["steps"][1] for _, e in listed) if listed else 0
            for listed in (manifest.chunks(files, "signals"), manifest.chunks(files, "params"))
        ]
        logged = f"the logs of steps 0-{min(ends) - 1}" if min(ends) else "no logs"
        where = f"{self.run_dir}"
        if steps:
            saved = f"Saved in {where}: {logged} and a checkpoint at step {steps[-1]}."
            go_on = f"continues from step {steps[-1]}"
        else:
            saved = f"Saved in {where}: {logged}, no checkpoint."
            go_on = "starts it again from step 0"
        if isinstance(exc, OSError):
            fix = "Free some space" if is_disk_full(exc) else "Fix that"
            return (
                f"The run stopped at step {self.step}. {saved} {fix}, then "
                f"`homeokinesis resume {where}` {go_on}, bit for bit as if never stopped."
            )
        if isinstance(exc, PhysicsReset):
            dt = self.cfg.world.timestep
            smaller = (  # where the run's world.timestep is the physics step
                f"; a smaller physics step may avoid them: `--set world.timestep={dt / 4:g}`"
                if exc.event.get("timestep") == dt
                else ""
            )
            return (
                f"The run stopped at step {self.step}. {saved} To run on through resets "
                "(each counted, its step left out of the metrics): "
                f'on_physics_reset = "continue" in {where}/config.toml, then '
                f"`homeokinesis resume {where}` ({go_on}), or a new run with `--set "
                f"on_physics_reset=continue`{smaller}. `homeokinesis plot {where}` analyses "
                "what is there."
            )
        return (
            f"The run stopped at step {self.step}. {saved} `homeokinesis plot {where}` "
            f"analyses what is there; `homeokinesis resume {where}` {go_on} (and meets the "
            "same error if its cause is in the run); other settings need a new --out."
        )

    def _agent_step(self, index: int, a: Agent, learn: bool) -> Callable[[], None]:
        """One agent's sensors -> noise -> controller -> motors, as one callable.

        Bodies whose input and output are linear in the world's arrays, with no motor
        noise, get one compiled call (controllers.fused); the rest the separate calls.
        Both give the same numbers (tested); the fused one is about 2 us faster per step.
        """
        x, y = a.x, a.y
        ctrl, wiring = a.controller, a.wiring
        read, write, linear = self.world.io(index, fuse=self.fuse)
        kernel = ctrl.kernel() if linear is not None else None
        if kernel is None or wiring.config.motor_noise.kind != "none":
            return separate_step(read, wiring.step, write, x, y, learn)
        src, divisor, dst, gain = linear
        noisy = np.empty_like(x)
        zeros = np.zeros_like(x)
        has_noise = wiring.config.sensor_noise.kind != "none"
        sample = wiring.sensor_noise.sample
        wired = kernel.wired if kernel.wired is not None else fused_step(kernel.step_one)
        buf, ist, par = kernel.buf, kernel.ist, kernel.par
        check = ctrl.raise_for_status

        def fused() -> None:
            noise = sample() if has_noise else zeros
            status = wired(src, divisor, noise, x, noisy, buf, ist, par, y, dst, gain, learn)
            if status:
                check(status, noisy)

        return fused

    def mujoco_warnings(self) -> dict[str, int]:
        """The world's warning counters that are not zero, by name (e.g. mjWARN_BADQACC)."""
        return self.world.warnings()

    def _record_warnings(self, *, quiet: bool = False) -> None:
        warnings = self.mujoco_warnings()
        write_atomic(self.run_dir / "mujoco_warnings.json", json.dumps(warnings, indent=2))
        if quiet:
            return
        if warnings:
            print(f"warning: the simulator reported {warnings} in this run", file=sys.stderr)
        resets = self.world.physics_resets
        if resets:
            print(
                f"warning: MuJoCo reset the simulation {resets} time(s) in this run "
                f"(unstable physics; {self.run_dir / PHYSICS_EVENTS}): the metrics leave "
                "those steps out",
                file=sys.stderr,
            )

    # ---- the simulator's own resets --------------------------------------------------
    def _physics_reset(self, step: int) -> None:
        """The world reset its own state during control step ``step`` (between the rows
        of steps ``step`` and ``step + 1``): record it; with ``on_physics_reset = "stop"``
        end the run.

        Raises:
            PhysicsReset: ``on_physics_reset`` is ``stop`` (one line: what, when, where,
                the likely cause).
        """
        world, cfg = self.world, self.cfg
        facts = dict(world.last_reset or {})
        event = {
            "step": step,
            "kind": "mujoco_reset",
            "resets": world.physics_resets,
            "action": cfg.on_physics_reset,
            **facts,
        }
        self.physics_events.append(event)
        if cfg.on_physics_reset == "stop":
            raise PhysicsReset.of(event)

    def _write_physics_events(self) -> None:
        """Append the resets recorded since the last call to ``physics_events.jsonl``."""
        if self.run_dir is None or not self.physics_events:
            return
        lines = "".join(json.dumps(e) + "\n" for e in self.physics_events)
        path = self.run_dir / PHYSICS_EVENTS
        try:
            with open(path, "a") as fh:
                fh.write(lines)
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:
            raise WriteError(path, exc) from None
        self.physics_events = []

    def _trim_physics_events(self, step: int) -> list[dict[str, Any]]:
        """The resets recorded in ``physics_events.jsonl`` before control step ``step``."""
        path = self.run_dir / PHYSICS_EVENTS if self.run_dir is not None else None
        if path is None or not path.exists():
            return []
        kept = []
        for line in path.read_text().splitlines():
            try:
                e = json.loads(line)
            except ValueError:
                continue  # the tail of an append cut short (the process was killed)
            if isinstance(e, dict) and isinstance(e.get("step"), int) and e["step"] < step:
                kept.append(e)
        return kept

    def tap(self) -> None:
        """Hand the log rows written since the last tap to every listener.

        Each of ``self.listeners`` is called as ``listener(signal_rows, param_rows)`` with
        read-only views of the new rows of the signals and params buffers (columns as
        ``signal_columns`` and ``param_columns``), every 1000 control steps and before
        every flush, so it sees each logged row once (e.g. a live view). Listeners must
        copy what they keep.
        """
        if not self.listeners or self.signals is None:
            return
        s0, p0 = self._tapped
        sig = self.signals.buffer[s0 : self.signals.rows]
        par = self.params.buffer[p0 : self.params.rows]
        sig.flags.writeable = par.flags.writeable = False
        for listener in self.listeners:
            listener(sig, par)
        self._tapped = (self.signals.rows, self.params.rows)

    def flush(self) -> None:
        """Write the buffered log rows as chunk files."""
        self.tap()
        self._tapped = (0, 0)
        if self.signals is not None:
            # the chunks cover the steps up to here: the next ones start at this step
            self.signals.flush(self.step)
            self.params.flush(self.step)

    def wait_for_logs(self) -> None:
        """Block until every flushed log chunk and checkpoint is on disk (and listed)."""
        if self.signals is not None:
            self.signals.wait()
            self.params.wait()
            self._join_commit()

    def _join_commit(self) -> None:
        commit, self._commit = self._commit, None
        if commit is not None:
            commit.join()
            if commit.error is not None:
                raise commit.error

    def _complete_observables(self, block: np.ndarray) -> None:
        for a in self.agents:
            a.robot.complete_observables(block[:, a.obs_cols])

    # ---- checkpoints -----------------------------------------------------------------
    def checkpoint(self) -> Path:
        """Store everything needed to continue bit for bit; atomic (rename of a folder).

        The buffered log rows are written first: a checkpoint closes a log chunk, so the
        logs on disk end exactly where it starts, and it is listed in the manifest only
        once they are on disk. Older checkpoints beyond the newest
        ``keep_checkpoints`` (a setting) are deleted, except those at multiples of
        ``checkpoint_every``.
        """
        if self.run_dir is None:
            raise HomeokinesisError("no run directory: cannot checkpoint")
        self.flush()
        return self._checkpoint(wait=True)

    def _checkpoint(self, *, wait: bool) -> Path:
        """Write the state at this step into a temporary folder (here, on the loop's
        thread: the state moves on), then commit it: now, or with ``wait=False`` on a
        thread once the log chunks handed over so far are on disk."""
        self._join_commit()  # one at a time (e.g. checkpoint() right after a boundary's)
        step = self.step
        root = self.run_dir / "checkpoints"
        final = root / f"step-{step:010d}"
        tmp = root / f".tmp-step-{step:010d}"
        remove_quietly(tmp)
        try:
            tmp.mkdir(parents=True)
            for a in self.agents:
                a.controller.save(tmp / f"controller-{a.prefix}.npz")
            state = {
                "format": CHECKPOINT_FORMAT,
                "step": step,
                "mujoco": mujoco.__version__,
                "wiring": {a.prefix: a.wiring.state() for a in self.agents},
                "config": config_mapping(self.cfg),
            }
            (tmp / "state.json").write_text(json.dumps(state))
            self.world.save(tmp)
        except OSError as exc:
            remove_quietly(tmp)
            name = Path(exc.filename).name if exc.filename else ""
            raise WriteError(final / name, exc) from None
        self._checkpointed_at = step
        writes = [w.in_flight for w in (self.signals, self.params) if w.in_flight is not None]
        if wait:
            self.wait_for_logs()
            self._commit_checkpoint(tmp, final, step)
        else:
            self._commit = _Commit(self, tmp, final, step, writes)
            self._commit.start()
        return final

    def _commit_checkpoint(self, tmp: Path, final: Path, step: int) -> None:
        """Make the checkpoint in ``tmp`` durable, rename it to ``final``, list it in the
        manifest, then delete the checkpoints no longer kept."""
        try:
            for f in tmp.iterdir():
                fsync_file(f)
            if final.exists():
                shutil.rmtree(final)
            os.replace(tmp, final)
            fsync_dir(final.parent)  # the rename on disk before older checkpoints go
        except OSError as exc:
            remove_quietly(tmp)
            raise WriteError(final, exc) from None
        self.manifest.add({f: {"checkpoint": step} for f in sorted(final.iterdir())})
        kept = sorted(manifest.checkpoints(self.manifest.files()))
        every = self.cfg.checkpoint_every
        keep = set(kept[-self.cfg.keep_checkpoints :]) | {s for s in kept if s % every == 0}
        gone = [s for s in kept if s not in keep]
        if gone:
            self.manifest.remove(lambda rel, e: e.get("checkpoint") not in gone)
            for s in gone:
                remove_quietly(self.run_dir / "checkpoints" / f"step-{s:010d}")

    def restore(self, checkpoint_dir: Path, *, discard: bool = True) -> None:
        """Continue from a checkpoint written by :meth:`checkpoint` of the same config.

        Args:
            checkpoint_dir: the checkpoint's folder.
            discard: remove the log chunks from the checkpoint's step on (and their
                manifest entries), which the continued run writes again; False leaves
                the directory untouched (:meth:`discard_logs_from` does it later).

        Raises:
            ConfigError: this run's configuration is not the checkpoint's (naming the
                differing settings; ``steps`` may differ).
            HomeokinesisError: another MuJoCo version, controller, or format.
        """
        checkpoint_dir = Path(checkpoint_dir)
        state = read_state(checkpoint_dir)
        if state["mujoco"] != mujoco.__version__:
            raise HomeokinesisError(
                f"{checkpoint_dir} was written with MuJoCo {state['mujoco']}, this is "
                f"{mujoco.__version__}: a bit-for-bit continuation needs the same version"
            )
        differ = config_differences(self.cfg, state)
        if differ:
            raise ConfigError(
                f"the configuration is not the one {checkpoint_dir} was written with: "
                f"{describe_differences(differ)}"
            )
        self.step = int(state["step"])
        self.world.load(checkpoint_dir, self.step)
        for a in self.agents:
            # the file must fit this run's arrays: the fused step indexes them unchecked
            ctrl = load_controller(
                checkpoint_dir / f"controller-{a.prefix}.npz",
                rule=a.controller.rule,
                n_sensors=a.robot.n_sensors,
                n_motors=a.robot.n_motors,
            )
            if ctrl.stats_names() != a.controller.stats_names() or ctrl.rule != a.controller.rule:
                raise HomeokinesisError(
                    f"{checkpoint_dir}: its controller ({ctrl.rule}) does not match the run's "
                    f"({a.controller.rule})"
                )
            fresh = self._agent(a.robot, ctrl, a.wiring)
            a.controller, a.ctrl_stats, a.ctrl_params = ctrl, fresh.ctrl_stats, fresh.ctrl_params
            a.wiring.controller = ctrl
            a.wiring.set_state(state["wiring"][a.prefix])
        self._checkpointed_at = self.step
        if discard:
            self.discard_logs_from(self.step)

    def discard_logs_from(self, step: int) -> None:
        """Remove the log chunks whose rows start at or after ``step`` and their manifest
        entries (before continuing from a checkpoint at ``step``)."""
        if self.signals is None:
            return
        kept = self._trim_physics_events(step)  # the resets from here on happen again
        if kept:
            write_atomic(self.run_dir / PHYSICS_EVENTS, "".join(json.dumps(e) + "\n" for e in kept))
        else:
            remove_quietly(self.run_dir / PHYSICS_EVENTS)
        self.manifest.remove(
            lambda rel, e: not ("stream" in e and e.get("logged", e["steps"])[0] >= step)
        )
        files = self.manifest.files()
        for writer in (self.signals, self.params):
            writer.discard_from(step)
            listed = manifest.chunks(files, writer.stream)
            # the next chunk's range starts where the last kept one ends
            writer.start_step = listed[-1][1]["steps"][1] if listed else 0

    def model_xml(self) -> str | None:
        """The world as a model file (MJCF text), if it has one."""
        return self.world.description()


def separate_step(read, wire, write, x, y, learn) -> Callable[[], None]:
    """Sensors, wiring and motors as three calls (any body, any controller)."""

    def separate() -> None:
        read(x)
        wire(x, y, learn)
        write(y)

    return separate


class _Commit(threading.Thread):
    """The commit of a checkpoint once the log chunks before it are on disk."""

    def __init__(self, sim: Simulation, tmp: Path, final: Path, step: int, writes: list) -> None:
        super().__init__(name=f"checkpoint-{step}")
        self._job = (sim, tmp, final, step, writes)
        self.error: BaseException | None = None

    def run(self) -> None:
        sim, tmp, final, step, writes = self._job
        try:
            for w in writes:
                w.join()
            if any(w.error is not None for w in writes):
                remove_quietly(tmp)  # its logs are not on disk: no checkpoint (wait() says why)
                return
            sim._commit_checkpoint(tmp, final, step)
        except BaseException as exc:  # raised on the loop's thread by wait_for_logs()
            remove_quietly(tmp)
            self.error = exc


def reset_message(event: dict[str, Any]) -> str:
    """One line on a reset of the simulator (its record, as in ``physics_events.jsonl``):
    when, what MuJoCo found bad and where, and the likely cause."""
    warnings = event.get("warnings") or {}
    bad = [name for name in _BAD_WHAT if warnings.get(name)]
    if bad:
        what = f"{bad[0]} (NaN, Inf or a huge {_BAD_WHAT[bad[0]]}"
        what += f" at {event['where']})" if event.get("where") else ")"
    else:
        what = "no warning says why"
    t = event.get("time_before")
    when = f" (t = {t:.4f} s)" if isinstance(t, float) else ""
    dt = event.get("timestep")
    step = f"the physics step ({dt:g} s)" if isinstance(dt, float) else "the physics step"
    return (
        f"MuJoCo reset the simulation during control step {event['step']}{when}: {what}. "
        f"The physics went unstable: most likely {step} is too large for this model (its "
        "stiffness, contacts or actuator gains)."
    )


def available_memory() -> int | None:
    """Bytes of memory available for new allocations (MemAvailable), if known."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_log_memory(
    cfg: RunConfig, n_signal_columns: int, n_param_columns: int, until: int
) -> tuple[int, int]:
    """Rows per chunk buffer of the signals and params streams, for a run to ``until``.

    A buffer holds one chunk (``chunk_steps``, or the whole run if shorter); each stream
    has two (one being filled, one being written).

    Raises:
        ConfigError: the buffers would take more than :data:`LOG_MEMORY_SHARE` of the
            memory available, naming chunk_steps and the largest value that fits.
    """
    span = min(cfg.chunk_steps, until)
    rows = (-(-span // cfg.log_every), -(-span // cfg.param_log_every))
    need = 2 * 8 * (rows[0] * n_signal_columns + rows[1] * n_param_columns)
    avail = available_memory()
    if avail is not None and need > LOG_MEMORY_SHARE * avail:
        per_step = 16 * (n_signal_columns / cfg.log_every + n_param_columns / cfg.param_log_every)
        unit = math.lcm(cfg.log_every, cfg.param_log_every)
        most = max(unit, int(LOG_MEMORY_SHARE * avail / per_step) // unit * unit)
        raise ConfigError(
            f"chunk_steps = {cfg.chunk_steps}: the log buffers would take {format_bytes(need)} "
            f"(2 x {rows[0]} rows x {n_signal_columns} columns of signals, 2 x {rows[1]} rows "
            f"x {n_param_columns} of params), more than {LOG_MEMORY_SHARE:.0%} of the "
            f"{format_bytes(avail)} of memory available; choose chunk_steps = {most} or "
            "less (the default is 10000; checkpoint_every must be a multiple of it)"
        )
    return rows
