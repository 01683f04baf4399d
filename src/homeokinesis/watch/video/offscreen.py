"""Offscreen pictures of a world from a camera path (:class:`FrameRenderer`), with the
floor planes and the world's lights moved under the camera in the rendered scene only.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from homeokinesis.errors import HomeokinesisError
from homeokinesis.watch.video.camera import FollowCamera


class FrameRenderer:
    """Offscreen pictures of a world from a :class:`FollowCamera`'s path.

    The floor planes of the world body move under the camera by whole periods of their
    texture, and the fixed lights of the world body move with them (so shadows are cast
    wherever the agents are); both only in the rendered scene, never in the model.

    Args:
        model, data: the world; ``data.qpos`` is overwritten per frame.
        width, height: picture size, pixels.
        view: the camera's direction.

    Raises:
        HomeokinesisError: no OpenGL context (headless without ``MUJOCO_GL=egl``).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        *,
        width: int,
        height: int,
        view: FollowCamera,
    ) -> None:
        self.model, self.data, self.view = model, data, view
        self.width, self.height = width, height
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.elevation, self.camera.azimuth = view.elevation, view.azimuth
        self._planes = _floor_planes(model, data)
        self._lights = {
            i: data.light_xpos[i].copy()
            for i in range(model.nlight)
            if model.light_bodyid[i] == 0
            and model.light_mode[i] == mujoco.mjtCamLight.mjCAMLIGHT_FIXED
        }
        self.renderer: Any = None

    def fit_scenery(self, distance: np.ndarray, lookat: np.ndarray) -> None:
        """Grow the drawn floor and the shadowed area to what a camera path sees.

        Changes drawing parameters of ``model`` (the floor planes' drawn size, the shadow
        map's extent; a video's model is a copy that is never stepped); call after
        :meth:`FollowCamera.path` and before the first :meth:`render`.

        Args:
            distance: (n,) camera distances, m.
            lookat: (n, 3) lookat points, m.
        """
        model = self.model
        far = model.vis.map.zfar * model.stat.extent
        d = float(np.max(distance))
        height = float(np.max(lookat[:, 2])) if len(lookat) else 0.0
        for g, (origin, _, period) in self._planes.items():
            size = model.geom_size[g, :2]
            matid = model.geom_matid[g]
            scales_texture = matid >= 0 and not model.mat_texuniform[matid]
            if np.all(size > 0) and not scales_texture:
                reach = _view_reach(self.view, d, height - origin[2], far)
                model.geom_size[g, :2] = np.maximum(size, reach + period)
        # A directional light shadows a square of +-shadowclip * extent about its position
        # (which follows the lookat point), and MuJoCo draws dark dashes along the square's
        # edges: reach the picture's edges where that keeps the shadow map sharp enough.
        reach = _view_reach(self.view, d, height, far)
        clip = max(self.view.radius + 2.0, min(reach, 3.0 * d))
        model.vis.map.shadowclip = max(model.vis.map.shadowclip, clip / model.stat.extent)

    def render(
        self, qpos: np.ndarray, lookat: np.ndarray, distance: float, *, out: np.ndarray
    ) -> np.ndarray:
        """Render the state ``qpos`` (nq,) seen from ``lookat`` (3,) at ``distance`` (m)
        into ``out`` (height, width, 3) uint8."""
        if self.renderer is None:
            self.open()
        model, data = self.model, self.data
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_camlight(model, data)
        self.camera.lookat[:] = lookat
        self.camera.distance = distance
        self.renderer.update_scene(data, camera=self.camera)
        self.follow(self.renderer.scene, lookat)
        return self.renderer.render(out=out)

    def follow(self, scene: mujoco.MjvScene, lookat: np.ndarray) -> None:
        """Move the floor planes and the world's lights of ``scene`` under ``lookat``.

        The lights move with the first floor, by whole texture periods too: shadows and
        floor then meet exactly as at the world's origin (MuJoCo's shadow map shows its
        texel grid as faint dashes, which would crawl with a light moved smoothly).
        """
        shift = None
        for i in range(scene.ngeom):
            geom = scene.geoms[i]
            if geom.objtype == mujoco.mjtObj.mjOBJ_GEOM and geom.objid in self._planes:
                origin, axes, period = self._planes[geom.objid]
                whole = np.round(((lookat - origin) @ axes[:, :2]) / period) * period
                moved = axes[:, :2] @ whole
                geom.pos[:] = origin + moved
                if shift is None:
                    shift = moved
        if shift is None:
            shift = lookat
        for i in range(scene.nlight):
            light = scene.lights[i]
            if light.id in self._lights:
                light.pos[:2] = self._lights[light.id][:2] + shift[:2]

    def open(self) -> None:
        """Make the OpenGL context (done by the first :meth:`render`)."""
        model = self.model
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        try:
            self.renderer = mujoco.Renderer(model, self.height, self.width)
        except Exception as exc:
            raise HomeokinesisError(
                f"offscreen rendering failed ({exc}); on a headless machine set MUJOCO_GL=egl "
                "(or osmesa) before mujoco is first imported"
            ) from exc

    def close(self) -> None:
        """Free the OpenGL context; safe to call more than once."""
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _floor_planes(
    model: mujoco.MjModel, data: mujoco.MjData
) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """geom id -> (position (3,), axes (3, 3) as columns, texture period along x and y
    (2,), m) of each upward plane of the world body: moving a plane by whole periods
    leaves its checker where it was."""
    out = {}
    for g in range(model.ngeom):
        if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE or model.geom_bodyid[g] != 0:
            continue
        axes = data.geom_xmat[g].reshape(3, 3).copy()
        if axes[2, 2] < 0.999:  # a wall, not a floor
            continue
        size = model.geom_size[g, :2]
        matid = model.geom_matid[g]
        period = np.full(2, 2.0 * model.geom_size[g, 2] if model.geom_size[g, 2] > 0 else 1.0)
        if matid >= 0:
            # MuJoCo maps 2 / texrepeat m per texture (texuniform or infinite planes),
            # else 2 * size / texrepeat
            rep = model.mat_texrepeat[matid]
            for k in range(2):
                if rep[k] > 0:
                    uniform = model.mat_texuniform[matid] or size[k] <= 0
                    period[k] = 2.0 / rep[k] if uniform else 2.0 * size[k] / rep[k]
        out[g] = (data.geom_xpos[g].copy(), axes, period)
    return out


def _view_reach(view: FollowCamera, distance: float, height: float, far: float) -> float:
    """How far from the lookat point the picture's corners meet the floor ``height`` m
    below it (at most ``far``, m)."""
    camera = -distance * view.forward
    reach = 0.0
    for sx in (-1, 1):
        for sy in (-1, 1):
            ray = (
                view.forward + sx * view.tan_half[0] * view.right + sy * view.tan_half[1] * view.up
            )
            ray /= np.linalg.norm(ray)
            t = (-height - camera[2]) / ray[2] if ray[2] < -1e-9 else far
            hit = camera + min(t, far) * ray
            reach = max(reach, float(np.hypot(hit[0], hit[1])))
    return min(reach, far)
