"""The stamper's body in MuJoCo: trunk, pole, servos and IR rays added to an MjSpec, its
sensors and motors read and written (:class:`Stamper`), and the body's open-loop
measurements (:func:`free_swing_test`, :func:`sensor_response`)."""

from __future__ import annotations

import math
from collections.abc import Callable

import mujoco
import numpy as np

from homeokinesis.errors import ConfigError, ModelError
from homeokinesis.robots.stamper.config import StamperConfig
from homeokinesis.worlds.arena import WorldConfig, build_world
from homeokinesis.worlds.robot import Robot

_mj_ray = mujoco.mj_ray  # looked up once: read_sensors runs every control step
_mj_kinematics = mujoco.mj_kinematics
_POLE_AXES = {"pole_x": (1.0, 0.0, 0.0), "pole_y": (0.0, 1.0, 0.0)}
_IR_SIDES = {"ir_left": 1.0, "ir_right": -1.0}  # sign of the trunk's y
_FRICTION = (0.005, 0.0001)  # torsional, rolling: MuJoCo's defaults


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
        the ``inverse`` characteristic, see :mod:`homeokinesis.robots.stamper`).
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
