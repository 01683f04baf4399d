"""The settings of an RL run with self-organised exploration: one frozen, validated dataclass."""

from __future__ import annotations

from dataclasses import dataclass

from homeokinesis.config import param, validate
from homeokinesis.errors import ConfigError
from homeokinesis.rl.schemes import ExploreConfig

ALGOS = ("sac", "td3")
SENSORS = ("auto", "observation", "muscle", "joint")
REWARDS = ("auto", "none", "forward")


@dataclass(frozen=True)
class RLConfig:
    """An RL run: the env, the algorithm, the budget and the exploration (docs/rl.md)."""

    env: str = param(
        "InvertedPendulum-v5",
        "a Gymnasium env id (e.g. Ant-v5, homeokinesis/MyoLegsWalk-v0, homeokinesis/Snake-v0) "
        "or a MuJoCo model file (.xml), wired as homeokinesis run wires it",
    )
    algo: str = param("sac", "the off-policy algorithm of Stable-Baselines3", choices=ALGOS)
    steps: int = param(100_000, "env steps of the run, all envs together", ge=1)
    seed: int = param(0, "seed of everything: envs, networks, explorer, schedule", ge=0)
    n_envs: int = param(1, "envs stepped together (one batched explorer)", ge=1)
    max_episode_steps: int | None = param(
        None, "time limit of an episode, env steps (unset: the env's own; model files 1000)", ge=1
    )
    reward: str = param(
        "auto",
        "our robots' envs and model files: none, or forward (the centre's displacement "
        "along +x per step, m); auto: forward there, the env's own reward elsewhere",
        choices=REWARDS,
    )
    sensors: str = param(
        "auto",
        "what the explorer senses: muscle (lengths, running min/max), joint (actuated joint "
        "angles), observation; auto: muscle or joint on a MuJoCo env, else observation",
        choices=SENSORS,
    )
    force_scale: float = param(0.0, "muscle sensors: weight of the normalised force", ge=0.0)
    eval_every: int = param(5000, "env steps between evaluations (policy alone)", ge=1)
    eval_episodes: int = param(5, "episodes per evaluation, deterministic policy", ge=1)
    checkpoint_every: int = param(
        10_000, "env steps between checkpoints; a multiple of eval_every", ge=1
    )
    learning_rate: float = param(3e-4, "Adam's step size", gt=0.0)
    buffer_size: int = param(1_000_000, "replay buffer capacity, transitions", ge=1)
    batch_size: int = param(256, "minibatch size", ge=1)
    gamma: float = param(0.99, "discount", gt=0.0, le=1.0)
    net_arch: tuple[int, ...] = param((256, 256), "hidden layers of actor and critic")
    action_noise: float = param(0.1, "td3: sd of the Gaussian action noise (scaled)", ge=0.0)
    torch_threads: int = param(1, "torch's CPU threads", ge=1)
    explore: ExploreConfig = param(default_factory=ExploreConfig, help="the exploration")

    def __post_init__(self) -> None:
        validate(self)
        if self.checkpoint_every % self.eval_every:
            raise ConfigError(
                f"checkpoint_every = {self.checkpoint_every} is not a multiple of "
                f"eval_every = {self.eval_every}"
            )
        if any(n < 1 for n in self.net_arch):
            raise ConfigError(f"net_arch = {self.net_arch}: every layer needs >= 1 unit")
