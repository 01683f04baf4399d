"""A run in the Rerun viewer: streamed live from the loop, or replayed from its logs.

Needs the optional extra ``[live]`` (``rerun-sdk``), imported only by the functions
here: a run without a live view never imports it. The Parquet logs stay the canonical
record; a stream is a view of the same rows.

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
"""

from __future__ import annotations

import itertools
import re
import sys
import time
import urllib.parse
import uuid
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from homeokinesis.errors import HomeokinesisError
from homeokinesis.worlds.base import sensor_names

if TYPE_CHECKING:
    from homeokinesis.run.runner import Simulation

#: pose frames of the bodies per simulated second, live (10 keeps the stream's cost
#: within 5 % of the snake's loop) and in replay (25: smooth playback at real time)
LIVE_POSE_RATE = 10.0
REPLAY_POSE_RATE = 25.0
#: control steps between two heat maps of a matrix (at least ``param_log_every``)
MATRIX_EVERY = 100
#: a live stream sends every SEND_STEPS control steps, or after SEND_INTERVAL s of wall
#: clock since its last send if sooner (each send has a fixed cost, about 0.2 ms per
#: entity, so fewer and longer blocks cost the loop less; the viewer lags by at most
#: about a second)
SEND_STEPS = 10_000
SEND_INTERVAL = 1.0
#: the ports of the gRPC server ("spawn" and "serve", Rerun's default) and of the web
#: viewer ("serve")
GRPC_PORT = 9876
WEB_PORT = 9090
#: what a "serve" keeps for viewers that connect late (Rerun drops the oldest beyond it);
#: a 200 000-step snake run is about 70 MB as a recording
SERVER_MEMORY = "2GiB"
#: the half-size of a plane that MuJoCo draws without end (size 0), m
INFINITE_PLANE = 50.0
#: MuJoCo's viewer shows geom groups 0-2 by default; higher groups are collision meshes
VISIBLE_GROUPS = 3
#: the row and column names of the heat maps of the rules' matrices (others: row, column)
MATRIX_DIMS = {
    "C": ("motor", "sensor"),
    "C_update": ("motor", "sensor"),
    "A": ("sensor", "motor"),
    "S": ("sensor", "sensor"),
}
_MODEL_EVENTS = ("add_obstacle", "move_obstacle", "remove_obstacle")


def _rerun() -> Any:
    """The rerun module, or an error saying how to install it."""
    try:
        import rerun
    except ImportError as exc:
        raise HomeokinesisError(
            f"the live view needs the rerun-sdk package ({exc}); install the extra: "
            "pip install 'homeokinesis[live]'"
        ) from exc
    return rerun


# ---- which columns go to which entity --------------------------------------------------
@dataclass(frozen=True)
class AgentColumns:
    """What the logs hold of one agent (meta.json ``agents`` or a live agent)."""

    prefix: str
    n_sensors: int
    n_motors: int
    observable_names: tuple[str, ...] = ()
    channel_names: tuple[str, ...] = ()  # the motors'
    sensor_names: tuple[str, ...] = ()


@dataclass
class Layout:
    """The entity of each logged column.

    Attributes:
        scalars: (entity path, signals column) of each scalar series.
        vectors: (entity path, params columns) of each vector of the rules' params.
        matrices: (entity path, params columns, (rows, cols), dim names) of each matrix.
        qpos: the signals columns ``qpos0..`` in order (empty: no 3-D bodies).
        names: entity path -> the series names shown in the viewer.
    """

    scalars: list[tuple[str, int]] = field(default_factory=list)
    vectors: list[tuple[str, np.ndarray]] = field(default_factory=list)
    matrices: list[tuple[str, np.ndarray, tuple[int, int], tuple[str, str]]] = field(
        default_factory=list
    )
    qpos: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    names: dict[str, list[str]] = field(default_factory=dict)


def column_layout(
    signal_columns: Sequence[str], param_columns: Sequence[str], agents: Sequence[AgentColumns]
) -> Layout:
    """Map the logs' columns (docs/run-directory.md) to the stream's entities.

    The observables are left out: the derived ones (e.g. the snake's centre) are only
    computed when a chunk is written, after the live view has seen its rows.
    """
    out = Layout()
    index = {c: k for k, c in enumerate(signal_columns)}
    for a in agents:
        p = a.prefix
        for kind, letter, n, names in (
            ("sensors", "x", a.n_sensors, a.sensor_names),
            ("motors", "y", a.n_motors, a.channel_names),
        ):
            for i in range(n):
                path = f"{p}/{kind}/{letter}{i}"
                out.scalars.append((path, index[f"{p}/{letter}{i}"]))
                if len(names) == n:
                    out.names[path] = [f"{letter}{i} {names[i]}"]
        own = {f"{p}/x{i}" for i in range(a.n_sensors)} | {f"{p}/y{i}" for i in range(a.n_motors)}
        own |= {f"{p}/{o}" for o in a.observable_names}
        for c in signal_columns:
            if c.startswith(f"{p}/") and c not in own:
                out.scalars.append((f"{p}/stats/{_part(c[len(p) + 1 :])}", index[c]))
    for c in signal_columns:
        if c.startswith("contacts/"):
            out.scalars.append((f"contacts/{_part(c[len('contacts/') :])}", index[c]))
    out.qpos = np.array(
        [index[c] for c in sorted((c for c in index if re.fullmatch(r"qpos\d+", c)), key=_num)],
        dtype=np.int64,
    )
    for a in agents:
        _param_layout(out, a.prefix, param_columns)
    return out


def _param_layout(out: Layout, prefix: str, param_columns: Sequence[str]) -> None:
    """The vectors ``{name}{i}`` and matrices ``{name}{i}_{j}`` of one agent's params."""
    groups: dict[str, list[tuple[int, tuple[int, ...]]]] = {}
    for k, c in enumerate(param_columns):
        if not c.startswith(f"{prefix}/"):
            continue
        rest = c[len(prefix) + 1 :]
        m = re.fullmatch(r"(.+?)(\d+)_(\d+)", rest) or re.fullmatch(r"(.+?)(\d+)", rest)
        if m is None:
            continue
        groups.setdefault(m.group(1), []).append((k, tuple(int(g) for g in m.groups()[1:])))
    for name, cols in groups.items():
        idx = np.array([k for k, _ in cols], dtype=np.int64)
        path = f"{prefix}/params/{_part(name)}"
        if len(cols[0][1]) == 1:
            out.vectors.append((path, idx))
            out.names[path] = [f"{name}{i}" for (_, (i,)) in cols]
        else:
            rows = 1 + max(i for _, (i, _j) in cols)
            ncols = 1 + max(j for _, (_i, j) in cols)
            expected = [(i, j) for i in range(rows) for j in range(ncols)]
            if [ij for _, ij in cols] != expected:
                raise HomeokinesisError(
                    f"params columns of {prefix}/{name} are not a whole matrix in row order"
                )
            dims = MATRIX_DIMS.get(name, ("row", "column"))
            out.matrices.append((path, idx, (rows, ncols), dims))


def _num(column: str) -> int:
    return int(re.search(r"\d+$", column).group())


def _part(name: str) -> str:
    """A name as entity path parts: ``/`` nests, anything else is escaped."""
    return "/".join(_escape(p) for p in name.split("/") if p)


def _escape(part: str) -> str:
    return _rerun().escape_entity_path_part(part)


# ---- the bodies in 3-D -----------------------------------------------------------------
class Bodies:
    """The geoms of a MuJoCo model as Rerun shapes, posed from logged ``qpos`` rows.

    Geoms of moving bodies get a static shape and a pose per logged row sent; geoms fixed
    to the world (floor, obstacles) get shape and pose on the timeline, sent again when
    the model changes (obstacle events: moved, added, removed).

    Args:
        model: the world (only read).
        model_event_steps: control steps at which scripted events change the model.
    """

    def __init__(self, model: mujoco.MjModel, model_event_steps: Sequence[int] = ()) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.event_steps = np.array(sorted(model_event_steps), dtype=np.int64)
        shown = [
            g
            for g in range(model.ngeom)
            if model.geom_group[g] < VISIBLE_GROUPS and model.geom_type[g] in _SHAPES
        ]
        self.paths = _geom_paths(model, shown)
        body = model.geom_bodyid
        fixed = model.body_weldid[body] == 0
        fixed &= model.body_mocapid[model.body_rootid[body]] < 0
        self.moving = np.array([g for g in shown if not fixed[g]], dtype=np.int64)
        self.fixed = np.array([g for g in shown if fixed[g]], dtype=np.int64)
        self._sent: np.ndarray | None = None  # the fixed geoms' state last sent
        self._last_step: int | None = None

    def log_static(self, rec: Any, step: int) -> None:
        """The coordinate frame, the moving geoms' shapes, the fixed geoms at ``step``."""
        rr = _rerun()
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for g in self.moving:
            rec.log(self.paths[g], _shape(rr, self.model, g), static=True)
        self._last_step = step - 1
        self.update_fixed(rec, step, step)

    def update_fixed(self, rec: Any, first: int, last: int) -> None:
        """Send the fixed geoms that changed since the last call, at the step of the last
        model event in [first, last] (else at ``first``)."""
        rr = _rerun()
        m = self.model
        lo = self._last_step + 1 if self._last_step is not None else first
        self._last_step = last
        f = self.fixed
        state = np.concatenate((m.geom_pos[f], m.geom_quat[f], m.geom_size[f], _rgba(m, f)), axis=1)
        before = self._sent
        self._sent = state
        changed = np.ones(len(f), bool) if before is None else np.any(state != before, axis=1)
        if not changed.any():
            return
        events = self.event_steps[(self.event_steps >= lo) & (self.event_steps <= last)]
        rec.set_time("step", sequence=int(events[-1]) if len(events) else first)
        mujoco.mj_kinematics(m, self.data)  # fixed bodies: their poses whatever qpos is
        quat = _xyzw(_quat_mul(self.data.xquat[m.geom_bodyid[f]], m.geom_quat[f]))
        for k in np.flatnonzero(changed):
            g, path = f[k], self.paths[f[k]]
            if state[k, -1] > 0:
                rec.log(path, _shape(rr, m, g))
                rec.log(
                    path, rr.Transform3D(translation=self.data.geom_xpos[g], quaternion=quat[k])
                )
            elif before is not None and before[k, -1] > 0:  # hidden now (alpha 0)
                rec.log(path, rr.Clear(recursive=False))

    def poses(
        self, qpos: np.ndarray, mocap: mujoco.MjData | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The moving geoms' world poses from ``qpos`` (n, nq) rows.

        Args:
            mocap: an ``MjData`` whose mocap bodies' poses are used (live: the current).

        Returns:
            Positions (n, n_moving, 3), m, and quaternions (n, n_moving, 4) as Rerun's
            (x, y, z, w), both float32.
        """
        m, d = self.model, self.data
        if mocap is not None and m.nmocap:
            d.mocap_pos[:] = mocap.mocap_pos
            d.mocap_quat[:] = mocap.mocap_quat
        n, g = len(qpos), self.moving
        pos = np.empty((n, m.ngeom, 3))
        xquat = np.empty((n, m.nbody, 4))
        # whole-array copies: a third of the time of copying the moving geoms' rows
        kinematics, q, geom_xpos, body_xquat = mujoco.mj_kinematics, d.qpos, d.geom_xpos, d.xquat
        for k in range(n):
            q[:] = qpos[k]
            kinematics(m, d)
            pos[k] = geom_xpos
            xquat[k] = body_xquat
        quat = _xyzw(_quat_mul(xquat[:, m.geom_bodyid[g]], m.geom_quat[g][None]))
        return pos[:, g].astype(np.float32), quat


def _geom_paths(model: mujoco.MjModel, geoms: Sequence[int]) -> dict[int, str]:
    """Entity path of each geom: ``world/`` + its name (``/`` nests), unique, and no
    path inside another (Rerun would compose their poses); else ``world/geom{g}``."""
    paths = {g: f"world/{_part(model.geom(g).name)}" if model.geom(g).name else "" for g in geoms}
    counts = Counter(p for p in paths.values() if p)
    inner = {"/".join(p.split("/")[:k]) for p in counts for k in range(2, p.count("/") + 1)}
    return {
        g: p if p and counts[p] == 1 and p not in inner else f"world/geom{g}"
        for g, p in paths.items()
    }


def _rgba(model: mujoco.MjModel, geoms: np.ndarray) -> np.ndarray:
    """Geoms' colours (n, 4): their material's where they have one, as MuJoCo draws it,
    with the geom's alpha where lower (a hidden obstacle's alpha is 0)."""
    rgba = model.geom_rgba[geoms].copy()
    mat = model.geom_matid[geoms]
    rgba[mat >= 0] = model.mat_rgba[mat[mat >= 0]]
    rgba[:, 3] = np.minimum(rgba[:, 3], model.geom_rgba[geoms, 3])
    return rgba


def _color(model: mujoco.MjModel, g: int) -> np.ndarray:
    """A geom's colour as RGBA bytes; a textured material's (a floor's checker, which
    Rerun's shapes cannot show) times its texture's mean colour."""
    rgba = _rgba(model, np.array([g]))[0]
    mat = model.geom_matid[g]
    tex = model.mat_texid[mat, mujoco.mjtTextureRole.mjTEXROLE_RGB] if mat >= 0 else -1
    if tex >= 0:
        a, c = model.tex_adr[tex], model.tex_nchannel[tex]
        pixels = model.tex_data[a : a + model.tex_width[tex] * model.tex_height[tex] * c]
        rgba[:3] *= pixels.reshape(-1, c)[:, :3].mean(axis=0) / 255.0
    return np.round(np.clip(rgba, 0, 1) * 255).astype(np.uint8)


def _shape(rr: Any, model: mujoco.MjModel, g: int) -> Any:
    """The Rerun archetype of geom ``g`` in its own frame (MuJoCo's sizes are halves)."""
    t, size, color = model.geom_type[g], model.geom_size[g], _color(model, g)
    solid = rr.components.FillMode.Solid
    G = mujoco.mjtGeom
    if t == G.mjGEOM_PLANE:
        half = [s if s > 0 else INFINITE_PLANE for s in size[:2]]
        thin = 1e-3
        return rr.Boxes3D(
            half_sizes=[[half[0], half[1], thin]],
            centers=[[0, 0, -thin]],
            colors=[color],
            fill_mode=solid,
        )
    if t == G.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=[color], fill_mode=solid)
    if t == G.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=[color], fill_mode=solid)
    if t == G.mjGEOM_CAPSULE:
        return rr.Capsules3D(
            lengths=[2 * size[1]],
            radii=[size[0]],
            translations=[[0, 0, -size[1]]],  # Rerun's capsule starts at its origin
            colors=[color],
            fill_mode=solid,
        )
    if t == G.mjGEOM_CYLINDER:
        return rr.Cylinders3D(
            lengths=[2 * size[1]], radii=[size[0]], colors=[color], fill_mode=solid
        )
    if t == G.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=[color], fill_mode=solid)
    mesh = model.geom_dataid[g]  # a mesh: its vertices are in the geom's frame
    v0, nv = model.mesh_vertadr[mesh], model.mesh_vertnum[mesh]
    f0, nf = model.mesh_faceadr[mesh], model.mesh_facenum[mesh]
    return rr.Mesh3D(
        vertex_positions=model.mesh_vert[v0 : v0 + nv],
        triangle_indices=model.mesh_face[f0 : f0 + nf],
        albedo_factor=color,
    )


_SHAPES = {
    int(t)
    for t in (
        mujoco.mjtGeom.mjGEOM_PLANE,
        mujoco.mjtGeom.mjGEOM_SPHERE,
        mujoco.mjtGeom.mjGEOM_CAPSULE,
        mujoco.mjtGeom.mjGEOM_ELLIPSOID,
        mujoco.mjtGeom.mjGEOM_CYLINDER,
        mujoco.mjtGeom.mjGEOM_BOX,
        mujoco.mjtGeom.mjGEOM_MESH,
    )
}


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products a b of quaternions (..., 4), (w, x, y, z) as MuJoCo writes them."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


def _xyzw(q: np.ndarray) -> np.ndarray:
    """(w, x, y, z) quaternions as Rerun's (x, y, z, w), float32."""
    return np.ascontiguousarray(np.roll(q, -1, axis=-1), dtype=np.float32)


# ---- record batches -------------------------------------------------------------------
class Columns:
    """Arrow record batches of many entities' components on the ``step`` timeline.

    One ``send_record_batch`` call sends every entity's column of a block (Rerun splits
    it into one chunk per entity); one ``send_columns`` call per entity costs about
    0.25 ms each, which is more than the loop can spare per block.

    Args:
        rr: the rerun module.
    """

    def __init__(self, rr: Any) -> None:
        import pyarrow as pa

        self.rr, self.pa = rr, pa
        self.index = pa.field(
            "step", pa.int64(), metadata={b"rerun:kind": b"index", b"rerun:index_name": b"step"}
        )
        self.types = {
            "scalar": pa.float64(),
            "scalars": pa.list_(pa.float64()),
            "translation": rr.components.Translation3DBatch([[0, 0, 0]]).as_arrow_array().type,
            "quaternion": rr.components.RotationQuatBatch([[0, 0, 0, 1]]).as_arrow_array().type,
            "tensor": rr.components.TensorDataBatch._ARROW_DATATYPE,
        }
        self.descriptors = {
            "scalar": rr.Scalars.descriptor_scalars(),
            "scalars": rr.Scalars.descriptor_scalars(),
            "translation": rr.Transform3D.descriptor_translation(),
            "quaternion": rr.Transform3D.descriptor_quaternion(),
            "tensor": rr.Tensor.descriptor_data(),
        }
        self._empty_buffers = [
            pa.array([], f.type) for f in self.types["tensor"].field("buffer").type
        ]

    def schema(self, columns: Sequence[tuple[str, str]]) -> Any:
        """The schema of a batch of (entity path, kind) columns, kind one of
        scalar, scalars (several instances a row), translation, quaternion, tensor."""
        fields = [self.index]
        for path, kind in columns:
            d = self.descriptors[kind]
            meta = {
                b"rerun:kind": b"data",
                b"rerun:entity_path": f"/{path}".encode(),
                b"rerun:archetype": d.archetype.encode(),
                b"rerun:component": d.component.encode(),
                b"rerun:component_type": d.component_type.encode(),
            }
            fields.append(self.pa.field(f"/{path}:{d.component}", self.types[kind], metadata=meta))
        return self.pa.schema(fields)

    def send(self, rec: Any, schema: Any, steps: np.ndarray, arrays: Sequence[Any]) -> None:
        """Send one batch: ``steps`` (n,) and an Arrow array (n,) per schema column."""
        pa = self.pa
        batch = pa.RecordBatch.from_arrays([pa.array(steps, pa.int64()), *arrays], schema=schema)
        self.rr.send_record_batch(batch, recording=rec)

    def vectors(self, values: np.ndarray) -> Any:
        """Rows of instances (n, k) as a list array: k scalars a row."""
        pa = self.pa
        n, k = values.shape
        offsets = pa.array(np.arange(0, n * k + 1, k, dtype=np.int32))
        flat = pa.array(np.ascontiguousarray(values, dtype=np.float64).reshape(-1))
        return pa.ListArray.from_arrays(offsets, flat, type=self.types["scalars"])

    def fixed(self, values: np.ndarray, kind: str) -> Any:
        """Rows of 3- or 4-vectors (..., k) as Rerun's fixed-size lists of float32."""
        pa = self.pa
        flat = pa.array(np.ascontiguousarray(values, dtype=np.float32).reshape(-1))
        return pa.FixedSizeListArray.from_arrays(flat, type=self.types[kind])

    def tensors(self, mats: np.ndarray, dims: tuple[str, str]) -> Any:
        """2-D tensors (n, rows, cols) as one ``TensorData`` array.

        Rerun's ``Tensor.columns`` takes one tensor only, and converting one at a time
        costs about 0.3 ms a matrix; this builds all n at once (its layout is checked
        against Rerun's own conversion in the tests).
        """
        pa = self.pa
        n, r, c = mats.shape
        t = self.types["tensor"]
        two = pa.array(np.arange(0, 2 * n + 1, 2, dtype=np.int32))
        shape = pa.ListArray.from_arrays(
            two,
            pa.array(np.tile(np.array([r, c], dtype=np.uint64), n)),
            type=t.field("shape").type,
        )
        names = pa.ListArray.from_arrays(
            two, pa.array(list(dims) * n, pa.string()), type=t.field("names").type
        )
        union = t.field("buffer").type
        offsets = pa.array(np.arange(0, n * r * c + 1, r * c, dtype=np.int32))
        values = pa.array(np.ascontiguousarray(mats, dtype=np.float64).reshape(-1))
        f64 = [f.name for f in union].index("F64")
        children = list(self._empty_buffers)
        children[f64] = pa.ListArray.from_arrays(offsets, values, type=union[f64].type)
        code = union.type_codes[f64]
        buffer = pa.UnionArray.from_buffers(
            union,
            n,
            [
                None,
                pa.py_buffer(np.full(n, code, dtype=np.int8)),
                pa.py_buffer(np.arange(n, dtype=np.int32)),
            ],
            children=children,
        )
        return pa.StructArray.from_arrays([shape, names, buffer], fields=list(t))


# ---- the stream ------------------------------------------------------------------------
class Sender:
    """Sends blocks of logged rows to a Rerun recording, columnar.

    Args:
        rec: the ``rerun.RecordingStream``.
        layout: which column goes to which entity.
        bodies: the geoms (None: no 3-D view, e.g. a world without MuJoCo).
        pose_every: control steps between two poses sent (a multiple of ``log_every``).
        matrix_every: control steps between two heat maps (a multiple of
            ``param_log_every``).
    """

    def __init__(
        self,
        rec: Any,
        layout: Layout,
        bodies: Bodies | None,
        *,
        pose_every: int,
        matrix_every: int,
    ) -> None:
        self.rec, self.layout, self.bodies = rec, layout, bodies
        self.pose_every, self.matrix_every = pose_every, matrix_every
        self.rr = _rerun()
        self.columns = c = Columns(self.rr)
        self.rows = 0
        self._scalars = c.schema([(path, "scalar") for path, _ in layout.scalars])
        self._scalar_cols = np.array([col for _, col in layout.scalars], dtype=np.int64)
        self._vectors = c.schema([(path, "scalars") for path, _ in layout.vectors])
        self._matrices = c.schema([(path, "tensor") for path, *_ in layout.matrices])
        moving = [] if bodies is None else [bodies.paths[g] for g in bodies.moving]
        self._poses = c.schema(
            [(path, kind) for path in moving for kind in ("translation", "quaternion")]
        )

    def log_static(self, step: int) -> None:
        """Series names and the bodies' shapes, once before the first block."""
        rr = self.rr
        for path, names in self.layout.names.items():
            self.rec.log(path, rr.SeriesLines(names=names), static=True)
        if self.bodies is not None:
            self.bodies.log_static(self.rec, step)

    def send_signals(self, rows: np.ndarray, *, mocap: mujoco.MjData | None = None) -> None:
        """Send signals rows (n, n_columns): the series, and the bodies' poses."""
        if not len(rows):
            return
        c, pa = self.columns, self.columns.pa
        steps = rows[:, 0].astype(np.int64)
        n = len(rows)
        if len(self._scalar_cols):
            flat = pa.array(np.ascontiguousarray(rows[:, self._scalar_cols].T).reshape(-1))
            arrays = [flat.slice(k * n, n) for k in range(len(self._scalar_cols))]
            c.send(self.rec, self._scalars, steps, arrays)
        self.rows += len(rows)
        bodies = self.bodies
        if bodies is None or not len(self.layout.qpos):
            return
        keep = steps % self.pose_every == 0
        if not len(bodies.moving) or not keep.any():
            return
        pos, quat = bodies.poses(rows[np.ix_(keep, self.layout.qpos)], mocap)
        translations = c.fixed(pos.transpose(1, 0, 2), "translation")
        quaternions = c.fixed(quat.transpose(1, 0, 2), "quaternion")
        arrays = []
        n = len(pos)
        for k in range(len(bodies.moving)):
            arrays += [translations.slice(k * n, n), quaternions.slice(k * n, n)]
        c.send(self.rec, self._poses, steps[keep], arrays)

    def update_scenery(self, first: int, last: int) -> None:
        """Send the fixed geoms that the model events up to step ``last`` changed."""
        if self.bodies is not None and len(self.layout.qpos):
            self.bodies.update_fixed(self.rec, first, last)

    def send_params(self, rows: np.ndarray) -> None:
        """Send params rows (n, n_param_columns): vectors every row, matrices decimated."""
        if not len(rows):
            return
        c = self.columns
        steps = rows[:, 0].astype(np.int64)
        if self.layout.vectors:
            arrays = [c.vectors(rows[:, cols]) for _, cols in self.layout.vectors]
            c.send(self.rec, self._vectors, steps, arrays)
        keep = steps % self.matrix_every == 0
        if not keep.any() or not self.layout.matrices:
            return
        arrays = [
            c.tensors(rows[np.ix_(keep, cols)].reshape(-1, *shape), dims)
            for _, cols, shape, dims in self.layout.matrices
        ]
        c.send(self.rec, self._matrices, steps[keep], arrays)


def _every(every: int, base: int) -> int:
    """``every`` rounded up to a multiple of ``base`` (at least ``base``)."""
    return max(base, -(-every // base) * base)


def _blueprint(
    layout: Layout, prefixes: Sequence[str], eye: Any | None, steps_per_second: float
) -> Any:
    """The viewer's layout: the bodies in 3-D beside each agent's series and heat maps,
    played back in real time.

    Args:
        eye: the 3-D view's camera (``EyeControls3D``); None: no bodies, no 3-D view.
        steps_per_second: control steps per simulated second.
    """
    import rerun.blueprint as rrb

    panes = []
    for p in prefixes:
        series = [
            rrb.TimeSeriesView(origin=f"{p}/sensors", name=f"{p} sensors x"),
            rrb.TimeSeriesView(origin=f"{p}/motors", name=f"{p} motors y"),
            rrb.TimeSeriesView(origin=f"{p}/stats", name=f"{p} stats"),
        ]
        maps = [
            rrb.TensorView(origin=path, name=path.rsplit("/", 1)[-1])
            for path, _, _, _ in layout.matrices
            if path.startswith(f"{p}/")
        ]
        panes.append(
            rrb.Vertical(*series, rrb.Horizontal(*maps)) if maps else rrb.Vertical(*series)
        )
    if any(path.startswith("contacts/") for path, _ in layout.scalars):
        panes.append(rrb.TimeSeriesView(origin="contacts", name="contacts between agents"))
    right = panes[0] if len(panes) == 1 else rrb.Tabs(*panes)
    time = rrb.TimePanel(state="collapsed", timeline="step", fps=steps_per_second)
    if eye is None:
        return rrb.Blueprint(right, time, collapse_panels=True)
    bodies = rrb.Spatial3DView(origin="world", name="bodies", eye_controls=eye)
    return rrb.Blueprint(rrb.Horizontal(bodies, right), time, collapse_panels=True)


def _eye(cfg: Any, world: Any, bodies: Bodies, prefix: str | None) -> Any:
    """A camera on the first agent (its middle geom) at the start, from the run's camera
    distance, elevation and azimuth (MuJoCo's convention, as the videos use). It does
    not follow (Rerun's tracking zooms onto the one geom): double-click a body to."""
    import rerun.blueprint as rrb

    own = [g for g in bodies.moving if prefix and bodies.paths[g].startswith(f"world/{prefix}/")]
    geoms = own or list(bodies.moving)
    if not geoms:
        return rrb.EyeControls3D()
    g = geoms[len(geoms) // 2]
    scenery = getattr(cfg, "world", None)
    distance = float(getattr(scenery, "camera_distance", 3.0))
    el = np.radians(float(getattr(scenery, "camera_elevation", -30.0)))
    az = np.radians(float(getattr(scenery, "camera_azimuth", 90.0)))
    forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    data = getattr(world, "data", None)
    if data is None:
        data = bodies.data
        mujoco.mj_kinematics(bodies.model, data)
    target = np.array(data.geom_xpos[g])
    return rrb.EyeControls3D(
        position=target - distance * forward,
        look_target=target,
        eye_up=[0.0, 0.0, 1.0],
    )


class LiveStream:
    """A run's rows on their way to Rerun (made by :func:`attach_live` or :func:`view_run`).

    Attributes:
        target: "spawn", "serve" or the recording file's path.
        url: the gRPC address of the stream ("serve"), else None.
        sender: what sends the rows.
    """

    def __init__(
        self,
        rec: Any,
        sender: Sender,
        target: str,
        url: str | None = None,
        *,
        mocap: mujoco.MjData | None = None,
        send_steps: int = SEND_STEPS,
        send_interval: float = SEND_INTERVAL,
    ) -> None:
        self.rec, self.sender, self.target, self.url = rec, sender, target, url
        self.mocap = mocap  # live: the poses of mocap bodies are taken from here
        self.send_steps, self.send_interval = send_steps, send_interval
        self.closed = False
        self._signals: list[np.ndarray] = []
        self._params: list[np.ndarray] = []
        self._kept_from: int | None = None  # the first step kept
        self._sent_at = time.perf_counter()

    def __call__(self, signal_rows: np.ndarray, param_rows: np.ndarray) -> None:
        """The runner's listener: keep a copy of the new rows; send them once they span
        ``send_steps`` steps or ``send_interval`` s (wall clock) have passed since the
        last send; scenery changes (obstacle events) are sent at once."""
        span = 0
        if len(signal_rows):
            first, last = int(signal_rows[0, 0]), int(signal_rows[-1, 0])
            self.sender.update_scenery(first, last)
            self._signals.append(np.array(signal_rows))
            self._kept_from = first if self._kept_from is None else self._kept_from
            span = last + 1 - self._kept_from
        if len(param_rows):
            self._params.append(np.array(param_rows))
        waited = time.perf_counter() - self._sent_at
        if span >= self.send_steps or waited >= self.send_interval:
            self.send()

    def send(self) -> None:
        """Send the kept rows now."""
        if self._signals:
            self.sender.send_signals(np.concatenate(self._signals), mocap=self.mocap)
        if self._params:
            self.sender.send_params(np.concatenate(self._params))
        self._signals, self._params = [], []
        self._kept_from = None
        self._sent_at = time.perf_counter()

    def close(self) -> None:
        """Send what is kept and flush; a recording file is complete afterwards.

        Idempotent; call after the run (the runner hands the last rows to the listener
        as it writes its last chunk)."""
        if self.closed:
            return
        self.send()
        self.closed = True
        self.rec.flush()
        if self.target not in ("spawn", "serve"):
            self.rec.disconnect()  # closes the file, with its footer

    def hold(self) -> None:
        """With "serve", keep serving (the data stays with the server) until Ctrl-C."""
        if self.target != "serve":
            return
        print("the run is over; still serving it: Ctrl-C to stop", file=sys.stderr)
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            pass


def _open(
    rr: Any, target: str, name: str, blueprint: Any, ports: tuple[int, int]
) -> tuple[Any, str | None]:
    """A recording stream sending to ``target``; the gRPC url where it serves.

    Args:
        ports: the gRPC and web viewer ports ("spawn" uses the first, "serve" both).
    """
    rec = rr.RecordingStream("homeokinesis", recording_id=str(uuid.uuid4()))
    url = None
    if target == "spawn":
        if not has_display():
            raise HomeokinesisError(
                "--live spawns the Rerun viewer, which needs a display (DISPLAY or "
                "WAYLAND_DISPLAY is not set); use `--live serve` to watch from a browser "
                "or another machine, or `--live FILE.rrd` to write a recording"
            )
        try:
            rr.spawn(
                port=ports[0],
                default_blueprint=blueprint,
                recording=rec,
                executable_path=_viewer(),
            )
        except RuntimeError as exc:
            raise HomeokinesisError(f"cannot start the Rerun viewer: {exc}") from exc
    elif target == "serve":
        try:
            url = rec.serve_grpc(
                grpc_port=ports[0],
                default_blueprint=blueprint,
                server_memory_limit=SERVER_MEMORY,
            )
            rr.serve_web_viewer(web_port=ports[1], open_browser=False, connect_to=url)
        except RuntimeError as exc:
            raise HomeokinesisError(
                f"cannot serve the live view on ports {ports[0]} (gRPC) and {ports[1]} (web): "
                f"{exc}; is another one serving? Stop it, or write a recording with "
                "--live FILE.rrd"
            ) from exc
        print(connect_help(url, ports[1]), file=sys.stderr)
    elif target.endswith(".rrd"):
        path = Path(target)
        path.parent.mkdir(parents=True, exist_ok=True)
        rec.save(path, default_blueprint=blueprint)
    else:
        raise HomeokinesisError(
            f"live target {target!r}: expected 'spawn', 'serve' or a file name ending in .rrd"
        )
    rec.send_recording_name(name)
    return rec, url


def _viewer() -> str | None:
    """The ``rerun`` viewer that rerun-sdk installed beside this Python (a virtual
    environment's bin/, on PATH or not); None: let Rerun search PATH."""
    import shutil

    beside = Path(sys.executable).parent / ("rerun.exe" if sys.platform == "win32" else "rerun")
    return str(beside) if beside.is_file() else shutil.which("rerun")


def connect_help(url: str, web_port: int) -> str:
    """How to watch a served stream: in a browser, with the native viewer, from afar."""
    parts = urllib.parse.urlsplit(url.replace("rerun+http", "http", 1))
    port = parts.port or 9876
    local = f"rerun+http://localhost:{port}{parts.path}"
    web = f"http://localhost:{web_port}/?url={urllib.parse.quote(local, safe='')}"
    return (
        "serving the run to Rerun viewers:\n"
        f"  in a browser:       {web}\n"
        f"  the native viewer:  rerun --connect {local}\n"
        f"  from another machine: ssh -L {web_port}:localhost:{web_port} -L {port}:localhost:"
        f"{port} THIS-HOST, then either of the above there"
    )


def has_display() -> bool:
    """Whether a viewer window can open here."""
    import os

    return sys.platform in ("darwin", "win32") or bool(
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    )


def attach_live(
    sim: Simulation,
    target: str,
    *,
    pose_rate: float = LIVE_POSE_RATE,
    matrix_every: int = MATRIX_EVERY,
    ports: tuple[int, int] = (GRPC_PORT, WEB_PORT),
) -> LiveStream:
    """Stream a simulation's logged rows to Rerun while it runs.

    Appends a listener to ``sim.listeners`` (so call it before :meth:`Simulation.run`);
    the runner hands it the new rows every 1000 control steps, and it sends what it
    kept every :data:`SEND_STEPS` steps or :data:`SEND_INTERVAL` s, columnar, with the
    bodies' poses.

    Args:
        sim: a simulation that logs (made with a run directory).
        target: "spawn" (a viewer window; needs a display), "serve" (a gRPC server and a
            web viewer; how to connect is printed to stderr) or a path ending in ``.rrd``.
        pose_rate: pose frames of the bodies per simulated second.
        matrix_every: control steps between two heat maps of a matrix.
        ports: the gRPC and web viewer ports ("spawn" uses the first, "serve" both).

    Returns:
        The stream; call its :meth:`LiveStream.close` when the run is over (and with
        "serve", :meth:`LiveStream.hold` to keep serving it).

    Raises:
        HomeokinesisError: rerun-sdk is missing, "spawn" without a display, "serve" on
            ports in use, or an unknown target.
    """
    if sim.run_dir is None:
        raise HomeokinesisError(
            "a live view streams the logged rows: make the Simulation with a run directory"
        )
    agents = [
        AgentColumns(
            prefix=a.prefix,
            n_sensors=a.robot.n_sensors,
            n_motors=a.robot.n_motors,
            observable_names=tuple(a.robot.observable_names),
            channel_names=tuple(getattr(a.robot, "joint_names", ())),
            sensor_names=sensor_names(a.robot),
        )
        for a in sim.agents
    ]
    layout = column_layout(sim.signal_columns, sim.param_columns, agents)
    name = sim.run_dir.name
    stream = _stream(
        sim.cfg, sim.world, layout, agents, target, name, pose_rate, matrix_every, ports
    )
    stream.sender.log_static(sim.step)
    bodies = stream.sender.bodies
    if bodies is not None and bodies.model.nmocap:
        stream.mocap = sim.world.data
    sim.listeners.append(stream)
    return stream


def _stream(
    cfg: Any,
    world: Any,
    layout: Layout,
    agents: Sequence[AgentColumns],
    target: str,
    name: str,
    pose_rate: float,
    matrix_every: int,
    ports: tuple[int, int],
) -> LiveStream:
    """The stream of a run with this config, world and layout, opened to ``target``."""
    rr = _rerun()
    model = getattr(world, "model", None)  # MuJoCo worlds: the geoms in 3-D
    bodies = (
        Bodies(model, [e.step for e in cfg.events if e.kind in _MODEL_EVENTS])
        if isinstance(model, mujoco.MjModel) and len(layout.qpos) == model.nq
        else None
    )
    prefixes = [a.prefix for a in agents]
    first = prefixes[0] if prefixes else None
    eye = _eye(cfg, world, bodies, first) if bodies is not None else None
    blueprint = _blueprint(layout, prefixes, eye, 1.0 / cfg.control_interval)
    rec, url = _open(rr, target, name, blueprint, ports)
    sender = Sender(
        rec,
        layout,
        bodies,
        pose_every=_every(round(1.0 / (pose_rate * cfg.control_interval)), cfg.log_every),
        matrix_every=_every(matrix_every, cfg.param_log_every),
    )
    return LiveStream(rec, sender, target, url)


def view_run(
    run_dir: str | Path,
    target: str | None = None,
    *,
    pose_rate: float = REPLAY_POSE_RATE,
    matrix_every: int = MATRIX_EVERY,
    ports: tuple[int, int] = (GRPC_PORT, WEB_PORT),
    wait: bool = True,
) -> Path | None:
    """Replay a finished (or interrupted) run directory into Rerun from its Parquet logs.

    The same entities as :func:`attach_live`, sent columnar one log chunk at a time
    (bounded memory); the model is rebuilt from the run's config, and its obstacle
    events are replayed at their steps.

    Args:
        run_dir: the run directory.
        target: "spawn", "serve" or a ``.rrd`` path; default ``run_dir/run.rrd``.
        pose_rate, matrix_every, ports: as for :func:`attach_live`.
        wait: with "serve", keep serving until Ctrl-C.

    Returns:
        The recording's path (a file target), else None.
    """

    from homeokinesis.run.config import read_config
    from homeokinesis.run.runner import Simulation
    from homeokinesis.storage.reading import chunk_files, has_stream, read_chunk, read_meta

    run_dir = Path(run_dir)
    target = str(run_dir / "run.rrd") if target is None else str(target)
    meta = read_meta(run_dir)
    cfg = read_config(run_dir)
    agents = [
        AgentColumns(
            prefix=a["prefix"],
            n_sensors=int(a["n_sensors"]),
            n_motors=int(a["n_motors"]),
            observable_names=tuple(a.get("observable_names", ())),
            channel_names=tuple(a.get("channel_names", ())),
            sensor_names=tuple(a.get("sensor_names", ())),  # none in runs before 2026-12
        )
        for a in meta.get("agents", [])
    ]
    signal_columns, param_columns = meta["signal_columns"], meta["param_columns"]
    layout = column_layout(signal_columns, param_columns, agents)
    world = Simulation(cfg, None).world
    stream = _stream(
        cfg, world, layout, agents, target, run_dir.name, pose_rate, matrix_every, ports
    )
    sender = stream.sender
    events = sorted((e for e in cfg.events if e.kind in _MODEL_EVENTS), key=lambda e: e.step)
    wanted = sorted({0, *(c for _, c in layout.scalars), *layout.qpos.tolist()})
    started = False
    for path in chunk_files(run_dir, "signals"):
        table = read_chunk(path, [signal_columns[k] for k in wanted])
        rows = np.zeros((len(table[signal_columns[0]]), len(signal_columns)))
        for k in wanted:
            rows[:, k] = table[signal_columns[k]]
        steps = rows[:, 0].astype(np.int64)
        if not started and len(steps):
            _apply_events(world, events, int(steps[0]))
            sender.log_static(int(steps[0]))
            started = True
        # pieces end before each model event: the scenery changes at the event's step
        cuts = np.searchsorted(steps, [e.step for e in events])
        for a, b in itertools.pairwise(sorted({0, len(steps), *cuts.tolist()})):
            if a < b:
                _apply_events(world, events, int(steps[a]))
                sender.update_scenery(int(steps[a]), int(steps[b - 1]))
                sender.send_signals(rows[a:b])
    if has_stream(run_dir, "params"):
        for path in chunk_files(run_dir, "params"):
            table = read_chunk(path, param_columns)
            sender.send_params(np.stack([table[c] for c in param_columns], axis=1))
    stream.close()
    world.close()
    if target in ("spawn", "serve"):
        if wait:
            stream.hold()
        return None
    return Path(target)


def _apply_events(world: Any, events: list[Any], step: int) -> None:
    """Apply (and drop from ``events``) the model events up to control ``step``."""
    while events and events[0].step <= step:
        world.apply_model_event(events.pop(0))
