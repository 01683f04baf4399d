"""Real robots with every rule at its defaults: does each run, stay physical, come alive?

Runs every model of ``../shared/models`` (Menagerie's go2, h1, panda, shadow hand, x2;
myo_sim's elbow, hand and legs), dm_control's suite quadruped, walker, humanoid and
cheetah, and gymnasium's ant, half_cheetah, swimmer and hopper model files with each
rule at its defaults, ``--steps`` control steps, for each seed, one after the other
(``homeokinesis run FILE --quiet``), then reads each run directory from disk and writes
the table of docs/real-robots.md and one picture per model (its last logged pose,
rendered off-screen) into ``--pictures``.

Per run, the run's own metrics.json (its definitions: docs or metric_docs.py): MuJoCo
resets (``mujoco_resets``), warnings (``mujoco_warnings_total``), non-finite
parameters, ``active_fraction``, alive late (not ``dead``: the actuated joints still move
in the last 5 000 steps), ``chatter_fraction`` (y changes sign with a jump larger than 1)
and its largest motor, the mean saturation, and for free-floating bodies
``upside_down_fraction``, ``off_floor_fraction`` (above halfway between the lying and
the start height) and ``root_path_length``.

Resumable: a run directory that holds metrics.json is read, not run again.

    .venv/bin/python benchmarks/bench_bodies.py --steps 20000 --seeds 0-2 \\
        --root ~/hk-bodies --out docs/real-robots-table.md --pictures docs/images/bodies
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

# off-screen pictures without a display: MuJoCo picks its OpenGL backend at import
os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "models"
MODELS = {
    "go2 (Menagerie unitree_go2)": "menagerie/unitree_go2/scene.xml",
    "h1 (Menagerie unitree_h1)": "menagerie/unitree_h1/scene.xml",
    "panda (Menagerie franka_emika_panda)": "menagerie/franka_emika_panda/scene.xml",
    "shadow hand (Menagerie shadow_hand, right)": "menagerie/shadow_hand/scene_right.xml",
    "x2 (Menagerie skydio_x2)": "menagerie/skydio_x2/scene.xml",
    "myo elbow (myo_sim elbow 2dof6muscles)": "myo_sim/elbow/myoelbow_2dof6muscles.xml",
    "myo hand (myo_sim hand)": "myo_sim/hand/myohand.xml",
    "myo legs (myo_sim leg)": "myo_sim/leg/myolegs.xml",
    "quadruped (dm_control suite)": "dm:quadruped",
    "walker (dm_control suite)": "dm:walker",
    "humanoid (dm_control suite)": "dm:humanoid",
    "cheetah (dm_control suite)": "dm:cheetah",
    "ant (gymnasium's assets)": "gym:ant",
    "half_cheetah (gymnasium's assets)": "gym:half_cheetah",
    "swimmer (gymnasium's assets)": "gym:swimmer",
    "hopper (gymnasium's assets)": "gym:hopper",
}
RULES = ("homeokinetic", "sox", "dep")


def model_file(where: str) -> Path:
    if where.startswith("gym:"):
        spec = importlib.util.find_spec("gymnasium")
        if spec is None or not spec.submodule_search_locations:
            raise SystemExit("gymnasium is not installed (pip install -e '.[dev]')")
        folder = Path(spec.submodule_search_locations[0]) / "envs" / "mujoco" / "assets"
        return folder / f"{where[4:]}.xml"
    if where.startswith("dm:"):
        spec = importlib.util.find_spec("dm_control")
        if spec is None or not spec.submodule_search_locations:
            raise SystemExit("dm-control is not installed (pip install -e '.[dev]')")
        return Path(spec.submodule_search_locations[0]) / "suite" / f"{where[3:]}.xml"
    return SHARED / where


def run(path: Path, rule: str, seed: int, steps: int, out: Path) -> None:
    if (out / "metrics.json").is_file():
        return
    if out.exists():
        subprocess.run(["rm", "-rf", str(out)], check=True)
    cmd = [
        sys.executable,
        "-m",
        "homeokinesis.cli",
        "run",
        str(path),
        "--steps",
        str(steps),
        "--seed",
        str(seed),
        "--set",
        f"controller.rule={rule}",
        "--quiet",
        "--out",
        str(out),
    ]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode:
        (out.parent / f"{out.name}.failed").write_text(done.stderr)


def row(run_dir: Path) -> dict:
    """The table's entries of one run, from its metrics.json."""
    if not (run_dir / "metrics.json").is_file():
        failed = run_dir.parent / f"{run_dir.name}.failed"
        why = failed.read_text().strip().splitlines()[-1] if failed.is_file() else "missing"
        return {"runs": False, "why": why}
    from homeokinesis.analysis.metrics import compute_metrics

    # the metrics as defined now (a run's metrics.json holds those of its own time)
    metrics = compute_metrics(run_dir)
    (agent,) = metrics["agents"].values()
    out = {
        "runs": True,
        "resets": int(metrics.get("mujoco_resets") or 0),
        "warnings": int(agent.get("mujoco_warnings_total") or 0),
        "nonfinite": int(agent.get("nonfinite_params") or 0),
        "active": agent["active_fraction"],
        "alive_late": not agent["dead"],
        "chatter": agent["chatter_fraction"],
        "chatter_max": agent["chatter_fraction_max"],
        "saturation": agent["saturation_fraction_mean"],
    }
    for key, name in (
        ("upside_down", "upside_down_fraction"),
        ("off_floor", "off_floor_fraction"),
        ("path", "root_path_length"),
    ):
        if agent.get(name) is not None:
            out[key] = agent[name]
    return out


def picture(run_dir: Path, target: Path) -> None:
    """The run's last logged pose, rendered from its own model.xml, as a PNG: looking at
    the robot's root from the run's camera distance."""
    import imageio.v3 as iio
    import mujoco

    from homeokinesis.analysis.logs import read_meta, read_stream

    meta = read_meta(run_dir)
    agent = meta["agents"][0]
    sig = read_stream(run_dir, "signals", verify=False)
    model = mujoco.MjModel.from_xml_path(str(run_dir / "model.xml"))
    data = mujoco.MjData(model)
    data.qpos[:] = [sig[f"qpos{k}"][-1] for k in range(model.nq)]
    mujoco.mj_forward(model, data)
    root = f"{agent['prefix']}/{agent['characterization']['root_body']}"
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, root)
    with mujoco.Renderer(model, 240, 320) as r:
        cam = mujoco.MjvCamera()
        mujoco.mjv_defaultFreeCamera(model, cam)
        cam.lookat[:] = data.subtree_com[body]
        cam.distance = float(meta["config"]["world"]["camera_distance"])
        cam.elevation, cam.azimuth = -20.0, 120.0
        r.update_scene(data, cam)
        target.parent.mkdir(parents=True, exist_ok=True)
        iio.imwrite(target, r.render())


def fmt(values: list[float], pct: bool = True) -> str:
    v = [x for x in values if x is not None and x == x]
    if not v:
        return "-"
    if pct:
        return f"{100 * min(v):.1f}-{100 * max(v):.1f} %" if len(v) > 1 else f"{100 * v[0]:.1f} %"
    return f"{min(v):.3g}-{max(v):.3g}" if len(v) > 1 else f"{v[0]:.3g}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--seeds", default="0-2")
    ap.add_argument("--root", default=os.path.expanduser("~/hk-bodies"))
    ap.add_argument("--out", default=None, help="write the markdown table here")
    ap.add_argument("--pictures", default=None, help="a folder for one PNG per model")
    ap.add_argument("--only", default=None, help="a comma list of model names' first words")
    ap.add_argument(
        "--rules",
        default=",".join(RULES),
        help="a comma list of the rules to run (the table shows every rule's runs in --root)",
    )
    ap.add_argument(
        "--table-only",
        action="store_true",
        help="run nothing: the table of the runs already in --root (a run not there is "
        "left out of its row's count)",
    )
    args = ap.parse_args()
    run_rules = args.rules.split(",")
    if unknown := [r for r in run_rules if r not in RULES]:
        raise SystemExit(f"--rules: unknown {', '.join(unknown)}; choose from {', '.join(RULES)}")
    a, _, b = args.seeds.partition("-")
    seeds = list(range(int(a), int(b or a) + 1))
    root = Path(args.root)
    root.mkdir(parents=True, exist_ok=True)
    names = list(MODELS)
    if args.only:
        keep = args.only.split(",")
        names = [n for n in names if n.split(" (")[0] in keep]
    lines = [
        "| model | rule | runs | resets | warnings | non-finite | active | alive late | "
        "chatter (max motor) | saturation | upside down | off floor | path m |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def slug(name: str) -> str:
        return name.split(" (")[0].replace(" ", "_")

    # seed by seed, so that an interrupted measurement has every model at the first seeds
    for seed in [] if args.table_only else seeds:
        for name in names:
            for rule in run_rules:
                out = root / f"{slug(name)}-{rule}-s{seed}-{args.steps}"
                run(model_file(MODELS[name]), rule, seed, args.steps, out)
                print(slug(name), rule, seed, "done", flush=True)
    for name in names:
        for rule in RULES:
            rows = []
            for seed in seeds:
                out = root / f"{slug(name)}-{rule}-s{seed}-{args.steps}"
                if args.table_only and not out.exists():
                    continue
                rows.append(row(out))
                print(slug(name), rule, seed, rows[-1], flush=True)
            if not rows:
                continue
            ok = [r for r in rows if r["runs"]]
            if args.pictures and ok and rule == "homeokinetic":
                picture(
                    root / f"{slug(name)}-{rule}-s{seeds[0]}-{args.steps}",
                    Path(args.pictures) / f"{slug(name)}.png",
                )
            if not ok:
                lines.append(f"| {name} | {rule} | no: {rows[0]['why']} |" + " |" * 10)
                continue

            def col(key: str, rows: list[dict] = ok) -> list[float]:
                return [r[key] for r in rows if key in r]

            lines.append(
                f"| {name} | {rule} | {len(ok)}/{len(rows)} | {sum(col('resets'))} | "
                f"{sum(col('warnings'))} | {sum(col('nonfinite'))} | {fmt(col('active'))} | "
                f"{sum(col('alive_late'))}/{len(ok)} | {fmt(col('chatter'))} "
                f"({fmt(col('chatter_max'))}) | {fmt(col('saturation'))} | "
                f"{fmt(col('upside_down'))} | {fmt(col('off_floor'))} | "
                f"{fmt(col('path'), pct=False)} |"
            )
    table = "\n".join(lines)
    print(table)
    if args.out:
        Path(args.out).write_text(table + "\n")


if __name__ == "__main__":
    main()
