"""The rocking stamper of Der, Hesse and Martius (2006), Section 3: a roly-poly with a pole.

A squat ellipsoidal trunk (a covered bowl, rounded underneath) rocks and rolls on the
floor; lead ballast low inside keeps its centre of mass far below the centres of
curvature of its bottom, so it rights itself like a roly-poly toy. A pole with a tip
mass stands on top, driven by two position servos about the trunk's x and y axes at the
pole's base. Swinging the pole sideways makes the trunk rock (roll), swinging it to the
front and back makes it pitch; rocking with a suitable phase between the two makes it
waddle over the floor (the paper's "walking").

* motor ``y_i`` in [-1, 1] is the pole's target angle ``y_i * max_angle`` (rad) about
  the trunk's x (``pole_x``) or y (``pole_y``) axis, held by a MuJoCo position servo,
  torque ``clip(kp (y_i max_angle - q_i) - kv qdot_i, +-max_force)``;
* the only sensors are two infrared distance sensors at the front left and front right
  of the trunk's rim, looking down, a little outward and a little forward. Each gives
  ``x = max(0, (ir_range - d) / ir_range) ** ir_exponent`` of the length ``d`` of its
  ray to the nearest geom (floor, wall, obstacle, another robot): 1 touching, 0 at
  ``ir_range`` and beyond (LpzRobots' IR characteristic). ``ir_curve = "inverse"``
  gives a 1/d-like characteristic instead, as a Sharp IR ranger's voltage:
  ``x = (k / (d + k) - c) / (1 - c)`` with ``k = ir_knee`` and ``c = k / (ir_range + k)``,
  also 1 touching and 0 at the range, but steep near the robot and flat far off.

The controller knows nothing else. The trunk's frame has x forward, y left, z up: a
positive roll (``tilt_x``) lifts the left side, a positive pitch (``tilt_y``) lowers the
front. :func:`free_swing_test` measures the body's rocking eigenfrequencies with the
controller off (defaults: roll 1.72 Hz, pitch 2.11 Hz, damping ratios 0.11 and 0.09).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from homeokinesis.errors import ConfigError, ModelError
from homeokinesis.worlds.arena import Obstacle, WorldConfig, build_world
from homeokinesis.worlds.registry import RobotEntry, Scenario
from homeokinesis.worlds.robot import Robot

_mj_ray = mujoco.mj_ray  # looked up once: read_sensors runs every control step
_mj_kinematics = mujoco.mj_kinematics
_LEAD_DENSITY = 11340.0  # kg/m^3: the ballast's radius follows from its mass
_POLE_AXES = {"pole_x": (1.0, 0.0, 0.0), "pole_y": (0.0, 1.0, 0.0)}
_IR_SIDES = {"ir_left": 1.0, "ir_right": -1.0}  # sign of the trunk's y
_FRICTION = (0.005, 0.0001)  # torsional, rolling: MuJoCo's defaults
IR_CURVES = ("linear", "inverse")


@dataclass(frozen=True)
class StamperConfig:
    """Body, servos, IR sensors and start pose of one stamper; validated on construction.

    The defaults make a 3.15 kg robot, 0.36 m long, 0.30 m wide and 0.5 m tall to the
    pole's tip, whose trunk rocks at 1.7 Hz (roll) and 2.1 Hz (pitch): 47 to 58 control
    steps of 10 ms per period, slow enough for the controller to follow within a period,
    fast enough to be excited by a pole that its servos swing in about 0.1 s.
    """

    robot: str = field(
        default="stamper",
        metadata={"help": "the robot: the paper's rocking stamper", "choices": ("stamper",)},
    )

    # Semi-axes of the ellipsoidal trunk. Its bottom has radii of curvature b^2/c =
    # 0.25 m across (roll) and a^2/c = 0.36 m along (pitch), so the trunk rocks about
    # centres of curvature 0.25 and 0.36 m above the floor while its centre of mass sits
    # 0.07 m above it (metacentric heights 0.18 and 0.29 m): released at rest it rights
    # itself from a roll or pitch of 1.4 rad (80 degrees). The unequal a and b detune
    # pitch from roll: with a = b, a strong planar rocking drifted into a whirl that spins
    # the trunk.
    trunk_half_length: float = field(
        default=0.18, metadata={"help": "semi-axis of the ellipsoidal trunk along x (front), m"}
    )
    trunk_half_width: float = field(
        default=0.15, metadata={"help": "semi-axis of the trunk along y (left), m"}
    )
    trunk_half_height: float = field(
        default=0.09, metadata={"help": "semi-axis of the trunk along z (up), m"}
    )
    trunk_mass: float = field(
        default=0.5, metadata={"help": "mass of the trunk's shell, kg (without ballast)"}
    )
    # 2.5 of the 3.15 kg, in a lead sphere (radius 3.7 cm) whose centre is 4.5 cm below the
    # trunk's: this low centre of mass makes the restoring torque (about M g h theta,
    # h the metacentric height) large against the rocking inertia, for a 1.7-2.1 Hz rocking.
    ballast_mass: float = field(
        default=2.5, metadata={"help": "mass of the lead ballast sphere inside the trunk, kg"}
    )
    ballast_depth: float = field(
        default=0.045, metadata={"help": "depth of the ballast's centre below the trunk's, m"}
    )
    # On a mirror-symmetric body no periodic pole motion makes the stamper travel: every
    # reaction is symmetric, a circling pole only spins the trunk about its axis (measured:
    # < 1 cm in 60 s for every drive tried with pole_offset = 0). The pole's base 5 cm in
    # front of the trunk's axis turns sideways pole swings into yaw torques about the floor
    # contact, which sits to the side while the trunk rolls: the rocking trunk waddles.
    # Measured at 0.85 x the roll frequency: sideways swings y = 1 travel 2.0 m in 60 s,
    # a circling pole (|y| = 0.5, 90 degrees phase) 1.1 m. The ballast is shifted back to
    # keep the centre of mass on the axis, so the stamper stands upright at rest.
    pole_offset: float = field(
        default=0.05, metadata={"help": "pole's base forward of the trunk's axis, m"}
    )
    # Pole and tip, 0.15 kg reaching 0.39 m above the trunk's centre: swung sideways by
    # +-0.25 rad (y = +-0.5) they roll the trunk by 0.03 rad at a third of the roll
    # frequency, 0.34 rad at it and 0.10 rad at three times it; light enough that the
    # trunk stays self-righting.
    pole_length: float = field(default=0.3, metadata={"help": "pole length, base to tip, m"})
    pole_radius: float = field(default=0.01, metadata={"help": "pole (capsule) radius, m"})
    pole_mass: float = field(default=0.05, metadata={"help": "mass of the pole rod, kg"})
    tip_mass: float = field(default=0.1, metadata={"help": "mass at the pole's tip, kg"})
    max_angle: float = field(
        default=0.5, metadata={"help": "pole angle at motor value 1, rad (joint limit 1.2x)"}
    )
    # The pole's inertia about its base is 0.0125 kg m^2 with the armature: kp = 20 gives
    # the servo a natural frequency of 40 rad/s (6.4 Hz, 3 to 4 times the rocking) and
    # kv = 0.5 a damping ratio of 0.5, so the pole settles on a new target within 0.1 s
    # without ringing (a full step, 0 to max_angle: 70 ms, 12 of them at the torque
    # limit). Gravity makes the leaning pole sag by up to 0.03 rad. max_force = 4 N m is
    # 10 times the pole's largest gravity torque. implicitfast integrates kv implicitly;
    # kp dt^2 / I = 0.006 keeps the explicit stiffness far from unstable.
    kp: float = field(default=20.0, metadata={"help": "position servo gain, N m/rad"})
    kv: float = field(default=0.5, metadata={"help": "position servo damping, N m s/rad"})
    max_force: float = field(default=4.0, metadata={"help": "servo torque limit, N m"})
    joint_armature: float = field(
        default=0.002, metadata={"help": "rotor inertia added to each pole hinge, kg m^2"}
    )
    # The world's floor has priority, so its condim 3 holds for the stamper: no rolling or
    # torsional friction, and the bare contact leaves the rocking almost undamped (damping
    # ratio 0.011 in roll, 0.017 in pitch: it rings for 10 s). A viscous damping of the
    # free joint lumps rolling resistance and air drag: 0.1 gives damping ratios of 0.11
    # (roll) and 0.09 (pitch), resonance still sharp (3.4 times the tilt at the roll
    # frequency as at 3 times it). It acts on translation too (0.1 N s/m): with 3.15 kg a
    # time constant of 30 s, which leaves the waddling alone.
    rocking_damping: float = field(
        default=0.1,
        metadata={"help": "damping of the trunk's free joint (rolling resistance), N m s/rad"},
    )
    # The rays start on the rim, 0.09 m above the floor at rest. Tilted 1.0 rad outward
    # (and 0.2 rad forward) they look "down and slightly sideways" far enough to see walls
    # next to the robot: in the corner scenario the rays hit the walls instead of the
    # floor from about 0.3 m away. With the first design (0.45 rad, range 0.25 m) the
    # walls were seen only within ~5 cm and the rocking robot pushed itself out of that
    # zone within a second, so the corner changed nothing (measured, issue 4 note).
    # 0.5 m is about the reach of a Sharp GP2Y0A21 (10-80 cm).
    ir_range: float = field(
        default=0.5, metadata={"help": "IR sensor range: value 0 at and beyond it, m"}
    )
    ir_curve: str = field(
        default="linear",
        metadata={
            "help": "IR characteristic: 'linear' ((range - d) / range) ** exponent, or "
            "'inverse' (k / (d + k) - c) / (1 - c), c = k / (range + k), k = ir_knee"
        },
    )
    ir_exponent: float = field(
        default=1.0, metadata={"help": "exponent of the 'linear' IR characteristic"}
    )
    ir_knee: float = field(
        default=0.05, metadata={"help": "distance k of the 'inverse' IR characteristic, m"}
    )
    ir_azimuth: float = field(
        default=0.6, metadata={"help": "IR sensors on the rim, +- rad from straight ahead"}
    )
    ir_tilt_out: float = field(
        default=1.0, metadata={"help": "IR rays' tilt from vertical, sideways outward, rad"}
    )
    ir_tilt_forward: float = field(
        default=0.2, metadata={"help": "IR rays' tilt from vertical, forward, rad"}
    )
    friction: float = field(
        default=1.0,
        metadata={"help": "sliding friction of the stamper (robot-robot; the floor's wins there)"},
    )
    start_pos: tuple[float, float] = field(
        default=(0.0, 0.0), metadata={"help": "start position of the trunk's centre (x, y), m"}
    )
    start_yaw: float = field(
        default=0.0, metadata={"help": "start heading, rad; 0: the trunk's front faces +x"}
    )
    start_gap: float = field(
        default=0.001, metadata={"help": "start height of the trunk's bottom above the floor, m"}
    )
    rgba: tuple[float, float, float, float] = field(
        default=(0.75, 0.55, 0.3, 1.0), metadata={"help": "trunk colour, RGBA in [0, 1]"}
    )

    def __post_init__(self) -> None:
        for name in (
            "trunk_half_length",
            "trunk_half_width",
            "trunk_half_height",
            "trunk_mass",
            "ballast_mass",
            "pole_length",
            "pole_radius",
            "max_angle",
            "kp",
            "max_force",
            "ir_range",
            "ir_exponent",
            "ir_knee",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be > 0, got {value}")
        for name in (
            "ballast_depth",
            "pole_mass",
            "tip_mass",
            "kv",
            "joint_armature",
            "rocking_damping",
            "friction",
            "start_gap",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"{name} must be >= 0, got {value}")
        if self.ir_curve not in IR_CURVES:
            raise ConfigError(f"ir_curve must be one of {IR_CURVES}, got {self.ir_curve!r}")
        if not (math.isfinite(self.pole_offset) and abs(self.pole_offset) < self.trunk_half_length):
            raise ConfigError(
                f"pole_offset must be within +-trunk_half_length = {self.trunk_half_length} m, "
                f"got {self.pole_offset}"
            )
        bottom = self.ballast_depth + self.ballast_radius
        if bottom > self.trunk_half_height:
            raise ConfigError(
                f"the ballast (radius {self.ballast_radius:.4f} m, centre {self.ballast_depth} m "
                f"below the trunk's) reaches {bottom:.4f} m down, out of the trunk "
                f"(trunk_half_height {self.trunk_half_height} m): lower ballast_depth or "
                "ballast_mass"
            )
        if not self.max_angle < math.pi / 2:
            raise ConfigError(f"max_angle must be < pi/2 rad, got {self.max_angle}")
        if not 0 < self.ir_azimuth < math.pi / 2:
            raise ConfigError(
                f"ir_azimuth must be in (0, pi/2) rad (front left/right), got {self.ir_azimuth}"
            )
        for name in ("ir_tilt_out", "ir_tilt_forward"):
            value = getattr(self, name)
            if not -math.pi / 2 < value < math.pi / 2:
                raise ConfigError(f"{name} must be in (-pi/2, pi/2) rad, got {value}")
        if len(self.start_pos) != 2 or not all(math.isfinite(v) for v in self.start_pos):
            raise ConfigError(f"start_pos must be (x, y) in m, got {self.start_pos}")
        if not math.isfinite(self.start_yaw):
            raise ConfigError(f"start_yaw must be finite, got {self.start_yaw}")
        if len(self.rgba) != 4 or not all(0 <= v <= 1 for v in self.rgba):
            raise ConfigError(f"rgba must be 4 numbers in [0, 1], got {self.rgba}")

    @property
    def ballast_radius(self) -> float:
        """Radius of the lead ballast sphere of ``ballast_mass``, m."""
        return (3 * self.ballast_mass / (4 * math.pi * _LEAD_DENSITY)) ** (1 / 3)

    @property
    def ballast_shift(self) -> float:
        """How far back the ballast sits to keep the centre of mass on the trunk's axis, m."""
        return (self.pole_mass + self.tip_mass) * self.pole_offset / self.ballast_mass


class Stamper(Robot):
    """A rocking trunk with a servo-driven pole, sensing the floor with two IR rays.

    Element names (with ``prefix="stamper0"``): bodies ``stamper0/trunk`` and
    ``stamper0/pole``; the free joint ``stamper0/root``; hinges ``stamper0/pole_x`` and
    ``stamper0/pole_y``; actuators ``stamper0/act_pole_x``, ``stamper0/act_pole_y``;
    geoms ``stamper0/trunk_geom``, ``stamper0/ballast_geom``, ``stamper0/pole_geom``,
    ``stamper0/tip_geom``; IR sites ``stamper0/ir_left_site``, ``stamper0/ir_right_site``
    (the ray is the site's z axis) with ``rangefinder`` sensors ``stamper0/ir_left``,
    ``stamper0/ir_right`` on them.

    Attributes:
        config: the stamper's configuration.
        joint_names: the motor channels, ``("pole_x", "pole_y")``; the sensors are the
            IR values, left and right, in that order.
        channel_names: the same as ``joint_names``.
        trunk_body_id: body id of the trunk, set by :meth:`bind`.
        segment_body_ids: ``(2,)`` body ids of trunk and pole, set by :meth:`bind`.
        qpos_slice: this stamper's 9 entries of ``data.qpos`` (free joint, then the pole's
            two hinges), set by :meth:`bind`.
        qvel_slice: this stamper's 8 entries of ``data.qvel``, set by :meth:`bind`.
        ir_site_ids: ``(2,)`` site ids of the IR sensors (left, right), set by :meth:`bind`.
        ir_sensor_adr: ``(2,)`` addresses of the rangefinders in ``data.sensordata`` (one
            physics step old after ``mj_step``), set by :meth:`bind`.
    """

    n_sensors = 2
    n_motors = 2
    joint_names = ("pole_x", "pole_y")
    channel_names = joint_names
    observable_names = (
        "trunk_x",
        "trunk_y",
        "trunk_z",
        "tilt_x",
        "tilt_y",
        "pole_x_angle",
        "pole_y_angle",
        "ir_left_distance",
        "ir_right_distance",
    )

    def __init__(self, config: StamperConfig | None = None, *, prefix: str = "stamper0") -> None:
        if not prefix or "/" in prefix:
            raise ConfigError(f"prefix must be a non-empty name without '/', got {prefix!r}")
        self.config = config if config is not None else StamperConfig()
        self.prefix = prefix
        self.trunk_body_id: int | None = None
        self.segment_body_ids: np.ndarray | None = None
        self.qpos_slice: slice | None = None
        self.qvel_slice: slice | None = None
        self.ir_site_ids: np.ndarray | None = None
        self.ir_sensor_adr: np.ndarray | None = None
        self._model: mujoco.MjModel | None = None
        self._data: mujoco.MjData | None = None

    def _name(self, local: str) -> str:
        return f"{self.prefix}/{local}"

    def attach(self, spec: mujoco.MjSpec) -> None:
        """Add trunk, pole, servos, IR sites and rangefinders to ``spec``.

        The trunk body's origin is the centre of its ellipsoid; the pole body's origin is
        the pole's base on the trunk's top, where both hinges sit.
        """
        cfg = self.config
        # A bare MjSpec reads angles in degrees (the MJCF default); honour its setting.
        to_spec_angle = math.degrees(1.0) if spec.compiler.degree else 1.0
        a, b, c = cfg.trunk_half_length, cfg.trunk_half_width, cfg.trunk_half_height
        friction = [cfg.friction, *_FRICTION]

        trunk = spec.worldbody.add_body(
            name=self._name("trunk"),
            pos=[cfg.start_pos[0], cfg.start_pos[1], c + cfg.start_gap],
            euler=[0.0, 0.0, cfg.start_yaw * to_spec_angle],
        )
        root = trunk.add_freejoint(name=self._name("root"))
        root.damping = [cfg.rocking_damping, 0.0, 0.0]  # linear; no higher-order terms
        shell = trunk.add_geom(
            name=self._name("trunk_geom"),
            type=mujoco.mjtGeom.mjGEOM_ELLIPSOID,
            size=[a, b, c],
            mass=cfg.trunk_mass,
            friction=friction,
            rgba=list(cfg.rgba),
        )
        shell.typeinertia = mujoco.mjtGeomInertia.mjINERTIA_SHELL  # a hollow trunk
        # inside the shell: it carries mass and never touches anything
        trunk.add_geom(
            name=self._name("ballast_geom"),
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[cfg.ballast_radius, 0.0, 0.0],
            pos=[-cfg.ballast_shift, 0.0, -cfg.ballast_depth],
            mass=cfg.ballast_mass,
            contype=0,
            conaffinity=0,
            rgba=[0.35, 0.35, 0.4, 1.0],
        )
        for local, side in _IR_SIDES.items():
            pos = [a * math.cos(cfg.ir_azimuth), side * b * math.sin(cfg.ir_azimuth), 0.0]
            ray = np.array([math.tan(cfg.ir_tilt_forward), side * math.tan(cfg.ir_tilt_out), -1.0])
            quat = np.zeros(4)
            mujoco.mju_quatZ2Vec(quat, ray / np.linalg.norm(ray))
            trunk.add_site(
                name=self._name(f"{local}_site"),
                pos=pos,
                quat=quat.tolist(),
                size=[0.012, 0.0, 0.0],
                rgba=[0.9, 0.1, 0.1, 1.0],
            )

        # the joint limit leaves the servo room to overshoot a little, never to swing the
        # pole down onto the trunk
        limit = min(1.2 * cfg.max_angle, 0.5 * math.pi) * to_spec_angle
        top = c * math.sqrt(1.0 - (cfg.pole_offset / a) ** 2)  # the trunk's surface there
        pole = trunk.add_body(name=self._name("pole"), pos=[cfg.pole_offset, 0.0, top])
        for local, axis in _POLE_AXES.items():
            pole.add_joint(
                name=self._name(local),
                type=mujoco.mjtJoint.mjJNT_HINGE,
                axis=list(axis),
                limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                range=[-limit, limit],
                armature=cfg.joint_armature,
            )
        pole.add_geom(
            name=self._name("pole_geom"),
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[0.0, 0.0, 0.0, 0.0, 0.0, cfg.pole_length],
            size=[cfg.pole_radius, 0.0, 0.0],
            mass=cfg.pole_mass,
            friction=friction,
            rgba=[0.3, 0.3, 0.3, 1.0],
        )
        pole.add_geom(
            name=self._name("tip_geom"),
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[max(2.5 * cfg.pole_radius, 0.02), 0.0, 0.0],
            pos=[0.0, 0.0, cfg.pole_length],
            mass=cfg.tip_mass,
            friction=friction,
            rgba=[0.8, 0.2, 0.2, 1.0],
        )

        for local in self.joint_names:
            act = spec.add_actuator(
                name=self._name(f"act_{local}"),
                target=self._name(local),
                trntype=mujoco.mjtTrn.mjTRN_JOINT,
            )
            act.set_to_position(kp=cfg.kp, kv=cfg.kv)
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.ctrlrange = [-cfg.max_angle, cfg.max_angle]
            act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.forcerange = [-cfg.max_force, cfg.max_force]
        for local in _IR_SIDES:
            sensor = spec.add_sensor(
                name=self._name(local),
                type=mujoco.mjtSensor.mjSENS_RANGEFINDER,
                objtype=mujoco.mjtObj.mjOBJ_SITE,
                objname=self._name(f"{local}_site"),
            )
            # which ray data it outputs, a bit field: the distance only (MJCF's default)
            sensor.intprm = [1 << int(mujoco.mjtRayDataField.mjRAYDATA_DIST), 0, 0]

    def bind(self, model: mujoco.MjModel) -> None:
        """Resolve names to indices of the compiled ``model``.

        Raises:
            ModelError: an element is missing, or this stamper's joints or actuators do
                not occupy contiguous ranges (they always do when added by :meth:`attach`).
        """

        def ids(obj: mujoco.mjtObj, names: list[str]) -> np.ndarray:
            out = np.array([mujoco.mj_name2id(model, obj, self._name(n)) for n in names])
            if (out < 0).any():
                missing = [n for n, i in zip(names, out, strict=True) if i < 0]
                raise ModelError(f"stamper {self.prefix!r}: model lacks {obj.name} {missing}")
            return out

        body_ids = ids(mujoco.mjtObj.mjOBJ_BODY, ["trunk", "pole"])
        joint_ids = ids(mujoco.mjtObj.mjOBJ_JOINT, ["root", *self.joint_names])
        act_ids = ids(mujoco.mjtObj.mjOBJ_ACTUATOR, [f"act_{n}" for n in self.joint_names])
        site_ids = ids(mujoco.mjtObj.mjOBJ_SITE, [f"{n}_site" for n in _IR_SIDES])
        sensor_ids = ids(mujoco.mjtObj.mjOBJ_SENSOR, list(_IR_SIDES))
        qpos_adr = model.jnt_qposadr[joint_ids]
        dof_adr = model.jnt_dofadr[joint_ids]
        # free joint: 7 qpos, 6 dofs; each hinge: 1 and 1
        if not (
            np.array_equal(qpos_adr - qpos_adr[0], [0, 7, 8])
            and np.array_equal(dof_adr - dof_adr[0], [0, 6, 7])
            and act_ids[1] == act_ids[0] + 1
        ):
            raise ModelError(
                f"stamper {self.prefix!r}: joints or actuators are not contiguous "
                f"(qpos {qpos_adr.tolist()}, dofs {dof_adr.tolist()}, actuators "
                f"{act_ids.tolist()})"
            )

        self._model = model
        self._data = None  # views of an MjData are remade for this model
        self.trunk_body_id = int(body_ids[0])
        self.segment_body_ids = body_ids
        self.ir_site_ids = site_ids
        self.ir_sensor_adr = model.sensor_adr[sensor_ids]
        self.qpos_slice = slice(int(qpos_adr[0]), int(qpos_adr[0]) + 9)
        self.qvel_slice = slice(int(dof_adr[0]), int(dof_adr[0]) + 8)
        self._hinge_qpos_slice = slice(int(qpos_adr[1]), int(qpos_adr[1]) + 2)
        self._ctrl_slice = slice(int(act_ids[0]), int(act_ids[0]) + 2)
        self._ir = _ir_characteristic(self.config)

    def _views(self, data: mujoco.MjData) -> None:
        # MjData arrays never move, so views made once serve every later step; attribute
        # access and slicing would cost as much as the work itself at this size.
        self._data = data
        self._ctrl = data.ctrl[self._ctrl_slice]
        self._hinges = data.qpos[self._hinge_qpos_slice]
        self._trunk_pos = data.xpos[self.trunk_body_id]
        self._trunk_mat = data.xmat[self.trunk_body_id]
        left, right = (int(s) for s in self.ir_site_ids)
        self._origin_l = data.site_xpos[left]
        self._origin_r = data.site_xpos[right]
        # a rangefinder looks along its site's z axis: column 2 of the row-major site_xmat
        self._dir_l = data.site_xmat[left][2::3]
        self._dir_r = data.site_xmat[right][2::3]

    def ray_distances(self, data: mujoco.MjData, out: np.ndarray) -> None:
        """Write ``out: (2,)`` = lengths of the left and right IR rays, m.

        Uses the site poses in ``data`` as they are (current after ``mj_kinematics`` or
        ``mj_forward``). A ray that hits nothing within ``ir_range`` reads ``ir_range``: an
        IR sensor cannot tell farther distances apart. As MuJoCo's rangefinder does, a
        ray ignores the trunk it starts from and invisible geoms (alpha 0: e.g. removed
        obstacles).
        """
        if data is not self._data:
            self._views(data)
        model, trunk, r = self._model, self.trunk_body_id, self.config.ir_range
        d = _mj_ray(model, data, self._origin_l, self._dir_l, None, 1, trunk, None)
        out[0] = d if 0.0 <= d < r else r
        d = _mj_ray(model, data, self._origin_r, self._dir_r, None, 1, trunk, None)
        out[1] = d if 0.0 <= d < r else r

    def read_sensors(self, data: mujoco.MjData, out: np.ndarray) -> None:
        """Write ``out: (2,)`` = IR values (left, right) of the current state, in [0, 1].

        ``x = max(0, (ir_range - d) / ir_range) ** ir_exponent``, ``d`` the ray's length (or
        the ``inverse`` characteristic, see the module docstring).
        The kinematics are recomputed first: after ``mj_step`` both ``data.site_xpos`` and
        the rangefinders' ``data.sensordata`` still describe the state one physics step
        (2 ms) earlier, which would hide part of the response to the last motor command.
        Cost on one CPU core: 2.2 us in a world with one stamper, 2.8 us with three robots
        (``mj_kinematics`` 0.25 and 0.7 us; each ray about 0.9 us, mostly the Python call).
        """
        if data is not self._data:
            self._views(data)
        model, trunk = self._model, self.trunk_body_id
        _mj_kinematics(model, data)
        out[0] = self._ir(_mj_ray(model, data, self._origin_l, self._dir_l, None, 1, trunk, None))
        out[1] = self._ir(_mj_ray(model, data, self._origin_r, self._dir_r, None, 1, trunk, None))

    @property
    def sensor_names(self) -> tuple[str, ...]:
        """The two IR values, left then right."""
        return ("ir_left", "ir_right")

    def sensor_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """0..1, the range of the IR characteristic (0 at and beyond ``ir_range``, 1
        touching). The upper bound is the characteristic's value at distance 0, which can
        be 1 plus one rounding unit for some ``ir_range``; the characteristic falls
        monotonically with the distance, so no reading is above it."""
        n = self.n_sensors
        return np.zeros(n), np.full(n, max(1.0, float(self.ir_value(0.0))))

    def ir_value(self, d: float | np.ndarray) -> np.ndarray:
        """IR value(s) in [0, 1] of ray length(s) ``d`` (m), as :meth:`read_sensors` gives."""
        d = np.asarray(d, dtype=float)
        return np.array([self._ir(float(v)) for v in d.ravel()]).reshape(d.shape)

    def write_motors(self, data: mujoco.MjData, y: np.ndarray) -> None:
        """Set the servo targets to ``y * max_angle`` rad, ``y: (2,)``.

        MuJoCo clamps the targets to +-max_angle, i.e. ``y`` to [-1, 1].
        """
        if data is not self._data:
            self._views(data)
        np.multiply(y, self.config.max_angle, out=self._ctrl)

    def observe_raw(self, data: mujoco.MjData, out: np.ndarray) -> None:
        """Write every observable, ``out: (9,)`` (needs current kinematics).

        Trunk position (m); roll ``tilt_x`` and pitch ``tilt_y`` (rad) of the trunk,
        independent of its heading (``R = Rz(yaw) Ry(pitch) Rx(roll)``); the pole's hinge
        angles (rad); the IR rays' lengths (m, see :meth:`ray_distances`). Nothing is
        derived later, so :meth:`complete_observables` keeps the default no-op.
        """
        if data is not self._data:
            self._views(data)
        out[0:3] = self._trunk_pos
        out[3], out[4] = _roll_pitch(self._trunk_mat)
        out[5:7] = self._hinges
        self.ray_distances(data, out[7:9])

    def observe(self, data: mujoco.MjData, out: np.ndarray) -> None:
        """Write ``out: (9,)``, as :meth:`observe_raw` (needs current kinematics)."""
        self.observe_raw(data, out)

    def centre(self, data: mujoco.MjData) -> np.ndarray:
        """The trunk's centre, (3,), m: scripted moves place the trunk, not the pole."""
        return data.xpos[self.trunk_body_id].copy()

    def characterize(self, world: WorldConfig | None = None) -> dict:
        """The body's free-swing eigenfrequencies, controller off (see free_swing_test)."""
        return free_swing_test(self.config, world)


def _roll_pitch(xmat: np.ndarray) -> tuple[float, float]:
    """Roll and pitch, rad, of a body from its row-major rotation matrix ``xmat: (9,)``."""
    # the bottom row of Rz(yaw) Ry(pitch) Rx(roll) is (-sin p, cos p sin r, cos p cos r)
    return (
        math.atan2(xmat[7], xmat[8]),
        math.atan2(-xmat[6], math.hypot(xmat[7], xmat[8])),
    )


def _ir_characteristic(cfg: StamperConfig) -> Callable[[float], float]:
    """The IR value of one ray length d (m) as a plain function; mj_ray's -1 (no hit) reads 0.

    The constants are bound once: read_sensors calls it twice every control step.
    """
    r, e, k = cfg.ir_range, cfg.ir_exponent, cfg.ir_knee
    inv_r = 1.0 / r
    c = k / (r + k)
    scale = 1.0 / (1.0 - c)
    if cfg.ir_curve == "inverse":

        def inverse(d: float) -> float:
            return (k / (d + k) - c) * scale if 0.0 <= d < r else 0.0

        return inverse

    def linear(d: float) -> float:
        return ((r - d) * inv_r) ** e if 0.0 <= d < r else 0.0

    return linear


def free_swing_test(
    config: StamperConfig | None = None,
    world: WorldConfig | None = None,
    *,
    tilt: float = 0.2,
    seconds: float = 10.0,
) -> dict[str, float]:
    """Measure the body's rocking eigenfrequencies and damping with the controller off.

    A world holding this stamper alone is built; the trunk is tilted by ``tilt`` rad about
    its x axis (roll), set on the floor at rest, with the servos holding the pole at its
    neutral angle (target 0), released and simulated for ``seconds``; then the same about
    its y axis (pitch). The frequency is the mean rate of the tilt's zero crossings (about
    its final value) while the swing exceeds 2 % of ``tilt``; the damping ratio comes
    from the mean logarithmic decrement of the successive maxima.

    Args:
        config: the stamper (default: ``StamperConfig()``).
        world: the world (default: ``WorldConfig()``).
        tilt: initial tilt, rad, in (0, pi/2).
        seconds: simulated time of each release, s.

    Returns:
        ``roll_hz``, ``pitch_hz`` (Hz) and ``damping_ratio_roll``,
        ``damping_ratio_pitch``; nan where the trunk did not swing through upright twice
        (frequency) or showed fewer than two maxima (damping ratio).

    Raises:
        ConfigError: ``tilt`` or ``seconds`` out of range.
    """
    if not 0 < tilt < math.pi / 2:
        raise ConfigError(f"tilt must be in (0, pi/2) rad, got {tilt}")
    if not (math.isfinite(seconds) and seconds > 0):
        raise ConfigError(f"seconds must be > 0, got {seconds}")
    config = config if config is not None else StamperConfig()
    world = world if world is not None else WorldConfig()
    result: dict[str, float] = {}
    for axis, name in ((0, "roll"), (1, "pitch")):
        swing = _release(config, world, axis, tilt, seconds)
        swing -= swing[-len(swing) // 10 :].mean()  # about the pose it settles in
        loud = np.flatnonzero(np.abs(swing) > 0.02 * tilt)
        swing = swing[: loud[-1] + 1] if len(loud) else swing[:0]
        dt = world.timestep
        result[f"{name}_hz"] = _crossing_frequency(swing, dt)
        result[f"damping_ratio_{name}"] = _damping_ratio(swing)
    order = ("roll_hz", "pitch_hz", "damping_ratio_roll", "damping_ratio_pitch")
    return {k: result[k] for k in order}


def _release(
    config: StamperConfig, world: WorldConfig, axis: int, tilt: float, seconds: float
) -> np.ndarray:
    """Tilt the trunk about its ``axis`` (0: x, 1: y), release it; return the tilt, rad."""
    robot = Stamper(config)
    _, model = build_world([robot], world)
    data = mujoco.MjData(model)
    q = data.qpos[robot.qpos_slice]
    unit = np.zeros(3)
    unit[axis] = 1.0
    turn = np.zeros(4)
    mujoco.mju_axisAngle2Quat(turn, unit, tilt)
    quat = np.zeros(4)
    mujoco.mju_mulQuat(quat, q[3:7].copy(), turn)  # about the trunk's own axis
    q[3:7] = quat
    # rest the tilted ellipsoid on the floor: the centre at its support height
    side = config.trunk_half_width if axis == 0 else config.trunk_half_length
    c = config.trunk_half_height
    q[2] = math.hypot(side * math.sin(tilt), c * math.cos(tilt))
    data.ctrl[:] = 0.0
    mujoco.mj_forward(model, data)
    xmat = data.xmat[robot.trunk_body_id]
    swing = np.empty(round(seconds / model.opt.timestep))
    for t in range(len(swing)):
        mujoco.mj_step(model, data)
        mujoco.mj_kinematics(model, data)
        swing[t] = _roll_pitch(xmat)[axis]
    return swing


def _crossing_frequency(swing: np.ndarray, dt: float) -> float:
    """Mean frequency, Hz, of the zero crossings of ``swing: (n,)`` sampled every ``dt`` s."""
    i = np.flatnonzero(np.signbit(swing[:-1]) != np.signbit(swing[1:]))
    if len(i) < 3:
        return float("nan")
    t = (i + swing[i] / (swing[i] - swing[i + 1])) * dt  # linear interpolation
    return float((len(t) - 1) / (2.0 * (t[-1] - t[0])))


def _damping_ratio(swing: np.ndarray) -> float:
    """Damping ratio from the logarithmic decrement of the maxima of ``swing: (n,)``."""
    inner = swing[1:-1]
    peaks = np.flatnonzero((inner > swing[:-2]) & (inner >= swing[2:]) & (inner > 0)) + 1
    if len(peaks) < 2:
        return float("nan")
    delta = math.log(swing[peaks[0]] / swing[peaks[-1]]) / (len(peaks) - 1)
    return float(delta / math.sqrt(4.0 * math.pi**2 + delta**2))


def sensor_response(
    config: StamperConfig | None = None,
    world: WorldConfig | None = None,
    *,
    frequency: float = 2.2,
    amplitude: float = 0.3,
    seconds: float = 6.0,
    control_interval: float = 0.01,
) -> np.ndarray:
    """The open-loop response of the IR sensors to a sinusoidal pole drive.

    A world holding this stamper alone (at ``config.start_pos``, heading
    ``config.start_yaw``, among the world's obstacles) is built; the trunk settles for
    1 s with the pole at its neutral angle, then motor ``j`` alone is driven with
    ``y_j = amplitude sin(2 pi frequency t)``, updated every ``control_interval`` like a
    controller would, for ``seconds``; the sensors are read every control step. The
    first third of each drive is left out as the transient.

    Returns:
        ``T: (2, 2)`` complex, ``T[i, j]`` = the Fourier component of sensor ``i`` at
        ``frequency`` per unit of motor ``j`` (``abs`` is the gain in IR value per unit
        motor value, ``angle`` its phase against the drive).

    Raises:
        ConfigError: an argument out of range, or ``control_interval`` not a multiple of
            the world's time step.
    """
    for name, value in (
        ("frequency", frequency),
        ("amplitude", amplitude),
        ("seconds", seconds),
        ("control_interval", control_interval),
    ):
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{name} must be > 0, got {value}")
    if amplitude > 1:
        raise ConfigError(f"amplitude must be at most 1 (the motor range), got {amplitude}")
    config = config if config is not None else StamperConfig()
    world = world if world is not None else WorldConfig()
    substeps = round(control_interval / world.timestep)
    if substeps < 1 or abs(substeps * world.timestep - control_interval) > 1e-9:
        raise ConfigError(
            f"control_interval = {control_interval} s must be a multiple of the world's "
            f"time step {world.timestep} s"
        )
    steps = round(seconds / control_interval)
    if steps < 30:
        raise ConfigError(f"seconds must cover at least 30 control steps, got {steps}")
    t = np.arange(steps) * control_interval
    keep = slice(steps // 3, steps)
    ref = np.exp(-2j * math.pi * frequency * t[keep])
    response = np.zeros((2, 2), dtype=complex)
    for j in range(2):
        robot = Stamper(config)
        _, model = build_world([robot], world)
        data = mujoco.MjData(model)
        y = np.zeros(2)
        robot.write_motors(data, y)
        mujoco.mj_step(model, data, nstep=round(1.0 / world.timestep))
        x = np.empty((steps, 2))
        for k in range(steps):
            y[j] = amplitude * math.sin(2 * math.pi * frequency * t[k])
            robot.write_motors(data, y)
            mujoco.mj_step(model, data, nstep=substeps)
            robot.read_sensors(data, x[k])
        xk = x[keep] - x[keep].mean(axis=0)
        response[:, j] = 2.0 * (xk.T @ ref) / (len(ref) * amplitude)
    return response


# ---- registration: the stamper's scenarios, rule settings, metrics and columns ----------

# The corner of the stamper scenario: two perpendicular walls meeting at CORNER, away from
# the start. Placed CORNER_DISTANCE from the corner along the diagonal, facing into it, the
# two infrared rays hit the walls 4.4 cm away (value 0.82) instead of the floor 10 cm
# away (0.59), and the trunk does not touch the walls at rest (measured; a closer
# placement touches them).
CORNER = (4.0, 4.0)
CORNER_DISTANCE = 0.26
_WALL_LENGTH, _WALL_THICKNESS, _WALL_HEIGHT = 1.5, 0.05, 0.3

# The paper's Figure 3 runs to about 1000 time units with the corner at 640 and the pull
# back at 870; we keep those proportions over 30 000 control steps (300 s at 10 ms).
STAMPER_STEPS = 30_000
CORNER_STEP = 19_200  # 0.64 of the run
BACK_STEP = 26_100  # 0.87 of the run


def _corner_walls() -> tuple[Obstacle, ...]:
    cx, cy = CORNER
    half_l, half_t, half_h = _WALL_LENGTH / 2, _WALL_THICKNESS / 2, _WALL_HEIGHT / 2
    return (
        Obstacle(
            name="corner_wall_a",
            pos=(cx - half_l, cy + half_t, half_h),
            size=(half_l, half_t, half_h),
        ),
        Obstacle(
            name="corner_wall_b",
            pos=(cx + half_t, cy - half_l, half_h),
            size=(half_t, half_l, half_h),
        ),
    )


def _stamper_free() -> Any:
    # Section 3, Figure 2: free space, small random C with det L > 0 (re-drawn otherwise)
    from homeokinesis.controllers import HomeokineticConfig
    from homeokinesis.run.config import Placement, RunConfig

    return RunConfig(
        scenario="stamper-free",
        body=StamperConfig(),
        steps=STAMPER_STEPS,
        agents=(Placement(prefix="stamper0"),),
        world=WorldConfig(obstacles=_corner_walls(), camera_distance=1.6),
        # Updates clipped to 0.01 per element and step (issue 4 note, seeds 0-4): with
        # LpzRobots' 0.1 two of five seeds pinned a pole at its limit (a servo saturated
        # in 61-82 % of the steps) and never rocked for good; with 0.01 all five rock,
        # near the eigenfrequency, with no lasting saturation; 0.005 lost one seed again.
        controller=HomeokineticConfig(
            init="small-random", init_c_scale=0.1, clip_c=0.01, clip_h=0.01
        ),
    )


def _stamper() -> Any:
    # Section 3, Figure 3: rocking in free space, put into a corner, pulled back
    from homeokinesis.run.config import Event

    d = CORNER_DISTANCE / math.sqrt(2)
    base = _stamper_free()
    return dataclasses.replace(
        base,
        scenario="stamper",
        events=(
            Event(
                step=CORNER_STEP,
                kind="move_body",
                agent="stamper0",
                pos=(CORNER[0] - d, CORNER[1] - d),
                yaw=math.pi / 4,
            ),
            Event(step=BACK_STEP, kind="move_body", agent="stamper0", pos=(0.0, 0.0), yaw=0.0),
        ),
    )


def _mujoco_world(cfg: Any) -> Any:
    from homeokinesis.worlds.mujoco import MujocoWorld

    return MujocoWorld(cfg)


ROBOT = RobotEntry(
    name="stamper",
    description="the paper's rocking stamper (Sec. 3): a roly-poly with a pole, two IR sensors",
    config=StamperConfig,
    world=_mujoco_world,
    make_body=lambda config, prefix, index: Stamper(config, prefix=prefix),
    scenarios=(
        Scenario(
            "stamper",
            _stamper,
            "the rocking stamper (Sec. 3, Fig. 3): free space, a corner, back",
        ),
        Scenario(
            "stamper-free", _stamper_free, "the rocking stamper in free space (Sec. 3, Fig. 2)"
        ),
    ),
    rule_defaults={
        # Sox: with LpzRobots' defaults both motors saturate (65-86 % of the steps, seeds
        # 0-1) and it never rocks: the extended model's S learns the slow IR signals'
        # persistence (x' ~ S x), L = A g' C + S is then S's and C grows unchecked with h
        # (|C| ~ 3, h ~ -6). Without the extended model, C starting at 0.1 I and updates
        # clipped to 0.005 (the paper rule's 0.01 saturated a motor in 4 of 5 seeds) it
        # rocks near the eigenfrequency (docs/stamper.md).
        "sox": {
            "controller.extended_model": False,
            "controller.init_feedback_strength": 0.1,
            "controller.clip_controller": 0.005,
        },
    },
    metrics="homeokinesis.analysis.stamper:stamper_run_metrics",
    metric_columns="homeokinesis.analysis.stamper:stamper_metric_columns",
    thresholds="homeokinesis.analysis.stamper:STAMPER_THRESHOLDS",
    plots="homeokinesis.analysis.stamper:stamper_plots",
    summary=(
        ("onset", "oscillation_onset_step"),
        ("corner calm", "calm_steps_after_corner"),
        ("corner re-onset after", "reonset_delay_after_corner"),
        ("back calm", "calm_steps_after_back"),
        ("back re-onset after", "reonset_delay_after_back"),
        ("dominant Hz", "dominant_frequency"),
        ("ratio to eigen", "frequency_ratio"),
        ("amplitude", "rocking_amplitude"),
        ("displacement", "displacement"),
        ("flip", "flip_fraction"),
        ("sat max", "saturation_fraction_max"),
    ),
)
