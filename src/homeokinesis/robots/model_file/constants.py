"""The constants of a model file's body: the choices its settings take, the physics
options and sizes the run keeps from the file, and MuJoCo's enums as plain ints."""

from __future__ import annotations

import mujoco

from homeokinesis.robots.actuators import HINGE, JOINT_TRANSMISSIONS, SLIDE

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
