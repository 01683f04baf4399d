"""An RL run's directory: create, train in chunks, evaluate, checkpoint, resume.

Layout (docs/rl.md)::

    config.toml          the RLConfig (every setting)
    meta.json            versions, git revision, command, start time, env spaces
    run.lock             the writer's lock (storage.lock)
    manifest.json        every file with its size and SHA-256 (storage.manifest)
    curves/train.parquet one row per finished training episode
    curves/eval.parquet  one row per evaluation episode (policy alone, deterministic)
    checkpoints/step-N/  model.zip (SB3), replay_buffer.pkl (SB3), explorer/member-RR.npz
                         (the controllers' save), envs.pkl (env states, RNG states),
                         state.json (schedule, counters, timings)
    summary.json         final evaluation and DEP's share of the training wall time
    report.html          settings, provenance, the learning curves

SB3 drives its own loop; the run calls ``learn`` once per evaluation interval (the same
chunks whether or not the run was interrupted), evaluates, and checkpoints every
``checkpoint_every`` steps, so a resumed run continues the uninterrupted one bit for bit
(see :func:`resume` for where it cannot).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from homeokinesis._version import __version__
from homeokinesis.config import from_mapping, to_mapping
from homeokinesis.errors import ConfigError, HomeokinesisError
from homeokinesis.rl import checkpoint, curves, env_state
from homeokinesis.rl.build import agent_kwargs, attach_explorer, make_vec, sensor_kind
from homeokinesis.rl.config import RLConfig
from homeokinesis.storage.files import write_atomic
from homeokinesis.storage.layout import clear_but_lock, is_run_dir, undo_claim
from homeokinesis.storage.lock import RunLock, command_line
from homeokinesis.storage.manifest import Manifest
from homeokinesis.storage.manifest import load as load_manifest


def _versions() -> dict[str, Any]:
    import gymnasium
    import mujoco
    import stable_baselines3
    import torch

    from homeokinesis.storage.meta import git_revision

    return {
        "homeokinesis": __version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "git_revision": git_revision(),
    }


def read_config(run_dir: Path) -> RLConfig:
    """The RLConfig of a run directory (ConfigError: missing or invalid)."""
    import tomllib

    path = Path(run_dir) / "config.toml"
    if not path.is_file():
        raise ConfigError(f"{run_dir} is not an RL run directory (no config.toml)")
    return from_mapping(RLConfig, tomllib.loads(path.read_text()), context=str(path))


class Run:
    """A run directory being written: the agent, its envs, curves and checkpoints.

    Made by :func:`create` or :func:`resume`; holds the directory's lock until
    :meth:`close`.
    """

    def __init__(self, cfg: RLConfig, out: Path, lock: RunLock, manifest: Manifest) -> None:
        import torch

        torch.set_num_threads(cfg.torch_threads)
        self.cfg, self.out, self.lock, self.manifest = cfg, Path(out), lock, manifest
        self.vec = make_vec(cfg)
        self.eval_vec = make_vec(dataclasses.replace(cfg, n_envs=1))
        self.model: Any = None
        self.eval_rows: list[dict[str, Any]] = []
        self.train_seconds = 0.0  # wall time inside SB3's learn
        self.eval_seconds = 0.0

    # ---- the loop
    def train(self, *, until: int | None = None, progress: bool = True) -> None:
        """Train to cfg.steps: learn a chunk, evaluate, checkpoint where due.

        Args:
            until: stop at the first checkpoint at or after this step instead (as an
                interrupted run would: resume continues it), without the summary.
        """
        cfg, model = self.cfg, self.model
        stop = cfg.steps if until is None else min(until, cfg.steps)
        if model.num_timesteps == 0 and not self.eval_rows:
            self.evaluate()
        while model.num_timesteps < cfg.steps:
            end = min((model.num_timesteps // cfg.eval_every + 1) * cfg.eval_every, cfg.steps)
            t0 = time.perf_counter()
            model.learn(end - model.num_timesteps, reset_num_timesteps=False)
            self.train_seconds += time.perf_counter() - t0
            self.evaluate()
            if progress:
                last = [r["return"] for r in self.eval_rows if r["step"] == model.num_timesteps]
                print(
                    f"step {model.num_timesteps}/{cfg.steps}: eval return "
                    f"{np.mean(last):.4g} ± {np.std(last):.3g}",
                    file=sys.stderr,
                )
            done = model.num_timesteps >= cfg.steps
            if done or model.num_timesteps % cfg.checkpoint_every == 0:
                self.checkpoint()
                if model.num_timesteps >= stop and not done:
                    return
        self.finish()

    def evaluate(self) -> None:
        """cfg.eval_episodes episodes of the deterministic policy alone (no explorer)."""
        from stable_baselines3.common.evaluation import evaluate_policy

        t0 = time.perf_counter()
        step = int(self.model.num_timesteps)
        # a seed of its own per evaluation: the same episodes whatever came before
        self.eval_vec.seed(int(np.random.SeedSequence([self.cfg.seed, step]).generate_state(1)[0]))
        returns, lengths = evaluate_policy(
            self.model,
            self.eval_vec,
            n_eval_episodes=self.cfg.eval_episodes,
            deterministic=True,
            return_episode_rewards=True,
            warn=False,
        )
        for k, (r, n) in enumerate(zip(returns, lengths)):
            self.eval_rows.append(
                {"step": step, "episode": k, "return": float(r), "length": int(n)}
            )
        self.eval_seconds += time.perf_counter() - t0

    # ---- storage
    def write_curves(self) -> dict[Path, dict[str, Any]]:
        folder = self.out / "curves"
        folder.mkdir(exist_ok=True)
        files = {
            folder / "train.parquet": curves.write(
                folder / "train.parquet", self.model.train_episodes, curves.TRAIN
            ),
            folder / "eval.parquet": curves.write(
                folder / "eval.parquet", self.eval_rows, curves.EVAL
            ),
        }
        return {p: {"rows": n} for p, n in files.items()}

    def checkpoint(self) -> Path:
        """Write checkpoints/step-N and the curves; drop the older checkpoints."""
        return checkpoint.write(self)

    def finish(self) -> None:
        """summary.json and report.html."""
        from homeokinesis.rl.report import write_report

        write_atomic(self.out / "summary.json", json.dumps(summary(self), indent=1) + "\n")
        write_report(self.out)

    def close(self) -> None:
        self.vec.close()
        self.eval_vec.close()
        self.lock.release()


def summary(run: Run) -> dict[str, Any]:
    """The final evaluation and the explorer's share of the training wall time."""
    m = run.model
    last = [r["return"] for r in run.eval_rows if r["step"] == m.num_timesteps]
    ex_s = 0.0 if m.explorer is None else m.explorer.seconds
    return {
        "step": int(m.num_timesteps),
        "final_eval_mean": float(np.mean(last)) if last else None,
        "final_eval_sd": float(np.std(last)) if last else None,
        "train_episodes": len(m.train_episodes),
        "explorer_actions": m.schedule.explorer_actions,
        "policy_actions": m.schedule.policy_actions,
        "explorer_seconds": ex_s,
        "train_seconds": run.train_seconds,
        # None without an explorer (scheme none)
        "explorer_share_of_train_time": (
            ex_s / run.train_seconds if run.train_seconds and m.explorer is not None else None
        ),
        # all the exploration adds to a step: the schedule, the explorer, reading sensors
        "exploration_seconds": m.exploration_seconds,
        "exploration_share_of_train_time": (
            m.exploration_seconds / run.train_seconds
            if run.train_seconds and m.explorer is not None
            else None
        ),
        "nonfinite_truncations": sum(bool(e["nonfinite"]) for e in m.train_episodes),
    }


def create(cfg: RLConfig, out: Path, *, overwrite: bool = False) -> Run:
    """Claim ``out``, write config.toml and meta.json, build the agent; return the Run.

    Raises:
        HomeokinesisError: ``out`` is a run already (use resume), or is in use.
        Whatever stops the set-up (an env that cannot be built, a setting SB3 refuses)
        leaves ``out`` as it was, released.
    """
    out = Path(out)
    existed = out.exists()
    replace = existed and any(out.iterdir())
    if replace:
        if not overwrite:
            raise HomeokinesisError(
                f"{out} is not empty; resume it with --resume, or choose another --out"
            )
        if not is_run_dir(out):  # never delete a folder that is not a run of ours
            raise HomeokinesisError(f"{out} is not a run directory: it is not overwritten")
    out.mkdir(parents=True, exist_ok=True)
    lock = RunLock(out, "rl")
    if replace:
        lock.acquire()  # refused while another process writes it (a stale lock is taken)
    else:
        lock.claim()
    try:
        if replace:
            clear_but_lock(out)
        return _set_up(cfg, out, lock)
    except BaseException:
        # nothing of a run that never started stays behind: the same command, corrected,
        # may use the same --out
        undo_claim(out, lock, created=not existed)
        raise


def _set_up(cfg: RLConfig, out: Path, lock: RunLock) -> Run:
    """Write config.toml and meta.json into the claimed ``out``, build the agent."""
    from homeokinesis.rl.agents import ALGOS
    from homeokinesis.storage.tomlfile import to_toml

    manifest = Manifest(out)
    write_atomic(out / "config.toml", to_toml(to_mapping(cfg)))
    run = Run(cfg, out, lock, manifest)
    env0 = run.vec.envs[0]
    meta = {
        "kind": "rl",
        **_versions(),
        "command": command_line(),
        "argv": sys.argv,
        "started": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "env": cfg.env,
        "observation_shape": list(run.vec.observation_space.shape),
        "action_shape": list(run.vec.action_space.shape),
        "explorer_senses": sensor_kind(cfg, env0),
        "env_restorable": all(env_state.restorable(e) for e in run.vec.envs),
    }
    write_atomic(out / "meta.json", json.dumps(meta, indent=1) + "\n")
    manifest.add({out / "config.toml": {}, out / "meta.json": {}})
    run.model = ALGOS[cfg.algo]("MlpPolicy", run.vec, **agent_kwargs(cfg, run.vec))
    attach_explorer(cfg, run.model)
    return run


def latest_checkpoint(run_dir: Path) -> Path | None:
    """The newest complete checkpoint folder of a run directory, or None."""
    return checkpoint.latest(run_dir)


def resume(run_dir: Path, *, steps: int | None = None) -> Run:
    """Continue a run from its latest checkpoint (``steps``: a new total, to extend it).

    Bit for bit as the uninterrupted run where every env's state is captured
    (:func:`homeokinesis.rl.env_state.restorable`: Gymnasium's MuJoCo envs, ours); an
    env that is not is reset instead, so its episode at the checkpoint is cut short.

    Raises:
        HomeokinesisError: not an RL run, no checkpoint, or the directory is in use.
    """
    run_dir = Path(run_dir)
    cfg = read_config(run_dir)
    if steps is not None:
        cfg = dataclasses.replace(cfg, steps=steps)
    ckpt = checkpoint.latest(run_dir)
    if ckpt is None:
        raise HomeokinesisError(f"{run_dir} has no complete checkpoint to resume from")
    lock = RunLock(run_dir, "resume")
    lock.acquire()
    try:
        manifest = Manifest(run_dir, load_manifest(run_dir))
        if steps is not None:  # the new total is the run's setting from now on
            from homeokinesis.storage.tomlfile import to_toml

            write_atomic(run_dir / "config.toml", to_toml(to_mapping(cfg)))
            manifest.add({run_dir / "config.toml": {}})
        run = Run(cfg, run_dir, lock, manifest)
        checkpoint.restore(run, ckpt)
    except BaseException:
        lock.release()
        raise
    return run
