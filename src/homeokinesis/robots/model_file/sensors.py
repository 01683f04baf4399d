"""The sensor channels of a model file's body: one joint's velocity or position, one
actuator's length or its rate, the components of one of the model's own sensors, each
scaled to be of order 1 (:class:`SensorChannel`), and the valid names for a message."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco

from homeokinesis.errors import ConfigError
from homeokinesis.robots.actuators import length_range
from homeokinesis.robots.model_file.constants import (
    _HINGE,
    _JOINT_TRN,
    _JOINT_TYPES,
    _SLIDE,
    SENSOR_CHOICES,
    SENSOR_FORMS,
)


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
