"""The live stream of a running run: the listener that keeps the runner's rows and sends
them to Rerun, columnar (:func:`attach_live`), and the sender both live and replay use."""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from homeokinesis.errors import HomeokinesisError
from homeokinesis.watch.live.batches import Columns
from homeokinesis.watch.live.bodies import Bodies
from homeokinesis.watch.live.entities import AgentColumns, Layout, column_layout
from homeokinesis.watch.live.sdk import _rerun
from homeokinesis.watch.live.viewer import GRPC_PORT, WEB_PORT, _blueprint, _eye, _open
from homeokinesis.worlds.base import sensor_names

if TYPE_CHECKING:
    from homeokinesis.run.runner import Simulation

#: pose frames of the bodies per simulated second, live (10 keeps the stream's cost
#: within 5 % of the snake's loop) and in replay (25: smooth playback at real time)
LIVE_POSE_RATE = 10.0
REPLAY_POSE_RATE = 25.0
#: control steps between two heat maps of a matrix (at least ``param_log_every``)
MATRIX_EVERY = 100
#: a live stream sends every SEND_STEPS control steps, or after SEND_INTERVAL s of wall
#: clock since its last send if sooner (each send has a fixed cost, about 0.2 ms per
#: entity, so fewer and longer blocks cost the loop less; the viewer lags by at most
#: about a second)
SEND_STEPS = 10_000
SEND_INTERVAL = 1.0
_MODEL_EVENTS = ("add_obstacle", "move_obstacle", "remove_obstacle")


class Sender:
    """Sends blocks of logged rows to a Rerun recording, columnar.

    Args:
        rec: the ``rerun.RecordingStream``.
        layout: which column goes to which entity.
        bodies: the geoms (None: no 3-D view, e.g. a world without MuJoCo).
        pose_every: control steps between two poses sent (a multiple of ``log_every``).
        matrix_every: control steps between two heat maps (a multiple of
            ``param_log_every``).
    """

    def __init__(
        self,
        rec: Any,
        layout: Layout,
        bodies: Bodies | None,
        *,
        pose_every: int,
        matrix_every: int,
    ) -> None:
        self.rec, self.layout, self.bodies = rec, layout, bodies
        self.pose_every, self.matrix_every = pose_every, matrix_every
        self.rr = _rerun()
        self.columns = c = Columns(self.rr)
        self.rows = 0
        self._scalars = c.schema([(path, "scalar") for path, _ in layout.scalars])
        self._scalar_cols = np.array([col for _, col in layout.scalars], dtype=np.int64)
        self._vectors = c.schema([(path, "scalars") for path, _ in layout.vectors])
        self._matrices = c.schema([(path, "tensor") for path, *_ in layout.matrices])
        moving = [] if bodies is None else [bodies.paths[g] for g in bodies.moving]
        self._poses = c.schema(
            [(path, kind) for path in moving for kind in ("translation", "quaternion")]
        )

    def log_static(self, step: int) -> None:
        """Series names and the bodies' shapes, once before the first block."""
        rr = self.rr
        for path, names in self.layout.names.items():
            self.rec.log(path, rr.SeriesLines(names=names), static=True)
        if self.bodies is not None:
            self.bodies.log_static(self.rec, step)

    def send_signals(self, rows: np.ndarray, *, mocap: mujoco.MjData | None = None) -> None:
        """Send signals rows (n, n_columns): the series, and the bodies' poses."""
        if not len(rows):
            return
        c, pa = self.columns, self.columns.pa
        steps = rows[:, 0].astype(np.int64)
        n = len(rows)
        if len(self._scalar_cols):
            flat = pa.array(np.ascontiguousarray(rows[:, self._scalar_cols].T).reshape(-1))
            arrays = [flat.slice(k * n, n) for k in range(len(self._scalar_cols))]
            c.send(self.rec, self._scalars, steps, arrays)
        self.rows += len(rows)
        bodies = self.bodies
        if bodies is None or not len(self.layout.qpos):
            return
        keep = steps % self.pose_every == 0
        if not len(bodies.moving) or not keep.any():
            return
        pos, quat = bodies.poses(rows[np.ix_(keep, self.layout.qpos)], mocap)
        translations = c.fixed(pos.transpose(1, 0, 2), "translation")
        quaternions = c.fixed(quat.transpose(1, 0, 2), "quaternion")
        arrays = []
        n = len(pos)
        for k in range(len(bodies.moving)):
            arrays += [translations.slice(k * n, n), quaternions.slice(k * n, n)]
        c.send(self.rec, self._poses, steps[keep], arrays)

    def update_scenery(self, first: int, last: int) -> None:
        """Send the fixed geoms that the model events up to step ``last`` changed."""
        if self.bodies is not None and len(self.layout.qpos):
            self.bodies.update_fixed(self.rec, first, last)

    def send_params(self, rows: np.ndarray) -> None:
        """Send params rows (n, n_param_columns): vectors every row, matrices decimated."""
        if not len(rows):
            return
        c = self.columns
        steps = rows[:, 0].astype(np.int64)
        if self.layout.vectors:
            arrays = [c.vectors(rows[:, cols]) for _, cols in self.layout.vectors]
            c.send(self.rec, self._vectors, steps, arrays)
        keep = steps % self.matrix_every == 0
        if not keep.any() or not self.layout.matrices:
            return
        arrays = [
            c.tensors(rows[np.ix_(keep, cols)].reshape(-1, *shape), dims)
            for _, cols, shape, dims in self.layout.matrices
        ]
        c.send(self.rec, self._matrices, steps[keep], arrays)


def _every(every: int, base: int) -> int:
    """``every`` rounded up to a multiple of ``base`` (at least ``base``)."""
    return max(base, -(-every // base) * base)


class LiveStream:
    """A run's rows on their way to Rerun (made by :func:`attach_live` or :func:`view_run`).

    Attributes:
        target: "spawn", "serve" or the recording file's path.
        url: the gRPC address of the stream ("serve"), else None.
        sender: what sends the rows.
    """

    def __init__(
        self,
        rec: Any,
        sender: Sender,
        target: str,
        url: str | None = None,
        *,
        mocap: mujoco.MjData | None = None,
        send_steps: int = SEND_STEPS,
        send_interval: float = SEND_INTERVAL,
    ) -> None:
        self.rec, self.sender, self.target, self.url = rec, sender, target, url
        self.mocap = mocap  # live: the poses of mocap bodies are taken from here
        self.send_steps, self.send_interval = send_steps, send_interval
        self.closed = False
        self._signals: list[np.ndarray] = []
        self._params: list[np.ndarray] = []
        self._kept_from: int | None = None  # the first step kept
        self._sent_at = time.perf_counter()

    def __call__(self, signal_rows: np.ndarray, param_rows: np.ndarray) -> None:
        """The runner's listener: keep a copy of the new rows; send them once they span
        ``send_steps`` steps or ``send_interval`` s (wall clock) have passed since the
        last send; scenery changes (obstacle events) are sent at once."""
        span = 0
        if len(signal_rows):
            first, last = int(signal_rows[0, 0]), int(signal_rows[-1, 0])
            self.sender.update_scenery(first, last)
            self._signals.append(np.array(signal_rows))
            self._kept_from = first if self._kept_from is None else self._kept_from
            span = last + 1 - self._kept_from
        if len(param_rows):
            self._params.append(np.array(param_rows))
        waited = time.perf_counter() - self._sent_at
        if span >= self.send_steps or waited >= self.send_interval:
            self.send()

    def send(self) -> None:
        """Send the kept rows now."""
        if self._signals:
            self.sender.send_signals(np.concatenate(self._signals), mocap=self.mocap)
        if self._params:
            self.sender.send_params(np.concatenate(self._params))
        self._signals, self._params = [], []
        self._kept_from = None
        self._sent_at = time.perf_counter()

    def close(self) -> None:
        """Send what is kept and flush; a recording file is complete afterwards.

        Idempotent; call after the run (the runner hands the last rows to the listener
        as it writes its last chunk)."""
        if self.closed:
            return
        self.send()
        self.closed = True
        self.rec.flush()
        if self.target not in ("spawn", "serve"):
            self.rec.disconnect()  # closes the file, with its footer

    def hold(self) -> None:
        """With "serve", keep serving (the data stays with the server) until Ctrl-C."""
        if self.target != "serve":
            return
        print("the run is over; still serving it: Ctrl-C to stop", file=sys.stderr)
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            pass


def attach_live(
    sim: Simulation,
    target: str,
    *,
    pose_rate: float = LIVE_POSE_RATE,
    matrix_every: int = MATRIX_EVERY,
    ports: tuple[int, int] = (GRPC_PORT, WEB_PORT),
) -> LiveStream:
    """Stream a simulation's logged rows to Rerun while it runs.

    Appends a listener to ``sim.listeners`` (so call it before :meth:`Simulation.run`);
    the runner hands it the new rows every 1000 control steps, and it sends what it
    kept every :data:`SEND_STEPS` steps or :data:`SEND_INTERVAL` s, columnar, with the
    bodies' poses.

    Args:
        sim: a simulation that logs (made with a run directory).
        target: "spawn" (a viewer window; needs a display), "serve" (a gRPC server and a
            web viewer; how to connect is printed to stderr) or a path ending in ``.rrd``.
        pose_rate: pose frames of the bodies per simulated second.
        matrix_every: control steps between two heat maps of a matrix.
        ports: the gRPC and web viewer ports ("spawn" uses the first, "serve" both).

    Returns:
        The stream; call its :meth:`LiveStream.close` when the run is over (and with
        "serve", :meth:`LiveStream.hold` to keep serving it).

    Raises:
        HomeokinesisError: rerun-sdk is missing, "spawn" without a display, "serve" on
            ports in use, or an unknown target.
    """
    if sim.run_dir is None:
        raise HomeokinesisError(
            "a live view streams the logged rows: make the Simulation with a run directory"
        )
    agents = [
        AgentColumns(
            prefix=a.prefix,
            n_sensors=a.robot.n_sensors,
            n_motors=a.robot.n_motors,
            observable_names=tuple(a.robot.observable_names),
            channel_names=tuple(getattr(a.robot, "joint_names", ())),
            sensor_names=sensor_names(a.robot),
        )
        for a in sim.agents
    ]
    layout = column_layout(sim.signal_columns, sim.param_columns, agents)
    name = sim.run_dir.name
    stream = _stream(
        sim.cfg, sim.world, layout, agents, target, name, pose_rate, matrix_every, ports
    )
    stream.sender.log_static(sim.step)
    bodies = stream.sender.bodies
    if bodies is not None and bodies.model.nmocap:
        stream.mocap = sim.world.data
    sim.listeners.append(stream)
    return stream


def _stream(
    cfg: Any,
    world: Any,
    layout: Layout,
    agents: Sequence[AgentColumns],
    target: str,
    name: str,
    pose_rate: float,
    matrix_every: int,
    ports: tuple[int, int],
) -> LiveStream:
    """The stream of a run with this config, world and layout, opened to ``target``."""
    rr = _rerun()
    model = getattr(world, "model", None)  # MuJoCo worlds: the geoms in 3-D
    bodies = (
        Bodies(model, [e.step for e in cfg.events if e.kind in _MODEL_EVENTS])
        if isinstance(model, mujoco.MjModel) and len(layout.qpos) == model.nq
        else None
    )
    prefixes = [a.prefix for a in agents]
    first = prefixes[0] if prefixes else None
    eye = _eye(cfg, world, bodies, first) if bodies is not None else None
    blueprint = _blueprint(layout, prefixes, eye, 1.0 / cfg.control_interval)
    rec, url = _open(rr, target, name, blueprint, ports)
    sender = Sender(
        rec,
        layout,
        bodies,
        pose_every=_every(round(1.0 / (pose_rate * cfg.control_interval)), cfg.log_every),
        matrix_every=_every(matrix_every, cfg.param_log_every),
    )
    return LiveStream(rec, sender, target, url)
