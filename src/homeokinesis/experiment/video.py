"""Videos rendered offscreen from a run's logged states, never from the hot loop.

The model is rebuilt exactly from the run's config; each frame sets ``qpos`` from the
``qpos{k}`` columns of the signals log (and replays the scenario's obstacle events),
computes the kinematics and renders. Headless machines use ``MUJOCO_GL=egl``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from homeokinesis.errors import HomeokinesisError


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
) -> Path:
    """Render ``seconds`` of simulated time from control step ``start`` to an mp4.

    Args:
        run_dir: the run directory.
        out: the mp4 path (default run_dir/video.mp4).
        start: first control step shown.
        seconds: simulated time shown, s.
        speed: simulated seconds per video second.
        fps: video frames per second.
        width, height: frame size, pixels.

    Returns:
        The path of the video.
    """
    import imageio.v2 as imageio
    import mujoco

    from homeokinesis.analysis.logs import read_meta, read_stream
    from homeokinesis.experiment.rundir import read_config
    from homeokinesis.experiment.runner import Simulation

    run_dir = Path(run_dir)
    cfg = read_config(run_dir)
    meta = read_meta(run_dir)
    nq_cols = [c for c in meta["signal_columns"] if c.startswith("qpos")]
    cols = read_stream(run_dir, "signals", ["step", *nq_cols])
    steps = cols["step"]
    qpos = np.stack([cols[c] for c in nq_cols], axis=1)
    dt_step = cfg.control_interval
    wanted = start + np.arange(0.0, seconds * fps) * (speed / fps) / dt_step
    wanted = wanted[wanted <= steps[-1]]
    if len(wanted) == 0:
        raise HomeokinesisError(
            f"no logged steps from step {start} on (the log ends at {int(steps[-1])})"
        )
    rows = np.searchsorted(steps, wanted.astype(np.int64))
    rows = np.minimum(rows, len(steps) - 1)

    sim = Simulation(cfg, None)
    model, data = sim.model, sim.data
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    events = sorted((e for e in cfg.events if e.kind.endswith("obstacle")), key=lambda e: e.step)
    applied = 0
    out = Path(out) if out is not None else run_dir / "video.mp4"
    frame = np.empty((height, width, 3), dtype=np.uint8)
    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as exc:
        raise HomeokinesisError(
            f"offscreen rendering failed ({exc}); on a headless machine set MUJOCO_GL=egl "
            "(or osmesa) before mujoco is first imported"
        ) from exc
    camera = "track" if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "track") >= 0 else -1
    with imageio.get_writer(out, fps=fps, codec="libx264", quality=7, macro_block_size=8) as w:
        for r in rows:
            step = int(steps[r])
            while applied < len(events) and events[applied].step <= step:
                sim._apply_model_event(events[applied])
                applied += 1
            data.qpos[:] = qpos[r]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)  # the tracking camera follows the centre of mass
            mujoco.mj_camlight(model, data)
            renderer.update_scene(data, camera=camera)
            renderer.render(out=frame)
            w.append_data(frame)
    renderer.close()
    return out
