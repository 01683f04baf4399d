"""The ``homeokinesis`` command line. Parsing only: the work is done by the modules."""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import sys
from pathlib import Path
from typing import Any

from homeokinesis.errors import HomeokinesisError


def _settings(items: list[str] | None) -> list[tuple[str, str]]:
    """The ``--set key=value`` arguments as (key, value text) pairs."""
    out = []
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise HomeokinesisError(f"--set needs key=value, got {item!r}")
        out.append((key.strip(), value.strip()))
    return out


def _run_config(args: argparse.Namespace):
    from homeokinesis.run.config import build_config
    from homeokinesis.storage.tomlfile import load_config_file

    cfg = build_config(
        args.scenario,
        file=load_config_file(args.config) if args.config else None,
        settings=_settings(args.set),
        steps=args.steps,
        seed=args.seed,
    )
    late = cfg.late_events()
    if late:
        listed = ", ".join(f"{e.kind} at step {e.step}" for e in late)
        print(
            f"note: {len(late)} scripted event(s) lie at or beyond the run's {cfg.steps} steps "
            f"and will not happen: {listed}",
            file=sys.stderr,
        )
    return cfg


def _cmd_run(args: argparse.Namespace) -> int:
    from homeokinesis.analysis.finish import finish
    from homeokinesis.run import rundir

    cfg = _run_config(args)
    if args.view and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise HomeokinesisError(
            "--view needs a display (DISPLAY or WAYLAND_DISPLAY is not set); run without "
            "--view and render the run afterwards with `homeokinesis video DIR`"
        )
    display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    if args.live == "spawn" and not display:  # before the run directory is made
        raise HomeokinesisError(
            "--live opens the Rerun viewer, which needs a display (DISPLAY or "
            "WAYLAND_DISPLAY is not set); use `--live serve` to watch from a browser or "
            "another machine, or `--live FILE.rrd` to write a recording"
        )
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) if args.out else Path("runs") / f"{cfg.scenario}-seed{cfg.seed}-{stamp}"
    sim = rundir.create(cfg, out)
    print(f"run directory: {out}", file=sys.stderr)
    stream = None
    if args.live:
        from homeokinesis.watch.live import attach_live  # only here: rerun is optional

        stream = attach_live(sim, args.live)
    try:
        if args.view:
            _run_with_viewer(sim, cfg.steps)
            finish(out)
        else:
            rundir.execute(sim, cfg.steps, finish=finish, progress=not args.quiet)
    finally:
        if stream is not None:
            stream.close()
    _summary(out)
    if args.video and not sim.interrupted:
        from homeokinesis.analysis.report import write_report
        from homeokinesis.watch.clips import video_path

        target = video_path(out)
        print(f"rendering {target.name} (the whole run, in clips) ...", file=sys.stderr)
        options = {"overlay": True} if args.overlay else {}
        path = render_run_video(out, out=target, progress=not args.quiet, **options)
        print(f"video: {path}. {_what_it_shows(path)}", file=sys.stderr)
        write_report(out)  # again, now with the video
    if stream is not None:
        stream.hold()  # --live serve: keep serving until Ctrl-C; otherwise nothing
    return 128 + sim.stop_signal if sim.interrupted and sim.stop_signal else 0


def render_run_video(run_dir: Path, **options: Any) -> Path:
    """Render a run's video with its robot's renderer (its registry entry's ``video``)."""
    from homeokinesis.run.config import read_config
    from homeokinesis.worlds.registry import robot_entry

    entry = robot_entry(read_config(run_dir).robot)
    if entry.video is None:
        raise HomeokinesisError(f"robot {entry.name!r} has no video renderer")
    return entry.resolve("video")(Path(run_dir), **options)


def _run_with_viewer(sim: Any, total: int) -> None:
    """Step in short slices and show each in MuJoCo's passive viewer, in real time."""
    import time

    import mujoco.viewer

    with mujoco.viewer.launch_passive(sim.model, sim.data) as viewer:
        t0, s0 = time.perf_counter(), sim.step
        while viewer.is_running() and sim.step < total and not sim.interrupted:
            sim.run(min(sim.step + 2, total), final=False)
            viewer.sync()
            ahead = (sim.step - s0) * sim.cfg.control_interval - (time.perf_counter() - t0)
            if ahead > 0:
                time.sleep(ahead)
    sim.run(sim.step, final=True)


def _summary(run_dir: Path) -> None:
    import json

    metrics_path = run_dir / "metrics.json"
    if not metrics_path.exists():
        return
    m = json.loads(metrics_path.read_text())
    columns = _summary_columns(m.get("robot"))
    keys = [key for _, key in columns]
    shown = {k: v for k in keys if (v := metric_value(m, k)) is not None}
    if shown:
        width = max(len(k) for k in shown)
        for k, v in shown.items():
            print(f"  {k:<{width}}  {v:.4g}" if isinstance(v, float) else f"  {k:<{width}}  {v}")
    from homeokinesis.analysis.hints import hint_lines

    for line in hint_lines(m, color=sys.stdout.isatty()):
        print(f"  ! {line}")
    print(
        f"metrics: {metrics_path}; plots: {run_dir / 'plots'}; report: {run_dir / 'report.html'}",
        file=sys.stderr,
    )


def _rl_run(path: Path) -> bool:
    """Whether ``path`` holds a run of ``homeokinesis rl`` (its meta.json says so)."""
    import json

    try:
        return json.loads((path / "meta.json").read_text()).get("kind") == "rl"
    except (OSError, ValueError, AttributeError):
        return False


def _cmd_resume(args: argparse.Namespace) -> int:
    from homeokinesis.analysis.finish import finish
    from homeokinesis.run import rundir

    if _rl_run(Path(args.dir)):
        raise HomeokinesisError(
            f"{args.dir} is a run of `homeokinesis rl`; continue it with "
            f"`homeokinesis rl --resume {args.dir}`"
        )
    sim = rundir.resume(Path(args.dir), steps=args.steps)
    print(f"resuming {args.dir} at step {sim.step} of {sim.cfg.steps}", file=sys.stderr)
    rundir.execute(sim, sim.cfg.steps, finish=finish, progress=not args.quiet)
    _summary(Path(args.dir))
    return 128 + sim.stop_signal if sim.interrupted and sim.stop_signal else 0


def _run_dir_arg(path: str, command: str) -> Path:
    """``path`` as a run directory, or the one-line error the other commands give."""
    from homeokinesis.storage.layout import is_run_dir

    run_dir = Path(path)
    if not is_run_dir(run_dir):
        what = "does not exist" if not run_dir.exists() else "is not a run directory"
        raise HomeokinesisError(
            f"{run_dir} {what}; `homeokinesis {command}` takes a run directory "
            "(one that `homeokinesis run` wrote)"
        )
    return run_dir


def _cmd_plot(args: argparse.Namespace) -> int:
    from homeokinesis.analysis.metrics import write_metrics
    from homeokinesis.analysis.plots import make_plots
    from homeokinesis.analysis.report import write_report

    _run_dir_arg(args.dir, "plot")
    write_metrics(Path(args.dir))
    # the SVGs always (the report shows them), the figures described once for all formats
    for p in make_plots(Path(args.dir), tuple(dict.fromkeys(["svg", *args.format]))):
        print(p)
    print(write_report(Path(args.dir)))
    return 0


def _cmd_set(args: argparse.Namespace) -> int:
    from homeokinesis.run import control

    [(key, value)] = _settings([args.setting])
    step = control.request(Path(args.dir), key, value, agent=args.agent or "")
    print(f"{key} = {value} applied at step {step}, recorded in {Path(args.dir) / 'config.toml'}")
    return 0


def _cmd_view(args: argparse.Namespace) -> int:
    from homeokinesis.watch.live import view_run

    out = view_run(_run_dir_arg(args.dir, "view"), args.to)
    if out is not None:
        print(out)
        print(
            f"open it with the Rerun viewer: `rerun {out}` (pip install rerun-sdk; the "
            "viewer's version must match the recording's), or drag it onto a viewer window",
            file=sys.stderr,
        )
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    if _rl_run(Path(args.dir)):  # its own page: the learning curves
        from homeokinesis.rl.report import write_report

        print(write_report(Path(args.dir)))
        return 0
    from homeokinesis.analysis.report import write_report_for

    print(write_report_for(Path(args.dir)))
    return 0


def _cmd_video(args: argparse.Namespace) -> int:
    from homeokinesis.watch.clips import video_path

    run_dir = Path(args.dir)
    target = video_path(run_dir, args.out, overwrite=args.overwrite)
    if args.out is None and target.name != "video.mp4":
        print(
            f"{run_dir / 'video.mp4'} is kept; writing {target.name} "
            "(--overwrite replaces video.mp4, --out FILE names the new one)",
            file=sys.stderr,
        )
    path = render_run_video(
        run_dir,
        out=target,
        start=args.start,
        seconds=args.seconds,
        speed=args.speed,
        fps=args.fps,
        width=args.width,
        height=args.height,
        progress=not args.quiet,
        **({"overlay": True} if args.overlay else {}),
        **({"workers": args.workers} if args.workers is not None else {}),
    )
    print(_what_it_shows(path), file=sys.stderr)
    print(path)
    return 0


def _what_it_shows(video: Path) -> str:
    """The sentence of the record beside ``video`` saying what it shows ('' if none)."""
    import json

    record = video.with_name(video.name + ".json")
    return json.loads(record.read_text()).get("shows", "") if record.is_file() else ""


# the generic columns of a robot that registers none of its own
GENERIC_COLUMNS = (
    ("flip", "flip_fraction"),
    ("sat max", "saturation_fraction_max"),
    ("nonfinite", "nonfinite_params"),
)


def _summary_columns(robot: Any) -> tuple[tuple[str, str], ...]:
    """(label, dotted metrics key) of a robot's summary table (its registry entry's)."""
    from homeokinesis.errors import ConfigError
    from homeokinesis.worlds.registry import robot_entry

    try:
        return robot_entry(str(robot)).summary or GENERIC_COLUMNS
    except ConfigError:
        return GENERIC_COLUMNS


def metric_value(metrics: dict[str, Any], key: str) -> Any:
    """The value of a dotted key (``c_diag_mean.end``) in metrics.json, None if absent."""
    value: Any = metrics
    for part in key.split("."):
        if not isinstance(value, dict):
            return None
        value = value.get(part)
    return value


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, sep, b = part.partition("-")
        if not a.strip().isdigit() or (sep and not b.strip().isdigit()):
            raise HomeokinesisError(f"--seeds takes e.g. 0-4 or 0,2,5; got {text!r}")
        out += list(range(int(a), int(b) + 1)) if sep else [int(a)]
    return out


def _cmd_list(args: argparse.Namespace) -> int:
    from homeokinesis.controllers import RULES
    from homeokinesis.run.config import SCENARIOS
    from homeokinesis.worlds.registry import robots

    if args.model:
        from homeokinesis.robots.model_file import describe_wiring
        from homeokinesis.run.config import build_config
        from homeokinesis.storage.tomlfile import load_config_file

        cfg = build_config(
            args.model,
            file=load_config_file(args.config) if args.config else None,
            # --rule as for --settings: the rule first, so its wiring applies
            settings=[
                *((("controller.rule", args.rule),) if args.rule else ()),
                *_settings(args.set),
            ],
        )
        if cfg.robot != "model":
            raise HomeokinesisError(f"--model takes a MuJoCo model file, got {args.model!r}")
        print("\n".join(describe_wiring(cfg.body, cfg)))
        return 0
    if args.settings:
        _list_settings(args.scenario, args.rule)
        return 0
    print("scenarios:")
    for name, (_, text) in SCENARIOS.items():
        print(f"  {name:<14} {text}")
    for entry in robots().values():
        if entry.parse_help:
            print(f"  {'':<14} or {entry.parse_help}")
    print("robots (body.robot):")
    for name, entry in robots().items():
        print(f"  {name:<14} {entry.description}")
    print("rules (--set controller.rule=NAME):")
    for name, entry in RULES.items():
        print(f"  {name:<14} {entry.description}")
    print("\na scenario's settings: homeokinesis list --settings [--scenario NAME] [--rule NAME]")
    return 0


def _list_settings(name: str, rule: str | None) -> None:
    """Print every setting of scenario ``name`` (with ``rule``): key, type, value, help."""
    import dataclasses
    import json

    from homeokinesis.config import describe, to_mapping
    from homeokinesis.run.config import scenario

    base = scenario(name, rule=rule)
    print(
        f"settings of scenario {name!r} with rule {base.controller.rule!r} "
        "(use --set key=value; nested with dots, e.g. controller.eps_c=0.2; another "
        "rule's with --rule NAME):"
    )

    def text(value: Any) -> str:
        # a tuple of settings (agents, events, obstacles) as the TOML tables it is written as
        if isinstance(value, tuple) and any(dataclasses.is_dataclass(v) for v in value):
            value = [to_mapping(v) if dataclasses.is_dataclass(v) else v for v in value]
        if isinstance(value, (tuple, list, dict)):
            return json.dumps(value, default=str)
        return str(value)

    def show(obj: Any, prefix: str) -> None:
        for field, typ, _default, help_text in describe(type(obj)):
            value = getattr(obj, field)
            if dataclasses.is_dataclass(value):
                show(value, f"{prefix}{field}.")
            else:
                print(f"  {prefix + field:<30} {typ:<22} {text(value):<14} {help_text}")

    show(base, "")


def _cmd_demo(args: argparse.Namespace) -> int:
    """The controller alone on a synthetic linear plant x' = 0.8 y + noise."""
    import textwrap

    import numpy as np

    from homeokinesis import Homeokinetic

    n = args.n
    rng = np.random.default_rng(args.seed)
    ctrl = Homeokinetic(n, n, seed=args.seed, init="small-random", init_c_scale=0.02)
    x = np.zeros(n)
    about = (
        f"The homeokinetic controller alone ({n} sensors = {n} motors, no robot) on the "
        "plant x' = 0.8 y + uniform noise of 0.05, from a small random C. Every tenth of "
        "the run: E, the time-loop error it minimises (paper eqs. 8, 11); |xi|, the norm "
        "of its world model's prediction error; rho(L), the spectral radius of the loop's "
        "Jacobian L = A g'(C x + h) C (eq. 12), which the rule drives towards 1, the edge "
        "of instability; max|C|, the largest controller entry."
    )
    print(textwrap.fill(about, 88) + "\n")
    print(f"{'step':>7} {'E':>10} {'|xi|':>8} {'rho(L)':>7} {'max|C|':>7}")
    for t in range(args.steps):
        y = ctrl.step(x)
        x = 0.8 * y + 0.05 * rng.uniform(-1, 1, n)
        if (t + 1) % max(1, args.steps // 10) == 0:
            i = ctrl.inspect()
            print(
                f"{t + 1:>7} {i['E']:>10.4g} {i['xi_norm']:>8.4f} "
                f"{i['L_spectral_radius']:>7.3f} {np.abs(i['C']).max():>7.3f}"
            )
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    p = argparse.ArgumentParser(
        prog="homeokinesis",
        description="Self-organising robot control by the homeokinetic rule (Der et al. 2006).",
    )
    from homeokinesis._version import __version__
    from homeokinesis.analysis.figure import FORMATS as FIGURE_FORMATS

    p.add_argument("--version", action="version", version=f"homeokinesis {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run a scenario and write a run directory")
    r.add_argument(
        "scenario",
        help="scenario name (see `homeokinesis list`) or the path of a MuJoCo model file (.xml)",
    )
    r.add_argument("--steps", type=int, help="control steps (default: the scenario's)")
    r.add_argument("--seed", type=int, help="seed of the run (default 0)")
    r.add_argument("--out", help="run directory (default runs/SCENARIO-seedS-TIME)")
    r.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="change a setting, e.g. controller.eps_c=0.2 (repeatable)",
    )
    r.add_argument("--config", help="a TOML file of settings (applied before --set)")
    r.add_argument("--video", action="store_true", help="render video.mp4 at the end")
    r.add_argument(
        "--overlay", action="store_true", help="with --video: step, time and sensor traces"
    )
    r.add_argument("--view", action="store_true", help="show the run live in MuJoCo's viewer")
    r.add_argument(
        "--live",
        nargs="?",
        const="spawn",
        metavar="serve|FILE.rrd",
        help="stream the run to the Rerun viewer: a window (default), `serve` for a browser "
        "or a remote viewer, or a recording FILE.rrd (pip install 'homeokinesis[live]')",
    )
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=_cmd_run)

    s = sub.add_parser("resume", help="continue a run from its last checkpoint")
    s.add_argument("dir")
    s.add_argument("--steps", type=int, help="new total number of steps (to extend a run)")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=_cmd_resume)

    pl = sub.add_parser("plot", help="(re)compute metrics.json, the plots and the report of a run")
    pl.add_argument("dir")
    pl.add_argument(
        "--format",
        action="append",
        default=[],
        choices=FIGURE_FORMATS,
        help="also write the figures in this format, through Matplotlib (repeatable; "
        "the SVGs, which runs and the report use, are always written)",
    )
    pl.set_defaults(func=_cmd_plot)

    st = sub.add_parser(
        "set", help="change a controller setting of the run going on in DIR, between two steps"
    )
    st.add_argument("dir")
    st.add_argument("setting", metavar="KEY=VALUE", help="e.g. controller.eps_c=0.05")
    st.add_argument("--agent", help="only this agent (default: every agent)")
    st.set_defaults(func=_cmd_set)

    vw = sub.add_parser("view", help="replay a run directory into Rerun (default: DIR/run.rrd)")
    vw.add_argument("dir")
    vw.add_argument(
        "--to", metavar="spawn|serve|FILE.rrd", help="a viewer window, a server, or a file"
    )
    vw.set_defaults(func=_cmd_view)

    rp = sub.add_parser("report", help="(re)write report.html of a run or a sweep folder")
    rp.add_argument("dir")
    rp.set_defaults(func=_cmd_report)

    v = sub.add_parser("video", help="render a video of a run from its logs")
    v.add_argument("dir")
    v.add_argument(
        "--start",
        type=int,
        help="show one stretch from this control step (default: the whole run in clips: "
        "start, onset, middle, scripted events, end)",
    )
    v.add_argument("--seconds", type=float, help="simulated seconds of that stretch (default 60)")
    v.add_argument("--out", metavar="FILE.mp4", help="where (default DIR/video.mp4)")
    v.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an existing video (otherwise video.mp4 is kept and video-2.mp4 ... "
        "written, and an existing --out FILE is refused)",
    )
    v.add_argument("--workers", type=int, help="processes rendering frames (default 2)")
    v.add_argument("--quiet", action="store_true", help="no progress display")
    v.add_argument("--speed", type=float, default=2.0, help="simulated seconds per video second")
    v.add_argument("--fps", type=int, default=25)
    v.add_argument("--width", type=int, default=640)
    v.add_argument("--height", type=int, default=480)
    v.add_argument(
        "--overlay", action="store_true", help="write step and time, add a strip of sensor traces"
    )
    v.set_defaults(func=_cmd_video)

    from homeokinesis.sweeps import cli as sweep_cli

    sweep_cli.add_parser(sub)

    from homeokinesis.rl import cli as rl_cli

    rl_cli.add_parser(sub)

    li = sub.add_parser("list", help="list scenarios and robots")
    li.add_argument("--settings", action="store_true", help="also list the run settings")
    li.add_argument("--scenario", default="snake", help="whose settings --settings lists")
    li.add_argument("--rule", help="list the settings with this learning rule")
    li.add_argument(
        "--model",
        metavar="FILE",
        help="print how a MuJoCo model file is wired: motors, sensors, root, floor, physics "
        "(with --set and --config: as a run with those settings would be)",
    )
    li.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="with --model: a setting, as for run (e.g. body.sensors=position)",
    )
    li.add_argument("--config", metavar="FILE", help="with --model: a TOML config, as for run")
    li.set_defaults(func=_cmd_list)

    d = sub.add_parser(
        "demo",
        help="the controller alone on a synthetic linear plant",
        description="Run the homeokinetic controller without a robot, on the plant "
        "x' = 0.8 y + noise, and print how its error, its loop's spectral radius and its "
        "largest controller entry develop (no run directory is written).",
    )
    d.add_argument("--steps", type=int, default=20000, help="control steps (default 20000)")
    d.add_argument("--seed", type=int, default=0, help="seed of the controller and noise")
    d.add_argument("--n", type=int, default=5, help="sensors = motors (default 5)")
    d.set_defaults(func=_cmd_demo)
    return p


def console_main() -> int:
    """The ``homeokinesis`` command: :func:`main` on ``sys.argv``, and a finished ``run``
    or ``resume`` ends its process at once (:func:`_exit_now`). Code that calls
    :func:`main` itself keeps its process and its own clean-up."""
    return main(fast_exit=True)


def main(argv: list[str] | None = None, *, fast_exit: bool = False) -> int:
    """The command line on ``argv`` (default ``sys.argv[1:]``); ``fast_exit``: as the
    console script (:func:`console_main`).

    Exit status: 0 done; 2 an error (one line on stderr: what was wrong and what to do);
    128 + signal when stopped by one (130 Ctrl-C, 143 SIGTERM), whenever it comes.
    """
    from homeokinesis.run import interrupts

    previous = interrupts.install()  # SIGTERM outside a run's loop: a message and 143
    args = None
    try:
        args = build_parser().parse_args(argv)
        code = args.func(args)
        if fast_exit and args.func in (_cmd_run, _cmd_resume):
            _exit_now(code)
        return code
    except KeyboardInterrupt as exc:
        message = getattr(exc, "message", "") or (
            "stopped; run the command again to finish its work"
        )
        print(f"homeokinesis: {message}", file=sys.stderr)
        return interrupts.exit_status(exc)
    except HomeokinesisError as exc:
        message = _did_you_mean(_one_line(exc), getattr(args, "scenario", None))
        print(f"homeokinesis: error: {message}", file=sys.stderr)
        return 2
    except MemoryError:
        print(
            "homeokinesis: error: out of memory; choose smaller settings (e.g. chunk_steps)",
            file=sys.stderr,
        )
        return 2
    except OSError as exc:
        where = f" {exc.filename}" if getattr(exc, "filename", None) else ""
        reason = exc.strerror or str(exc)
        print(f"homeokinesis: error: cannot access{where}: {reason}", file=sys.stderr)
        return 2
    finally:
        interrupts.uninstall(previous)


def _exit_now(code: int) -> None:
    """End the process of a finished ``run`` or ``resume`` now, without the interpreter's
    teardown: freeing the modules of numba, MuJoCo and Matplotlib took 0.2-0.3 s of a
    1 000-step run's 2 s (benchmarks/bench_fixed_cost.py). What of the teardown matters is
    done first: other threads joined, the atexit functions run, stdout and stderr flushed;
    every file of the run is written, closed and synced by then."""
    import atexit
    import threading

    for thread in threading.enumerate():
        if thread is not threading.main_thread() and not thread.daemon:
            thread.join()
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # closed, or a reader gone: nothing left to say
            pass
    try:  # and C's own buffers: MuJoCo prints its warnings with printf
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass
    os._exit(code)


def _did_you_mean(message: str, name: str | None) -> str:
    """``message``, with `` (did you mean 'snake'?)`` after the name where it says the
    scenario ``name`` is unknown and a scenario's name is close to it."""
    import difflib

    from homeokinesis.run.config import SCENARIOS

    head = f"unknown scenario {name!r}"
    if not name or not message.startswith(head):
        return message
    close = difflib.get_close_matches(name, list(SCENARIOS), n=1, cutoff=0.6)
    return f"{head} (did you mean {close[0]!r}?){message[len(head) :]}" if close else message


def _one_line(exc: BaseException) -> str:
    """An error's message with its notes (e.g. what a failed run saved), on one line."""
    parts = [str(exc), *getattr(exc, "__notes__", ())]
    return " ".join(" ".join(p.split()) for p in parts if p)


if __name__ == "__main__":
    sys.exit(console_main())
