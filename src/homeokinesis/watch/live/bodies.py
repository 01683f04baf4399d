"""The bodies in 3-D: a MuJoCo model's geoms as Rerun shapes, posed from logged ``qpos``
rows (and the fixed geoms, sent again when obstacle events change the model)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np

from homeokinesis.watch.live.entities import _part
from homeokinesis.watch.live.sdk import _rerun

#: the half-size of a plane that MuJoCo draws without end (size 0), m
INFINITE_PLANE = 50.0
#: MuJoCo's viewer shows geom groups 0-2 by default; higher groups are collision meshes
VISIBLE_GROUPS = 3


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
