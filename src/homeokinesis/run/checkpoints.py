"""What a checkpoint holds, and whether a configuration agrees with it.

A checkpoint is a folder ``checkpoints/step-NNNNNNNNNN`` with ``state.json`` (the step,
the generators, the controllers' files and the run's configuration), the world's state
and each controller's; :class:`homeokinesis.run.runner.Simulation` writes and reads
them. Here: finding the newest, reading its state.json, and comparing a configuration
with the one it was written under (what a resume may change and what it may not).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from homeokinesis.config import to_mapping
from homeokinesis.errors import HomeokinesisError
from homeokinesis.run.config import RunConfig, upgrade_run_mapping
from homeokinesis.storage import manifest

# 2: state.json also holds the run's configuration (format 1 is still read)
CHECKPOINT_FORMAT = 2


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The newest complete checkpoint of a run (the newest listed in its manifest, or
    the newest folder of a run without one), or None. Not verified: see rundir.resume."""
    root = Path(run_dir) / "checkpoints"
    try:
        files = manifest.load(run_dir)
    except manifest.ManifestError:
        files = None
    if files is not None:
        steps = sorted(manifest.checkpoints(files))
        return root / f"step-{steps[-1]:010d}" if steps else None
    found = sorted(p for p in root.glob("step-*") if p.name[5:].isdigit())
    return found[-1] if found else None


def read_state(checkpoint_dir: Path) -> dict[str, Any]:
    """A checkpoint's state.json, checked for its format.

    Raises:
        HomeokinesisError: it is missing, not JSON, or of an unknown format.
    """
    path = Path(checkpoint_dir) / "state.json"
    try:
        state = json.loads(path.read_text())
    except FileNotFoundError:
        raise HomeokinesisError(f"{path} is missing: the checkpoint is incomplete") from None
    except (OSError, ValueError) as exc:
        raise HomeokinesisError(f"{path} is damaged ({exc})") from None
    if not isinstance(state, dict) or state.get("format") not in (1, CHECKPOINT_FORMAT):
        raise HomeokinesisError(f"{checkpoint_dir}: unknown checkpoint format")
    return state


def config_mapping(cfg: RunConfig) -> dict[str, Any]:
    """The configuration as JSON data (as stored in state.json and meta.json)."""
    return json.loads(json.dumps(to_mapping(cfg)))


def config_differences(cfg: RunConfig, state: dict[str, Any]) -> list[tuple[str, Any, Any]]:
    """(dotted key, value in ``cfg``, value stored) for each setting that differs from the
    configuration stored with a checkpoint; [] if none is stored (format 1).

    Three things may differ: ``steps`` (a resume may extend a run), ``on_physics_reset``
    (what to do at the simulator's next reset: a run stopped at one goes on through it),
    and ``set_param`` events at or after the checkpoint's step, which have not happened
    yet (``homeokinesis set`` adds them while a run goes on). Everything else determined
    the run so far.
    """
    stored = state.get("config")
    if stored is None:
        return []
    step = int(state.get("step", 0))

    def comparable(mapping: dict[str, Any]) -> dict[str, Any]:
        events = [
            e
            for e in mapping.get("events") or []
            if not (isinstance(e, dict) and e.get("kind") == "set_param" and e["step"] >= step)
        ]
        return _flatten({**mapping, "events": events})

    ours = comparable(config_mapping(cfg))
    theirs = comparable(upgrade_run_mapping(stored))
    free = ("steps", "on_physics_reset")
    keys = [k for k in dict.fromkeys([*ours, *theirs]) if k not in free]
    missing = object()
    return [
        (k, ours.get(k, missing), theirs.get(k, missing))
        for k in keys
        if (json.dumps(ours.get(k)) != json.dumps(theirs.get(k)) or (k in ours) != (k in theirs))
        and not (k not in theirs and k in SAME_AS_BEFORE and ours.get(k) == SAME_AS_BEFORE[k])
    ]


#: Settings added later whose value here is how the runs before them behaved: a
#: checkpoint written before a setting existed agrees with a config that has it at this
#: value (the floor's contact: MuJoCo's default time constant; the amplitude of position
#: targets is not used by a model file's run from before, whose motors map onto their
#: ctrlranges; DEP's global norm per member was the only form).
SAME_AS_BEFORE: dict[str, Any] = {
    "world.floor_timeconst": 0.02,
    "body.amplitude": 0.3,
    "controller.global_scope": "member",
}


def describe_differences(differ: list[tuple[str, Any, Any]], limit: int = 6) -> str:
    """'controller.eps_c = 0.2 here, 0.1 in the checkpoint; seed = ...' (the first few)."""

    def show(v: Any) -> str:
        return "(unset)" if not isinstance(v, (str, int, float, bool, list, dict)) else repr(v)

    parts = [f"{k} = {show(a)} here, {show(b)} in the checkpoint" for k, a, b in differ[:limit]]
    more = f"; and {len(differ) - limit} more" if len(differ) > limit else ""
    return "; ".join(parts) + more


def _flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out or {prefix[:-1]: {}}
    if isinstance(value, list) and any(isinstance(v, dict) for v in value):
        out = {}
        for i, v in enumerate(value):
            out.update(_flatten(v, f"{prefix[:-1]}[{i}]."))
        return out
    return {prefix[:-1]: value}
