"""What each actuator of a MuJoCo model is, and how a motor value y in [-1, 1] drives it.

A model file's actuators come in kinds that want different mappings (``body.motors =
"auto"``, the default; ``"ctrlrange"`` maps every actuator onto its whole ctrlrange):

position  (gain fixed, bias affine with -kp < 0: ``<position>`` and its ``<general>``
    twins) the target is a length (``gear * q`` for a joint, the tendon's length for a
    tendon) about the start pose within the actuator's own range (the joint's range, a
    tendon's range, else the ctrlrange): ``target = c + y * half`` with ``half =
    body.amplitude`` times half the range and ``c`` the start length, moved inwards just
    enough that ``c +- half`` stays inside the range.
torque  (gain fixed, no bias, joint or tendon transmission: ``<motor>``) on a joint
    ``ctrl = y * s`` with ``s`` the smaller of the ctrlrange's half-width and the torque
    that lifts the whole body's weight on the joint's lever (``M g l``, ``l`` the
    farthest reach of the geoms the joint moves), so a small body's strong motor does not
    fling it; on a tendon its ctrlrange (times ``body.motor_scale``). With
    ``body.torque_servo`` a position servo is put over each such motor of a joint instead
    (MuJoCo ``<position>`` semantics: ``force = kp (target - length) - kd length'``,
    limited to the motor's force: its ctrlrange and its own forcerange), targets as for
    position actuators: ``kp`` gives the full force at an error of ``half``, ``kd``
    critical damping for the joint's own inertia.
muscle  (muscle dynamics or gain) the activation command, ``ctrl = (y + 1) / 2`` on
    [0, 1] (the ctrlrange).
thrust  (site transmission without a reference site, fixed gain, no bias, a force in
    its gear: propellers) about the operating point that carries the body's weight,
    shared by the thrusters: ``ctrl = c (1 + a y)`` with ``c = M g / (n gain |gear|)``
    and ``a = body.amplitude`` (as far as the ctrlrange allows; none left: its ctrlrange).
velocity (``<velocity>``, ``<intvelocity>``: the ctrl is a rate) and anything else: the
    ctrlrange, ``ctrl = mid + y * half`` (times ``body.motor_scale``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

MOTOR_CHOICES = ("auto", "ctrlrange")
KINDS = ("position", "torque", "muscle", "thrust", "velocity", "other")

#: the joint transmissions and the joint types a length is sensed for, as plain ints
#: (MjModel's arrays hold ints, which do not compare equal to the enums); model_file too
JOINT_TRANSMISSIONS = (int(mujoco.mjtTrn.mjTRN_JOINT), int(mujoco.mjtTrn.mjTRN_JOINTINPARENT))
HINGE, SLIDE = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
_TRN_JOINT = JOINT_TRANSMISSIONS
_TRN_TENDON = int(mujoco.mjtTrn.mjTRN_TENDON)
_TRN_SITE = int(mujoco.mjtTrn.mjTRN_SITE)
_GAIN_FIXED = int(mujoco.mjtGain.mjGAIN_FIXED)
_GAIN_MUSCLE = int(mujoco.mjtGain.mjGAIN_MUSCLE)
_BIAS_NONE = int(mujoco.mjtBias.mjBIAS_NONE)
_BIAS_AFFINE = int(mujoco.mjtBias.mjBIAS_AFFINE)
_DYN_MUSCLE = int(mujoco.mjtDyn.mjDYN_MUSCLE)
_DYN_INTEGRATOR = int(mujoco.mjtDyn.mjDYN_INTEGRATOR)
_HINGE, _SLIDE = HINGE, SLIDE


def actuator_kind(m: mujoco.MjModel, i: int) -> str:
    """The kind of actuator ``i`` (one of :data:`KINDS`), from its gain, bias and dynamics."""
    gain, bias = int(m.actuator_gaintype[i]), int(m.actuator_biastype[i])
    trn = int(m.actuator_trntype[i])
    if int(m.actuator_dyntype[i]) == _DYN_MUSCLE or gain == _GAIN_MUSCLE:
        return "muscle"
    if int(m.actuator_dyntype[i]) == _DYN_INTEGRATOR:
        return "velocity"  # <intvelocity>: its ctrl is a rate, integrated into a target
    if gain == _GAIN_FIXED and bias == _BIAS_AFFINE and m.actuator_biasprm[i, 1] < 0:
        return "position"
    if gain == _GAIN_FIXED and bias == _BIAS_AFFINE and m.actuator_biasprm[i, 2] < 0:
        return "velocity"
    if gain == _GAIN_FIXED and bias == _BIAS_NONE:
        if trn == _TRN_SITE:
            # a propeller: a force along the site's axes, no reference site (a refsite
            # makes it a Cartesian arm actuator) and no pure torque
            if m.actuator_trnid[i, 1] < 0 and np.linalg.norm(m.actuator_gear[i, :3]) > 0:
                return "thrust"
            return "other"
        if trn in _TRN_JOINT or trn == _TRN_TENDON:
            return "torque"
    return "other"


def own_range(m: mujoco.MjModel, i: int) -> tuple[float, float] | None:
    """The range of actuator ``i``'s length, in its own units (``gear * q`` for a joint):
    the joint's range, the tendon's range, else MuJoCo's lengthrange; None if none is known."""
    trn, t = int(m.actuator_trntype[i]), int(m.actuator_trnid[i, 0])
    gear = float(m.actuator_gear[i, 0])
    if trn in _TRN_JOINT and int(m.jnt_type[t]) in (_HINGE, _SLIDE) and m.jnt_limited[t]:
        lo, hi = sorted(gear * float(v) for v in m.jnt_range[t])
        return lo, hi
    if trn == _TRN_TENDON and m.tendon_limited[t]:
        lo, hi = sorted(gear * float(v) for v in m.tendon_range[t])
        return lo, hi
    lr = m.actuator_lengthrange[i]
    if lr[1] > lr[0]:
        return float(lr[0]), float(lr[1])
    return None


def length_range(m: mujoco.MjModel, i: int) -> tuple[float, float] | None:
    """:func:`own_range`, else for a position actuator with a ctrlrange the lengths its
    targets can reach (ctrl / kp x gain); None if neither is known."""
    rng = own_range(m, i)
    if rng is not None or actuator_kind(m, i) != "position" or not m.actuator_ctrllimited[i]:
        return rng
    gain = float(m.actuator_gainprm[i, 0])
    if not gain > 0:
        return None
    k = -float(m.actuator_biasprm[i, 1]) / gain
    lo, hi = (float(v) / k for v in m.actuator_ctrlrange[i])
    return (lo, hi) if hi > lo else None


@dataclass(frozen=True)
class MotorMap:
    """How y drives one actuator: ``ctrl = offset + gain * y``, and why.

    ``servo`` is ``(kp, kd, force_lo, force_hi)`` where a position servo is put over a
    torque motor (its ctrl is then a target length), else None.
    """

    kind: str
    offset: float
    gain: float
    rule: str
    servo: tuple[float, float, float, float] | None = None


def _ctrlrange(m: mujoco.MjModel, i: int, scale: float, kind: str) -> MotorMap:
    if not m.actuator_ctrllimited[i]:
        return MotorMap(kind, 0.0, scale, "no ctrlrange: ctrl = y" + _times(scale))
    lo, hi = (float(v) for v in m.actuator_ctrlrange[i])
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    return MotorMap(kind, mid, half * scale, f"ctrlrange [{lo:.4g}, {hi:.4g}]" + _times(scale))


def _times(scale: float) -> str:
    return "" if scale == 1 else f" x motor_scale {scale:g}"


def _targets(lo: float, hi: float, start: float, amplitude: float) -> tuple[float, float, str]:
    """(centre, half, words) of targets c +- half about ``start`` inside [lo, hi]."""
    half = amplitude * 0.5 * (hi - lo)
    c = min(max(start, lo + half), hi - half)
    return c, half, f"{c:.4g} +- {half:.4g} in [{lo:.4g}, {hi:.4g}] (start {start:.4g})"


def _lever(m: mujoco.MjModel, d: mujoco.MjData, i: int) -> float:
    """The farthest reach, m, of the geoms that actuator ``i``'s joint moves."""
    j = int(m.actuator_trnid[i, 0])
    b = int(m.jnt_bodyid[j])
    sub = [k for k in range(m.nbody) if _descends(m, k, b)]
    geoms = np.flatnonzero(np.isin(m.geom_bodyid, sub))
    if len(geoms) == 0:
        return 0.0
    dist = np.linalg.norm(d.geom_xpos[geoms] - d.xanchor[j], axis=1) + m.geom_rbound[geoms]
    return float(dist.max())


def _descends(m: mujoco.MjModel, body: int, ancestor: int) -> bool:
    while body > 0:
        if body == ancestor:
            return True
        body = int(m.body_parentid[body])
    return ancestor == 0


def motor_maps(
    m: mujoco.MjModel,
    d: mujoco.MjData,
    *,
    motors: str,
    amplitude: float,
    motor_scale: float,
    torque_servo: bool,
    root: int,
) -> list[MotorMap]:
    """The mapping of every actuator of ``m`` (module docstring); ``d`` holds the start
    state with its kinematics and actuator lengths computed (``mj_forward``)."""
    if motors == "ctrlrange":
        return [_ctrlrange(m, i, motor_scale, actuator_kind(m, i)) for i in range(m.nu)]
    weight = float(m.body_subtreemass[root]) * abs(float(m.opt.gravity[2]) or 9.81)
    kinds = [actuator_kind(m, i) for i in range(m.nu)]
    n_thrust = kinds.count("thrust")
    out = []
    for i, kind in enumerate(kinds):
        gain = float(m.actuator_gainprm[i, 0])
        start = float(d.actuator_length[i])
        rng = own_range(m, i)
        ctrl = (
            tuple(float(v) for v in m.actuator_ctrlrange[i]) if m.actuator_ctrllimited[i] else None
        )
        if kind == "position" and gain > 0:
            k = -float(m.actuator_biasprm[i, 1]) / gain  # ctrl per unit of target length
            lo, hi = rng if rng is not None else (None, None)
            if ctrl is not None:  # targets the ctrlrange can reach
                lo = ctrl[0] / k if lo is None else max(lo, ctrl[0] / k)
                hi = ctrl[1] / k if hi is None else min(hi, ctrl[1] / k)
            if lo is None or not hi > lo:
                out.append(_ctrlrange(m, i, motor_scale, kind))
                continue
            c, half, words = _targets(lo, hi, start, amplitude)
            out.append(MotorMap(kind, c * k, half * k, "target " + words))
        elif (
            kind == "torque"
            and torque_servo
            and rng is not None
            and ctrl is not None
            and int(m.actuator_trntype[i]) in _TRN_JOINT
        ):
            c, half, words = _targets(rng[0], rng[1], start, amplitude)
            flo, fhi = sorted((gain * ctrl[0], gain * ctrl[1]))
            if m.actuator_forcelimited[i]:  # the file's own force limit holds too
                flo = max(flo, float(m.actuator_forcerange[i, 0]))
                fhi = min(fhi, float(m.actuator_forcerange[i, 1]))
            fmax = max(abs(flo), abs(fhi))
            kp = fmax / half if half > 0 else 0.0
            inertia = float(m.dof_M0[int(m.jnt_dofadr[int(m.actuator_trnid[i, 0])])])
            gear = abs(float(m.actuator_gear[i, 0])) or 1.0
            kd = 2.0 * math.sqrt(kp * inertia) / gear if inertia > 0 else 0.0
            servo = f"servo (kp {kp:.4g}, kd {kd:.3g}, force {flo:.4g}..{fhi:.4g})"
            out.append(MotorMap(kind, c, half, f"{servo} to target {words}", (kp, kd, flo, fhi)))
        elif kind == "torque" and ctrl is not None and int(m.actuator_trntype[i]) in _TRN_JOINT:
            half = 0.5 * (ctrl[1] - ctrl[0])
            mid = 0.5 * (ctrl[0] + ctrl[1])
            body = weight * _lever(m, d, i) / (abs(gain * float(m.actuator_gear[i, 0])) or 1.0)
            s = min(half, body) if body > 0 else half
            why = "ctrlrange half-width" if s == half else f"body weight x lever {body:.4g}"
            out.append(
                MotorMap(
                    kind,
                    mid,
                    s * motor_scale,
                    f"ctrl = {mid:.4g} + y x {s:.4g} ({why})" + _times(motor_scale),
                )
            )
        elif kind == "thrust" and gain > 0 and ctrl is not None:
            gear = float(np.linalg.norm(m.actuator_gear[i, :3])) or 1.0
            c = weight / (max(n_thrust, 1) * gain * gear)
            c = min(max(c, ctrl[0]), ctrl[1])
            half = min(amplitude * c, c - ctrl[0], ctrl[1] - c)
            out.append(
                MotorMap(kind, c, half, f"thrust {c:.4g} +- {half:.4g} (carries the weight)")
            )
        elif kind == "muscle":
            out.append(_ctrlrange(m, i, 1.0, kind))
        else:
            out.append(_ctrlrange(m, i, motor_scale, kind))
    return out


def add_servos(spec: mujoco.MjSpec, maps: list[MotorMap]) -> None:
    """Turn each torque motor of ``spec`` (in actuator order) that has a servo in ``maps``
    into a position servo: gain kp, bias (0, -kp, -kd), its force limited as its
    ctrlrange limited it, its ctrl a target length (ctrlrange dropped)."""
    for a, mm in zip(spec.actuators, maps):
        if mm.servo is None:
            continue
        kp, kd, flo, fhi = mm.servo
        a.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        a.gainprm = [kp] + [0.0] * 9
        a.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        a.biasprm = [0.0, -kp, -kd] + [0.0] * 7
        a.forcelimited = True
        a.forcerange = [flo, fhi]
        a.ctrllimited = False
