"""The stamper's settings: body, servos, IR sensors and start pose (:class:`StamperConfig`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from homeokinesis.errors import ConfigError

_LEAD_DENSITY = 11340.0  # kg/m^3: the ballast's radius follows from its mass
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
