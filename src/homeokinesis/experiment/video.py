"""Videos rendered offscreen from a run's logged states, never from the hot loop.

The model is rebuilt exactly from the run's config; each frame sets ``qpos`` from the
``qpos{k}`` columns of the signals log (and replays the scenario's obstacle events),
computes the kinematics and renders. Headless machines use ``MUJOCO_GL=egl``.

The camera follows the agents' own bodies: it looks at the midpoint of the agents'
centres of mass (each agent's root bodies, found by its prefix) from the world config's
distance, elevation and azimuth, and backs away when the agents spread out of view. Its
path is computed for all frames first and smoothed forwards and backwards, so it neither
jitters nor lags. The floor planes and the world's lights move with the camera in the
rendered scene only (the floor by whole periods of its texture, so the checker stays
put): floor and shadows are drawn wherever the robots go, and the physics model is
untouched.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from homeokinesis.errors import HomeokinesisError

#: time constant of the camera path's smoothing, simulated s
SMOOTHING_S = 0.5
#: the agents fill at most 1 / FIT_MARGIN of the picture's half-width and half-height
FIT_MARGIN = 1.2
_TAB10 = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
)


def render_video(
    run_dir: Path,
    *,
    out: Path | None = None,
    start: int = 0,
    seconds: float = 60.0,
    speed: float = 2.0,
    fps: int = 25,
    width: int = 640,
    height: int = 480,
    overlay: bool = False,
    trace_window: float = 10.0,
) -> Path:
    """Render ``seconds`` of simulated time from control step ``start`` to an mp4.

    Args:
        run_dir: the run directory.
        out: the mp4 path (default run_dir/video.mp4).
        start: first control step shown.
        seconds: simulated time shown, s (the video lasts ``seconds / speed``).
        speed: simulated seconds per video second.
        fps: video frames per second.
        width, height: size of the rendered picture, pixels.
        overlay: write the step and the simulated time on the picture and add a strip
            below it (:func:`strip_height` rows) with every agent's sensor values ``x``.
        trace_window: simulated time the strip shows around the current step, s.

    Returns:
        The path of the video.
    """
    import imageio.v2 as imageio

    from homeokinesis.analysis.logs import read_meta, read_stream
    from homeokinesis.experiment.rundir import read_config
    from homeokinesis.experiment.runner import Simulation

    run_dir = Path(run_dir)
    cfg = read_config(run_dir)
    meta = read_meta(run_dir)
    prefixes = [a["prefix"] for a in meta.get("agents", [])]
    nq_cols = [c for c in meta["signal_columns"] if c.startswith("qpos")]
    x_cols = {
        p: [c for c in meta["signal_columns"] if re.fullmatch(rf"{re.escape(p)}/x\d+", c)]
        for p in prefixes
    }
    wanted_cols = [*nq_cols, *(c for cs in x_cols.values() for c in cs)] if overlay else nq_cols
    cols = read_stream(run_dir, "signals", ["step", *wanted_cols])
    steps = cols["step"]
    qpos = np.stack([cols[c] for c in nq_cols], axis=1)
    dt_step = cfg.control_interval
    # frame k shows simulated time k * speed / fps after start; seconds / speed * fps frames
    wanted = start + np.arange(0.0, round(seconds / speed * fps)) * (speed / fps) / dt_step
    wanted = wanted[wanted <= steps[-1]]
    if len(wanted) == 0:
        raise HomeokinesisError(
            f"no logged steps from step {start} on (the log ends at {int(steps[-1])})"
        )
    rows = np.searchsorted(steps, wanted.astype(np.int64))
    rows = np.minimum(rows, len(steps) - 1)

    sim = Simulation(cfg, None)
    model, data = sim.model, sim.data
    world = cfg.world
    view = FollowCamera(
        model,
        agent_roots(model, prefixes),
        distance=world.camera_distance,
        elevation=world.camera_elevation,
        azimuth=world.camera_azimuth,
        aspect=width / height,
    )
    lookat, distance = view.path(data, qpos[rows], frame_dt=speed / fps)
    renderer = FrameRenderer(model, data, width=width, height=height, view=view)
    renderer.fit_scenery(distance, lookat)

    strip = strip_height(height) if overlay else 0
    painter = (
        TraceOverlay(
            steps,
            [np.stack([cols[c] for c in x_cols[p]], axis=1) for p in prefixes if x_cols[p]],
            [p for p in prefixes if x_cols[p]],
            step_seconds=dt_step,
            window_steps=max(2, round(trace_window / dt_step)),
            width=width,
            strip=strip,
            span=(int(steps[rows[0]]), int(steps[rows[-1]])),
        )
        if overlay
        else None
    )
    events = sorted((e for e in cfg.events if e.kind.endswith("obstacle")), key=lambda e: e.step)
    applied = 0
    out = Path(out) if out is not None else run_dir / "video.mp4"
    frame = np.zeros((height + strip, width, 3), dtype=np.uint8)
    with (
        renderer,
        imageio.get_writer(out, fps=fps, codec="libx264", quality=7, macro_block_size=8) as w,
    ):
        for k, r in enumerate(rows):
            step = int(steps[r])
            while applied < len(events) and events[applied].step <= step:
                sim._apply_model_event(events[applied])
                applied += 1
            renderer.render(qpos[r], lookat[k], distance[k], out=frame[:height])
            if painter is not None:
                painter.draw(frame, step, height)
            w.append_data(frame)
    return out


def strip_height(height: int) -> int:
    """Rows of the sensor strip that ``overlay=True`` adds below a picture ``height`` high
    (a multiple of 8, as video codecs want)."""
    return max(32, 8 * round(height * 0.3 / 8))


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


class TraceOverlay:
    """The step and the simulated time on the picture, the agents' sensor traces below.

    The traces are drawn with Pillow (a dependency of imageio and matplotlib) straight
    into the frame: about a millisecond per frame, where a matplotlib figure takes tens.

    Args:
        steps: (T,) the logged steps.
        traces: per agent, (T, n) its sensor values.
        names: per agent, its prefix (drawn at its band).
        step_seconds: simulated time of one control step, s.
        window_steps: steps shown in the strip, centred on the current step.
        width: frame width, pixels.
        strip: strip height, pixels.
        span: first and last step shown in the video (fixes the traces' scale).
    """

    def __init__(
        self,
        steps: np.ndarray,
        traces: Sequence[np.ndarray],
        names: Sequence[str],
        *,
        step_seconds: float,
        window_steps: int,
        width: int,
        strip: int,
        span: tuple[int, int],
    ) -> None:
        from PIL import Image, ImageDraw, ImageFont

        self.steps, self.traces, self.names = steps, list(traces), list(names)
        self.step_seconds, self.window = step_seconds, window_steps
        self.width, self.strip = width, strip
        lo, hi = np.searchsorted(steps, [span[0] - window_steps, span[1] + window_steps])
        self.ranges = []
        for x in self.traces:
            shown = x[lo:hi]
            shown = shown[np.isfinite(shown)]
            a, b = (float(shown.min()), float(shown.max())) if shown.size else (-1.0, 1.0)
            self.ranges.append((a, b) if b - a > 1e-9 else (a - 1.0, b + 1.0))
        self._Image, self._ImageDraw = Image, ImageDraw
        self._strip = Image.new("RGB", (width, max(strip, 1)))
        self._draw = ImageDraw.Draw(self._strip)
        self._font = _font(ImageFont, max(9, strip // 9))
        self._big = _font(ImageFont, max(10, int(width / 40)))

    def draw(self, frame: np.ndarray, step: int, picture_height: int) -> None:
        """Draw onto ``frame`` (picture_height + strip, width, 3) at control ``step``."""
        steps = f"{step:,}".replace(",", " ")
        self._label(frame[:picture_height], f"step {steps}   t = {step * self.step_seconds:.2f} s")
        if self.strip <= 0:
            return
        d = self._draw
        w, h = self.width, self.strip
        d.rectangle((0, 0, w, h), fill=(18, 18, 22))
        half = self.window / 2
        i0, i1 = np.searchsorted(self.steps, [step - half, step + half + 1])
        bands = max(1, len(self.traces))
        band = h / bands
        for a, (x, (lo, hi), name) in enumerate(zip(self.traces, self.ranges, self.names)):
            top = a * band
            if a:
                d.line((0, top, w, top), fill=(70, 70, 80))
            if lo < 0 < hi:
                z = top + 2 + (hi / (hi - lo)) * (band - 4)
                d.line((0, z, w, z), fill=(50, 50, 58))
            n = i1 - i0
            if n >= 2:
                idx = np.unique(np.linspace(i0, i1 - 1, min(n, 2 * w)).astype(np.int64))
                px = (self.steps[idx] - (step - half)) * (w / self.window)
                for c in range(x.shape[1]):
                    py = top + 2 + (hi - x[idx, c]) / (hi - lo) * (band - 4)
                    ok = np.isfinite(py)
                    pts = np.column_stack((px[ok], py[ok])).ravel().tolist()
                    if len(pts) >= 4:
                        d.line(pts, fill=_TAB10[c % len(_TAB10)], width=1)
            d.text((3, top + 1), f"{name} x", fill=(200, 200, 210), font=self._font)
        d.line((w / 2, 0, w / 2, h), fill=(235, 235, 235))
        frame[picture_height:] = np.asarray(self._strip)

    def _label(self, picture: np.ndarray, text: str) -> None:
        """Write ``text`` at the top left of ``picture``, white with a dark outline."""
        font = self._big
        _, _, x1, y1 = font.getbbox(text, stroke_width=2)
        w, h = min(picture.shape[1], x1 + 8), min(picture.shape[0], y1 + 6)
        patch = self._Image.fromarray(picture[:h, :w])
        self._ImageDraw.Draw(patch).text(
            (4, 3), text, fill=(255, 255, 255), font=font, stroke_width=2, stroke_fill=(0, 0, 0)
        )
        picture[:h, :w] = np.asarray(patch)


def _font(image_font: Any, size: int) -> Any:
    """Pillow's own font at ``size`` pixels (a bitmap font on Pillow < 10.1)."""
    try:
        return image_font.load_default(size=size)
    except TypeError:
        return image_font.load_default()
