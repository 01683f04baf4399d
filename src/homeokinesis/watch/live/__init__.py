"""A run in the Rerun viewer: streamed live from the loop, or replayed from its logs.

Needs the optional extra ``[live]`` (``rerun-sdk``), imported only by the functions
of this package (through :mod:`.sdk`): a run without a live view never imports it. The
Parquet logs stay the canonical record; a stream is a view of the same rows.

Entities, the same live and in replay, all on the sequence timeline ``step`` (control
steps); ``P`` is an agent's prefix:

- ``P/sensors/x{i}``, ``P/motors/y{i}``: every logged row, one scalar series each.
- ``P/stats/{name}``: the rule's stats (``E``, ``xi_norm``, ...), every logged row.
- ``P/params/{M}``: each matrix of the rule's ``params()`` (``C``, ``A``, ...) as a
  heat map (a 2-D tensor), one per :data:`MATRIX_EVERY` control steps.
- ``P/params/{v}``: each vector (``h``, ``b``, ...), one series per element (the
  entity's instances), every logged params row.
- ``contacts/P-Q``: contacts between two agents, every logged row.
- ``world/...``: the MuJoCo geoms (named by geom, ``/`` in a name nests), a shape each
  (capsule, box, sphere, ellipsoid, cylinder, plane, mesh; not height fields or SDFs),
  posed from the logged ``qpos`` through ``mj_kinematics`` on a scratch ``MjData``.

Everything is sent columnar, as Arrow record batches of many entities' columns
(``send_record_batch``, which Rerun splits into a chunk per entity): live, the rows
that the runner hands over every 1000 steps are kept and sent every
:data:`SEND_STEPS` steps or :data:`SEND_INTERVAL` s of wall clock, whichever comes
first; in replay, one log chunk file at a time. A send costs about 5 ms whatever its
length, then 2 to 3 us per step of the snake, so longer blocks cost the loop less
(benchmarks/bench_live.py). Decimated, live: the poses, :data:`LIVE_POSE_RATE` frames
per simulated second (every 10th step of the snake: mj_kinematics and its copies are
a third of the stream's cost per step; a replay has :data:`REPLAY_POSE_RATE`, smooth
at real time), and the heat maps, one per :data:`MATRIX_EVERY` steps (a tenth of the
params rows: a matrix changes slowly; the vectors keep every params row).

The parts: :mod:`.entities` (which column goes to which entity), :mod:`.bodies` (the
geoms in 3-D), :mod:`.batches` (Arrow record batches), :mod:`.viewer` (the viewer's
layout and camera, where a stream goes), :mod:`.stream` (the live stream of a running
run, :func:`attach_live`) and :mod:`.replay` (a run directory replayed, :func:`view_run`).
"""

from homeokinesis.watch.live.batches import Columns
from homeokinesis.watch.live.bodies import INFINITE_PLANE, VISIBLE_GROUPS, Bodies
from homeokinesis.watch.live.entities import MATRIX_DIMS, AgentColumns, Layout, column_layout
from homeokinesis.watch.live.replay import view_run
from homeokinesis.watch.live.stream import (
    LIVE_POSE_RATE,
    MATRIX_EVERY,
    REPLAY_POSE_RATE,
    SEND_INTERVAL,
    SEND_STEPS,
    LiveStream,
    Sender,
    attach_live,
)
from homeokinesis.watch.live.viewer import (
    GRPC_PORT,
    SERVER_MEMORY,
    WEB_PORT,
    connect_help,
    has_display,
)

__all__ = [
    "GRPC_PORT",
    "INFINITE_PLANE",
    "LIVE_POSE_RATE",
    "MATRIX_DIMS",
    "MATRIX_EVERY",
    "REPLAY_POSE_RATE",
    "SEND_INTERVAL",
    "SEND_STEPS",
    "SERVER_MEMORY",
    "VISIBLE_GROUPS",
    "WEB_PORT",
    "AgentColumns",
    "Bodies",
    "Columns",
    "Layout",
    "LiveStream",
    "Sender",
    "attach_live",
    "column_layout",
    "connect_help",
    "has_display",
    "view_run",
]
