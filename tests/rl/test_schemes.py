"""Who acts when: each scheme's switching, on a seeded schedule (no RL, no env)."""

import dataclasses

import numpy as np
import pytest

from homeokinesis.errors import ConfigError
from homeokinesis.rl.schemes import ExploreConfig, Schedule


def _runs(acts: np.ndarray) -> list[int]:
    """Lengths of the runs of True in a 1-d bool array."""
    out, n = [], 0
    for a in acts:
        if a:
            n += 1
        elif n:
            out.append(n)
            n = 0
    if n:
        out.append(n)
    return out


def _play(cfg: ExploreConfig, steps: int, n_envs: int = 1, episode: int = 0, seed: int = 0):
    """(acts, stepped), each (steps, n_envs); episodes of ``episode`` steps (0: one)."""
    s = Schedule(cfg, n_envs, seed)
    acts = np.zeros((steps, n_envs), dtype=bool)
    stepped = np.zeros((steps, n_envs), dtype=bool)
    for t in range(steps):
        a, st = s.decide(t * n_envs)
        acts[t], stepped[t] = a, st
        if episode and (t + 1) % episode == 0:
            s.episodes_done(np.ones(n_envs, dtype=bool))
    return acts, stepped, s


def test_none_never_and_dep_only_always():
    a, st, s = _play(ExploreConfig(scheme="none", warmup_steps=10), 100)
    assert not a.any() and not st.any()
    assert s.policy_actions == 100 and s.explorer_actions == 0
    a, st, _ = _play(
        ExploreConfig(scheme="dep_only", warmup_steps=10, test_episode_every=2), 100, 1, 10
    )
    assert a.all() and st.all()  # no test episodes for dep_only


def test_init_explore_until_warm():
    # warm-up in env steps of all envs (SB3's num_timesteps): 2 envs, 19 vector steps
    a, st, _ = _play(ExploreConfig(scheme="init_explore", warmup_steps=37), 100, n_envs=2)
    assert a[:19].all() and not a[19:].any()
    assert np.array_equal(a, st)


def test_warmup_is_the_explorers_in_every_scheme():
    for scheme in ("det_switch", "stoch_switch"):
        a, _, _ = _play(ExploreConfig(scheme=scheme, warmup_steps=25, intervention_proba=0), 60)
        assert a[:25].all(), scheme


def test_det_switch_blocks():
    cfg = ExploreConfig(
        scheme="det_switch", warmup_steps=0, dep_length=7, policy_length=3, test_episode_every=0
    )
    a, st, _ = _play(cfg, 100)
    assert _runs(a[:, 0]) == [7] * 10
    assert st.all()  # the explorer learns on every step, also while the policy acts
    assert a.sum() == 70


def test_stoch_switch_proportion_and_lengths():
    p, L, T = 0.01, 5, 200_000
    cfg = ExploreConfig(
        scheme="stoch_switch",
        warmup_steps=0,
        intervention_proba=p,
        intervention_length=L,
        test_episode_every=0,
    )
    a, st, s = _play(cfg, T)
    runs = _runs(a[:, 0])
    # every intervention lasts L steps; two may touch (one starts right after another)
    assert all(r % L == 0 for r in runs)
    # a start is drawn on each step with no intervention going on: a renewal process whose
    # cycle is 1/p policy steps (mean) plus L explorer steps
    expected = L / (1 / p + L)
    frac = a.mean()
    assert abs(frac - expected) < 4 * np.sqrt(expected * (1 - expected) * L / T)
    assert st.all()
    assert s.explorer_actions == a.sum()


def test_stoch_switch_is_seeded_and_envs_independent():
    cfg = ExploreConfig(scheme="stoch_switch", warmup_steps=0, intervention_proba=0.05)
    a1, _, _ = _play(cfg, 2000, n_envs=3, seed=4)
    a2, _, _ = _play(cfg, 2000, n_envs=3, seed=4)
    a3, _, _ = _play(cfg, 2000, n_envs=3, seed=5)
    assert np.array_equal(a1, a2) and not np.array_equal(a1, a3)
    assert not np.array_equal(a1[:, 0], a1[:, 1])


def test_test_episodes_are_the_policys_alone():
    cfg = ExploreConfig(
        scheme="stoch_switch", warmup_steps=0, intervention_proba=1.0, test_episode_every=3
    )
    a, st, s = _play(cfg, 90, n_envs=1, episode=10)
    per_episode = a[:, 0].reshape(9, 10)
    stepped = st[:, 0].reshape(9, 10)
    for e in range(9):
        is_test = (e + 1) % 3 == 0
        assert per_episode[e].all() != is_test, e
        assert stepped[e].all() != is_test, e
    assert s.episode[0] == 9


def test_intervention_ends_with_its_episode():
    cfg = ExploreConfig(
        scheme="stoch_switch", warmup_steps=0, intervention_length=50, test_episode_every=0
    )
    s = Schedule(dataclasses.replace(cfg, intervention_proba=1.0), 1, 0)
    s.decide(0)
    assert s.left[0] == 49
    s.episodes_done(np.array([True]))
    assert s.left[0] == 0


def test_state_round_trip_continues_exactly():
    cfg = ExploreConfig(scheme="stoch_switch", warmup_steps=0, intervention_proba=0.1)
    s = Schedule(cfg, 2, 1)
    for t in range(50):
        s.decide(t)
    t2 = Schedule(cfg, 2, 99)
    t2.set_state(s.state())
    for t in range(50, 200):
        a, b = s.decide(t), t2.decide(t)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


@pytest.mark.parametrize(
    ("key", "value"),
    [("scheme", "noise"), ("intervention_proba", 1.5), ("intervention_length", 0)],
)
def test_bad_settings_are_named(key, value):
    with pytest.raises(ConfigError, match=key):
        ExploreConfig(**{key: value})
