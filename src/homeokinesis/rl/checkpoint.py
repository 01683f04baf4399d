"""A run's checkpoint: everything the next chunk of training reads, written and read back.

``checkpoints/step-N/`` holds SB3's model (``model.zip``: networks, optimisers, counters,
last observation), SB3's replay buffer (``replay_buffer.pkl``), the explorer's
controllers (``explorer/member-RR.npz``, each by its ``save``), every env's state and the
torch, NumPy, ``random`` and action-space generators (``envs.pkl``), and the schedule,
the explorer's last sensors, counters and timings (``state.json``). It is written into a
temporary folder, renamed when complete and listed in the manifest; the older ones are
then removed.
"""

from __future__ import annotations

import json
import random
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from homeokinesis.errors import HomeokinesisError
from homeokinesis.rl import curves, env_state
from homeokinesis.storage.files import (
    WriteError,
    dump_pickle,
    fsync_dir,
    fsync_file,
    load_pickle,
    write_atomic,
)
from homeokinesis.storage.manifest import load as load_manifest

CHECKPOINTS = "checkpoints"


def _state(run: Any) -> dict[str, Any]:
    m = run.model
    ex = m.explorer
    return {
        "step": int(m.num_timesteps),
        "schedule": m.schedule.state(),
        "dep_sensors": None if m.dep_sensors is None else m.dep_sensors.tolist(),
        "episode_dep": m._episode_dep.tolist(),
        "explorer_seconds": 0.0 if ex is None else ex.seconds,
        "explorer_calls": 0 if ex is None else ex.calls,
        "exploration_seconds": m.exploration_seconds,
        "train_seconds": run.train_seconds,
        "eval_seconds": run.eval_seconds,
        "train_rows": len(m.train_episodes),
        "eval_rows": len(run.eval_rows),
    }


def write(run: Any) -> Path:
    """Write checkpoints/step-N (in a temporary folder, renamed when complete), the
    curves, and drop the older checkpoints."""
    import torch

    step = int(run.model.num_timesteps)
    final = run.out / CHECKPOINTS / f"step-{step:010d}"
    tmp = final.with_name(f".{final.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    run.model.save(tmp / "model.zip")
    run.model.save_replay_buffer(tmp / "replay_buffer.pkl")
    if run.model.explorer is not None:
        run.model.explorer.save(tmp / "explorer")
    rng = {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),  # noqa: NPY002 (SB3 samples from it)
        "random": random.getstate(),
        "action_space": run.model.action_space.np_random.bit_generator.state,
    }
    envs = [env_state.get_state(e) for e in run.vec.envs]
    dump_pickle({"envs": envs, "rng": rng}, tmp / "envs.pkl")
    write_atomic(tmp / "state.json", json.dumps(_state(run), indent=1) + "\n")
    # on the disk before it is renamed and listed, as a run's own checkpoints: SB3 writes
    # the model and the buffer without syncing, and a crash after the manifest lists
    # them must not leave them empty
    try:
        for f in sorted(tmp.rglob("*")):
            if f.is_file():
                fsync_file(f)
        shutil.rmtree(final, ignore_errors=True)
        tmp.rename(final)
        fsync_dir(final.parent)  # the rename on disk before the old checkpoints go
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise WriteError(final, exc) from None
    listed = {p: {"checkpoint": step} for p in sorted(final.rglob("*")) if p.is_file()}
    listed.update(run.write_curves())
    run.manifest.add(listed)
    for old in (run.out / CHECKPOINTS).glob("step-*"):
        if old != final:
            shutil.rmtree(old, ignore_errors=True)
    run.manifest.remove(lambda rel, e: (run.out / rel).exists())
    return final


def latest(run_dir: Path) -> Path | None:
    """The newest complete checkpoint folder listed in the manifest, or None."""
    files = load_manifest(Path(run_dir)) or {}
    steps = {e["checkpoint"] for e in files.values() if "checkpoint" in e}
    for step in sorted(steps, reverse=True):
        folder = Path(run_dir) / CHECKPOINTS / f"step-{step:010d}"
        if (folder / "state.json").is_file():
            return folder
    return None


def restore(run: Any, ckpt: Path) -> None:
    """Load the checkpoint folder ``ckpt`` into ``run`` (its envs built, no model yet).

    Where an env's state cannot be captured (:func:`env_state.restorable`), SB3 resets
    the envs instead.
    """
    import torch

    from homeokinesis.rl.agents import ALGOS
    from homeokinesis.rl.build import attach_explorer

    cfg, run_dir = run.cfg, run.out
    state = json.loads((ckpt / "state.json").read_text())
    saved = load_pickle(ckpt / "envs.pkl")
    restorable = all(env_state.restorable(e) for e in run.vec.envs)
    if restorable:
        for env, s in zip(run.vec.envs, saved["envs"]):
            env_state.set_state(env, s)
    model = ALGOS[cfg.algo].load(
        ckpt / "model.zip", env=run.vec, device="cpu", force_reset=not restorable
    )
    # SB3's load seeds the envs' next reset and the action space with the run's seed, as
    # at the start of a run: the resumed envs continue their own streams instead
    run.vec._reset_seeds()
    model.action_space.np_random.bit_generator.state = saved["rng"]["action_space"]
    model.load_replay_buffer(ckpt / "replay_buffer.pkl")
    _grow_buffer(model.replay_buffer, min(cfg.buffer_size, cfg.steps), model.num_timesteps)
    run.model = model
    attach_explorer(cfg, model)
    if model.explorer is not None:
        model.explorer.load(ckpt / "explorer")
        model.explorer.seconds = state["explorer_seconds"]
        model.explorer.calls = state["explorer_calls"]
    model.schedule.set_state(state["schedule"])
    model.exploration_seconds = state["exploration_seconds"]
    if restorable and state["dep_sensors"] is not None:
        model.dep_sensors = np.asarray(state["dep_sensors"], dtype=np.float64)
    model._episode_dep[:] = state["episode_dep"]
    model.train_episodes = curves.read(run_dir / "curves" / "train.parquet")[: state["train_rows"]]
    run.eval_rows = curves.read(run_dir / "curves" / "eval.parquet")[: state["eval_rows"]]
    run.train_seconds, run.eval_seconds = state["train_seconds"], state["eval_seconds"]
    # the generators last: building the agent above drew from them
    torch.set_rng_state(saved["rng"]["torch"])
    np.random.set_state(saved["rng"]["numpy"])  # noqa: NPY002 (SB3 samples from it)
    random.setstate(saved["rng"]["random"])


def _grow_buffer(buffer: Any, capacity: int, steps_done: int) -> None:
    """Give a replay buffer loaded from a checkpoint the capacity the run has now.

    A run allocates min(buffer_size, steps) transitions; a resume that extends ``steps``
    loads the buffer at its old size, which would then start overwriting its oldest
    transitions where the longer run keeps them. Every per-step array grows to the new
    capacity (zeros beyond, as SB3 allocates them) and the write position carries on,
    so the buffer holds and samples what that of a run set up with the new total holds
    at this step. Only SB3's plain ``ReplayBuffer`` of arrays is grown.

    Raises:
        HomeokinesisError: the buffer wrapped around already (its oldest transitions
            are gone, as they are not in the longer run), or is of another kind.
    """
    from stable_baselines3.common.buffers import ReplayBuffer

    per_env = max(capacity // buffer.n_envs, 1)
    old = buffer.buffer_size
    if per_env <= old:
        return
    if type(buffer) is not ReplayBuffer or buffer.optimize_memory_usage:
        raise HomeokinesisError(
            f"a {type(buffer).__name__} cannot grow to the extended run's capacity "
            "(resume without --steps)"
        )
    written = steps_done // buffer.n_envs  # rows written so far
    if written > old or (buffer.full and written != old):
        raise HomeokinesisError(
            f"the replay buffer wrapped around at {old} transitions per env; it cannot "
            "grow to the extended run's capacity (resume without --steps)"
        )
    for name, value in list(vars(buffer).items()):
        if isinstance(value, np.ndarray) and value.ndim >= 1 and value.shape[0] == old:
            grown = np.zeros((per_env, *value.shape[1:]), dtype=value.dtype)
            grown[:old] = value
            setattr(buffer, name, grown)
    if buffer.full:  # it had just filled: the extended run goes on writing after it
        buffer.pos, buffer.full = old, False
    buffer.buffer_size = per_env
