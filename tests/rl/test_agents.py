"""SB3's SAC and TD3 with the explorer: the env gets, and the replay buffer stores, the
action executed, whichever chose it."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from homeokinesis.rl.agents import ALGOS
from homeokinesis.rl.build import agent_kwargs, attach_explorer, make_vec
from homeokinesis.rl.config import RLConfig
from homeokinesis.rl.schemes import ExploreConfig


def _agent(algo: str, scheme: str, steps: int = 240, n_envs: int = 1):
    cfg = RLConfig(
        env="Pendulum-v1",  # action bounds [-2, 2]: scaled and executed actions differ
        algo=algo,
        steps=steps,
        n_envs=n_envs,
        batch_size=16,
        net_arch=(16,),
        explore=ExploreConfig(
            scheme=scheme, warmup_steps=60, intervention_proba=0.1, intervention_length=4
        ),
    )
    vec = make_vec(cfg)
    model = ALGOS[algo]("MlpPolicy", vec, **agent_kwargs(cfg, vec))
    attach_explorer(cfg, model)
    sent, acts, ys = [], [], []
    step_async = vec.step_async
    vec.step_async = lambda a: (sent.append(np.array(a)), step_async(a))[1]
    decide = model.schedule.decide
    model.schedule.decide = lambda t: (r := decide(t), acts.append(r[0].copy()))[0]
    if model.explorer is not None:
        explore = model.explorer.step
        model.explorer.step = lambda x, rows=None: (y := explore(x, rows), ys.append(y.copy()))[0]
    model.learn(steps)
    return model, np.array(sent), np.array(acts), ys


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_buffer_stores_the_executed_action(algo):
    model, sent, acts, ys = _agent(algo, "stoch_switch")
    n = len(sent)
    stored = model.replay_buffer.actions[:n, 0]  # scaled, float32
    # the env got exactly the stored action, mapped onto its bounds
    np.testing.assert_allclose(sent[:, 0], 2.0 * stored, rtol=0, atol=1e-6)  # float32 buffer
    ys = np.array(ys)[:, 0]
    assert len(ys) == n  # stoch_switch steps the explorer on every step (no test episode)
    explorer = acts[:, 0]
    assert explorer[:60].all()  # the warm-up is the explorer's
    assert 0 < explorer[60:].sum() < n - 60
    np.testing.assert_array_equal(stored[explorer], ys[explorer].astype(np.float32))
    # where the policy acted, its action stands (the explorer's would differ)
    assert not np.allclose(stored[~explorer], ys[~explorer].astype(np.float32))
    assert model.schedule.explorer_actions == explorer.sum()


def test_dep_only_executes_only_the_explorer():
    model, sent, acts, ys = _agent("sac", "dep_only", steps=100)
    np.testing.assert_array_equal(
        model.replay_buffer.actions[:100, 0], np.array(ys)[:, 0].astype(np.float32)
    )


def test_none_never_steps_an_explorer():
    model, sent, acts, ys = _agent("sac", "none", steps=80)
    assert model.explorer is None and not acts.any()
    assert len(model.train_episodes) == 0  # Pendulum's episodes are 200 steps


def test_vector_envs_step_one_batch():
    model, sent, acts, ys = _agent("sac", "stoch_switch", steps=120, n_envs=3)
    assert model.explorer.batch.batch == 3
    assert len(ys) == 40 and ys[0].shape == (3, 1)  # one call per vector step
    stored = model.replay_buffer.actions[:40]
    explorer = acts
    np.testing.assert_array_equal(stored[explorer], np.array(ys)[explorer].astype(np.float32))
