"""The settings of a model file's body (:class:`ModelConfig`) and the wiring they resolve
to in the file (:func:`inspect_model`: :class:`ModelInfo` with its :class:`Motor` and
sensor channels). The two sit together because each needs the other: a ModelConfig is
validated by resolving its wiring, and the resolution reads the settings (which sensors
``body.sensors`` picks, by the motors' kinds)."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from homeokinesis.config import param, validate
from homeokinesis.errors import ConfigError
from homeokinesis.robots.actuators import MOTOR_CHOICES, length_range, motor_maps
from homeokinesis.robots.model_file.constants import (
    _FLOOR_GEOMS,
    _HINGE,
    _INTEGRATOR_NAMES,
    _JOINT_TRN,
    _JOINT_TYPES,
    _SLIDE,
    _TRN_NAMES,
    _TRN_OBJ,
    FLOOR_CHOICES,
    MODEL_OPTIONS,
    SENSOR_CHOICES,
)
from homeokinesis.robots.model_file.loading import (
    _actuated_joints,
    _compile_alone,
    _keyframe,
    _moved_joints,
    _root_body,
    file_sha256,
    load_spec,
)
from homeokinesis.robots.model_file.sensors import (
    SensorChannel,
    _actuator_length,
    _actuator_velocity,
    _joint_position,
    _joint_velocity,
    _model_sensor,
    _valid_names,
)


@dataclass(frozen=True)
class ModelConfig:
    """A model file as the body (``robot = "model"``); validated on construction.

    With a ``path``, construction reads the file, computes its SHA-256 (or checks it
    against ``sha256`` when that is given, as in a run's config.toml) and resolves the
    wiring, so that a missing or changed file, a file that is not MJCF, a model without
    actuators or an unknown sensor is an error before anything runs. The SHA-256 covers
    the file itself, not files it includes or the meshes and textures it loads.
    """

    robot: str = param("model", "the robot: a MuJoCo model file", choices=("model",))
    path: str = param("", "the MJCF model file (.xml) of the body; stored as an absolute path")
    sha256: str = param(
        "",
        "SHA-256 of the file, computed when the run is set up; a run whose file no longer "
        "matches it is refused (resume, --config)",
    )
    sensors: str | tuple[str, ...] = param(
        "auto",
        "the sensors: 'auto' (one per actuator by its kind: the position of what a "
        "position actuator or a muscle moves, the rate of what a torque motor or a "
        "thruster moves), 'velocity' (each actuator's own rate: its joint's qdot / speed, or "
        "its length's rate), 'position' (each actuator's own position: its joint's or its "
        "length's range onto [-1, 1]; what DEP wants), 'joint_velocity', 'joint_position', "
        "'actuator_length', 'sensordata' (the model's own sensors, calibrated at the start), "
        "or a list of the model's sensor names and joint_velocity:J, joint_position:J, "
        "actuator_length:A entries",
    )
    motors: str = param(
        "auto",
        "how y drives each actuator: 'auto' by its kind (position targets about the start "
        "pose, torque scaled to the body, muscle activation, thrust about hover; "
        "homeokinesis list --model says which), 'ctrlrange': y onto the whole ctrlrange",
        choices=MOTOR_CHOICES,
    )
    # 0.3, not 0.5: with 0.5 the go2's servos under the default rule rolled it onto its
    # back 69 % of the time in one of three seeds (26 %, 0 % in the others), with 0.3 in
    # none (0 %, 0 %, 0 %, torso up throughout, 42-48 m walked; 20 000 steps)
    amplitude: float = param(
        0.3,
        "share of an actuator's own range its targets span (position actuators, servos: "
        "start +- amplitude x half the range), and of the hover thrust a thruster varies",
        gt=0.0,
        le=1.0,
    )
    torque_servo: str = param(
        "auto",
        "'on': put a position servo over each torque motor of a joint (kp: the motor's "
        "force at the amplitude's error; kd: critical damping), so that y sets target "
        "angles about the start pose; 'off': y sets the torque (scaled to the body); "
        "'auto': on for a free-floating body that starts from a keyframe (a pose to "
        "stand in: go2, h1), else off",
        choices=("auto", "on", "off"),
    )
    keyframe: str = param(
        "auto",
        "the start state: a keyframe of the file by name or index, 'auto' (the keyframe "
        "named 'home' if there is one, else the model's default pose) or 'none'",
    )
    root: str = param(
        "",
        "the robot's root body, whose posture and path are measured ('': the top body of "
        "the tree that most actuators act on; loose objects are scenery)",
    )
    speed: float = param(
        10.0,
        "nominal joint speed: a joint_velocity sensor is qdot / speed (rad/s for hinges, "
        "m/s for slides), and the motion onset is measured on it",
        gt=0.0,
    )
    motor_scale: float = param(
        1.0,
        "share of an actuator's ctrlrange the motors use where they are mapped onto it "
        "(body.motors = 'ctrlrange'; under 'auto': direct torque, velocity and other "
        "actuators): ctrl = mid + motor_scale * y * half; position targets, servos and "
        "thrusters take body.amplitude instead, muscles their whole activation range",
        gt=0.0,
        le=1.0,
    )
    floor: str = param(
        "auto",
        "'auto': keep the model's floor (a plane or height field in its world body) and "
        "add none, or add the world's if it has none; 'world': replace the model's floor "
        "by the world's",
        choices=FLOOR_CHOICES,
    )
    start_pos: tuple[float, float] = param(
        (0.0, 0.0), "where the model's origin is placed in the world (x, y), m"
    )
    start_yaw: float = param(0.0, "rotation of the whole model about the vertical, rad")

    def __post_init__(self) -> None:
        validate(self, context="body")
        if isinstance(self.sensors, str) and self.sensors not in SENSOR_CHOICES:
            raise ConfigError(
                f"body.sensors = {self.sensors!r} is not valid; choose one of: "
                + ", ".join(repr(c) for c in SENSOR_CHOICES)
                + ", or a list of names"
            )
        if isinstance(self.sensors, tuple) and not self.sensors:
            raise ConfigError("body.sensors is an empty list; name at least one sensor")
        if not all(math.isfinite(v) for v in (*self.start_pos, self.start_yaw)):
            raise ConfigError(
                f"body.start_pos and start_yaw must be finite, got {self.start_pos} and "
                f"{self.start_yaw}"
            )
        if not self.path:
            if self.sha256:
                raise ConfigError("body.sha256 is set but body.path is empty")
            return
        try:
            path = Path(self.path).expanduser().resolve()
        except (OSError, RuntimeError, ValueError) as exc:  # ~nosuchuser, a loop, a NUL
            raise ConfigError(f"body.path: {self.path!r} is not a usable path: {exc}") from None
        object.__setattr__(self, "path", str(path))
        digest = file_sha256(path)
        if self.sha256 and self.sha256 != digest:
            raise ConfigError(
                f"body.path: {path} has changed since this run was set up: its SHA-256 is "
                f"now {digest}, the run recorded {self.sha256}; restore the file, or start "
                f"a new run from it (homeokinesis run {path})"
            )
        object.__setattr__(self, "sha256", digest)
        inspect_model(self)


# ---- what the model holds and how it is wired ------------------------------------------


@dataclass(frozen=True)
class Motor:
    """One motor channel: an actuator of the model, ``ctrl = offset + gain * y``."""

    name: str  # actuator name, without prefix
    transmission: str  # joint, tendon, site, body, slider-crank
    target: str  # name of the element it drives
    ctrlrange: tuple[float, float] | None  # None: no ctrlrange
    gear: float = 1.0  # the first entry of the actuator's gear
    kind: str = "other"  # position, torque, muscle, thrust, velocity, other
    offset: float = 0.0
    gain: float = 1.0
    rule: str = ""  # the mapping, in words
    servo: tuple[float, float, float, float] | None = None  # (kp, kd, force lo, hi)


@dataclass(frozen=True)
class JointInfo:
    """An actuated joint: what the generic metrics need."""

    name: str
    type: str  # hinge or slide
    range: tuple[float, float] | None  # None: no range


@dataclass(frozen=True)
class ModelInfo:
    """A model file's wiring and facts, from compiling the file alone."""

    path: str
    model_name: str
    motors: tuple[Motor, ...]
    sensors: tuple[SensorChannel, ...]
    joints: tuple[JointInfo, ...]  # the actuated hinge and slide joints
    root_body: str
    root_joints: tuple[tuple[str, str], ...]  # (name, type) of the root body's joints
    free_root: bool
    model_floor: tuple[str, ...]  # the model's floor geoms (names, '' if unnamed)
    uses_model_floor: bool
    body_masses: tuple[tuple[str, float], ...]
    total_mass: float
    extent: float  # largest distance of a geom's surface from the root body, m
    model_gravity: tuple[float, float, float]
    kept_options: tuple[tuple[str, Any], ...]  # the model's options that differ from MuJoCo's
    model_timestep: float = 0.002  # the file's own physics options
    model_integrator: str = "euler"
    keyframe: str | None = None  # the keyframe the run starts from (name or #index)
    start_qpos: tuple[float, ...] = ()  # the model's start state alone (its own frame)
    start_qvel: tuple[float, ...] = ()
    start_act: tuple[tuple[float, ...], ...] = ()  # per actuator
    free_joints: tuple[int, ...] = ()  # qpos addresses of the model's free joints

    @property
    def root_moves(self) -> bool:
        """True when the root can move horizontally: a free joint or a slide joint."""
        return any(t in ("free", "slide") for _, t in self.root_joints)


@functools.lru_cache(maxsize=64)
def inspect_model(config: ModelConfig) -> ModelInfo:
    """Compile ``config.path`` alone and resolve its wiring (cached per config).

    Raises:
        ConfigError: the file is not MJCF or does not compile, the model has no
            actuators, or ``config.sensors`` names something the model lacks or cannot
            be scaled; the message names the problem and the valid choices.
    """
    path = config.path
    spec = load_spec(path)
    m = _compile_alone(spec, path)
    if m.nu == 0:
        joints = [m.joint(j).name or "(unnamed)" for j in range(m.njnt)]
        raise ConfigError(
            f"body.path: {path} has no actuators: the controller needs at least one to drive "
            f"(the model has {m.njnt} joints: {', '.join(joints) or 'none'})"
        )
    key = _keyframe(m, config.keyframe, path)
    data = mujoco.MjData(m)
    if key is not None:
        mujoco.mj_resetDataKeyframe(m, data, key)
    mujoco.mj_forward(m, data)
    root = _root_body(m, config.root, path)
    free = int(m.body_jntnum[root]) > 0 and int(m.jnt_type[m.body_jntadr[root]]) == 0
    servo = config.torque_servo == "on" or (
        config.torque_servo == "auto" and key is not None and free
    )
    maps = motor_maps(
        m,
        data,
        motors=config.motors,
        amplitude=config.amplitude,
        motor_scale=config.motor_scale,
        torque_servo=servo,
        root=root,
    )
    motors = []
    for i, mm in enumerate(maps):
        trn = int(m.actuator_trntype[i])
        target_id = int(m.actuator_trnid[i, 0])
        target = (mujoco.mj_id2name(m, _TRN_OBJ[trn], target_id) or "") if target_id >= 0 else ""
        limited = bool(m.actuator_ctrllimited[i])
        lo, hi = (float(v) for v in m.actuator_ctrlrange[i])
        motors.append(
            Motor(
                name=m.actuator(i).name,
                transmission=_TRN_NAMES.get(trn, str(trn)),
                target=target,
                ctrlrange=(lo, hi) if limited else None,
                gear=float(m.actuator_gear[i, 0]),
                kind=mm.kind,
                offset=mm.offset,
                gain=mm.gain,
                rule=mm.rule,
                servo=mm.servo,
            )
        )
    sensors = tuple(_sensor_channels(m, config, path, data, motors))
    joints = []
    for jid in _moved_joints(m):
        lo, hi = (float(v) for v in m.jnt_range[jid])
        joints.append(
            JointInfo(
                name=m.joint(jid).name,
                type=_JOINT_TYPES[int(m.jnt_type[jid])],
                range=(lo, hi) if m.jnt_limited[jid] else None,
            )
        )
    adr, num = int(m.body_jntadr[root]), int(m.body_jntnum[root])
    root_joints = tuple(
        (m.joint(j).name, _JOINT_TYPES[int(m.jnt_type[j])]) for j in range(adr, adr + num)
    )
    floor = tuple(
        m.geom(g).name
        for g in range(m.ngeom)
        if m.geom_bodyid[g] == 0 and int(m.geom_type[g]) in _FLOOR_GEOMS
    )
    own = m.body_rootid[m.geom_bodyid] == m.body_rootid[root]
    if own.any():
        d = np.linalg.norm(data.geom_xpos[own] - data.xpos[root], axis=1) + m.geom_rbound[own]
        extent = float(d.max())
    else:
        extent = 1.0
    defaults = mujoco.MjModel.from_xml_string("<mujoco/>").opt
    kept = []
    for name in MODEL_OPTIONS:
        ours, theirs = getattr(m.opt, name), getattr(defaults, name)
        if not np.array_equal(np.asarray(ours), np.asarray(theirs)):
            value = np.asarray(ours)
            kept.append((name, value.tolist() if value.ndim else value.item()))
    return ModelInfo(
        path=path,
        model_name=spec.modelname,
        motors=tuple(motors),
        sensors=sensors,
        joints=tuple(joints),
        root_body=m.body(root).name,
        root_joints=root_joints,
        free_root=bool(num) and root_joints[0][1] == "free",
        model_floor=floor,
        uses_model_floor=config.floor == "auto" and bool(floor),
        body_masses=tuple((m.body(b).name, float(m.body_mass[b])) for b in range(1, m.nbody)),
        total_mass=float(m.body_mass.sum()),
        extent=extent,
        model_gravity=tuple(float(v) for v in m.opt.gravity),
        kept_options=tuple(kept),
        model_timestep=float(m.opt.timestep),
        model_integrator=_INTEGRATOR_NAMES.get(int(m.opt.integrator), "euler"),
        keyframe=None if key is None else (m.key(key).name or f"#{key}"),
        start_qpos=tuple(float(v) for v in data.qpos),
        start_qvel=tuple(float(v) for v in data.qvel),
        start_act=tuple(
            tuple(float(v) for v in data.act[m.actuator_actadr[i] : m.actuator_actadr[i] + n])
            if (n := int(m.actuator_actnum[i])) > 0
            else ()
            for i in range(m.nu)
        ),
        free_joints=tuple(int(m.jnt_qposadr[j]) for j in range(m.njnt) if int(m.jnt_type[j]) == 0),
    )


#: the motor kinds 'auto' senses by position: what sets a position (a position actuator)
#: or a muscle's length. A servo over a torque motor is sensed by rate like the motor:
#: measured on go2 (20 000 steps, seeds 0-1, default rule) it rolled onto its back 84-89 %
#: of the time sensing angles and 0 % sensing rates, and the shadow hand chattered 13.6 %
#: sensing rates and 0.4 % sensing angles (3 000 steps)
_POSITION_SENSED = ("position", "muscle")


def _per_actuator(
    m: mujoco.MjModel, config: ModelConfig, path: str, motors: list[Motor] | None
) -> list[SensorChannel]:
    """body.sensors 'auto', 'velocity' or 'position': one channel per actuator (a joint
    once), its joint's qdot or q where it drives a joint, else its length's rate or its
    length; a length without a known range is sensed by its rate (a thruster has none).
    'auto' senses by position where the motor sets a position (a position actuator) or
    is a muscle, by rate elsewhere (torque motors, servoed or not, and thrusters)."""
    out: list[SensorChannel] = []
    seen: set[int] = set()
    for i in range(m.nu):
        trn, t = int(m.actuator_trntype[i]), int(m.actuator_trnid[i, 0])
        if config.sensors == "auto":
            mo = motors[i] if motors is not None else None
            by_position = mo is not None and mo.kind in _POSITION_SENSED and mo.servo is None
            want = "position" if by_position else "velocity"
        else:
            want = config.sensors
        if trn in _JOINT_TRN and int(m.jnt_type[t]) in (_HINGE, _SLIDE):
            if t in seen:
                continue
            seen.add(t)
            position = want == "position" and (m.jnt_limited[t] or int(m.jnt_type[t]) == _HINGE)
            out.append(
                _joint_position(m, t, path)
                if position
                else _joint_velocity(m, t, config.speed, path)
            )
        elif want == "position" and length_range(m, i) is not None:
            out.append(_actuator_length(m, i, path))
        else:
            out.append(_actuator_velocity(m, i, config.speed))
    return out


def _sensor_channels(
    m: mujoco.MjModel,
    config: ModelConfig,
    path: str,
    data: mujoco.MjData | None = None,
    motors: list[Motor] | None = None,
) -> list[SensorChannel]:
    """The sensor channels ``config.sensors`` asks for (the package docstring); ``data`` holds
    the start state (the calibration of the model's own sensors), ``motors`` the motor
    mapping ('auto' senses by it)."""
    choice = config.sensors
    if choice in ("auto", "velocity", "position"):
        return _per_actuator(m, config, path, motors)
    if choice in ("joint_velocity", "joint_position"):
        for i in range(m.nu):
            if int(m.actuator_trntype[i]) not in _JOINT_TRN:
                trn = _TRN_NAMES.get(int(m.actuator_trntype[i]), "?")
                raise ConfigError(
                    f"body.sensors = {choice!r} senses the actuated joints, but actuator "
                    f"{m.actuator(i).name} of {path} drives a {trn}; choose 'velocity' or "
                    "'position' (one channel per actuator, whatever it drives)"
                )
        joints = _actuated_joints(m)
        if choice == "joint_velocity":
            return [_joint_velocity(m, j, config.speed, path) for j in joints]
        return [_joint_position(m, j, path) for j in joints]
    if choice == "actuator_length":
        return [_actuator_length(m, i, path) for i in range(m.nu)]
    if choice == "sensordata":
        if m.nsensor == 0:
            raise ConfigError(
                f"body.sensors = 'sensordata', but {path} has no sensors of its own; choose "
                "'velocity' or 'position' (one channel per actuator)"
            )
        return [c for s in range(m.nsensor) for c in _model_sensor(m, s, data)]
    out: list[SensorChannel] = []
    for entry in choice:
        kind, sep, name = entry.partition(":")
        if not sep:
            s = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, entry)
            if s < 0:
                raise ConfigError(
                    f"body.sensors: {path} has no sensor {entry!r}; {_valid_names(m)}"
                )
            out += _model_sensor(m, s, data)
        elif kind in ("joint_velocity", "joint_position"):
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)
            if j < 0:
                raise ConfigError(f"body.sensors: {path} has no joint {name!r}; {_valid_names(m)}")
            if kind == "joint_velocity":
                out.append(_joint_velocity(m, j, config.speed, path))
            else:
                out.append(_joint_position(m, j, path))
        elif kind in ("actuator_length", "actuator_velocity"):
            i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
            if i < 0:
                raise ConfigError(
                    f"body.sensors: {path} has no actuator {name!r}; {_valid_names(m)}"
                )
            out.append(
                _actuator_length(m, i, path)
                if kind == "actuator_length"
                else _actuator_velocity(m, i, config.speed)
            )
        else:
            raise ConfigError(f"body.sensors: {entry!r} is not a valid entry; {_valid_names(m)}")
    return out
