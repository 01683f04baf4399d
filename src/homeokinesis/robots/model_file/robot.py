"""The body of a model file in our world (:class:`ModelFile`): attaching the file's spec
under the agent's prefix, binding its names in the world's model, reading its sensors
and writing its motors."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from homeokinesis.errors import ConfigError, ModelError
from homeokinesis.robots.actuators import add_servos
from homeokinesis.robots.model_file.constants import (
    _FLOOR_GEOMS,
    LYING_SECONDS,
    MODEL_OPTIONS,
    RUN_OPTIONS,
    SIZE_FIELDS,
)
from homeokinesis.robots.model_file.loading import file_sha256, load_spec
from homeokinesis.robots.model_file.wiring import ModelConfig, inspect_model
from homeokinesis.worlds.robot import Robot


class ModelFile(Robot):
    """The body of a model file, wired as the package docstring says.

    Args:
        config: the model file and its wiring settings.
        prefix: the agent's name; every element of the model is named ``{prefix}/{name}``.
        keep_floor: whether this copy keeps the model's floor (``body.floor = "auto"``);
            with several agents only the first does.

    Attributes:
        info: the model's wiring and facts (:func:`inspect_model`).
        joint_names: the actuator names, in motor order.
        segment_body_ids: ids of every body of the model, set by :meth:`bind`.
        root_body_id: id of the root body, set by :meth:`bind`.
        qpos_slice, qvel_slice: the model's entries of ``data.qpos`` and ``data.qvel``
            (the root's free joint first, if it has one), set by :meth:`bind`.
    """

    observable_names = ("root_x", "root_y", "root_z", "root_up")

    def __init__(
        self, config: ModelConfig, *, prefix: str = "body0", keep_floor: bool = True
    ) -> None:
        if not prefix or "/" in prefix:
            raise ConfigError(f"prefix must be a non-empty name without '/', got {prefix!r}")
        if not config.path:
            raise ConfigError("robot 'model' needs body.path, the MJCF file of the body")
        self.config = config
        self.prefix = prefix
        self.keep_floor = keep_floor
        self.info = inspect_model(config)
        self.joint_names = tuple(mo.name for mo in self.info.motors)
        self.n_motors = len(self.info.motors)
        self.n_sensors = len(self.info.sensors)
        self.provides_floor = keep_floor and self.info.uses_model_floor
        self.segment_body_ids: np.ndarray | None = None
        self.root_body_id: int | None = None
        self.qpos_slice: slice | None = None
        self.qvel_slice: slice | None = None
        self._data: mujoco.MjData | None = None
        self._model: mujoco.MjModel | None = None
        self._motor_offset = np.array([mo.offset for mo in self.info.motors])
        self._motor_gain = np.array([mo.gain for mo in self.info.motors])
        self._motor_tmp = np.empty(self.n_motors)
        self._sensor_tmp = np.empty(self.n_sensors)

    def _name(self, local: str) -> str:
        return f"{self.prefix}/{local}"

    @property
    def sensor_names(self) -> tuple[str, ...]:
        """The channels' labels, e.g. ``hip_1`` or ``touch[0]`` (see :func:`inspect_model`)."""
        return tuple(s.name for s in self.info.sensors)

    def attach(self, spec: mujoco.MjSpec) -> None:
        """Attach the model file to ``spec`` under a frame at ``start_pos``, ``start_yaw``."""
        cfg = self.config
        digest = file_sha256(cfg.path)
        if digest != cfg.sha256:
            raise ConfigError(
                f"model file {cfg.path} changed while the run was set up (SHA-256 {digest}, "
                f"expected {cfg.sha256})"
            )
        child = load_spec(cfg.path)
        if not self.provides_floor:
            for g in list(child.worldbody.geoms):
                if int(g.type) in _FLOOR_GEOMS:
                    child.delete(g)
        if any(t.type == mujoco.mjtTexture.mjTEXTURE_SKYBOX for t in spec.textures):
            for t in list(child.textures):
                if t.type == mujoco.mjtTexture.mjTEXTURE_SKYBOX:
                    child.delete(t)
        for name in RUN_OPTIONS:
            setattr(child.option, name, _copy(getattr(spec.option, name)))
        for name in MODEL_OPTIONS:
            setattr(spec.option, name, _copy(getattr(child.option, name)))
        for name in SIZE_FIELDS:
            setattr(spec, name, max(getattr(spec, name), getattr(child, name)))
        for key in list(child.keys):  # the start state is set by start_state()
            child.delete(key)
        add_servos(child, list(self.info.motors))
        _absolute_assets(child, cfg.path)
        _match_visual(spec, child)
        yaw = cfg.start_yaw
        frame = spec.worldbody.add_frame(
            pos=[cfg.start_pos[0], cfg.start_pos[1], 0.0],
            quat=[math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)],
        )
        spec.attach(child, prefix=f"{self.prefix}/", frame=frame)

    def bind(self, model: mujoco.MjModel) -> None:
        """Resolve the model's names in the world ``model``; check its masses.

        Raises:
            ModelError: an element is missing, the model's joints are not contiguous in
                qpos, or a body's mass differs from the file's own compile.
        """
        info = self.info

        def one(obj: mujoco.mjtObj, local: str) -> int:
            i = mujoco.mj_name2id(model, obj, self._name(local))
            if i < 0:
                raise ModelError(f"model {self.prefix!r}: the world lacks {obj.name} {local!r}")
            return i

        bodies = np.array([one(mujoco.mjtObj.mjOBJ_BODY, n) for n, _ in info.body_masses])
        for (name, mass), b in zip(info.body_masses, bodies):
            if not math.isclose(model.body_mass[b], mass, rel_tol=1e-9, abs_tol=1e-12):
                raise ModelError(
                    f"model {self.prefix!r}: body {name} weighs {model.body_mass[b]:.6g} kg in "
                    f"the world but {mass:.6g} kg in {info.path} alone"
                )
        self.segment_body_ids = bodies
        self.root_body_id = one(mujoco.mjtObj.mjOBJ_BODY, info.root_body)
        acts = np.array([one(mujoco.mjtObj.mjOBJ_ACTUATOR, mo.name) for mo in info.motors])
        self._ctrl_index = acts
        self._ctrl_slice = _as_slice(acts)
        groups: dict[str, list[tuple[int, int, float, float]]] = {}
        for k, s in enumerate(info.sensors):
            if s.array in ("qpos", "qvel"):
                j = one(mujoco.mjtObj.mjOBJ_JOINT, s.element)
                idx = model.jnt_qposadr[j] if s.array == "qpos" else model.jnt_dofadr[j]
            elif s.array in ("actuator_length", "actuator_velocity"):
                idx = one(mujoco.mjtObj.mjOBJ_ACTUATOR, s.element)
            else:
                idx = model.sensor_adr[one(mujoco.mjtObj.mjOBJ_SENSOR, s.element)] + s.component
            groups.setdefault(s.array, []).append((k, int(idx), s.offset, s.scale))
        self._groups = [
            (
                array,
                np.array([g[0] for g in rows]),
                np.array([g[1] for g in rows]),
                np.array([g[2] for g in rows]),
                np.array([g[3] for g in rows]),
            )
            for array, rows in groups.items()
        ]
        joints = [j for j in range(model.njnt) if model.joint(j).name.startswith(f"{self.prefix}/")]
        self.joint_qpos_adr = {
            model.joint(j).name[len(self.prefix) + 1 :]: int(model.jnt_qposadr[j]) for j in joints
        }
        if joints:
            nq = {0: 7, 1: 4, 2: 1, 3: 1}
            nv = {0: 6, 1: 3, 2: 1, 3: 1}
            q0 = min(int(model.jnt_qposadr[j]) for j in joints)
            v0 = min(int(model.jnt_dofadr[j]) for j in joints)
            qn = sum(nq[int(model.jnt_type[j])] for j in joints)
            vn = sum(nv[int(model.jnt_type[j])] for j in joints)
            self.qpos_slice, self.qvel_slice = slice(q0, q0 + qn), slice(v0, v0 + vn)
            last = max(joints, key=lambda j: model.jnt_qposadr[j])
            if model.jnt_qposadr[last] + nq[int(model.jnt_type[last])] != q0 + qn:
                raise ModelError(f"model {self.prefix!r}: its qpos entries are not contiguous")
        else:
            self.qpos_slice = self.qvel_slice = slice(0, 0)
        self._model = model
        self._data = None
        self._calibrate_in_world(model)

    def _calibrate_in_world(self, model: mujoco.MjModel) -> None:
        """The model's own sensors read 0 at the start in this world: their offsets are
        their values in a fresh state of the world's model with this robot at its start
        (placed by start_pos and start_yaw, on the world's floor), not in the file alone.
        The same model and settings give the same offsets, so a resume reads as the run."""
        rows = [g for g in self._groups if g[0] == "sensordata"]
        if not rows:
            return
        data = mujoco.MjData(model)
        self.start_state(data)
        mujoco.mj_forward(model, data)
        for _, _, idx, off, _ in rows:
            off[:] = data.sensordata[idx]

    def _views(self, data: mujoco.MjData) -> None:
        # MjData arrays never move: views made once serve every later step
        self._data = data
        self._ctrl = data.ctrl[self._ctrl_slice] if self._ctrl_slice is not None else None
        self._read = [
            (getattr(data, array), out, idx, off, scale)
            for array, out, idx, off, scale in self._groups
        ]
        self._single = len(self._read) == 1 and np.array_equal(
            self._read[0][1], np.arange(self.n_sensors)
        )
        self._root_pos = data.xpos[self.root_body_id]
        self._root_mat = data.xmat[self.root_body_id]

    def start_state(self, data: mujoco.MjData) -> None:
        """The keyframe's state (``body.keyframe``), its free joints placed by the start
        frame (``start_pos``, ``start_yaw``); nothing without a keyframe (``qpos0``)."""
        info = self.info
        if info.keyframe is None:
            return
        q = np.array(info.start_qpos)
        yaw = self.config.start_yaw
        c, s = math.cos(yaw), math.sin(yaw)
        turn = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        for a in info.free_joints:  # a free joint's qpos is in world coordinates
            x, y = q[a], q[a + 1]
            q[a] = c * x - s * y + self.config.start_pos[0]
            q[a + 1] = s * x + c * y + self.config.start_pos[1]
            quat = np.empty(4)
            mujoco.mju_mulQuat(quat, turn, q[a + 3 : a + 7])
            q[a + 3 : a + 7] = quat
        data.qpos[self.qpos_slice] = q
        data.qvel[self.qvel_slice] = info.start_qvel
        for a, act in zip(self._ctrl_index, info.start_act):
            if act:
                adr = int(self._model.actuator_actadr[a])
                data.act[adr : adr + len(act)] = act

    def read_sensors(self, data: mujoco.MjData, out: np.ndarray) -> None:
        """Write ``out: (n_sensors,)``: x = (value - offset) / scale per channel."""
        if data is not self._data:
            self._views(data)
        if self._single:
            src, _, idx, off, scale = self._read[0]
            tmp = self._sensor_tmp
            np.take(src, idx, out=tmp)
            np.subtract(tmp, off, out=tmp)
            np.divide(tmp, scale, out=out)
            return
        for src, pos, idx, off, scale in self._read:
            out[pos] = (src[idx] - off) / scale

    def write_motors(self, data: mujoco.MjData, y: np.ndarray) -> None:
        """Set ``ctrl = mid + y * half`` of each actuator's ctrlrange (raw y without one)."""
        if data is not self._data:
            self._views(data)
        tmp = self._motor_tmp
        np.multiply(y, self._motor_gain, out=tmp)
        if self._ctrl is not None:
            np.add(tmp, self._motor_offset, out=self._ctrl)
        else:
            data.ctrl[self._ctrl_index] = tmp + self._motor_offset

    def linear_io(self, data: mujoco.MjData) -> tuple[np.ndarray, float, np.ndarray, float] | None:
        """(src, divisor, ctrl, gain) where the wiring is x = src / divisor, ctrl = y * gain
        on contiguous entries of ``data.qvel`` or ``data.qpos`` (e.g. joint_velocity
        sensors of joints in dof order, every ctrlrange [-g, g]); otherwise None."""
        if data is not self._data:
            self._views(data)
        if not self._single or self._ctrl is None:
            return None
        src, _, idx, off, scale = self._read[0]
        if src is not data.qvel and src is not data.qpos:
            return None
        contiguous = np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx)))
        if not (contiguous and (off == 0).all() and (scale == scale[0]).all()):
            return None
        if not (
            (self._motor_offset == 0).all() and (self._motor_gain == self._motor_gain[0]).all()
        ):
            return None
        view = src[int(idx[0]) : int(idx[0]) + len(idx)]
        return view, float(scale[0]), self._ctrl, float(self._motor_gain[0])

    def observe_raw(self, data: mujoco.MjData, out: np.ndarray) -> None:
        """Write ``root_x, root_y, root_z`` (m) and ``root_up`` (needs current kinematics)."""
        if data is not self._data:
            self._views(data)
        out[:3] = self._root_pos
        out[3] = self._root_mat[8]

    def observe(self, data: mujoco.MjData, out: np.ndarray) -> None:
        """Write the observables, ``out: (4,)``."""
        self.observe_raw(data, out)

    def centre(self, data: mujoco.MjData) -> np.ndarray:
        """The root body's position, (3,) m: what a scripted move places."""
        return data.xpos[self.root_body_id].copy()

    def characterize(self, world: Any = None) -> dict:
        """The wiring, for meta.json (the generic metrics read the joints from it)."""
        info = self.info
        return {
            "model_path": info.path,
            "model_sha256": self.config.sha256,
            "sensors_choice": (
                self.config.sensors
                if isinstance(self.config.sensors, str)
                else list(self.config.sensors)
            ),
            "speed": self.config.speed,
            "free_root": info.free_root,
            "root_moves": info.root_moves,
            "root_body": info.root_body,
            "root_joints": [list(j) for j in info.root_joints],
            "floor": "model" if self.provides_floor else "world",
            "motors": [
                {
                    "name": mo.name,
                    "transmission": mo.transmission,
                    "target": mo.target,
                    "ctrlrange": None if mo.ctrlrange is None else list(mo.ctrlrange),
                }
                for mo in info.motors
            ],
            "sensors": [
                {
                    "name": s.name,
                    "source": s.source,
                    "element": s.element,
                    "offset": s.offset,
                    "scale": s.scale,
                    "rule": s.rule,
                }
                for s in info.sensors
            ],
            "joints": [
                {
                    "name": j.name,
                    "type": j.type,
                    "range": None if j.range is None else list(j.range),
                    "qpos_column": f"qpos{self.joint_qpos_adr[j.name]}",
                }
                for j in info.joints
            ],
            "kept_options": {k: v for k, v in info.kept_options},
            "keyframe": info.keyframe,
            **self._heights(),
        }

    def _heights(self) -> dict[str, float | None]:
        """The root's start height and its lying height, m: where it comes to rest when
        the body falls from its start state with every actuator off for 3 s (on a copy
        of the world's model). None for a root that cannot move."""
        if self._model is None or not self.info.root_moves:
            return {"root_start_height": None, "root_lying_height": None}
        model = copy.copy(self._model)
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)
        data = mujoco.MjData(model)
        self.start_state(data)
        mujoco.mj_forward(model, data)
        start = float(data.xpos[self.root_body_id][2])
        mujoco.mj_step(model, data, nstep=max(1, round(LYING_SECONDS / model.opt.timestep)))
        return {
            "root_start_height": start,
            "root_lying_height": float(data.xpos[self.root_body_id][2]),
        }


def _absolute_assets(child: mujoco.MjSpec, path: str) -> None:
    """Give every mesh, texture, height field and skin of ``child`` its file's absolute
    path, so that the world's model.xml loads on its own from any working directory."""
    here = Path(path).parent
    for items, folder in (
        (child.meshes, child.meshdir),
        (child.skins, child.meshdir),
        (child.hfields, child.meshdir),
        (child.textures, child.texturedir),
    ):
        for item in items:
            if getattr(item, "file", ""):
                item.file = str((here / folder / item.file).resolve())
            if hasattr(item, "cubefiles") and any(item.cubefiles):
                item.cubefiles = [
                    str((here / folder / f).resolve()) if f else "" for f in item.cubefiles
                ]
    child.meshdir = ""
    child.texturedir = ""


_VISUAL_PARTS = ("global_", "quality", "headlight", "map", "scale", "rgba")


def _match_visual(spec: mujoco.MjSpec, child: mujoco.MjSpec) -> None:
    """Give ``child`` the world's visual settings: attaching keeps the world's anyway, and
    says so in a UserWarning for each that differs (gymnasium's models: znear)."""
    for part in _VISUAL_PARTS:
        ours, theirs = getattr(spec.visual, part), getattr(child.visual, part)
        for name in dir(ours):
            if name.startswith("_"):
                continue
            value = getattr(ours, name)
            if callable(value):
                continue
            try:
                setattr(theirs, name, _copy(value))
            except (AttributeError, TypeError):
                pass  # read-only


def _copy(value: Any) -> Any:
    return value.copy() if isinstance(value, np.ndarray) else value


def _as_slice(indices: np.ndarray) -> slice | None:
    start = int(indices[0])
    if np.array_equal(indices, np.arange(start, start + len(indices))):
        return slice(start, start + len(indices))
    return None
