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
from homeokinesis.errors import HomeokinesisError
from homeokinesis.experiment.config import Event, RunConfig
from homeokinesis.experiment.logs import ChunkWriter
from homeokinesis.robots.base import Robot
from homeokinesis.robots.registry import robot_entry
from homeokinesis.wiring import Wiring
from homeokinesis.worlds.base import Body, World

CHECKPOINT_FORMAT = 1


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
        cols = ["step", "time"]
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
        if self.run_dir is not None:
            ts = self.run_dir / "timeseries"
            ts.mkdir(parents=True, exist_ok=True)
            self.signals = ChunkWriter(
                ts,
                "signals",
                cols,
                cfg.chunk_steps // cfg.log_every,
                prepare=self._complete_observables,
            )
            self.params = ChunkWriter(ts, "params", pcols, cfg.chunk_steps // cfg.param_log_every)
        else:
            self.signals = self.params = None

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

        With ``final`` the partial log chunk is written and a checkpoint taken at the
        end; without, the buffers carry over to the next call (e.g. for a live view).
        Ctrl-C (or SIGTERM) ends the loop cleanly after the current step: the logs are
        flushed and a checkpoint is written; ``self.interrupted`` is then True.
        """
        cfg = self.cfg
        world = self.world
        agents = self.agents
        learn = cfg.learn
        row = self._row
        sig, par = self.signals, self.params
        log_every, param_every = cfg.log_every, cfg.param_log_every
        chunk, ckpt_every = cfg.chunk_steps, cfg.checkpoint_every
        events_at = self.events_at
        listeners = self.listeners
        # Ctrl-C and SIGTERM only raise a flag, checked between steps, so a step is never
        # cut in half (the logs, the controllers and the world stay at the same step)
        stop = [False]

        def request_stop(signum: int, frame: Any) -> None:
            stop[0] = True

        handlers = {}
        if threading.current_thread() is threading.main_thread():
            for sig_num in (signal.SIGINT, signal.SIGTERM):
                handlers[sig_num] = signal.signal(sig_num, request_stop)
        # every callable the loop makes, built once: the world's state objects are live
        io = [self._agent_step(i, a, learn) for i, a in enumerate(agents)]
        advance = world.stepper()
        log_world = world.logger(row[1:2], [a.obs for a in agents], row[self._world_slice])
        stats = [(a.stats, a.ctrl_stats) for a in agents]
        step = self.step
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
                advance()
                step += 1
                self.step = step
                if step % chunk == 0 and sig is not None:
                    self.flush()
                    if step % ckpt_every == 0:
                        self.checkpoint()
                if step % 1000 == 0:
                    if progress is not None:
                        progress(step)
                    if listeners:
                        self.tap()
        except BaseException:
            # e.g. a robot's NaN sensors: keep every completed step's log on disk
            self.step = step
            if sig is not None:
                self.flush()
                self.wait_for_logs()
            raise
        finally:
            for sig_num, handler in handlers.items():
                signal.signal(sig_num, handler)
        self.interrupted = stop[0]
        if sig is not None and (self.interrupted or final):
            if step % chunk or self.interrupted:
                self.flush()
            if step % ckpt_every or self.interrupted:
                self.checkpoint()
            self.wait_for_logs()
            self._record_warnings()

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
        wired = fused_step(kernel.step_one)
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

    def _record_warnings(self) -> None:
        warnings = self.mujoco_warnings()
        (self.run_dir / "mujoco_warnings.json").write_text(json.dumps(warnings, indent=2))
        if warnings:
            print(f"warning: the simulator reported {warnings} in this run", file=sys.stderr)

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
            self.signals.flush()
            self.params.flush()

    def wait_for_logs(self) -> None:
        """Block until every flushed log chunk is on disk."""
        if self.signals is not None:
            self.signals.wait()
            self.params.wait()

    def _complete_observables(self, block: np.ndarray) -> None:
        for a in self.agents:
            a.robot.complete_observables(block[:, a.obs_cols])

    # ---- checkpoints -----------------------------------------------------------------
    def checkpoint(self) -> Path:
        """Store everything needed to continue bit for bit; atomic (rename of a folder)."""
        if self.run_dir is None:
            raise HomeokinesisError("no run directory: cannot checkpoint")
        self.wait_for_logs()  # a checkpoint never runs ahead of the logs on disk
        root = self.run_dir / "checkpoints"
        final = root / f"step-{self.step:010d}"
        tmp = root / f".tmp-step-{self.step:010d}"
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir(parents=True)
        for a in self.agents:
            a.controller.save(tmp / f"controller-{a.prefix}.npz")
        state = {
            "format": CHECKPOINT_FORMAT,
            "step": self.step,
            "mujoco": mujoco.__version__,
            "wiring": {a.prefix: a.wiring.state() for a in self.agents},
        }
        (tmp / "state.json").write_text(json.dumps(state))
        self.world.save(tmp)
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
        return final

    def restore(self, checkpoint_dir: Path) -> None:
        """Continue from a checkpoint written by :meth:`checkpoint` of the same config."""
        checkpoint_dir = Path(checkpoint_dir)
        state = json.loads((checkpoint_dir / "state.json").read_text())
        if state.get("format") != CHECKPOINT_FORMAT:
            raise HomeokinesisError(f"{checkpoint_dir}: unknown checkpoint format")
        if state["mujoco"] != mujoco.__version__:
            raise HomeokinesisError(
                f"{checkpoint_dir} was written with MuJoCo {state['mujoco']}, this is "
                f"{mujoco.__version__}: a bit-for-bit continuation needs the same version"
            )
        self.step = int(state["step"])
        self.world.load(checkpoint_dir, self.step)
        for a in self.agents:
            ctrl = load_controller(checkpoint_dir / f"controller-{a.prefix}.npz")
            if ctrl.stats_names() != a.controller.stats_names() or ctrl.rule != a.controller.rule:
                raise HomeokinesisError(
                    f"{checkpoint_dir}: its controller ({ctrl.rule}) does not match the run's "
                    f"({a.controller.rule})"
                )
            fresh = self._agent(a.robot, ctrl, a.wiring)
            a.controller, a.ctrl_stats, a.ctrl_params = ctrl, fresh.ctrl_stats, fresh.ctrl_params
            a.wiring.controller = ctrl
            a.wiring.set_state(state["wiring"][a.prefix])
        if self.signals is not None:
            self.signals.discard_from(self.step)
            self.params.discard_from(self.step)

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


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The newest complete checkpoint of a run, or None."""
    found = sorted((Path(run_dir) / "checkpoints").glob("step-*"))
    return found[-1] if found else None
