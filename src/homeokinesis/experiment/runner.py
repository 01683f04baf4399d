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
import pickle
import shutil
import signal
import sys
import threading
import time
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
from homeokinesis.robots.model_file import ModelFile
from homeokinesis.robots.snake import Snake
from homeokinesis.robots.stamper import Stamper
from homeokinesis.robots.world import Obstacle, build_world, model_xml
from homeokinesis.wiring import Wiring

CHECKPOINT_FORMAT = 1


@dataclasses.dataclass
class Agent:
    """One robot with its controller and wiring, and its slots in the log rows."""

    prefix: str
    robot: Robot
    controller: Controller
    wiring: Wiring
    x: np.ndarray  # (n,) view into the current signals row
    y: np.ndarray  # (m,) view
    stats: np.ndarray  # (k,) view: the controller's stats
    obs: np.ndarray  # (k_raw,) view: the raw observables; the rest is derived per chunk
    obs_cols: slice  # columns of all its observables in the signals row
    ctrl_stats: np.ndarray  # (k,) live view of the controller's stats (stats_view)
    ctrl_params: list[tuple[slice, np.ndarray]]  # params row columns <- flat live views


ROBOT_CLASSES: dict[str, type[Robot]] = {"snake": Snake, "stamper": Stamper, "model": ModelFile}


def make_robot(cfg: RunConfig, index: int) -> Robot:
    """The robot of agent ``index``, placed as the config says."""
    place = cfg.agents[index]
    changes: dict[str, Any] = {}
    if place.pos is not None:
        changes["start_pos"] = place.pos
    if place.yaw is not None:
        changes["start_yaw"] = place.yaw
    body = dataclasses.replace(cfg.body, **changes)
    if cfg.robot == "model":  # only the first agent keeps the model's own floor
        return ModelFile(body, prefix=place.prefix, keep_floor=index == 0)
    return ROBOT_CLASSES[cfg.robot](body, prefix=place.prefix)


def _event_obstacles(cfg: RunConfig) -> list[Obstacle]:
    """Boxes that events add later: built into the model from the start, hidden."""
    seen = {o.name for o in cfg.world.obstacles}
    out = []
    for e in cfg.events:
        if e.kind == "add_obstacle" and e.target not in seen:
            seen.add(e.target)
            out.append(Obstacle(name=e.target, pos=tuple(e.pos), size=tuple(e.size)))
    return out


class Simulation:
    """A world with its agents, stepped by :meth:`run`, logging into ``run_dir``.

    Args:
        cfg: the run's configuration.
        run_dir: where logs and checkpoints go (None: no logging, e.g. benchmarks).
    """

    def __init__(self, cfg: RunConfig, run_dir: Path | None = None) -> None:
        self.cfg = cfg
        self.run_dir = Path(run_dir) if run_dir is not None else None
        robots = [make_robot(cfg, i) for i in range(len(cfg.agents))]
        self._hidden = _event_obstacles(cfg)
        world = dataclasses.replace(
            cfg.world, obstacles=tuple(cfg.world.obstacles) + tuple(self._hidden)
        )
        self.spec, self.model = build_world(robots, world)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        self._obstacle_geoms = {
            o.name: mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, o.name)
            for o in world.obstacles
        }
        self._geom_defaults = {
            g: (
                int(self.model.geom_contype[g]),
                int(self.model.geom_conaffinity[g]),
                float(self.model.geom_rgba[g, 3]),
            )
            for g in self._obstacle_geoms.values()
        }
        for o in self._hidden:
            self._set_obstacle_present(o.name, False)
        self.step = 0
        self.interrupted = False
        self.fuse = True  # one compiled call per agent step where robot and controller allow

        # one child seed sequence per agent, split into (controller, wiring)
        pairs = [seq.spawn(2) for seq in np.random.SeedSequence(cfg.seed).spawn(len(robots))]
        controllers = {
            robot.prefix: make_controller(
                cfg.controller.rule,
                robot.n_sensors,
                robot.n_motors,
                config=cfg.controller,
                seed=int(ctrl_seq.generate_state(1, dtype=np.uint64)[0]),
            )
            for robot, (ctrl_seq, _) in zip(robots, pairs)
        }
        self._build_logs(robots, controllers)
        self.agents: list[Agent] = []
        for robot, (_, wiring_seq) in zip(robots, pairs):
            ctrl = controllers[robot.prefix]
            wiring = Wiring(ctrl, cfg.wiring, np.random.default_rng(wiring_seq))
            self.agents.append(self._agent(robot, ctrl, wiring))
        self.events_at: dict[int, list[Event]] = {}
        for e in cfg.events:
            self.events_at.setdefault(e.step, []).append(e)
        self._geom_agent = self._geom_owner(robots)

    # ---- logging layout --------------------------------------------------------------
    def _build_logs(self, robots: list[Robot], controllers: dict[str, Controller]) -> None:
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
        self._pairs = [(ia, ib) for ia in range(len(robots)) for ib in range(ia + 1, len(robots))]
        self._contact_slice = slice(len(cols), len(cols) + len(self._pairs))
        cols += [f"contacts/{robots[a].prefix}-{robots[b].prefix}" for a, b in self._pairs]
        self._qpos_slice = slice(len(cols), len(cols) + self.model.nq)
        cols += [f"qpos{k}" for k in range(self.model.nq)]
        self.signal_columns = cols
        self.param_columns = pcols
        self._row = np.zeros(len(cols))
        self._qpos_row = self._row[self._qpos_slice]
        self._contacts_row = self._row[self._contact_slice]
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

    def _agent(self, robot: Robot, ctrl: Controller, wiring: Wiring) -> Agent:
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

    def _geom_owner(self, robots: list[Robot]) -> np.ndarray:
        """Agent index of every geom (-1: scenery), for counting contacts between agents."""
        owner = np.full(self.model.ngeom, -1, dtype=np.int64)
        for i, r in enumerate(robots):
            for b in r.segment_body_ids:
                owner[self.model.geom_bodyid == b] = i
        return owner

    # ---- events ----------------------------------------------------------------------
    def _set_obstacle_present(self, name: str, present: bool) -> None:
        g = self._obstacle_geoms[name]
        contype, conaff, alpha = self._geom_defaults[g]
        self.model.geom_contype[g] = contype if present else 0
        self.model.geom_conaffinity[g] = conaff if present else 0
        self.model.geom_rgba[g, 3] = alpha if present else 0.0

    def _apply_model_event(self, e: Event) -> None:
        if e.kind in ("add_obstacle", "move_obstacle"):
            g = self._obstacle_geoms[e.target]
            self.model.geom_pos[g] = e.pos
            self.model.geom_size[g] = e.size
            self._set_obstacle_present(e.target, True)
        elif e.kind == "remove_obstacle":
            self._set_obstacle_present(e.target, False)

    def _apply_event(self, e: Event) -> None:
        if e.kind == "set_param":
            for a in self.agents:
                if not e.agent or a.prefix == e.agent:
                    a.controller.set_param(e.target, e.value)
        elif e.kind == "move_body":
            agent = next(a for a in self.agents if a.prefix == e.agent)
            self._move_robot(agent.robot, e.pos[0], e.pos[1], e.yaw)
        else:
            self._apply_model_event(e)

    def _move_robot(self, robot: Robot, x: float, y: float, yaw: float) -> None:
        """Place the robot's centre at (x, y) with heading yaw, keeping its shape, at rest."""
        d = self.data
        q = d.qpos[robot.qpos_slice]
        centre = robot.centre(d)
        root = q[:3] - centre  # root position relative to the centre
        quat = q[3:7].copy()
        # rotate the body about the vertical axis through its centre by (yaw - heading)
        w, qx, qy, qz = quat
        heading = np.arctan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
        dpsi = yaw - heading
        c, s = np.cos(dpsi), np.sin(dpsi)
        root_rot = np.array([c * root[0] - s * root[1], s * root[0] + c * root[1], root[2]])
        rot = np.array([np.cos(dpsi / 2), 0.0, 0.0, np.sin(dpsi / 2)])
        new_quat = np.zeros(4)
        mujoco.mju_mulQuat(new_quat, rot, quat)
        q[:3] = np.array([x, y, centre[2]]) + root_rot
        q[3:7] = new_quat
        d.qvel[robot.qvel_slice] = 0.0
        mujoco.mj_forward(self.model, d)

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
        model, data = self.model, self.data
        agents = self.agents
        substeps = cfg.substeps
        learn = cfg.learn
        row, qpos_row = self._row, self._qpos_row
        sig, par = self.signals, self.params
        log_every, param_every = cfg.log_every, cfg.param_log_every
        chunk, ckpt_every = cfg.chunk_steps, cfg.checkpoint_every
        events_at = self.events_at
        count_contacts = bool(self._pairs)
        mj_step, mj_kinematics = mujoco.mj_step, mujoco.mj_kinematics
        # Ctrl-C and SIGTERM only raise a flag, checked between steps, so a step is never
        # cut in half (the logs, the controllers and the physics stay at the same step)
        stop = [False]

        def request_stop(signum: int, frame: Any) -> None:
            stop[0] = True

        handlers = {}
        if threading.current_thread() is threading.main_thread():
            for sig_num in (signal.SIGINT, signal.SIGTERM):
                handlers[sig_num] = signal.signal(sig_num, request_stop)
        io = [self._agent_step(a, learn) for a in agents]
        # what each logged row copies, looked up once (MuJoCo's arrays are live views)
        logged = [(a.stats, a.ctrl_stats, a.robot.observe_raw, a.obs) for a in agents]
        qpos = data.qpos
        step = self.step
        try:
            while step < until and not stop[0]:
                if step in events_at:
                    for e in events_at[step]:
                        self._apply_event(e)
                for agent_step in io:
                    agent_step()
                if sig is not None and step % log_every == 0:
                    mj_kinematics(model, data)  # observables of the state at step t
                    row[0] = step
                    row[1] = data.time
                    for stats, ctrl_stats, observe_raw, obs in logged:
                        stats[:] = ctrl_stats
                        observe_raw(data, obs)
                    if count_contacts:
                        self._count_contacts()
                    qpos_row[:] = qpos
                    sig.buffer[sig.rows] = row
                    sig.rows += 1
                if par is not None and step % param_every == 0:
                    prow = par.next_row()
                    prow[0] = step
                    for a in agents:
                        for cols, values in a.ctrl_params:
                            prow[cols] = values
                mj_step(model, data, nstep=substeps)
                step += 1
                self.step = step
                if step % chunk == 0 and sig is not None:
                    self.flush()
                    if step % ckpt_every == 0:
                        self.checkpoint()
                if progress is not None and step % 1000 == 0:
                    progress(step)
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

    def _agent_step(self, a: Agent, learn: bool) -> Callable[[], None]:
        """One agent's sensors -> noise -> controller -> motors, as one callable.

        Robots whose input and output are linear in MjData arrays, with no motor noise,
        get one compiled call (controllers.fused); the rest the separate calls. Both give
        the same numbers (tested); the fused one is about 2 us faster per step.
        """
        data, x, y = self.data, a.x, a.y
        ctrl, wiring = a.controller, a.wiring
        linear = a.robot.linear_io(data) if self.fuse else None
        read, wire, write = a.robot.read_sensors, wiring.step, a.robot.write_motors
        if linear is None or wiring.config.motor_noise.kind != "none":
            return separate_step(read, wire, write, data, x, y, learn)
        kernel = ctrl.kernel()
        if kernel is None:
            return separate_step(read, wire, write, data, x, y, learn)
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
        """MuJoCo's warning counters that are not zero, by name (e.g. mjWARN_BADQACC)."""
        out = {}
        for i in range(len(self.data.warning)):
            number = int(self.data.warning[i].number)
            if number:
                out[mujoco.mjtWarning(i).name] = number
        return out

    def _record_warnings(self) -> None:
        warnings = self.mujoco_warnings()
        (self.run_dir / "mujoco_warnings.json").write_text(json.dumps(warnings, indent=2))
        if warnings:
            print(f"warning: MuJoCo reported {warnings} in this run", file=sys.stderr)

    def _count_contacts(self) -> None:
        ncon = self.data.ncon
        counts = self._contacts_row
        counts[:] = 0
        if ncon == 0:
            return
        geoms = self.data.contact.geom[:ncon]
        own = self._geom_agent[geoms]
        for k, (ia, ib) in enumerate(self._pairs):
            counts[k] = np.count_nonzero(
                ((own[:, 0] == ia) & (own[:, 1] == ib)) | ((own[:, 0] == ib) & (own[:, 1] == ia))
            )

    def flush(self) -> None:
        """Write the buffered log rows as chunk files."""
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
        with open(tmp / "mjdata.pkl", "wb") as fh:
            pickle.dump(self.data, fh)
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
        with open(checkpoint_dir / "mjdata.pkl", "rb") as fh:
            data = pickle.load(fh)
        self.data = data
        self.step = int(state["step"])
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
        for e in self.cfg.events:  # the model's changes are not in the data: replay them
            if e.step < self.step and e.kind in (
                "add_obstacle",
                "move_obstacle",
                "remove_obstacle",
            ):
                self._apply_model_event(e)
        if self.signals is not None:
            self.signals.discard_from(self.step)
            self.params.discard_from(self.step)

    def model_xml(self) -> str:
        """The compiled world as MJCF text."""
        return model_xml(self.spec)


def separate_step(read, wire, write, data, x, y, learn) -> Callable[[], None]:
    """Sensors, wiring and motors as three calls (any robot, any controller)."""

    def separate() -> None:
        read(data, x)
        wire(x, y, learn)
        write(data, y)

    return separate


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The newest complete checkpoint of a run, or None."""
    found = sorted((Path(run_dir) / "checkpoints").glob("step-*"))
    return found[-1] if found else None


def progress_printer(total: int, start: int = 0) -> Callable[[int], None]:
    """A progress callback printing steps, rate and time left on one line to stderr."""
    t0 = time.perf_counter()
    stream = sys.stderr

    def show(step: int) -> None:
        done = step - start
        el = time.perf_counter() - t0
        rate = done / el if el > 0 else 0.0
        left = (total - step) / rate if rate > 0 else float("nan")
        width = 30
        filled = int(width * step / total)
        stream.write(
            f"\r[{'#' * filled}{'.' * (width - filled)}] {step}/{total} steps "
            f"{rate:,.0f} steps/s, {left:5.1f} s left "
        )
        if step >= total:
            stream.write("\n")
        stream.flush()

    return show
