"""The snake of Der, Hesse and Martius (2006), Section 4: a chain of capsules on a plane.

``n_segments`` capsules (1 m long, radius 0.1 m) are chained by hinge joints; the first
segment carries a free joint. Each hinge DOF is one sensorimotor channel, its motor
set by ``servo`` and its sensor by ``sensors`` (``q_i`` the hinge angle, ``qdot_i`` its
angular velocity, 0 when the snake lies straight):

* ``servo="velocity"`` (the paper's, default): motor ``y_i`` in [-1, 1] is a desired
  angular velocity ``y_i * max_speed`` (rad/s), tracked by a MuJoCo velocity servo,
  torque ``clip(kv * (y_i max_speed - qdot_i), +-max_force)``;
* ``servo="position"``: motor ``y_i`` in [-1, 1] is a desired angle ``y_i * joint_range``
  (rad; the joint range maps onto [-1, 1]), tracked by a MuJoCo position servo, torque
  ``clip(kp * (y_i joint_range - q_i) - kd * qdot_i, +-max_force)``, as in Der and
  Martius (2015) for the DEP rule;
* ``sensors="velocity"`` (the paper's, default): ``x_i = qdot_i / max_speed``, the
  measured angular velocity in the velocity servo's units, so that with a good velocity
  servo ``x_{t+1} ~ a * y_t`` with ``a`` close to 1;
* ``sensors="angle"``: ``x_i = q_i / joint_range``, the joint angle, in [-1, 1] between
  the limits (position-like sensors, as DEP needs; with the position servo
  ``x_{t+1} ~ y_t`` once the servo has settled). MuJoCo's joint limits are soft and
  ``x`` is not clipped (``linear_io`` stays exact): a joint driven into its limit
  overshoots it by up to about 13 % for some 50-90 ms; a velocity servo pushing on at
  full torque then holds it 1-2 % past, a position servo (target at most the limit) at it.

A ``jointvel`` sensor per hinge is in the model in every mode, a ``jointpos`` sensor per
hinge only with ``sensors="angle"`` (the default model is the velocity snake's, unchanged).
The controller knows nothing else about the body (paper, Figure 4). The logged
observables are the segment centres, the snake's centre and the highest and lowest
segment centre heights (paper, Figure 8: 0.1 m lying, 0.5 m upright).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from homeokinesis.errors import ConfigError, ModelError
from homeokinesis.worlds.registry import RobotEntry, Scenario
from homeokinesis.worlds.robot import Robot

_AXES = {"pitch": (0.0, 1.0, 0.0), "yaw": (0.0, 0.0, 1.0)}
_JOINT_AXES_CHOICES = ("alternating", "pitch", "yaw")
_SENSORS_CHOICES = ("velocity", "angle")
_SERVO_CHOICES = ("velocity", "position")
MAX_SEGMENTS = 200  # 199 joints, 398 channels with dof = 2


@dataclass(frozen=True)
class SnakeConfig:
    """Geometry, servos and start pose of one snake; validated on construction.

    The defaults make a 6 kg, 6 m snake whose velocity servos track a step command within
    a few 10 ms steps and whose pitch joints can lift one to three segments.
    """

    robot: str = field(
        default="snake", metadata={"help": "the robot: the paper's snake", "choices": ("snake",)}
    )
    n_segments: int = field(default=6, metadata={"help": "number of capsule segments (paper: 6)"})
    segment_length: float = field(
        default=1.0, metadata={"help": "length of one capsule, end to end, m (paper: 1)"}
    )
    radius: float = field(
        default=0.1, metadata={"help": "capsule radius, m (paper: centre 0.1 m above ground)"}
    )
    # 1 kg per segment keeps torques in a plain range (lifting one segment at the end
    # joint takes m g L/2 = 4.9 N m) and inertias large enough for the servo to be stable.
    segment_mass: float = field(default=1.0, metadata={"help": "mass of one segment, kg"})
    joint_axes: str = field(
        default="alternating",
        metadata={
            "help": "hinge axes for dof=1: 'alternating' (pitch, yaw, pitch, ...), "
            "'pitch' (all lift) or 'yaw' (all bend in the plane); ignored for dof=2"
        },
    )
    dof: int = field(
        default=1, metadata={"help": "hinges per joint: 1, or 2 (pitch and yaw at the same point)"}
    )
    joint_range: float = field(
        default=math.pi / 4, metadata={"help": "joint limit, +- rad from straight"}
    )
    # 6 rad/s sweeps the whole +-pi/4 range in about 0.26 s (26 control steps of 10 ms):
    # fast enough for a whip of the body that lifts it off the ground (jumps), slow
    # enough to resolve per control step. Measured (issue 3 note): 5 rad/s never jumped
    # in 200 000 steps; 8 rad/s with a strong servo jumped every ~3 s.
    max_speed: float = field(
        default=6.0,
        metadata={
            "help": "desired angular velocity at motor value 1 (velocity servo) and "
            "angular velocity at sensor value 1 (velocity sensors), rad/s"
        },
    )
    # The servo and the physics step have to be tuned together. While the torque is
    # below max_force, implicitfast integrates the servo implicitly and any kv is
    # stable; once it saturates the step is explicit and the joint chatters between
    # +-max_force if kv * dt > 2 I, I being the smallest effective inertia a hinge sees
    # (0.05 kg m^2 for an all-pitch chain, 0.11 for the end joints of the alternating
    # one, without armature). With the world's 2 ms step, kv = 200 and armature 0.2 keep
    # kv * dt / I below 1.6 in every chain (at a 10 ms step use kv <= 50). A stiff
    # servo makes each joint follow its own command: the world model A is then close to
    # diagonal and the self-coupling of C dominates, as in the paper's Figures 6 and 7
    # (kv = 50 gave strongly coupled joints and C rows dominated by other joints).
    kv: float = field(
        default=200.0, metadata={"help": "velocity servo gain, N m s/rad (servo='velocity' only)"}
    )
    sensors: str = field(
        default="velocity",
        metadata={
            "help": "what each channel senses: 'velocity' (x = joint angular velocity / "
            "max_speed, the paper's) or 'angle' (x = joint angle / joint_range, in [-1, 1])"
        },
    )
    servo: str = field(
        default="velocity",
        metadata={
            "help": "what a motor value sets: 'velocity' (desired angular velocity "
            "y * max_speed, gain kv, the paper's) or 'position' (desired angle "
            "y * joint_range, gains kp and kd)"
        },
    )
    # The position servo (servo="position") is limited by max_force more than by its
    # gains: beyond |target - q| > max_force / kp (0.033 rad, 4 % of the range) it
    # drives at the torque limit, and lifting an end segment by half the range (0.39
    # rad, I = 0.53 kg m^2 with armature) takes about 95 ms even bang-bang. kp = 3000
    # and kd = 100 come close to that. Measured lying on the floor, gravity on, 2 ms
    # implicitfast steps (10-90 % rise / overshoot / time to stay within 5 %): a
    # half-range step of the end pitch joint 90 ms / 0 % / 136 ms (down: 72 ms / 0.2 %),
    # of a yaw joint 82 ms / 0.3 % / 124 ms; a full-range step 108 ms / 0.1 %; every
    # joint at once to y = 0.5: within 5 % after 0.25 s, at most 3 % overshoot, 0.7 %
    # off after 1 s; in the air a tenth of the range rises in 64 ms. Gravity sags a
    # joint by torque / kp: 0.014 rad (1.7 % of the range) at the middle pitch joint
    # holding up three segments (kp = 1000: 0.04 rad). kd = 100 damps an end joint a
    # little beyond critically (kd / (2 sqrt(kp I)) = 1.2) and the middle joints, which
    # swing three segments (I up to ~9 kg m^2), at about 0.3 plus floor friction
    # (kd = 50: up to 110 % overshoot when all joints step at once; kp = 5000, kd = 150:
    # 5 % faster, 11 %). As with kv, kd is implicit below the torque limit and explicit
    # at it, where kd * dt < 2 I keeps it from chattering: kd * dt / I = 0.8 at the
    # smallest I, 0.25 kg m^2 (kd = 250, ratio 2: the torque flipped sign from one
    # step to the next 3-6 times as often under random commands). kp is explicit:
    # kp * dt^2 / I = 0.05.
    kp: float = field(
        default=3000.0,
        metadata={"help": "position servo gain, N m/rad (servo='position' only)"},
    )
    kd: float = field(
        default=100.0,
        metadata={"help": "position servo damping, N m s/rad (servo='position' only)"},
    )
    # 100 N m lifts half the snake held out straight (3 kg at 1.5 m: 44 N m) with margin:
    # the snake can sit up and, with momentum, jump; 60 N m rarely lifted it clear.
    max_force: float = field(default=100.0, metadata={"help": "servo torque limit, N m"})
    # Passive damping only regularises the hinge; the servo dominates (steady state
    # qdot = kv / (kv + damping) * command, 99.8 %).
    joint_damping: float = field(default=0.1, metadata={"help": "passive joint damping, N m s/rad"})
    # 0.2 kg m^2, the reflected rotor inertia of a geared servo (e.g. ratio 100 on a
    # 2e-5 kg m^2 rotor); it keeps the saturated servo from chattering (see kv).
    joint_armature: float = field(
        default=0.2, metadata={"help": "rotor inertia added to each hinge, kg m^2"}
    )
    friction: float = field(
        default=1.0,
        metadata={"help": "sliding friction of the segments (snake-snake; the floor's wins there)"},
    )
    start_pos: tuple[float, float] = field(
        default=(-3.0, 0.0), metadata={"help": "start position of the snake's centre (x, y), m"}
    )
    start_yaw: float = field(
        default=0.0, metadata={"help": "start heading, rad; 0: the snake lies along +x"}
    )
    start_gap: float = field(
        default=0.002, metadata={"help": "start height of the capsules above the floor, m"}
    )
    rgba: tuple[float, float, float, float] = field(
        default=(0.2, 0.6, 0.3, 1.0), metadata={"help": "segment colour, RGBA in [0, 1]"}
    )

    def __post_init__(self) -> None:
        if not 2 <= self.n_segments <= MAX_SEGMENTS:
            # bounded: MuJoCo's compile and the controller's matrices grow with it, and a
            # huge count (say 100 000) would hang the set-up rather than fail
            raise ConfigError(f"body.n_segments must be in 2-{MAX_SEGMENTS}, got {self.n_segments}")
        if not self.radius > 0:
            raise ConfigError(f"radius must be > 0 m, got {self.radius}")
        if not self.segment_length > 2 * self.radius:
            raise ConfigError(
                f"segment_length must exceed 2 * radius = {2 * self.radius} m, "
                f"got {self.segment_length}"
            )
        if self.joint_axes not in _JOINT_AXES_CHOICES:
            raise ConfigError(
                f"joint_axes must be one of {_JOINT_AXES_CHOICES}, got {self.joint_axes!r}"
            )
        if self.dof not in (1, 2):
            raise ConfigError(f"dof must be 1 or 2, got {self.dof}")
        if self.sensors not in _SENSORS_CHOICES:
            raise ConfigError(f"sensors must be one of {_SENSORS_CHOICES}, got {self.sensors!r}")
        if self.servo not in _SERVO_CHOICES:
            raise ConfigError(f"servo must be one of {_SERVO_CHOICES}, got {self.servo!r}")
        if not 0 < self.joint_range <= math.pi:
            raise ConfigError(f"joint_range must be in (0, pi] rad, got {self.joint_range}")
        for name in ("segment_mass", "max_speed", "kv", "kp", "max_force"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be > 0, got {value}")
        for name in ("kd", "joint_damping", "joint_armature", "friction", "start_gap"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"{name} must be >= 0, got {value}")
        if len(self.start_pos) != 2 or not all(math.isfinite(v) for v in self.start_pos):
            raise ConfigError(f"start_pos must be (x, y) in m, got {self.start_pos}")
        if len(self.rgba) != 4 or not all(0 <= v <= 1 for v in self.rgba):
            raise ConfigError(f"rgba must be 4 numbers in [0, 1], got {self.rgba}")

    @property
    def channel_axes(self) -> tuple[tuple[int, str], ...]:
        """``(joint index, axis name)`` of every hinge, in channel order."""
        n_joints = self.n_segments - 1
        if self.dof == 2:
            return tuple((j, axis) for j in range(n_joints) for axis in ("pitch", "yaw"))
        if self.joint_axes == "alternating":
            return tuple((j, ("pitch", "yaw")[j % 2]) for j in range(n_joints))
        return tuple((j, self.joint_axes) for j in range(n_joints))


class Snake(Robot):
    """A chain of capsules driven by velocity or position servos, sensing its joint
    velocities or angles (see the module docstring).

    Element names (with ``prefix="snake0"``): bodies ``snake0/seg{i}``, geoms
    ``snake0/seg{i}_geom``, the free joint ``snake0/root``, hinges ``snake0/j{k}_{axis}``,
    actuators ``snake0/act_j{k}_{axis}``, ``jointvel`` sensors ``snake0/vel_j{k}_{axis}``
    and, with ``sensors="angle"``, ``jointpos`` sensors ``snake0/pos_j{k}_{axis}``, where
    ``k`` is the joint between segments ``k`` and ``k + 1`` and ``axis`` is ``pitch``
    (horizontal, lifts) or ``yaw`` (vertical, bends in the plane).

    Attributes:
        config: the snake's configuration.
        joint_names: hinge names without the prefix, in channel order, e.g. ``j0_pitch``.
        segment_body_ids: ``(n_segments,)`` body ids, set by :meth:`bind`.
        qpos_slice: this snake's entries of ``data.qpos`` (free joint first), set by
            :meth:`bind`.
        qvel_slice: this snake's entries of ``data.qvel``, set by :meth:`bind`.
        hinge_dof_adr: ``(n_motors,)`` dof address of each hinge, in channel order.
        sensor_slice: the ``jointvel`` sensors' entries of ``data.sensordata`` (rad/s,
            current after ``mj_forward``), set by :meth:`bind`.
        angle_sensor_slice: the ``jointpos`` sensors' entries of ``data.sensordata`` (rad,
            current after ``mj_forward``), set by :meth:`bind`; None unless
            ``sensors="angle"``.
    """

    def __init__(self, config: SnakeConfig | None = None, *, prefix: str = "snake0") -> None:
        if not prefix or "/" in prefix:
            raise ConfigError(f"prefix must be a non-empty name without '/', got {prefix!r}")
        self.config = config if config is not None else SnakeConfig()
        self.prefix = prefix
        axes = self.config.channel_axes
        self.joint_names = tuple(f"j{j}_{axis}" for j, axis in axes)
        self.n_sensors = len(axes)
        self.n_motors = len(axes)
        n = self.config.n_segments
        self.observable_names = (
            *(f"seg{i}_{c}" for i in range(n) for c in "xyz"),
            "center_x",
            "center_y",
            "center_z",
            "altitude_max",
            "altitude_min",
        )
        self.segment_body_ids: np.ndarray | None = None
        self.qpos_slice: slice | None = None
        self.qvel_slice: slice | None = None
        self.hinge_dof_adr: np.ndarray | None = None
        self.sensor_slice: slice | None = None
        self.angle_sensor_slice: slice | None = None
        self._hinge_qpos_slice: slice | None = None
        self._hinge_dof_slice: slice | None = None
        self._ctrl_slice: slice | None = None
        self._xpos_slice: slice | None = None
        self._data: mujoco.MjData | None = None

    def _name(self, local: str) -> str:
        return f"{self.prefix}/{local}"

    @property
    def sensor_names(self) -> tuple[str, ...]:
        """One channel per hinge, named as the hinge (its velocity or angle)."""
        return self.joint_names

    def sensor_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """-inf..inf: no finite bound holds for sure. Velocity sensors (``qdot /
        max_speed``) exceed 1 whenever a joint moves faster than the servo's top speed
        (whipped by the body, thrown by a contact); angle sensors (``q / joint_range``)
        overshoot the soft joint limits by up to about 13 % (see the module docstring)."""
        return super().sensor_bounds()

    def attach(self, spec: mujoco.MjSpec) -> None:
        """Add the segments, hinges, servos and joint sensors to ``spec``.

        Each segment body's origin is its capsule's centre, so ``data.xpos`` of a
        segment body is the segment centre.
        """
        cfg = self.config
        half_cyl = cfg.segment_length / 2 - cfg.radius  # capsule half-length without caps
        # A bare MjSpec reads angles in degrees (the MJCF default); honour its setting.
        to_spec_angle = math.degrees(1.0) if spec.compiler.degree else 1.0

        seg_class = spec.add_default(self._name("segment"), spec.default)
        seg_class.geom.type = mujoco.mjtGeom.mjGEOM_CAPSULE
        seg_class.geom.size = [cfg.radius, half_cyl, 0.0]
        seg_class.geom.mass = cfg.segment_mass
        seg_class.geom.friction = [cfg.friction, 0.005, 0.0001]
        seg_class.geom.rgba = list(cfg.rgba)
        seg_class.joint.type = mujoco.mjtJoint.mjJNT_HINGE
        seg_class.joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        seg_class.joint.range = [-cfg.joint_range * to_spec_angle, cfg.joint_range * to_spec_angle]
        seg_class.joint.damping = [cfg.joint_damping, 0.0, 0.0]
        seg_class.joint.armature = cfg.joint_armature
        if cfg.servo == "position":
            seg_class.actuator.set_to_position(kp=cfg.kp, kv=cfg.kd)
            # ctrl is in rad: MjSpec's angle units apply to joint ranges, not to ctrlrange
            target_limit = cfg.joint_range
        else:
            seg_class.actuator.set_to_velocity(kv=cfg.kv)
            target_limit = cfg.max_speed
        seg_class.actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        seg_class.actuator.ctrlrange = [-target_limit, target_limit]
        seg_class.actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        seg_class.actuator.forcerange = [-cfg.max_force, cfg.max_force]

        # Segment i's centre, in the snake's own frame, is at x = (i - (n - 1) / 2) L;
        # the root segment is placed in the world, every other one relative to its parent.
        yaw = cfg.start_yaw
        x0 = -(cfg.n_segments - 1) / 2 * cfg.segment_length
        root_pos = [
            cfg.start_pos[0] + x0 * math.cos(yaw),
            cfg.start_pos[1] + x0 * math.sin(yaw),
            cfg.radius + cfg.start_gap,
        ]
        capsule_axis = [math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0]  # capsule z onto x
        axes_of_joint: dict[int, list[str]] = {}
        for j, axis in cfg.channel_axes:
            axes_of_joint.setdefault(j, []).append(axis)

        body = spec.worldbody.add_body(
            name=self._name("seg0"),
            childclass=seg_class.name,
            pos=root_pos,
            euler=[0.0, 0.0, yaw * to_spec_angle],
        )
        body.add_freejoint(name=self._name("root"))
        body.add_geom(name=self._name("seg0_geom"), quat=capsule_axis)
        for i in range(1, cfg.n_segments):
            body = body.add_body(name=self._name(f"seg{i}"), pos=[cfg.segment_length, 0, 0])
            for axis in axes_of_joint[i - 1]:
                body.add_joint(
                    name=self._name(f"j{i - 1}_{axis}"),
                    pos=[-cfg.segment_length / 2, 0.0, 0.0],
                    axis=list(_AXES[axis]),
                )
            body.add_geom(name=self._name(f"seg{i}_geom"), quat=capsule_axis)

        for local in self.joint_names:
            spec.add_actuator(
                seg_class,
                name=self._name(f"act_{local}"),
                target=self._name(local),
                trntype=mujoco.mjtTrn.mjTRN_JOINT,
            )
        for local in self.joint_names:
            spec.add_sensor(
                name=self._name(f"vel_{local}"),
                type=mujoco.mjtSensor.mjSENS_JOINTVEL,
                objtype=mujoco.mjtObj.mjOBJ_JOINT,
                objname=self._name(local),
            )
        if cfg.sensors == "angle":
            for local in self.joint_names:
                spec.add_sensor(
                    name=self._name(f"pos_{local}"),
                    type=mujoco.mjtSensor.mjSENS_JOINTPOS,
                    objtype=mujoco.mjtObj.mjOBJ_JOINT,
                    objname=self._name(local),
                )

    def bind(self, model: mujoco.MjModel) -> None:
        """Resolve names to contiguous index ranges of the compiled ``model``.

        Raises:
            ModelError: an element is missing, or this snake's sensors, actuators or
                segment bodies do not occupy a contiguous range (they always do when
                added by :meth:`attach`).
        """
        cfg = self.config

        def ids(obj: mujoco.mjtObj, names: list[str]) -> np.ndarray:
            out = np.array([mujoco.mj_name2id(model, obj, self._name(n)) for n in names])
            if (out < 0).any():
                missing = [n for n, i in zip(names, out, strict=True) if i < 0]
                raise ModelError(f"snake {self.prefix!r}: model lacks {obj.name} {missing}")
            return out

        body_ids = ids(mujoco.mjtObj.mjOBJ_BODY, [f"seg{i}" for i in range(cfg.n_segments)])
        act_ids = ids(mujoco.mjtObj.mjOBJ_ACTUATOR, [f"act_{n}" for n in self.joint_names])
        sens_ids = ids(mujoco.mjtObj.mjOBJ_SENSOR, [f"vel_{n}" for n in self.joint_names])
        joint_ids = ids(mujoco.mjtObj.mjOBJ_JOINT, ["root", *self.joint_names])
        sens_adr = model.sensor_adr[sens_ids]
        if cfg.sensors == "angle":
            pos_ids = ids(mujoco.mjtObj.mjOBJ_SENSOR, [f"pos_{n}" for n in self.joint_names])
            angle_slice = _as_slice(model.sensor_adr[pos_ids], "angle sensors", self.prefix)
        else:
            angle_slice = None

        self.segment_body_ids = body_ids
        self._data = None  # views of an MjData are remade for this model
        self._xpos_slice = _as_slice(body_ids, "segment bodies", self.prefix)
        self._ctrl_slice = _as_slice(act_ids, "actuators", self.prefix)
        self.sensor_slice = _as_slice(sens_adr, "sensor addresses", self.prefix)
        self.angle_sensor_slice = angle_slice
        qpos_adr = model.jnt_qposadr[joint_ids]
        dof_adr = model.jnt_dofadr[joint_ids]
        # free joint: 7 qpos, 6 dofs; every hinge: 1 and 1
        self.qpos_slice = slice(int(qpos_adr[0]), int(qpos_adr[-1]) + 1)
        self.qvel_slice = slice(int(dof_adr[0]), int(dof_adr[-1]) + 1)
        self.hinge_dof_adr = dof_adr[1:]
        self._hinge_dof_slice = _as_slice(self.hinge_dof_adr, "hinge dofs", self.prefix)
        if self.qpos_slice.stop - self.qpos_slice.start != 7 + self.n_motors:
            raise ModelError(f"snake {self.prefix!r}: qpos entries are not contiguous")
        self._hinge_qpos_slice = slice(self.qpos_slice.start + 7, self.qpos_slice.stop)

    def _views(self, data: mujoco.MjData) -> None:
        # MjData arrays never move, so views made once serve every later step; property
        # access and slicing cost as much as the copy itself at this size.
        self._data = data
        self._qvel_hinges = data.qvel[self._hinge_dof_slice]
        self._qpos_hinges = data.qpos[self._hinge_qpos_slice]
        cfg = self.config
        if cfg.sensors == "angle":
            self._sensor_src, self._sensor_divisor = self._qpos_hinges, cfg.joint_range
        else:
            self._sensor_src, self._sensor_divisor = self._qvel_hinges, cfg.max_speed
        self._motor_gain = cfg.joint_range if cfg.servo == "position" else cfg.max_speed
        self._ctrl = data.ctrl[self._ctrl_slice]
        self._centres = data.xpos[self._xpos_slice]  # (n_segments, 3)
        self._centres_flat = self._centres.reshape(-1)

    def read_sensors(self, data: mujoco.MjData, out: np.ndarray) -> None:
        """Write ``out: (n_sensors,)`` = joint angular velocities / max_speed, or with
        ``sensors="angle"`` joint angles / joint_range.

        The values are those of the ``jointvel`` (``jointpos``) sensors, but read from
        ``data.qvel`` (``data.qpos``): ``mj_step`` evaluates sensors before it
        integrates, so after a step ``data.sensordata`` still holds the state of one
        physics step earlier, which would hide part of the response to the last motor
        command from the controller.
        """
        if data is not self._data:
            self._views(data)
        np.divide(self._sensor_src, self._sensor_divisor, out=out)

    def write_motors(self, data: mujoco.MjData, y: np.ndarray) -> None:
        """Set the servo targets to ``y * max_speed`` rad/s, or with ``servo="position"``
        to ``y * joint_range`` rad, ``y: (n_motors,)``.

        MuJoCo clamps the targets to +-max_speed (+-joint_range), i.e. ``y`` to [-1, 1].
        """
        if data is not self._data:
            self._views(data)
        np.multiply(y, self._motor_gain, out=self._ctrl)

    def linear_io(self, data: mujoco.MjData) -> tuple[np.ndarray, float, np.ndarray, float]:
        """(src, divisor, ctrl, gain) as views of ``data``, the same numbers as
        :meth:`read_sensors` and :meth:`write_motors` in every mode: src the hinges'
        ``qvel`` (divisor max_speed) or, for angle sensors, ``qpos`` (divisor
        joint_range); gain max_speed, or joint_range for the position servo."""
        if data is not self._data:
            self._views(data)
        return self._sensor_src, self._sensor_divisor, self._ctrl, self._motor_gain

    @property
    def n_raw_observables(self) -> int:
        """The segment centres (3 per segment) are observed; the rest is derived."""
        return 3 * self.config.n_segments

    def observe_raw(self, data: mujoco.MjData, out: np.ndarray) -> None:
        """Write the segment centres, ``out[:3 n_segments]``, m (needs current kinematics)."""
        if data is not self._data:
            self._views(data)
        out[: self._centres_flat.shape[0]] = self._centres_flat

    def complete_observables(self, block: np.ndarray) -> None:
        """Derive centre and max/min altitude of ``block: (rows, 3 n_segments + 5)``."""
        n3 = 3 * self.config.n_segments
        centres = block[:, :n3].reshape(len(block), self.config.n_segments, 3)
        block[:, n3 : n3 + 3] = centres.mean(axis=1)
        block[:, n3 + 3] = centres[:, :, 2].max(axis=1)
        block[:, n3 + 4] = centres[:, :, 2].min(axis=1)

    def observe(self, data: mujoco.MjData, out: np.ndarray) -> None:
        """Write ``out: (3 n_segments + 5,)``: segment centres, centre, max/min altitude, m."""
        self.observe_raw(data, out)
        self.complete_observables(out[None, :])


def _as_slice(indices: np.ndarray, what: str, prefix: str) -> slice:
    """Return ``indices`` as a slice; they must be consecutive integers."""
    start = int(indices[0])
    if not np.array_equal(indices, np.arange(start, start + len(indices))):
        raise ModelError(f"snake {prefix!r}: {what} are not contiguous: {indices.tolist()}")
    return slice(start, start + len(indices))


# ---- registration: the snake's scenarios, rule settings, metrics and columns ------------


def _snake() -> Any:
    # The paper's snake: 6 segments of 1 m on a plane, centre starting at (-3, 0) (Fig. 8).
    # Section 4: A diagonal (the servo makes x_{t+1} ~ y_t, so gain 1), C diagonal with
    # small random entries (0.05-0.15, well below the critical ~1). Every update is
    # clipped to 0.005 per element and step: at the start L is small and the gradient
    # huge, so the clip sets the pace. With LpzRobots' 0.1 every element of C jumped by
    # the full clip in noise-driven directions in the first steps (off-diagonals of
    # 0.1-0.2 before any motion); with 0.005 the diagonal grows steadily to its critical
    # value and motion sets in after 370-460 steps (paper: about 500, Figure 6), while
    # the off-diagonals stay small until then and grow after onset. Measured over seeds
    # 0-4 in the issue 3 note (0.01: onset 335-389, one seed's off-diagonals larger
    # before onset than after).
    from homeokinesis.controllers import HomeokineticConfig
    from homeokinesis.run.config import RunConfig

    return RunConfig(
        scenario="snake",
        body=SnakeConfig(),
        controller=HomeokineticConfig(
            init="diagonal", init_c_scale=0.1, clip_c=0.005, clip_h=0.005
        ),
    )


def _snake_cage() -> Any:
    # two snakes in a walled cage, each with its own controller (paper, Section 4)
    from homeokinesis.run.config import Placement

    base = _snake()
    return dataclasses.replace(
        base,
        scenario="snake-cage",
        world=dataclasses.replace(base.world, cage_half_size=5.0),
        agents=(
            Placement(prefix="snake0", pos=(0.0, -1.5), yaw=0.0),
            Placement(prefix="snake1", pos=(0.0, 1.5), yaw=math.pi),
        ),
    )


def _mujoco_world(cfg: Any) -> Any:
    from homeokinesis.worlds.mujoco import MujocoWorld

    return MujocoWorld(cfg)


ROBOT = RobotEntry(
    name="snake",
    description="the paper's snake (Sec. 4): capsules chained by hinges, velocity servos",
    config=SnakeConfig,
    world=_mujoco_world,
    make_body=lambda config, prefix, index: Snake(config, prefix=prefix),
    scenarios=(
        Scenario("snake", _snake, "the paper's snake (Sec. 4, Figs. 5-8) on a plane"),
        Scenario(
            "snake-cage", _snake_cage, "two snakes in a walled cage, each with its own controller"
        ),
    ),
    rule_defaults={
        # Sox: LpzRobots' defaults (C = I from the start) bring it alive at once.
        # DEP learns from sensor velocities and wants position-like sensors and position
        # servos (Der & Martius 2015): x = joint angle / range, y = target angle / range.
        # Measured (docs/rules.md): with LpzRobots' timedist 1 the white sensor noise, whose
        # step-to-step differences are anti-correlated, drove the diagonal of C negative
        # (-0.92..-0.97) and the motors into a period-2 flip (43-54 % of the steps); at
        # timedist 2 those differences are uncorrelated and the snake comes alive. Sensor
        # noise 0.05: with 0.1 one seed of five was thrown into the air by its own
        # whipping (55 km, MuJoCo's BADQACC) within 200 000 steps; with 0.05 none; 0.02
        # left one of two seeds flipping. kp 1000, kd 50: with the position servo's 3000
        # and 100 it flung itself higher (segments 3.9-7.5 m up, seeds 0-4) and with
        # noise 0.1 was thrown off. Seeds 0-19, 200 000 steps: never thrown off (no
        # MuJoCo reset or bad-state warning, highest segment 2.8-5.5 m, below the
        # snake's own 6 m length), but its landings sank a capsule 18-30 cm into the
        # floor (8-10 cm at 99.9 % of the steps) under MuJoCo's default contact (solref
        # timeconst 20 ms, the floor's, which wins), and the soft floor sprang it into
        # two to three times as many jumps; max_force 70 N m still sank 19-28 cm. A 5 ms
        # floor: 2-4 cm, 1.2 cm at 99.9 % (seeds 0-19), 133-209 jumps (seeds 0-4).
        "dep": {
            "body.sensors": "angle",
            "body.servo": "position",
            "body.kp": 1000.0,
            "body.kd": 50.0,
            "controller.timedist": 2.0,
            "wiring.sensor_noise.strength": 0.05,
            "world.floor_timeconst": 0.005,
        },
    },
    # its metrics (motion onset, sit-ups, jumps, the centre's track) and Figures 6-8 are
    # computed for every agent that logs the snake's observables (analysis.metrics)
    speed_scale="homeokinesis.analysis.metrics:snake_speed_scale",
    summary=(
        ("onset", "motion_onset_step"),
        ("offC before", "c_offdiag_mean_abs.before_onset"),
        ("offC after", "c_offdiag_mean_abs.after_onset"),
        ("diagC end", "c_diag_mean.end"),
        ("offA after", "a_offdiag_mean_abs.after_onset"),
        ("self-dom", "c_self_coupling_dominant_fraction"),
        ("sit-ups", "sit_up_count"),
        ("jumps", "jump_count"),
        ("highest", "highest_segment_altitude_max"),
        ("area 10k", "center_area_10000"),
        ("area 165k", "center_area_165000"),
        ("path", "center_path_length"),
        ("flip", "flip_fraction"),
        ("sat max", "saturation_fraction_max"),
    ),
)
