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

The package: :mod:`.constants` (the settings' choices, the options and sizes kept from
the file), :mod:`.loading` (reading and compiling the file; its keyframe, root and moved
joints), :mod:`.sensors` (one channel and its scale), :mod:`.wiring` (``ModelConfig`` and
``inspect_model``: the motors and the sensors ``body.sensors`` picks), :mod:`.robot`
(``ModelFile``), :mod:`.describe` (``describe_wiring``, for ``list --model``) and
:mod:`.registration` (``ROBOT``, the scenario of a file, the rules' defaults).
"""

from homeokinesis.robots.model_file.constants import (
    CONTROL_INTERVAL,
    FLOOR_CHOICES,
    LYING_SECONDS,
    MODEL_OPTIONS,
    RUN_OPTIONS,
    SENSOR_CHOICES,
    SENSOR_FORMS,
    SIZE_FIELDS,
)
from homeokinesis.robots.model_file.describe import describe_wiring
from homeokinesis.robots.model_file.loading import file_sha256, load_spec
from homeokinesis.robots.model_file.registration import (
    MODEL_DEFAULTS,
    ROBOT,
    is_model_path,
    model_scenario,
)
from homeokinesis.robots.model_file.robot import ModelFile
from homeokinesis.robots.model_file.sensors import SensorChannel
from homeokinesis.robots.model_file.wiring import (
    JointInfo,
    ModelConfig,
    ModelInfo,
    Motor,
    inspect_model,
)

# private, at its old path for importers from before the split (its home is .wiring)
from homeokinesis.robots.model_file.wiring import _sensor_channels as _sensor_channels

__all__ = [
    "CONTROL_INTERVAL",
    "FLOOR_CHOICES",
    "LYING_SECONDS",
    "MODEL_DEFAULTS",
    "MODEL_OPTIONS",
    "ROBOT",
    "RUN_OPTIONS",
    "SENSOR_CHOICES",
    "SENSOR_FORMS",
    "SIZE_FIELDS",
    "JointInfo",
    "ModelConfig",
    "ModelFile",
    "ModelInfo",
    "Motor",
    "SensorChannel",
    "describe_wiring",
    "file_sha256",
    "inspect_model",
    "is_model_path",
    "load_spec",
    "model_scenario",
]
