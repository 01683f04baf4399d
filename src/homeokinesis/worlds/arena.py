"""One MuJoCo world: a floor, lights, optional cage walls and obstacles, and the robots.

The world is built as a single :class:`mujoco.MjSpec`. Each robot adds its own bodies
(:meth:`Robot.attach`), the spec is compiled once and each robot then resolves its names
to indices (:meth:`Robot.bind`). The spec is returned too, so the exact model XML can be
stored with every run (:func:`model_xml`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import mujoco

from homeokinesis.errors import ConfigError, ModelError
from homeokinesis.worlds.robot import Robot

_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
}

_RESERVED_NAMES = frozenset({"floor", "wall_px", "wall_nx", "wall_py", "wall_ny"})
_WALL_RGBA = (0.55, 0.5, 0.45, 1.0)
_OBSTACLE_RGBA = (0.6, 0.35, 0.25, 1.0)


@dataclass(frozen=True)
class Obstacle:
    """A static box in the world.

    Attributes:
        name: geom name, unique in the world.
        pos: centre of the box in world coordinates, m.
        size: box half-sizes along x, y, z, m (all > 0).
        yaw: rotation about the vertical axis, rad.
    """

    name: str
    pos: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0

    def __post_init__(self) -> None:
        if not self.name:
            raise ConfigError("Obstacle.name must be a non-empty string")
        if len(self.pos) != 3 or not all(math.isfinite(v) for v in self.pos):
            raise ConfigError(
                f"Obstacle {self.name!r}: pos must be 3 finite numbers, got {self.pos}"
            )
        if not math.isfinite(self.yaw):
            raise ConfigError(f"Obstacle {self.name!r}: yaw must be finite, got {self.yaw}")
        if len(self.size) != 3 or not all(math.isfinite(v) and v > 0 for v in self.size):
            raise ConfigError(
                f"Obstacle {self.name!r}: size must be 3 positive half-sizes in m, got {self.size}"
            )


@dataclass(frozen=True)
class WorldConfig:
    """Physics and scenery of a world; validated on construction."""

    # MuJoCo's own default: contacts and the stiff servos of the robots are integrated
    # accurately; the controller runs at a multiple of it (RunConfig.control_interval)
    timestep: float = field(default=0.002, metadata={"help": "physics time step, s"})
    integrator: str = field(
        default="implicitfast",
        metadata={
            "help": "MuJoCo integrator; implicitfast treats stiff velocity servos implicitly "
            f"(one of {sorted(_INTEGRATORS)})"
        },
    )
    gravity: float = field(default=-9.81, metadata={"help": "gravity along z, m/s^2"})
    floor_friction: float = field(
        default=1.0,
        metadata={"help": "sliding friction coefficient of the floor (it wins over the robots')"},
    )
    # condim 3 (MuJoCo's default) has sliding friction only: a body resting on one point
    # spins about the contact normal for free. condim 4 adds torsional friction (torque up
    # to floor_torsional_friction x normal force, so in m), condim 6 rolling friction too.
    floor_condim: int = field(
        default=3,
        metadata={"help": "contact dimensionality of robot-floor contacts (one of 1, 3, 4, 6)"},
    )
    floor_torsional_friction: float = field(
        default=0.005,
        metadata={"help": "torsional friction of the floor, m (used with floor_condim >= 4)"},
    )
    floor_rolling_friction: float = field(
        default=0.0001,
        metadata={"help": "rolling friction of the floor, m (used with floor_condim 6)"},
    )
    # the floor's contact stiffness (MuJoCo's solref time constant; the floor's wins in
    # robot-floor contacts, as its priority says): MuJoCo's default 0.02 s lets a body
    # landing at metres per second sink tens of cm; MuJoCo wants at least 2 timesteps
    floor_timeconst: float = field(
        default=0.02,
        metadata={
            "help": "contact time constant of the floor, s (MuJoCo's solref; smaller is "
            "stiffer: less sinking on landings; at least 2 x timestep)"
        },
    )
    floor_half_size: float = field(
        default=20.0,
        metadata={
            "help": "half-size of the drawn floor, m (collision is infinite; videos draw the "
            "floor under their camera wherever the robots go)"
        },
    )
    cage_half_size: float | None = field(
        default=None,
        metadata={"help": "inner half-size of a square walled cage, m; None: no walls"},
    )
    wall_height: float = field(default=1.5, metadata={"help": "cage wall height, m"})
    wall_thickness: float = field(default=0.2, metadata={"help": "cage wall thickness, m"})
    obstacles: tuple[Obstacle, ...] = field(
        default=(), metadata={"help": "static boxes placed in the world"}
    )
    textures: bool = field(
        default=True, metadata={"help": "add a skybox and a checker floor (only changes pictures)"}
    )
    tracking_camera: bool = field(
        default=True,
        metadata={"help": "add a camera 'track' that follows the robots' centre of mass"},
    )
    camera_distance: float = field(
        default=8.6,
        metadata={"help": "distance of the tracking and video cameras from the robots, m"},
    )
    # the video's camera (watch.video) follows each agent's own bodies; it looks
    # from behind (-y) and above, like the 'track' camera (which looks down ~37 degrees)
    camera_elevation: float = field(
        default=-37.0,
        metadata={"help": "video camera elevation, degrees (negative: looking down, -90..90)"},
    )
    camera_azimuth: float = field(
        default=90.0,
        metadata={"help": "video camera azimuth, degrees (90: looking along +y)"},
    )
    offscreen_size: tuple[int, int] = field(
        default=(1280, 720), metadata={"help": "largest off-screen render size (width, height), px"}
    )

    def __post_init__(self) -> None:
        if not (math.isfinite(self.camera_distance) and self.camera_distance > 0):
            raise ConfigError(f"camera_distance must be > 0 m, got {self.camera_distance}")
        if not (math.isfinite(self.camera_elevation) and -90 <= self.camera_elevation <= 90):
            raise ConfigError(
                f"camera_elevation must be in -90..90 degrees, got {self.camera_elevation}"
            )
        if not math.isfinite(self.camera_azimuth):
            raise ConfigError(f"camera_azimuth must be finite, got {self.camera_azimuth}")
        if not (math.isfinite(self.timestep) and self.timestep > 0):
            raise ConfigError(f"timestep must be > 0 s, got {self.timestep}")
        if self.integrator not in _INTEGRATORS:
            raise ConfigError(
                f"integrator must be one of {sorted(_INTEGRATORS)}, got {self.integrator!r}"
            )
        if not math.isfinite(self.gravity):
            raise ConfigError(f"gravity must be finite, got {self.gravity}")
        for name, unit in (
            ("floor_friction", ""),
            ("floor_torsional_friction", " m"),
            ("floor_rolling_friction", " m"),
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"{name} must be >= 0{unit}, got {value}")
        if not (math.isfinite(self.floor_timeconst) and self.floor_timeconst > 0):
            raise ConfigError(f"floor_timeconst must be > 0 s, got {self.floor_timeconst}")
        if self.floor_condim not in (1, 3, 4, 6):
            raise ConfigError(f"floor_condim must be one of 1, 3, 4, 6, got {self.floor_condim}")
        if not self.floor_half_size > 0:
            raise ConfigError(f"floor_half_size must be > 0 m, got {self.floor_half_size}")
        if self.cage_half_size is not None and not self.cage_half_size > 0:
            raise ConfigError(f"cage_half_size must be > 0 m or None, got {self.cage_half_size}")
        if not self.wall_height > 0:
            raise ConfigError(f"wall_height must be > 0 m, got {self.wall_height}")
        if not self.wall_thickness > 0:
            raise ConfigError(f"wall_thickness must be > 0 m, got {self.wall_thickness}")
        names = [o.name for o in self.obstacles]
        if len(set(names)) != len(names):
            raise ConfigError(f"obstacle names must be unique, got {names}")
        reserved = sorted(set(names) & _RESERVED_NAMES)
        if reserved:
            raise ConfigError(
                f"obstacle names {reserved} are taken by the scenery; "
                f"avoid {sorted(_RESERVED_NAMES)}"
            )
        if len(self.offscreen_size) != 2 or min(self.offscreen_size) < 1:
            raise ConfigError(
                f"offscreen_size must be (width, height) >= 1, got {self.offscreen_size}"
            )


def build_world(
    robots: Sequence[Robot], config: WorldConfig
) -> tuple[mujoco.MjSpec, mujoco.MjModel]:
    """Build, compile and bind a world holding ``robots``.

    Args:
        robots: the robots to place; their prefixes must be unique.
        config: physics and scenery.

    Returns:
        The spec (keep it to store :func:`model_xml`) and the compiled model; every robot
        is bound to that model.

    Raises:
        ConfigError: two robots share a prefix.
        ModelError: MuJoCo refused the model (e.g. an obstacle named like a robot part).
    """
    prefixes = [r.prefix for r in robots]
    if len(set(prefixes)) != len(prefixes):
        raise ConfigError(f"robot prefixes must be unique, got {prefixes}")

    spec = mujoco.MjSpec()
    spec.modelname = "homeokinesis_world"
    spec.compiler.degree = False  # a bare MjSpec, like MJCF, reads angles in degrees
    spec.option.timestep = config.timestep
    spec.option.integrator = _INTEGRATORS[config.integrator]
    spec.option.gravity = [0.0, 0.0, config.gravity]
    spec.visual.global_.offwidth = config.offscreen_size[0]
    spec.visual.global_.offheight = config.offscreen_size[1]

    # a model file that brings its own floor (robots.model_file) replaces the world's
    floor = not any(getattr(robot, "provides_floor", False) for robot in robots)
    # MjSpec rejects some errors (e.g. a repeated name) when an element is added,
    # others only when compiling; both raise ValueError.
    try:
        _add_scenery(spec, config, floor=floor)
        for robot in robots:
            robot.attach(spec)
        model = spec.compile()
    except ValueError as exc:
        raise ModelError(f"MuJoCo could not build or compile the world: {exc}") from exc
    for robot in robots:
        robot.bind(model)
    return spec, model


def model_xml(spec: mujoco.MjSpec) -> str:
    """Return the MJCF XML of a compiled ``spec``, to store next to a run's results."""
    return spec.to_xml()


def check_no_warnings(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Raise if MuJoCo raised any warning (bad qacc, full contact buffer, ...) so far.

    Args:
        model: the model ``data`` belongs to (its timestep is quoted).
        data: the simulation state; its warning counters are read, not reset.

    Raises:
        ModelError: naming each warning, how often it occurred and the time reached.
    """
    found = []
    for i in range(len(data.warning)):
        stat = data.warning[i]
        if stat.number > 0:
            name = mujoco.mjtWarning(i).name
            found.append(f"{name} x{stat.number} (last info {stat.lastinfo})")
    if found:
        raise ModelError(
            f"MuJoCo warnings by t={data.time:.4f} s (timestep {model.opt.timestep} s): "
            f"{', '.join(found)}; reduce the timestep, soften the motors or check the model"
        )


def _add_scenery(spec: mujoco.MjSpec, config: WorldConfig, *, floor: bool = True) -> None:
    """Add floor (unless ``floor`` is False), lights, camera, walls and obstacles."""
    world = spec.worldbody
    floor_material = ""
    if config.textures:
        spec.add_texture(
            name="skybox",
            type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
            rgb1=[0.55, 0.7, 0.9],
            rgb2=[0.05, 0.05, 0.1],
            width=256,
            height=256,
        )
        spec.add_texture(
            name="floor_checker",
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
            rgb1=[0.3, 0.35, 0.4],
            rgb2=[0.2, 0.25, 0.3],
            width=256,
            height=256,
        )
        material = spec.add_material(name="floor_grid", texrepeat=[1.0, 1.0], texuniform=True)
        material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_checker"
        floor_material = "floor_grid"

    # priority=1 makes the floor's friction and condim win in robot-floor contacts, so
    # the floor_* settings alone set the ground's grip whatever the robots' geoms say.
    if floor:
        _add_floor(world, config, floor_material)
    world.add_light(
        name="light_top",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[0.0, 0.0, 10.0],
        dir=[0.0, 0.0, -1.0],
        diffuse=[0.7, 0.7, 0.7],
        castshadow=True,
    )
    world.add_light(
        name="light_fill",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[5.0, -5.0, 8.0],
        dir=[-0.4, 0.4, -0.8],
        diffuse=[0.3, 0.3, 0.3],
        castshadow=False,
    )
    if config.tracking_camera:
        # In the world body, trackcom follows the centre of mass of everything that has
        # mass: the robots (walls and obstacles are static and massless).
        world.add_camera(
            name="track",
            mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
            # behind and above, looking down at about 35 degrees
            pos=[0.0, -0.814 * config.camera_distance, 0.581 * config.camera_distance],
            xyaxes=[1.0, 0.0, 0.0, 0.0, 0.6, 0.8],
        )
    if config.cage_half_size is not None:
        _add_cage(spec, config.cage_half_size, config.wall_height, config.wall_thickness)
    for obstacle in config.obstacles:
        world.add_geom(
            name=obstacle.name,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=list(obstacle.pos),
            size=list(obstacle.size),
            quat=[math.cos(obstacle.yaw / 2), 0.0, 0.0, math.sin(obstacle.yaw / 2)],
            rgba=list(_OBSTACLE_RGBA),
        )


def _add_cage(spec: mujoco.MjSpec, half: float, height: float, thickness: float) -> None:
    """Four box walls whose inner faces are at x, y = +-half; they overlap at the corners."""
    centre = half + thickness / 2
    along = half + thickness  # half-length, so the walls close the corners
    walls = {
        "wall_px": ([centre, 0.0], [thickness / 2, along]),
        "wall_nx": ([-centre, 0.0], [thickness / 2, along]),
        "wall_py": ([0.0, centre], [along, thickness / 2]),
        "wall_ny": ([0.0, -centre], [along, thickness / 2]),
    }
    for name, ((x, y), (sx, sy)) in walls.items():
        spec.worldbody.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[x, y, height / 2],
            size=[sx, sy, height / 2],
            rgba=list(_WALL_RGBA),
        )


def _add_floor(world: mujoco.MjsBody, config: WorldConfig, material: str) -> None:
    """The floor plane, named ``floor``."""
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[config.floor_half_size, config.floor_half_size, 0.1],
        friction=[
            config.floor_friction,
            config.floor_torsional_friction,
            config.floor_rolling_friction,
        ],
        condim=config.floor_condim,
        priority=1,
        solref=[config.floor_timeconst, 1.0],
        material=material,
        rgba=[1.0, 1.0, 1.0, 1.0] if config.textures else [0.3, 0.35, 0.4, 1.0],
    )
