"""The Rerun viewer's side: its layout (blueprint) and camera, opening a recording stream
to a viewer window, a server or a file, and how to connect to a served stream."""

from __future__ import annotations

import sys
import urllib.parse
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from homeokinesis.errors import HomeokinesisError
from homeokinesis.watch.live.bodies import Bodies
from homeokinesis.watch.live.entities import Layout

#: the ports of the gRPC server ("spawn" and "serve", Rerun's default) and of the web
#: viewer ("serve")
GRPC_PORT = 9876
WEB_PORT = 9090
#: what a "serve" keeps for viewers that connect late (Rerun drops the oldest beyond it);
#: a 200 000-step snake run is about 70 MB as a recording
SERVER_MEMORY = "2GiB"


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
