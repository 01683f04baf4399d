"""The video's camera: the agents' root bodies (:func:`agent_roots`), a free camera that
keeps them in the middle of the picture (:class:`FollowCamera`) and the smoothing of
its path forwards and backwards (:func:`smooth_both_ways`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco
import numpy as np

#: time constant of the camera path's smoothing, simulated s
SMOOTHING_S = 0.5
#: the agents fill at most 1 / FIT_MARGIN of the picture's half-width and half-height
FIT_MARGIN = 1.2


def agent_roots(model: mujoco.MjModel, prefixes: Sequence[str] = ()) -> list[np.ndarray]:
    """The root bodies (children of the world body) of each agent.

    Args:
        model: the world.
        prefixes: the agents' prefixes (meta.json ``agents[*].prefix``); the robots name
            their bodies ``{prefix}/...``.

    Returns:
        Per agent, the ids of its root bodies. Without prefixes, or when a prefix names
        no body, each massive child of the world body counts as one agent.
    """
    top = [b for b in range(1, model.nbody) if model.body_parentid[b] == 0]
    found = [
        np.array([b for b in top if model.body(b).name.startswith(f"{p}/")], dtype=np.int64)
        for p in prefixes
    ]
    if found and all(len(f) for f in found):
        return found
    massive = [np.array([b]) for b in top if model.body_subtreemass[b] > 0]
    return massive or [np.array(top or [0])]


class FollowCamera:
    """A free camera that keeps the agents in the middle of the picture.

    It looks at the midpoint of the agents' centres of mass (the mass-weighted subtree
    centres of each agent's root bodies) from ``distance``, farther where the agents'
    geoms would leave the middle ``1 / FIT_MARGIN`` of the picture.

    Args:
        model: the world.
        roots: per agent, its root bodies (:func:`agent_roots`).
        distance: the least camera distance, m.
        elevation, azimuth: view direction, degrees (MuJoCo's convention: elevation < 0
            looks down, azimuth 90 looks along +y).
        aspect: picture width / height.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        roots: Sequence[np.ndarray],
        *,
        distance: float,
        elevation: float,
        azimuth: float,
        aspect: float,
    ) -> None:
        self.model = model
        self.distance, self.elevation, self.azimuth = distance, elevation, azimuth
        self._roots = [np.asarray(r, dtype=np.int64) for r in roots]
        self._mass = [model.body_subtreemass[r] for r in self._roots]
        mine = np.isin(model.body_rootid, np.concatenate(self._roots))
        mine[0] = False  # never the world's own scenery
        self._geoms = np.flatnonzero(mine[model.geom_bodyid])
        self._rbound = model.geom_rbound[self._geoms]
        el, az = math.radians(elevation), math.radians(azimuth)
        self.forward = np.array(
            [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)]
        )
        self.right = np.array([math.sin(az), -math.cos(az), 0.0])
        self.up = np.cross(self.right, self.forward)
        half_y = math.radians(model.vis.global_.fovy) / 2
        self.tan_half = (aspect * math.tan(half_y), math.tan(half_y))  # (x, y)
        #: the largest horizontal reach of the agents' geoms from a lookat point seen, m
        self.radius = 0.0

    def target(self, data: mujoco.MjData) -> tuple[np.ndarray, float]:
        """Unsmoothed lookat ``(3,)`` and distance (m) for ``data``, whose kinematics and
        ``subtree_com`` (``mj_comPos``) are current."""
        centres = np.array(
            [
                (m @ data.subtree_com[r]) / m.sum() if m.sum() > 0 else data.xpos[r].mean(0)
                for r, m in zip(self._roots, self._mass)
            ]
        )
        lookat = (centres.min(0) + centres.max(0)) / 2
        need = self.distance
        if len(self._geoms):
            rel = data.geom_xpos[self._geoms] - lookat
            radius = float(np.max(np.hypot(rel[:, 0], rel[:, 1]) + self._rbound))
            self.radius = max(self.radius, radius)
            depth = rel @ self.forward
            for axis, tan_half in zip((self.right, self.up), self.tan_half):
                extent = np.abs(rel @ axis) + self._rbound
                need = max(need, float(np.max(FIT_MARGIN * extent / tan_half - depth)))
        return lookat, need

    def path(
        self, data: mujoco.MjData, qpos: np.ndarray, *, frame_dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The smoothed camera path through the states ``qpos``.

        Args:
            data: scratch data of ``model`` (its qpos and kinematics are overwritten).
            qpos: (n_frames, nq) the states shown.
            frame_dt: simulated time between frames, s.

        Returns:
            lookat (n_frames, 3), m, and distance (n_frames,), m.
        """
        model = self.model
        targets = np.empty((len(qpos), 4))
        for k, q in enumerate(qpos):
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            look, dist = self.target(data)
            targets[k, :3], targets[k, 3] = look, dist
        # smoothing would shave the peaks of the distance (an agent would leave the
        # picture for a moment): smooth the distance's running maximum over +-2 time
        # constants instead
        reach = math.ceil(2 * SMOOTHING_S / frame_dt)
        padded = np.pad(targets[:, 3], reach, mode="edge")
        targets[:, 3] = np.lib.stride_tricks.sliding_window_view(padded, 2 * reach + 1).max(1)
        smooth = smooth_both_ways(targets, alpha=1.0 - math.exp(-frame_dt / SMOOTHING_S))
        return smooth[:, :3], smooth[:, 3]


def smooth_both_ways(x: np.ndarray, *, alpha: float) -> np.ndarray:
    """First-order low-pass filter run forwards, then backwards (zero phase: no lag).

    Args:
        x: (n, k) samples.
        alpha: weight of each new sample, in (0, 1]; 1 leaves ``x`` unchanged.

    Returns:
        (n, k) the smoothed samples.
    """
    y = np.array(x, dtype=float)
    for i in range(1, len(y)):
        y[i] = y[i - 1] + alpha * (y[i] - y[i - 1])
    for i in range(len(y) - 2, -1, -1):
        y[i] = y[i + 1] + alpha * (y[i] - y[i + 1])
    return y
