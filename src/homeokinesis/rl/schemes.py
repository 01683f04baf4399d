"""Who acts at each env step: the RL policy or the explorer (DEP-RL's schemes).

Schemes (Schumacher et al., ICLR 2023, and its code's agents), per env of a vector:

- ``init_explore``: the explorer alone acts during the first ``warmup_steps`` env steps
  (the replay buffer warms up with its data), then the policy alone.
- ``det_switch``: after the warm-up, blocks of ``dep_length`` explorer steps and
  ``policy_length`` policy steps alternate (counted in env steps of the whole run).
- ``stoch_switch`` (the paper's): after the warm-up the policy acts; the explorer learns on
  every step; at every step on which it does not already act, it takes over with
  probability ``intervention_proba`` for ``intervention_length`` steps (that step included).
- ``dep_only``: the explorer always acts.
- ``none``: the policy always acts (after SB3's own warm-up of uniform random actions).

In every scheme with the explorer, the warm-up (``warmup_steps``, SB3's ``learning_starts``)
is the explorer's: SB3's uniform random actions are replaced. Every ``test_episode_every``-th
training episode of each env (det_switch and stoch_switch) is run by the policy alone and
the explorer is not stepped in it; its data still go into the replay buffer.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from homeokinesis.config import param, validate
from homeokinesis.controllers.registry import rule_config
from homeokinesis.run.config import ControllerConfig

SCHEMES = ("init_explore", "det_switch", "stoch_switch", "dep_only", "none")


def _deprl_dep() -> Any:
    return rule_config("dep", variant="deprl")


@dataclass(frozen=True)
class ExploreConfig:
    """The exploration scheme and the controller that explores (default DEP, DEP-RL's)."""

    scheme: str = param("stoch_switch", "who acts when (docs/rl.md)", choices=SCHEMES)
    intervention_proba: float = param(
        4e-4, "stoch_switch: probability per step that the explorer takes over", ge=0.0, le=1.0
    )
    intervention_length: int = param(
        5, "stoch_switch: env steps the explorer acts once it takes over", ge=1
    )
    dep_length: int = param(1000, "det_switch: env steps of each explorer block", ge=1)
    policy_length: int = param(1000, "det_switch: env steps of each policy block", ge=1)
    test_episode_every: int = param(
        3, "det/stoch_switch: every k-th training episode the policy alone acts (0: never)", ge=0
    )
    warmup_steps: int = param(
        10_000, "env steps before learning starts (SB3 learning_starts); the explorer's", ge=0
    )
    controller: ControllerConfig = param(
        default_factory=_deprl_dep,
        help="the explorer: any rule's settings; controller.rule picks it (default DEP-RL's DEP)",
    )

    def __post_init__(self) -> None:
        validate(self)

    @property
    def uses_explorer(self) -> bool:
        return self.scheme != "none"


class Schedule:
    """The per-env decision of who acts, and whether the explorer is stepped.

    Args:
        cfg: the scheme's settings.
        n_envs: B, envs stepped together.
        seed: seed of the intervention draws (stoch_switch).

    State (checkpointed with :meth:`state` / :meth:`set_state`): the generator, the steps
    left of each env's intervention, each env's episode index and whether it is a test
    episode, and counts of explorer and policy actions.
    """

    def __init__(self, cfg: ExploreConfig, n_envs: int, seed: int) -> None:
        self.cfg = cfg
        self.n_envs = n_envs
        self.rng = np.random.default_rng(seed)
        self.left = np.zeros(n_envs, dtype=np.int64)  # intervention steps left
        self.episode = np.zeros(n_envs, dtype=np.int64)
        self.test = np.zeros(n_envs, dtype=bool)
        self.explorer_actions = 0
        self.policy_actions = 0
        self._mark_tests()

    def _mark_tests(self) -> None:
        k = self.cfg.test_episode_every
        if k > 0 and self.cfg.scheme in ("det_switch", "stoch_switch"):
            self.test[:] = (self.episode + 1) % k == 0

    def decide(self, step: int) -> tuple[np.ndarray, np.ndarray]:
        """Who acts at env step ``step`` (the run's count before this step, all envs).

        Returns:
            (explorer_acts, explorer_steps): bool (B,) each; where the explorer acts it
            is stepped too.
        """
        c, B = self.cfg, self.n_envs
        if c.scheme == "none":
            acts = np.zeros(B, dtype=bool)
            stepped = acts
        elif c.scheme == "dep_only" or step < c.warmup_steps:
            acts = np.ones(B, dtype=bool)
            stepped = acts
        elif c.scheme == "init_explore":
            acts = np.zeros(B, dtype=bool)
            stepped = acts
        elif c.scheme == "det_switch":
            # steps since the warm-up, per env (all envs advance together)
            k = (step - c.warmup_steps) // B
            phase = k % (c.dep_length + c.policy_length)
            acts = np.full(B, phase < c.dep_length) & ~self.test
            stepped = ~self.test
        else:  # stoch_switch
            # one uniform draw per env and step, whatever the state: the stream does not
            # depend on who acted, so a run's draws are the same with any probability
            u = self.rng.random(B)
            start = (self.left == 0) & (u < c.intervention_proba) & ~self.test
            self.left[start] = c.intervention_length
            acts = self.left > 0
            self.left[acts] -= 1
            stepped = ~self.test
        n = int(acts.sum())
        self.explorer_actions += n
        self.policy_actions += B - n
        return acts, stepped

    def episodes_done(self, dones: np.ndarray) -> None:
        """Advance the episode count of the envs whose episode ended; mark test episodes."""
        dones = np.asarray(dones, dtype=bool)
        self.episode[dones] += 1
        self.left[dones] = 0  # an intervention does not run into the next episode
        self._mark_tests()

    def state(self) -> dict[str, Any]:
        """Everything needed to continue exactly (JSON-ready)."""
        return {
            "rng": self.rng.bit_generator.state,
            "left": self.left.tolist(),
            "episode": self.episode.tolist(),
            "test": self.test.tolist(),
            "explorer_actions": self.explorer_actions,
            "policy_actions": self.policy_actions,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Continue from :meth:`state`'s output."""
        self.rng.bit_generator.state = state["rng"]
        self.left[:] = state["left"]
        self.episode[:] = state["episode"]
        self.test[:] = state["test"]
        self.explorer_actions = int(state["explorer_actions"])
        self.policy_actions = int(state["policy_actions"])
