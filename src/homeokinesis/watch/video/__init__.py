"""Videos rendered offscreen from a run's logged states, never from the hot loop.

The model is rebuilt exactly from the run's config; each frame sets ``qpos`` from the
``qpos{k}`` columns of the signals log (and replays the scenario's obstacle events),
computes the kinematics and renders. Headless machines use ``MUJOCO_GL=egl``.

What a video shows and how it is written: :mod:`homeokinesis.watch.clips`.
Frames are rendered in worker processes (each with its own OpenGL context; the parent
encodes them in order), and every frame is a function of the run's files alone, so the
video is the same whatever the worker count.

The camera follows the agents' own bodies: it looks at the midpoint of the agents'
centres of mass (each agent's root bodies, found by its prefix) from the world config's
distance, elevation and azimuth, and backs away when the agents spread out of view. Its
path is computed per clip for all its frames first and smoothed forwards and backwards,
so it neither jitters nor lags. The floor planes and the world's lights move with the
camera in the rendered scene only (the floor by whole periods of its texture, so the
checker stays put): floor and shadows are drawn wherever the robots go, and the physics
model is untouched.

The parts: :mod:`.render` (:func:`render_video`, the worker processes), :mod:`.frames`
(:class:`VideoFrames`), :mod:`.camera` (:class:`FollowCamera`, :func:`agent_roots`),
:mod:`.offscreen` (:class:`FrameRenderer`) and :mod:`.overlay` (the sensor strip and the
step label). Every public name is importable from here; robot entries name
``"homeokinesis.watch.video:render_video"``.
"""

from homeokinesis.watch.video.camera import (
    FIT_MARGIN,
    SMOOTHING_S,
    FollowCamera,
    agent_roots,
    smooth_both_ways,
)
from homeokinesis.watch.video.frames import (
    CHUNK_FRAMES,
    SHADOW_SIZE,
    VideoFrames,
)
from homeokinesis.watch.video.offscreen import (
    FrameRenderer,
)
from homeokinesis.watch.video.overlay import (
    StepLabel,
    TraceOverlay,
    strip_height,
)
from homeokinesis.watch.video.render import (
    render_video,
)

__all__ = [
    "CHUNK_FRAMES",
    "FIT_MARGIN",
    "SHADOW_SIZE",
    "SMOOTHING_S",
    "FollowCamera",
    "FrameRenderer",
    "StepLabel",
    "TraceOverlay",
    "VideoFrames",
    "agent_roots",
    "render_video",
    "smooth_both_ways",
    "strip_height",
]
