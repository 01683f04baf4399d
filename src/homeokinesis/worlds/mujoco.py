"""A MuJoCo world: every agent's robot in one MjSpec, with the world's scenery.

Built-in robots and model files alike attach their bodies to one spec
(:func:`homeokinesis.worlds.arena.build_world`); the world steps the compiled model by
``substeps`` physics steps per control step, logs each agent's observables, the contacts
between agents and the full ``qpos`` (videos are rendered from it), plays the scripted
moves and obstacle events, and checkpoints ``MjData`` exactly.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from homeokinesis.errors import HomeokinesisError
from homeokinesis.storage.files import dump_pickle, load_pickle
from homeokinesis.worlds.arena import Obstacle, build_world, model_xml
from homeokinesis.worlds.base import AgentIO, World
from homeokinesis.worlds.robot import Robot

OBSTACLE_EVENTS = ("add_obstacle", "move_obstacle", "remove_obstacle")
#: The warnings with which MuJoCo resets the state (mj_checkPos, mj_checkVel,
#: mj_checkAcc: a NaN, Inf or huge value), and what their ``lastinfo`` indexes.
BAD_STATE = {
    "mjWARN_BADQPOS": "qpos",
    "mjWARN_BADQVEL": "dof",
    "mjWARN_BADQACC": "dof",
}
_BAD = [int(getattr(mujoco.mjtWarning, name)) for name in BAD_STATE]
#: The world's own counters in a checkpoint (resets, warnings carried over them).
PHYSICS_FILE = "physics.json"


def make_robot(cfg: Any, index: int) -> Robot:
    """The robot of agent ``index`` of the run config ``cfg``, placed as it says."""
    from homeokinesis.worlds.registry import robot_entry

    place = cfg.agents[index]
    changes: dict[str, Any] = {}
    if place.pos is not None:
        changes["start_pos"] = place.pos
    if place.yaw is not None:
        changes["start_yaw"] = place.yaw
    body = dataclasses.replace(cfg.body, **changes)
    return robot_entry(cfg.robot).make_body(body, place.prefix, index)


def _event_obstacles(cfg: Any) -> list[Obstacle]:
    """Boxes that events add later: built into the model from the start, hidden."""
    seen = {o.name for o in cfg.world.obstacles}
    out = []
    for e in cfg.events:
        if e.kind == "add_obstacle" and e.target not in seen:
            seen.add(e.target)
            out.append(Obstacle(name=e.target, pos=tuple(e.pos), size=tuple(e.size)))
    return out


class ResetWatch:
    """MuJoCo's own resets of a simulation's state: detected, counted, described.

    MuJoCo checks ``qpos``, ``qvel`` and ``qacc`` in every physics step; finding a NaN, an
    Inf or a huge value it resets the state (``mj_resetData``: time 0, every warning
    counter cleared), sets that warning's counter to 1 and goes on, unless the model
    disables it (``mjDSBL_AUTORESET``). Without a reset a control step of ``nstep``
    physics steps ends at ``t0 + nstep dt``; after one in its k-th physics step at
    ``(nstep - k + 1) dt``, less by at least a whole physics step, unless ``t0 = 0`` and
    ``k = 1``: then the bad-state warning (cleared at every reset, so set only by this
    one) tells. A world's stepper compares the two (:meth:`bounds`) and calls
    :meth:`note` on a reset: two float reads per control step otherwise.

    Attributes:
        resets: resets seen so far.
        last: the last one (:attr:`World.last_reset`), or None.
    """

    def __init__(self) -> None:
        self.resets = 0
        self.last: dict[str, Any] | None = None
        # a reset clears the warning counters: what they held is carried here, as far
        # as it is seen (the counters right after each reset)
        self._carried = np.zeros(mujoco.mjtWarning.mjNWARNING.value, dtype=np.int64)
        self._since_reset = np.zeros_like(self._carried)

    @staticmethod
    def possible(model: mujoco.MjModel) -> bool:
        """Whether MuJoCo may reset this model's state (it does unless the model disables
        it; a bad state then stays, and NaN sensors end the run)."""
        return not model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_AUTORESET

    @staticmethod
    def bounds(
        model: mujoco.MjModel, data: mujoco.MjData, nstep: int
    ) -> tuple[float, Callable[[], bool]]:
        """(``short``, ``bad``): a control step of ``nstep`` physics steps that began at
        ``t0`` reset the state if ``data.time < t0 + short``, or if ``t0 == 0`` and
        ``bad()`` (whether a bad-state warning is counted now)."""
        number = data.warning.number  # a live view

        def bad() -> bool:
            return bool(number[_BAD].any())

        return (nstep - 0.5) * model.opt.timestep, bad

    def note(self, model: mujoco.MjModel, data: mujoco.MjData, time_before: float) -> None:
        """Count a reset during the control step that began at ``time_before`` (s) and
        describe it in :attr:`last`."""
        number = data.warning.number
        self.resets += 1
        # the counters seen after the previous reset were cleared by this one
        self._carried += self._since_reset
        self._since_reset[:] = number
        where = None
        for name, index in BAD_STATE.items():
            w = int(getattr(mujoco.mjtWarning, name))
            if number[w]:
                where = _where(model, index, int(data.warning.lastinfo[w]))
                break
        self.last = {
            "time_before": float(time_before),
            "time_after": float(data.time),
            "warnings": {mujoco.mjtWarning(i).name: int(n) for i, n in enumerate(number) if n},
            "where": where,
            "timestep": float(model.opt.timestep),
        }

    def warnings(self, data: mujoco.MjData) -> dict[str, int]:
        """MuJoCo's warning counters over the run, by name, those not zero: the counts
        seen after each earlier reset are added to ``data``'s (a lower bound: what came
        between a reset and the next one beyond that was cleared with it)."""
        total = self._carried + data.warning.number
        return {mujoco.mjtWarning(i).name: int(n) for i, n in enumerate(total) if n}

    def state(self) -> dict[str, Any]:
        """The counters as JSON data, for a checkpoint."""
        return {
            "physics_resets": self.resets,
            "last_reset": self.last,
            "carried": self._carried.tolist(),
            "since_reset": self._since_reset.tolist(),
        }

    def set_state(self, facts: dict[str, Any]) -> None:
        """Restore :meth:`state` (``{}``: a checkpoint written before resets were
        counted, none seen)."""
        self.resets = int(facts.get("physics_resets", 0))
        self.last = facts.get("last_reset")
        self._carried[:] = facts.get("carried", 0)
        self._since_reset[:] = facts.get("since_reset", 0)


def _where(model: mujoco.MjModel, index: str, i: int) -> str:
    """'DOF 7, joint snake0/j3': a ``qpos`` or ``dof`` index with its joint's name."""
    if index == "dof":
        joint = int(model.dof_jntid[i]) if 0 <= i < model.nv else -1
        label = f"DOF {i}"
    else:
        below = np.flatnonzero(model.jnt_qposadr <= i)
        joint = int(below[-1]) if len(below) and 0 <= i < model.nq else -1
        label = f"qpos {i}"
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, joint) if joint >= 0 else None
    return f"{label}, joint {name}" if name else label


class MujocoWorld(World):
    """The agents' robots in one MuJoCo world, as the run config ``cfg`` says.

    Attributes:
        spec, model, data: MuJoCo's spec, compiled model and state (``data`` is replaced
            by :meth:`load`).
        robots: the agents' robots (the bodies).
        contact_columns: ``contacts/{a}-{b}`` for each pair of agents (the first of
            :attr:`columns`).
    """

    def __init__(self, cfg: Any) -> None:
        self.cfg = cfg
        self.robots = [make_robot(cfg, i) for i in range(len(cfg.agents))]
        self.bodies = list(self.robots)
        self._hidden = _event_obstacles(cfg)
        world = dataclasses.replace(
            cfg.world, obstacles=tuple(cfg.world.obstacles) + tuple(self._hidden)
        )
        self.spec, self.model = build_world(self.robots, world)
        self.data = mujoco.MjData(self.model)
        self._start()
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
        robots = self.robots
        self._pairs = [(a, b) for a in range(len(robots)) for b in range(a + 1, len(robots))]
        self._geom_agent = self._geom_owner()
        self.contact_columns = [
            f"contacts/{robots[a].prefix}-{robots[b].prefix}" for a, b in self._pairs
        ]
        self.columns = [*self.contact_columns, *(f"qpos{k}" for k in range(self.model.nq))]
        self.watch = ResetWatch()

    def reset(self) -> None:
        """Back to the start state in place (the same ``MjData``, so the callables stay
        bound): the state of a fresh ``MjData``, every robot at its start pose at rest,
        with its derived quantities computed (``mj_forward``). What events changed in the
        model (obstacles) stays."""
        mujoco.mj_resetData(self.model, self.data)
        self._start()

    def _start(self) -> None:
        for robot in self.robots:
            robot.start_state(self.data)
        mujoco.mj_forward(self.model, self.data)

    # ---- the hot loop's callables ------------------------------------------------------
    def io(self, index: int, *, fuse: bool) -> AgentIO:
        robot, data = self.robots[index], self.data
        linear = robot.linear_io(data) if fuse else None
        return (
            functools.partial(robot.read_sensors, data),
            functools.partial(robot.write_motors, data),
            linear,
        )

    def stepper(self) -> Callable[[], bool | None]:
        model, data, nstep = self.model, self.data, self.cfg.substeps
        step = mujoco.mj_step
        watch = self.watch
        if not watch.possible(model):
            return functools.partial(step, model, data, nstep=nstep)
        short, bad = watch.bounds(model, data, nstep)

        def advance() -> bool:
            t0 = data.time
            step(model, data, nstep)
            if data.time < t0 + short or (t0 == 0.0 and bad()):
                watch.note(model, data, t0)
                return True
            return False

        return advance

    @property
    def physics_resets(self) -> int:
        return self.watch.resets

    @property
    def last_reset(self) -> dict[str, Any] | None:
        return self.watch.last

    def logger(
        self, time: np.ndarray, observables: list[np.ndarray], world: np.ndarray
    ) -> Callable[[], None]:
        model, data = self.model, self.data
        kinematics = mujoco.mj_kinematics
        observers = [(r.observe_raw, out) for r, out in zip(self.robots, observables)]
        contacts = world[: len(self._pairs)] if self._pairs else None
        qpos_row, qpos = world[len(self._pairs) :], data.qpos
        count = self.count_contacts

        def log() -> None:
            kinematics(model, data)  # the observables of the state at this step
            time[0] = data.time
            for observe_raw, out in observers:
                observe_raw(data, out)
            if contacts is not None:
                count(contacts)
            qpos_row[:] = qpos

        return log

    def _geom_owner(self) -> np.ndarray:
        """Agent index of every geom (-1: scenery), for counting contacts between agents."""
        owner = np.full(self.model.ngeom, -1, dtype=np.int64)
        for i, r in enumerate(self.robots):
            for b in r.segment_body_ids:
                owner[self.model.geom_bodyid == b] = i
        return owner

    def count_contacts(self, counts: np.ndarray) -> None:
        """Write the current contacts between each pair of agents, ``counts:
        (len(contact_columns),)``, in the order of :attr:`contact_columns`."""
        ncon = self.data.ncon
        counts[:] = 0
        if ncon == 0:
            return
        own = self._geom_agent[self.data.contact.geom[:ncon]]
        for k, (ia, ib) in enumerate(self._pairs):
            counts[k] = np.count_nonzero(
                ((own[:, 0] == ia) & (own[:, 1] == ib)) | ((own[:, 0] == ib) & (own[:, 1] == ia))
            )

    # ---- events ------------------------------------------------------------------------
    def _set_obstacle_present(self, name: str, present: bool) -> None:
        g = self._obstacle_geoms[name]
        contype, conaff, alpha = self._geom_defaults[g]
        self.model.geom_contype[g] = contype if present else 0
        self.model.geom_conaffinity[g] = conaff if present else 0
        self.model.geom_rgba[g, 3] = alpha if present else 0.0

    def apply_model_event(self, e: Any) -> None:
        """An obstacle event: it changes the model, not the state (replayed on resume)."""
        if e.kind in ("add_obstacle", "move_obstacle"):
            g = self._obstacle_geoms[e.target]
            self.model.geom_pos[g] = e.pos
            self.model.geom_size[g] = e.size
            self._set_obstacle_present(e.target, True)
        elif e.kind == "remove_obstacle":
            self._set_obstacle_present(e.target, False)

    def apply_event(self, e: Any) -> None:
        if e.kind == "move_body":
            robot = next(r for r in self.robots if r.prefix == e.agent)
            self.move_robot(robot, e.pos[0], e.pos[1], e.yaw)
        elif e.kind in OBSTACLE_EVENTS:
            self.apply_model_event(e)
        else:
            raise HomeokinesisError(f"a MuJoCo world cannot apply a {e.kind!r} event")

    def move_robot(self, robot: Robot, x: float, y: float, yaw: float) -> None:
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

    # ---- checkpoints -------------------------------------------------------------------
    def save(self, folder: Path) -> None:
        dump_pickle(self.data, Path(folder) / "mjdata.pkl")
        (Path(folder) / PHYSICS_FILE).write_text(json.dumps(self.watch.state()))

    def load(self, folder: Path, step: int) -> None:
        self.data = load_pickle(Path(folder) / "mjdata.pkl")
        path = Path(folder) / PHYSICS_FILE
        # a checkpoint written before resets were counted has none: none were seen
        self.watch.set_state(json.loads(path.read_text()) if path.exists() else {})
        for e in self.cfg.events:  # the model's changes are not in the data: replay them
            if e.step < step and e.kind in OBSTACLE_EVENTS:
                self.apply_model_event(e)

    # ---- facts -------------------------------------------------------------------------
    def warnings(self) -> dict[str, int]:
        return self.watch.warnings(self.data)

    def description(self) -> str:
        return model_xml(self.spec)

    def characterize(self, index: int) -> dict[str, Any]:
        probe = getattr(self.robots[index], "characterize", None)
        return probe(self.cfg.world) if probe is not None else {}
