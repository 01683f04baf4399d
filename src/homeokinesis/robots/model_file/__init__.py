"""Any MuJoCo model file (MJCF, ``.xml``) as the body of an agent.

``homeokinesis run path/to/robot.xml`` puts the model into our world
(:func:`homeokinesis.worlds.arena.build_world`) with :meth:`mujoco.MjSpec.attach`, every
element name prefixed by the agent's prefix (``body0/hip_1``), and wires it to the
controller by these rules (``homeokinesis list --model FILE`` prints the result):

Motors (``body.motors``)
    Every actuator of the model, in the model's order, mapped by its kind
    (:mod:`homeokinesis.robots.actuators` says how each kind is told and driven):
    position actuators get targets about the start pose within their joint's or tendon's
    own range (``body.amplitude`` of half the range, default 0.3); torque motors a torque
    scaled to the body, or, with ``body.torque_servo`` ('auto': for a free-floating body
    that starts from a keyframe, such as go2 and h1; 'on' under DEP), a position servo
    over them; muscles their activation on [0, 1]; thrusters a thrust about the one that
    carries the body's weight. ``body.motors = "ctrlrange"`` maps every actuator onto its
    whole ctrlrange instead (``ctrl = mid + motor_scale * y * half``; without a ctrlrange
    ``ctrl = motor_scale * y``). A model without actuators is refused.

Sensors (``body.sensors``)
    * ``"auto"`` (default): one channel per actuator (a joint once), by its kind: the
      position of what a position actuator or a muscle moves (its joint's angle or its
      length, by its range), the rate of what a torque motor (servoed or not) or a
      thruster moves;
    * ``"position"`` (DEP's default, as position-like sensors are what DEP wants) and
      ``"velocity"``: every actuator that way (a length without a known range, such as a
      thruster's, by its rate);
    * ``"joint_velocity"``: the velocity of each actuated joint (the joint of
      every actuator with a joint transmission, in actuator order, each joint once),
      ``x = qdot / model.speed`` (rad/s for hinges, m/s for slides; default 10), so that
      x is of order 1 for joints that swing at a few rad/s; a length's rate is scaled as
      if its half range were pi (``actuator_velocity``);
    * ``"joint_position"``: the position of each actuated joint, its range mapped onto
      [-1, 1]: ``x = (q - mid) / half``; a hinge without range is divided by pi
      (``x = q / pi``, one turn each way is +-1), a slide without range is refused;
    * ``"actuator_length"``: each actuator's length (``gear * q`` for a joint
      transmission), its range mapped onto [-1, 1]: the actuator's ``lengthrange`` where
      MuJoCo has one, else ``gear`` times the joint's range (a hinge without range:
      ``gear * pi``), else the tendon's range or the targets a position actuator reaches;
    * ``"sensordata"``: every component of the model's own sensors, calibrated at the
      start state: ``(value - start) / scale``, the scale its ``cutoff`` where it has one,
      else one by its type (g for accelerometers, pi rad/s for gyros, the model's weight
      for forces, ...). MuJoCo evaluates sensors at the start of a physics step, so these
      values are one physics step old;
    * a list of names: a bare name is one of the model's sensors (all its components,
      scaled as for ``"sensordata"``); ``joint_velocity:J``, ``joint_position:J``,
      ``actuator_length:A`` and ``actuator_velocity:A`` name one joint or actuator.

    joint_velocity, joint_position and joint transmissions of actuator_length are read
    from ``data.qvel`` / ``data.qpos``, current at the control step (as the snake's).

Start (``body.keyframe``)
    The keyframe named ``home`` if the file has one ('auto'), a keyframe by name or index,
    or ``none`` (the model's default pose); its free joints are placed by ``start_pos``
    and ``start_yaw``. The world's reset (a Gymnasium env's ``reset``) returns to it;
    MuJoCo's own reset of an unstable simulation (``on_physics_reset = "continue"``) goes
    to the model's default pose instead. The keyframe's mocap poses are not applied.

Names
    Elements without a name are named before attaching, so that every one the runner
    needs can be found: an actuator after the element it drives (``hip_4``; if that is
    taken ``actuator{i}``), a sensor ``sensor{i}``, a joint ``joint{i}``, a body
    ``body{i}`` (``i`` counting the elements of that kind in the file, from 0; bodies from 1).

Physics
    The file's ``timestep``, ``integrator`` and ``gravity`` are the run's defaults
    (``world.timestep``, ``world.integrator``, ``world.gravity``; a ``--set`` of them
    wins) and the control interval is the nearest whole number of the file's steps to
    0.01 s (``homeokinesis list --model`` and meta.json say it); every other option
    of the model is kept (:data:`MODEL_OPTIONS`: fluid ``density`` and ``viscosity``,
    ``wind``, solver settings, flags, contact overrides), and the larger of the world's
    and the model's sizes (``memory``, ``nuser_*``, ...). The compiler settings of the
    file (angle units, inertia from geoms) apply to its elements; the deprecated
    ``settotalmass`` is honoured by scaling the masses and densities of the model's geoms
    and bodies (and checked: every body's mass must equal the file's own compile).

Floor
    ``body.floor = "auto"`` (default): a model that brings a floor (a plane or height
    field directly in its world body) keeps it and the world adds none (the
    ``world.floor_*`` settings then do not apply); a model without one gets the world's
    floor. ``"world"``: the model's floor is removed and the world's is used. With several
    agents only the first keeps the model's floor. The model's own skybox is dropped when
    the world draws one; its lights and cameras are kept (prefixed).

Root (``body.root``)
    The root body is the top body (a child of the world body) of the tree that most
    actuators act on: a loose object in the scene (the hand's cube) is scenery. Its
    position (``root_x``, ``root_y``, ``root_z``, m) and the vertical component of its z
    axis (``root_up``: 1 upright, -1 upside down) are the logged observables. A root whose
    first joint is a free joint makes the model free-floating: scripted ``move_body``
    events place it (refused at config time otherwise).
"""

from __future__ import annotations

import copy
import functools
import hashlib
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from homeokinesis.config import param, validate
from homeokinesis.errors import ConfigError, ModelError
from homeokinesis.robots.actuators import (
    HINGE,
    JOINT_TRANSMISSIONS,
    MOTOR_CHOICES,
    SLIDE,
    add_servos,
    length_range,
    motor_maps,
)
from homeokinesis.worlds.registry import RobotEntry
from homeokinesis.worlds.robot import Robot

SENSOR_CHOICES = (
    "auto",
    "velocity",
    "position",
    "joint_velocity",
    "joint_position",
    "actuator_length",
    "sensordata",
)
#: the forms of an entry of an explicit list of sensors (besides a bare sensor name)
SENSOR_FORMS = (
    "joint_velocity:JOINT",
    "joint_position:JOINT",
    "actuator_length:ACTUATOR",
    "actuator_velocity:ACTUATOR",
)
FLOOR_CHOICES = ("auto", "world")
#: how long a body falls with its actuators off to find its lying height, s
LYING_SECONDS = 3.0
#: the control interval a model file's run asks for, s (rounded to the file's steps)
CONTROL_INTERVAL = 0.01
#: the options the run sets, from its WorldConfig
RUN_OPTIONS = ("timestep", "integrator", "gravity")
#: the options kept from the model file
MODEL_OPTIONS = (
    "density",
    "viscosity",
    "wind",
    "magnetic",
    "impratio",
    "cone",
    "jacobian",
    "solver",
    "iterations",
    "tolerance",
    "ls_iterations",
    "ls_tolerance",
    "noslip_iterations",
    "noslip_tolerance",
    "ccd_iterations",
    "ccd_tolerance",
    "sdf_iterations",
    "sdf_initpoints",
    "sleep_tolerance",
    "o_margin",
    "o_solref",
    "o_solimp",
    "o_friction",
    "disableflags",
    "enableflags",
    "disableactuator",
)
#: sizes of which the world takes the larger of its own and the model's
SIZE_FIELDS = (
    "memory",
    "njmax",
    "nconmax",
    "nstack",
    "nuserdata",
    "nkey",
    "nuser_body",
    "nuser_jnt",
    "nuser_geom",
    "nuser_site",
    "nuser_cam",
    "nuser_tendon",
    "nuser_actuator",
    "nuser_sensor",
)

# as plain ints: MjModel's arrays hold ints, which do not compare equal to the enums
_JOINT_TRN = JOINT_TRANSMISSIONS
_FLOOR_GEOMS = (int(mujoco.mjtGeom.mjGEOM_PLANE), int(mujoco.mjtGeom.mjGEOM_HFIELD))
_HINGE, _SLIDE = HINGE, SLIDE
_JOINT_TYPES = {0: "free", 1: "ball", 2: "slide", 3: "hinge"}
_INTEGRATOR_NAMES = {
    int(mujoco.mjtIntegrator.mjINT_EULER): "euler",
    int(mujoco.mjtIntegrator.mjINT_RK4): "rk4",
    int(mujoco.mjtIntegrator.mjINT_IMPLICIT): "implicit",
    int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST): "implicitfast",
}
_TRN_NAMES = {0: "joint", 1: "joint", 2: "slider-crank", 3: "tendon", 4: "site", 5: "body"}
_TRN_OBJ = {
    0: mujoco.mjtObj.mjOBJ_JOINT,
    1: mujoco.mjtObj.mjOBJ_JOINT,
    2: mujoco.mjtObj.mjOBJ_SITE,
    3: mujoco.mjtObj.mjOBJ_TENDON,
    4: mujoco.mjtObj.mjOBJ_SITE,
    5: mujoco.mjtObj.mjOBJ_BODY,
}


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


def file_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of an MJCF file that exists and ends in ``.xml``.

    Raises:
        ConfigError: the file does not exist, is a folder or is not a ``.xml`` file.
    """
    path = Path(path)
    text = str(path)
    shown = text if len(text) < 200 and text.isprintable() else repr(text[:200])
    try:
        if not path.exists():
            raise ConfigError(f"body.path: {shown} does not exist")
        if not path.is_file():
            raise ConfigError(f"body.path: {shown} is not a file")
        if path.suffix.lower() != ".xml":
            raise ConfigError(
                f"body.path: {shown} is not an MJCF model file (expected a .xml file)"
            )
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except (OSError, ValueError) as exc:  # a name too long, a NUL, no permission
        raise ConfigError(f"body.path: {shown} cannot be read: {_one_line(exc)}") from None


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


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
class SensorChannel:
    """One sensor channel: x = (array[index of element] - offset) / scale."""

    name: str  # channel label, e.g. hip_1 or touch[0]
    source: str  # joint_velocity, joint_position, actuator_length, sensordata
    array: str  # qvel, qpos, actuator_length, sensordata: the MjData array read
    obj: str  # joint, actuator or sensor
    element: str  # that element's name, without prefix
    component: int  # index within a multi-valued element (sensors), else 0
    offset: float
    scale: float
    rule: str  # the scaling rule, in words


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


def load_spec(path: str | Path) -> mujoco.MjSpec:
    """Parse the file into a spec, name its unnamed elements and honour settotalmass.

    Raises:
        ConfigError: the file is not valid MJCF.
    """
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            spec = mujoco.MjSpec.from_file(str(path))
    except ValueError as exc:
        raise ConfigError(f"body.path: {path} is not valid MJCF: {_one_line(exc)}") from None
    _name_unnamed(spec)
    _apply_total_mass(spec, path)
    return spec


def _name_unnamed(spec: mujoco.MjSpec) -> None:
    """Give every unnamed actuator, sensor, joint and body a name (module docstring)."""
    taken = {a.name for a in spec.actuators if a.name}
    for i, a in enumerate(spec.actuators):
        if not a.name:
            name = a.target if a.target and a.target not in taken else f"actuator{i}"
            while name in taken:
                name += "_"
            a.name = name
            taken.add(name)
    taken = {s.name for s in spec.sensors if s.name}
    for i, s in enumerate(spec.sensors):
        if not s.name:
            name = f"sensor{i}"
            while name in taken:
                name += "_"
            s.name = name
            taken.add(name)
    taken = {j.name for j in spec.joints if j.name}
    for i, j in enumerate(spec.joints):
        if not j.name:
            name = f"joint{i}"
            while name in taken:
                name += "_"
            j.name = name
            taken.add(name)
    bodies = [b for b in spec.bodies if b.name != "world"]
    taken = {b.name for b in bodies if b.name}
    for i, b in enumerate(bodies):
        if not b.name:
            name = f"body{i + 1}"
            while name in taken:
                name += "_"
            b.name = name
            taken.add(name)


def _compile_alone(spec: mujoco.MjSpec, path: str | Path) -> mujoco.MjModel:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return spec.compile()
    except ValueError as exc:
        raise ConfigError(f"body.path: MuJoCo cannot compile {path}: {_one_line(exc)}") from None


def _apply_total_mass(spec: mujoco.MjSpec, path: str | Path) -> None:
    """Replace the deprecated compiler settotalmass by scaled masses and densities.

    Attaching ignores the child's settotalmass (a whole-model setting), so the masses it
    asks for are written into the geoms and bodies: mass and inertia scale with density.
    """
    total = spec.compiler.settotalmass
    if not total > 0:
        return
    spec.compiler.settotalmass = -1.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        probe = mujoco.MjSpec.from_file(str(path))
    probe.compiler.settotalmass = -1.0
    model = _compile_alone(probe, path)
    now = float(model.body_mass.sum())
    if not now > 0:
        return
    k = total / now
    for g in spec.geoms:
        if math.isnan(g.mass):
            g.density = g.density * k
        else:
            g.mass = g.mass * k
    for b in spec.bodies:
        if b.name != "world" and b.explicitinertial:
            b.mass = b.mass * k
            b.inertia = [v * k for v in b.inertia]
            b.fullinertia = [v * k for v in b.fullinertia]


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


def _keyframe(m: mujoco.MjModel, choice: str, path: str) -> int | None:
    """The index of the keyframe ``body.keyframe`` names (module docstring), or None."""
    names = [m.key(k).name for k in range(m.nkey)]
    if choice == "none":
        return None
    if choice == "auto":
        return names.index("home") if "home" in names else None
    if choice in names:
        return names.index(choice)
    if choice.isdigit() and int(choice) < m.nkey:
        return int(choice)
    shown = ", ".join(f"{k} ({n or 'unnamed'})" for k, n in enumerate(names)) or "none"
    raise ConfigError(
        f"body.keyframe = {choice!r}: {Path(path).name} has no such keyframe; choose 'auto', "
        f"'none', or one of its keyframes by name or index: {shown}"
    )


def _moved_bodies(m: mujoco.MjModel, i: int) -> list[int]:
    """The bodies actuator ``i`` acts on: its joint's, its tendon's joints' and sites'
    bodies, its site's body or its body."""
    trn, t = int(m.actuator_trntype[i]), int(m.actuator_trnid[i, 0])
    if t < 0:
        return []
    if trn in _JOINT_TRN:
        return [int(m.jnt_bodyid[t])]
    if trn == int(mujoco.mjtTrn.mjTRN_TENDON):
        out = []
        for w in range(int(m.tendon_adr[t]), int(m.tendon_adr[t] + m.tendon_num[t])):
            kind, obj = int(m.wrap_type[w]), int(m.wrap_objid[w])
            if kind == int(mujoco.mjtWrap.mjWRAP_JOINT):
                out.append(int(m.jnt_bodyid[obj]))
            elif kind == int(mujoco.mjtWrap.mjWRAP_SITE):
                out.append(int(m.site_bodyid[obj]))
        return out
    if trn in (int(mujoco.mjtTrn.mjTRN_SITE), int(mujoco.mjtTrn.mjTRN_SLIDERCRANK)):
        return [int(m.site_bodyid[t])]
    return [t]


def _root_body(m: mujoco.MjModel, choice: str, path: str) -> int:
    """``body.root`` if given, else the top body (a child of the world) of the tree that
    most actuators act on (a loose object in the scene is not the robot)."""
    tops = [b for b in range(1, m.nbody) if m.body_parentid[b] == 0]
    if not tops:
        raise ConfigError(f"body.path: {path} has no bodies")
    if choice:
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, choice)
        if b < 0:
            names = ", ".join(m.body(t).name for t in tops)
            raise ConfigError(
                f"body.root = {choice!r}: {Path(path).name} has no such body; its top bodies "
                f"are: {names}"
            )
        return b
    votes: dict[int, int] = {}
    for i in range(m.nu):
        for b in set(int(m.body_rootid[b]) for b in _moved_bodies(m, i) if b > 0):
            votes[b] = votes.get(b, 0) + 1
    if votes:
        return max(tops, key=lambda b: (votes.get(b, 0), -b))
    moving = [b for b in tops if m.body_jntnum[b] > 0]
    return moving[0] if moving else tops[0]


def _actuated_joints(m: mujoco.MjModel) -> list[int]:
    """Ids of the hinge and slide joints that actuators drive, in actuator order, once."""
    out: list[int] = []
    for i in range(m.nu):
        if int(m.actuator_trntype[i]) in _JOINT_TRN:
            j = int(m.actuator_trnid[i, 0])
            if int(m.jnt_type[j]) in (_HINGE, _SLIDE) and j not in out:
                out.append(j)
    return out


def _moved_joints(m: mujoco.MjModel) -> list[int]:
    """Ids of the hinge and slide joints the actuators move, whatever they drive: a
    joint's own, a fixed tendon's joints, and the joints between a spatial tendon's or a
    site's bodies and their tree's top (the muscles' joints): :func:`_actuated_joints`
    first, then the others in id order. What the generic metrics judge liveness on."""
    out = _actuated_joints(m)
    more: set[int] = set()
    for i in range(m.nu):
        trn, t = int(m.actuator_trntype[i]), int(m.actuator_trnid[i, 0])
        if trn in _JOINT_TRN or t < 0:
            continue
        bodies = _moved_bodies(m, i)
        if trn == int(mujoco.mjtTrn.mjTRN_TENDON):
            wraps = range(int(m.tendon_adr[t]), int(m.tendon_adr[t] + m.tendon_num[t]))
            joint = [int(m.wrap_type[w]) == int(mujoco.mjtWrap.mjWRAP_JOINT) for w in wraps]
            more.update(int(m.wrap_objid[w]) for w, j in zip(wraps, joint) if j)
            if all(joint):
                bodies = []  # a fixed tendon moves its own joints only
        for b in bodies:
            while b > 0:
                for j in range(int(m.body_jntadr[b]), int(m.body_jntadr[b] + m.body_jntnum[b])):
                    more.add(j)
                b = int(m.body_parentid[b])
    extra = sorted(j for j in more if j not in out and int(m.jnt_type[j]) in (_HINGE, _SLIDE))
    return out + extra


def _valid_names(m: mujoco.MjModel) -> str:
    sens = [m.sensor(i).name for i in range(m.nsensor)]
    joints = [m.joint(j).name for j in range(m.njnt) if int(m.jnt_type[j]) in (_HINGE, _SLIDE)]
    acts = [m.actuator(i).name for i in range(m.nu)]
    return (
        f"valid: one of {', '.join(SENSOR_CHOICES)}, or a list of the model's sensors "
        f"[{', '.join(sens) or 'none'}] and {', '.join(SENSOR_FORMS)} entries "
        f"(joints: {', '.join(joints) or 'none'}; actuators: {', '.join(acts)})"
    )


def _joint_velocity(m: mujoco.MjModel, j: int, speed: float, path: str) -> SensorChannel:
    name = m.joint(j).name
    if int(m.jnt_type[j]) not in (_HINGE, _SLIDE):
        raise ConfigError(
            f"body.sensors: joint {name} of {path} is a "
            f"{_JOINT_TYPES[int(m.jnt_type[j])]} joint; joint_velocity senses hinge and slide "
            "joints only"
        )
    unit = "rad/s" if int(m.jnt_type[j]) == _HINGE else "m/s"
    return SensorChannel(
        name, "joint_velocity", "qvel", "joint", name, 0, 0.0, speed, f"qdot / {speed:g} {unit}"
    )


def _joint_position(m: mujoco.MjModel, j: int, path: str) -> SensorChannel:
    name = m.joint(j).name
    kind = int(m.jnt_type[j])
    if kind not in (_HINGE, _SLIDE):
        raise ConfigError(
            f"body.sensors: joint {name} of {path} is a {_JOINT_TYPES[kind]} joint; "
            "joint_position senses hinge and slide joints only"
        )
    if m.jnt_limited[j]:
        lo, hi = (float(v) for v in m.jnt_range[j])
        mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
        rule = f"(q - {mid:.4g}) / {half:.4g}: range [{lo:.4g}, {hi:.4g}] onto [-1, 1]"
        return SensorChannel(name, "joint_position", "qpos", "joint", name, 0, mid, half, rule)
    if kind == _SLIDE:
        raise ConfigError(
            f"body.sensors: slide joint {name} of {path} has no range, so joint_position "
            "cannot scale it; give it a range in the model, or sense it with joint_velocity"
        )
    return SensorChannel(
        name, "joint_position", "qpos", "joint", name, 0, 0.0, math.pi, "q / pi: no range"
    )


def _actuator_length(m: mujoco.MjModel, i: int, path: str) -> SensorChannel:
    name = m.actuator(i).name
    gear = float(m.actuator_gear[i, 0])
    lr = m.actuator_lengthrange[i]
    trn_joint = int(m.actuator_trntype[i]) in _JOINT_TRN
    j = int(m.actuator_trnid[i, 0])
    if lr[1] > lr[0]:
        lo, hi = float(lr[0]), float(lr[1])
        rule = f"lengthrange [{lo:.4g}, {hi:.4g}] onto [-1, 1]"
    elif trn_joint and int(m.jnt_type[j]) in (_HINGE, _SLIDE) and m.jnt_limited[j]:
        lo, hi = sorted(gear * float(v) for v in m.jnt_range[j])
        rule = f"gear {gear:g} x joint range: [{lo:.4g}, {hi:.4g}] onto [-1, 1]"
    elif trn_joint and int(m.jnt_type[j]) == _HINGE:
        lo, hi = -abs(gear) * math.pi, abs(gear) * math.pi
        rule = f"(gear {gear:g} x q) / ({abs(gear):g} pi): joint without range"
    elif (rng := length_range(m, i)) is not None:
        lo, hi = rng
        rule = f"the tendon's range or the targets' reach [{lo:.4g}, {hi:.4g}] onto [-1, 1]"
    else:
        raise ConfigError(
            f"body.sensors: actuator {name} of {path} has no lengthrange and no joint range "
            "to scale its length by; sense it by its rate ('velocity', or "
            f"actuator_velocity:{name})"
        )
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    if trn_joint and int(m.jnt_type[j]) in (_HINGE, _SLIDE) and gear != 0:
        # gear * q, read from qpos (current), as (q - mid / gear) / (half / gear)
        return SensorChannel(
            name,
            "actuator_length",
            "qpos",
            "joint",
            m.joint(j).name,
            0,
            mid / gear,
            half / gear,
            rule,
        )
    return SensorChannel(
        name,
        "actuator_length",
        "actuator_length",
        "actuator",
        name,
        0,
        mid,
        half,
        rule + " (one physics step old)",
    )


#: the scale of a model sensor without a cutoff, by type: what a lively body shows
#: (g for accelerations, the body's weight for forces, one turn a second for rates)
_SENSOR_SCALES = {
    int(mujoco.mjtSensor.mjSENS_ACCELEROMETER): ("g", 9.81),
    int(mujoco.mjtSensor.mjSENS_GYRO): ("pi rad/s", math.pi),
    int(mujoco.mjtSensor.mjSENS_VELOCIMETER): ("1 m/s", 1.0),
    int(mujoco.mjtSensor.mjSENS_JOINTPOS): ("pi rad", math.pi),
    int(mujoco.mjtSensor.mjSENS_JOINTVEL): ("pi rad/s", math.pi),
    int(mujoco.mjtSensor.mjSENS_FRAMEQUAT): ("1", 1.0),
    int(mujoco.mjtSensor.mjSENS_BALLQUAT): ("1", 1.0),
}
_WEIGHT_SENSORS = (
    int(mujoco.mjtSensor.mjSENS_TOUCH),
    int(mujoco.mjtSensor.mjSENS_FORCE),
    int(mujoco.mjtSensor.mjSENS_ACTUATORFRC),
    int(mujoco.mjtSensor.mjSENS_JOINTACTFRC),
)


def _model_sensor(
    m: mujoco.MjModel, s: int, data: mujoco.MjData | None = None
) -> list[SensorChannel]:
    """The components of sensor ``s``: ``(value - start) / scale`` with the value at the
    start state (``data``, with sensors computed) as offset and the cutoff as scale, or
    a scale by the sensor's type (:data:`_SENSOR_SCALES`; forces by the model's weight)."""
    name = m.sensor(s).name
    dim, adr = int(m.sensor_dim[s]), int(m.sensor_adr[s])
    cutoff = float(m.sensor_cutoff[s])
    kind = int(m.sensor_type[s])
    if cutoff > 0:
        scale, rule = cutoff, f"/ cutoff {cutoff:g}"
    elif kind in _SENSOR_SCALES:
        words, scale = _SENSOR_SCALES[kind]
        rule = f"/ {words}"
    elif kind in _WEIGHT_SENSORS:
        scale = float(m.body_mass.sum()) * 9.81 or 1.0
        rule = f"/ the model's weight {scale:.4g} N"
    else:
        scale, rule = 1.0, "unscaled"
    out = []
    for k in range(dim):
        start = float(data.sensordata[adr + k]) if data is not None else 0.0
        words = f"(value - start {start:.4g}) {rule}" if start else f"value {rule}"
        out.append(
            SensorChannel(
                name if dim == 1 else f"{name}[{k}]",
                "sensordata",
                "sensordata",
                "sensor",
                name,
                k,
                start,
                scale,
                words + " (one physics step old)",
            )
        )
    return out


def _actuator_velocity(m: mujoco.MjModel, i: int, speed: float) -> SensorChannel:
    """The rate of actuator ``i``'s length, scaled as a hinge's qdot / speed would be if
    the length's half range were pi (a length without a range: 1 m)."""
    name = m.actuator(i).name
    rng = length_range(m, i)
    half = 0.5 * (rng[1] - rng[0]) if rng is not None else 1.0
    scale = speed * half / math.pi
    return SensorChannel(
        name,
        "actuator_velocity",
        "actuator_velocity",
        "actuator",
        name,
        0,
        0.0,
        scale,
        f"length rate / {scale:.4g} (speed x half range / pi; one physics step old)",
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
    """The sensor channels ``config.sensors`` asks for (module docstring); ``data`` holds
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


def _why(config: ModelConfig, info: ModelInfo, rule: str) -> list[str]:
    """Why the wiring is as it is, for ``list --model``: the choices made by kind and
    those the rule brings (:data:`ROBOT`'s ``rule_defaults``)."""
    out = []
    kinds = sorted({mo.kind for mo in info.motors})
    out.append(
        "why: motors by their kind (" + ", ".join(kinds) + "): position targets about the "
        "start pose, torque scaled to the body (or a servo over it), muscle activations, "
        "thrust about hover (robots/actuators.py)"
    )
    if config.sensors == "auto":
        out.append(
            "why: sensors 'auto': a position actuator's or a muscle's by position, a torque "
            "motor's (servoed or not) or a thruster's by rate"
        )
    own = ROBOT.rule_defaults.get(rule, {})
    if own:
        said = ", ".join(f"{k} = {v!r}" for k, v in own.items())
        out.append(f"why: rule {rule} brings {said} (see robots/model_file.py ROBOT)")
    return out


def describe_wiring(config: ModelConfig, run: Any = None) -> list[str]:
    """Lines saying what a run of ``config`` wires and keeps (``homeokinesis list --model``);
    with the run config ``run``, the physics and control interval in force too."""
    info = inspect_model(config)
    lines = [f"model {info.path} ({info.model_name or 'unnamed'}), sha256 {config.sha256}"]
    lines.append(
        f"motors ({len(info.motors)}, body.motors = {config.motors!r}, amplitude "
        f"{config.amplitude:g}): ctrl = offset + gain * y, y in [-1, 1]"
    )
    for i, mo in enumerate(info.motors):
        lines.append(
            f"  y{i:<3} {mo.name:<20} {mo.kind:<8} {mo.transmission} {mo.target:<18} "
            f"{mo.rule}{'' if mo.gear in (0, 1) else f', gear {mo.gear:g}'}"
        )
    lines.append(f"sensors ({len(info.sensors)}, body.sensors = {config.sensors!r}):")
    for i, s in enumerate(info.sensors):
        what = f"{s.source} of {s.obj} {s.element}"
        lines.append(f"  x{i:<3} {s.name:<20} {what:<36} scale: {s.rule}")
    root = ", ".join(f"{n} ({t})" for n, t in info.root_joints) or "no joints"
    lines.append(
        f"root body: {info.root_body} (body.root), joints: {root}; "
        + (
            "free-floating (move_body events work)"
            if info.free_root
            else "not free-floating (move_body events are refused)"
        )
    )
    lines.append(
        "start: "
        + (
            f"keyframe {info.keyframe} (body.keyframe = {config.keyframe!r})"
            if info.keyframe is not None
            else f"the model's default pose (body.keyframe = {config.keyframe!r})"
        )
    )
    if info.uses_model_floor:
        names = ", ".join(n or "(unnamed)" for n in info.model_floor)
        lines.append(f"floor: the model's ({names}); the world.floor_* settings do not apply")
    elif info.model_floor:
        lines.append("floor: the world's (body.floor = 'world' removes the model's)")
    else:
        lines.append("floor: the world's (the model has none)")
    lines.append(
        f"mass {info.total_mass:.4g} kg in {len(info.body_masses)} bodies; the file's physics: "
        f"timestep {info.model_timestep:g} s, integrator {info.model_integrator}, gravity "
        f"{list(info.model_gravity)}"
    )
    if run is not None:
        w = run.world
        lines.append(
            f"physics in force: timestep {w.timestep:g} s, integrator {w.integrator}, gravity "
            f"{w.gravity:g} m/s^2; control every {run.substeps} physics steps "
            f"({run.substeps * w.timestep:g} s); rule {run.controller.rule}"
        )
        lines += _why(config, info, run.controller.rule)
    if info.kept_options:
        kept = ", ".join(f"{k}={v}" for k, v in info.kept_options)
        lines.append(f"kept from the file's options: {kept}")
    return lines


# ---- the robot ---------------------------------------------------------------------------


class ModelFile(Robot):
    """The body of a model file, wired as the module docstring says.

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


# ---- registration: a model file's scenario, metrics and columns ---------------------------


def is_model_path(name: str) -> bool:
    """True when a scenario argument names a model file rather than a scenario."""
    return name.lower().endswith(".xml") or os.sep in name or Path(name).exists()


def _model_controller() -> Any:
    # The paper rule as in the snake scenario (A = I, C diagonal with small entries,
    # updates clipped to 0.005 per step), a start that suits any body whose sensor i
    # answers motor i (the default wiring pairs each actuator with its own joint or
    # length). The sensors smoothed over 2 steps (s4avg): unsmoothed, the motors of
    # bodies that answer within a step or two chattered (sign changes with a jump > 1:
    # skydio_x2 21.7 %, myo_sim hand 8.9 % and legs 10.3 %, the myo elbow 7.6 %, 20 000
    # steps, seed 0); smoothed 1.2 %, 0 %, 0.2 % and 0 % (10 000 steps), and the go2
    # 3.3 % -> 0.1 %, still standing and walking.
    from homeokinesis.controllers import HomeokineticConfig

    return HomeokineticConfig(
        init="diagonal", init_c_scale=0.1, clip_c=0.005, clip_h=0.005, s4avg=2
    )


#: Settings for particular model files, by the file's SHA-256 (only that exact file gets
#: them: an edited copy is another model), as ``(file name, {dotted path: value})``,
#: applied by :func:`model_scenario` before any --set. Empty: the three Gymnasium models
#: measured all come alive with the defaults.
MODEL_DEFAULTS: dict[str, tuple[str, dict[str, Any]]] = {}


def model_scenario(path: str) -> Any:
    """The run of the MJCF file ``path`` as the body of one agent, ``body0``.

    The default controller (the paper rule, as the snake's), the file's own settings if
    it is in :data:`MODEL_DEFAULTS`, and a tracking camera at a distance that fits the
    body.

    Raises:
        ConfigError: the file is missing, not MJCF, has no actuators, ... (ModelConfig).
    """
    from homeokinesis.run.config import Placement, RunConfig, set_setting
    from homeokinesis.worlds.arena import WorldConfig

    model = ModelConfig(path=path)
    info = inspect_model(model)
    camera = round(min(20.0, max(1.5, 3.5 * info.extent)), 2)
    # the file's physics: its timestep, integrator and gravity (its other options are
    # kept by attach); the control interval is the nearest whole number of its steps to
    # the runs' 0.01 s
    timestep = info.model_timestep
    substeps = max(1, round(CONTROL_INTERVAL / timestep))
    cfg = RunConfig(
        scenario=f"model-{Path(model.path).stem}",
        body=model,
        agents=(Placement(prefix="body0"),),
        world=WorldConfig(
            camera_distance=camera,
            timestep=timestep,
            integrator=info.model_integrator,
            gravity=info.model_gravity[2],
        ),
        control_interval=substeps * timestep,
        controller=_model_controller(),
    )
    for key, value in MODEL_DEFAULTS.get(model.sha256, ("", {}))[1].items():
        cfg = set_setting(cfg, key, value)
    return cfg


def _parse(argument: str) -> Any:
    return model_scenario(argument) if is_model_path(argument) else None


def _check(cfg: Any) -> None:
    """A run config's model: a file is given, and scripted moves need a free root."""
    if not cfg.body.path:
        raise ConfigError(
            "robot 'model' needs body.path, the MJCF file of the body "
            "(or run the file itself: homeokinesis run FILE.xml)"
        )
    info = inspect_model(cfg.body)
    for e in cfg.events:
        if e.kind == "move_body" and not info.free_root:
            joints = ", ".join(f"{n} ({t})" for n, t in info.root_joints) or "none"
            raise ConfigError(
                f"event move_body at step {e.step}: {Path(info.path).name} is not "
                f"free-floating (its root body {info.root_body} has the joints {joints}, "
                "not a free joint), so it cannot be moved; move_body needs a model whose "
                "root body has a free joint"
            )


def _mujoco_world(cfg: Any) -> Any:
    from homeokinesis.worlds.mujoco import MujocoWorld

    return MujocoWorld(cfg)


ROBOT = RobotEntry(
    name="model",
    description="any MuJoCo model file (MJCF) as the body (`homeokinesis run FILE.xml`)",
    config=ModelConfig,
    world=_mujoco_world,
    # only the first agent keeps the model's own floor
    make_body=lambda config, prefix, index: ModelFile(config, prefix=prefix, keep_floor=index == 0),
    parse=_parse,
    parse_help="the path of a MuJoCo model file (.xml)",
    check=_check,
    rule_defaults={
        # DEP learns from the sensors' velocities and wants position-like sensors and
        # position targets (Der & Martius 2015), as the snake's DEP does: joint angles and
        # tendon lengths by their ranges, and servos over torque motors. timedist 2 as the
        # snake's, for the same reason: at 1 the shadow hand's motors flipped sign with a
        # jump > 1 at 30.8 % of (step, motor) pairs and saturated 86 %, at 2 0.3 % and
        # 0.2 % (3 000 steps, seed 0)
        "dep": {
            "body.sensors": "position",
            "body.torque_servo": "on",
            "controller.timedist": 2.0,
        },
        # Sox with its sensors smoothed over 2 steps: unsmoothed it chattered on the
        # shadow hand (13.7 %) and the go2 (7.9 %), or rolled the go2 onto its back
        # (87 %); smoothed 0 % chatter, and the go2 on its back 24 % (20 000 steps, seed 0)
        "sox": {"controller.s4avg": 2},
    },
    metrics="homeokinesis.analysis.metrics:model_run_metrics",
    metric_columns="homeokinesis.analysis.metrics:model_metric_columns",
    thresholds="homeokinesis.analysis.metrics:MODEL_THRESHOLDS",
    summary=(
        ("onset", "motion_onset_step"),
        ("displacement", "root_displacement"),
        ("path", "root_path_length"),
        ("area", "root_area_covered"),
        ("height mean", "root_height.mean"),
        ("upside down", "upside_down_fraction"),
        ("range visited", "joint_range_visited_mean"),
        ("flip", "flip_fraction"),
        ("sat max", "saturation_fraction_max"),
        ("nonfinite", "nonfinite_params"),
        ("max |C|", "param_abs_max.C"),
        ("warnings", "mujoco_warnings_total"),
    ),
)
