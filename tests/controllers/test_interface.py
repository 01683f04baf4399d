"""Every registered rule behind the one controller interface (make_controller & co)."""

from __future__ import annotations

import numpy as np
import pytest

from homeokinesis import ConfigError, SensorError
from homeokinesis.controllers import (
    RULES,
    Controller,
    load_controller,
    make_controller,
    rule_config,
)
from homeokinesis.controllers.fused import fused_step

ALL = sorted(RULES)


def drive(ctrl: Controller, steps: int, seed: int = 0) -> np.ndarray:
    """A closed loop with the linear plant x' = 0.8 y + noise; returns the motor rows."""
    rng = np.random.default_rng(seed)
    x = np.zeros(ctrl.n_sensors)
    ys = np.empty((steps, ctrl.n_motors))
    for t in range(steps):
        y = ctrl.step(x)
        ys[t] = y
        x = 0.8 * np.resize(y, ctrl.n_sensors) + 0.05 * rng.uniform(-1, 1, ctrl.n_sensors)
    return ys


def state(ctrl: Controller) -> dict[str, np.ndarray]:
    return {k: v.copy() for k, v in ctrl.params().items()}


@pytest.mark.parametrize("rule", ALL)
def test_interface_shapes_and_views(rule):
    ctrl = make_controller(rule, 4, 3, seed=1)
    assert isinstance(ctrl, Controller)
    assert ctrl.rule == rule
    p = ctrl.params()
    assert p["C"].shape == (3, 4) and p["h"].shape == (3,)
    for v in p.values():
        assert not v.flags.writeable
    ys = drive(ctrl, 300)
    assert ys.shape == (300, 3) and np.all(np.abs(ys) <= 1.0)
    assert all(np.all(np.isfinite(v)) for v in ctrl.params().values())
    names = ctrl.stats_names()
    assert names and set(ctrl.stats()) == set(names)
    assert ctrl.stats_view().shape == (len(names),) and not ctrl.stats_view().flags.writeable
    assert ctrl.inspect()["rule"] == rule


@pytest.mark.parametrize("rule", ALL)
def test_views_are_live(rule):
    ctrl = make_controller(rule, 3, 3, seed=0)
    C = ctrl.params()["C"]
    before = C.copy()
    drive(ctrl, 200)
    assert not np.array_equal(C, before), "params() must be live views of the state"


@pytest.mark.parametrize("rule", ALL)
def test_save_load_continues_bit_for_bit(rule, tmp_path):
    a = make_controller(rule, 3, 3, seed=2)
    drive(a, 150)
    a.save(tmp_path / "c.npz")
    b = load_controller(tmp_path / "c.npz")
    assert type(b) is type(a) and b.config == a.config
    ya, yb = drive(a, 200, seed=5), drive(b, 200, seed=5)
    assert np.array_equal(ya, yb)
    for k, v in a.params().items():
        assert np.array_equal(v, b.params()[k])


@pytest.mark.parametrize("rule", ALL)
def test_bad_input_changes_nothing(rule):
    ctrl = make_controller(rule, 3, 2, seed=0)
    drive(ctrl, 50)
    before = state(ctrl)
    t = ctrl.t
    for bad in (np.zeros(4), np.array([0.0, np.nan, 0.0]), np.array([1j, 0, 0]), "abc"):
        with pytest.raises(SensorError):
            ctrl.step(bad)
    assert ctrl.t == t
    for k, v in before.items():
        assert np.array_equal(v, ctrl.params()[k])


@pytest.mark.parametrize("rule", ALL)
def test_step_no_learning_freezes_parameters(rule):
    ctrl = make_controller(rule, 3, 3, seed=0)
    drive(ctrl, 100)
    before = state(ctrl)
    rng = np.random.default_rng(0)
    for _ in range(50):
        ctrl.step_no_learning(rng.uniform(-1, 1, 3))
    after = state(ctrl)
    # the rules' parameters (C, h and the model) stay; DEP's h follows its own rule
    for k in ("A", "S", "b", "C_update"):
        if k in before:
            assert np.array_equal(before[k], after[k]), k


@pytest.mark.parametrize("own", [True, False], ids=["cached", "closure"])
@pytest.mark.parametrize("rule", ALL)
def test_fused_step_equals_separate_calls(rule, own):
    """The runner's one-call path gives the same numbers as step() to the bit: each
    rule's own cached wired_step, and the closure built for a rule without one."""
    a = make_controller(rule, 3, 3, seed=4)
    b = make_controller(rule, 3, 3, seed=4)
    k = b.kernel()
    assert k.wired is not None  # every rule of ours has its own
    wired = k.wired if own else fused_step(k.step_one)
    rng = np.random.default_rng(1)
    src = np.zeros(3)
    x, noisy, y, dst = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)
    for _ in range(300):
        src[:] = rng.uniform(-2, 2, 3)
        noise = rng.uniform(-0.1, 0.1, 3)
        ya = a.step(src / 2.0 + noise) * 3.0
        status = wired(src, 2.0, noise, x, noisy, k.buf, k.ist, k.par, y, dst, 3.0, True)
        assert status == 0
        assert np.array_equal(ya, dst)


@pytest.mark.parametrize("rule", ALL)
def test_set_param_validates_and_keeps_state(rule):
    ctrl = make_controller(rule, 3, 3, seed=0)
    drive(ctrl, 20)
    before = state(ctrl)
    cfg = ctrl.config
    with pytest.raises(ConfigError, match="valid keys"):
        ctrl.set_param("no_such_setting", 1.0)
    assert ctrl.config == cfg
    for k, v in before.items():
        assert np.array_equal(v, ctrl.params()[k])


def test_make_controller_errors_name_the_valid_choices():
    with pytest.raises(ConfigError, match="valid rules: .*homeokinetic"):
        make_controller("sux", 2, 2)
    with pytest.raises(ConfigError, match="unknown setting 'epsc'.*valid keys"):
        make_controller("homeokinetic", 2, 2, epsc=0.1)
    with pytest.raises(ConfigError, match="n_motors must be a positive integer"):
        make_controller("homeokinetic", 2, 0)


def test_make_controller_takes_config_and_overrides():
    cfg = rule_config("homeokinetic", eps_c=0.3)
    ctrl = make_controller("homeokinetic", 2, 2, config=cfg, eps_a=0.05)
    assert ctrl.config.eps_c == 0.3 and ctrl.config.eps_a == 0.05
    if len(RULES) > 1:
        other = next(r for r in ALL if r != "homeokinetic")
        with pytest.raises(ConfigError, match="takes"):
            make_controller(other, 2, 2, config=cfg)


def test_load_controller_rejects_garbage(tmp_path):
    from homeokinesis import HomeokinesisError

    p = tmp_path / "x.npz"
    p.write_bytes(b"not a controller")
    with pytest.raises(HomeokinesisError, match="not a controller file"):
        load_controller(p)


@pytest.mark.parametrize("rule", ALL)
def test_a_batch_steps_only_the_members_asked_for(rule):
    """step_members: the members asked for step as alone; the others keep their state
    bit for bit (an RL env whose episode the policy runs alone)."""
    from homeokinesis import Batched

    B, n = 3, 3
    batch = Batched(rule, B, n, n, seed=7)
    singles = [batch.member(r) for r in range(B)]
    rng = np.random.default_rng(1)
    rows = np.array([True, False, True])
    for k in range(60):
        X = rng.uniform(-1, 1, (B, n))
        mask = rows if k % 3 else np.ones(B, bool)
        Y = batch.step_members(X, mask)
        for r, c in enumerate(singles):
            if mask[r]:
                assert np.array_equal(Y[r], c.step(X[r]))
    for name, v in batch.params().items():
        for r, c in enumerate(singles):
            assert np.array_equal(v[r], c.params()[name]), name


@pytest.mark.parametrize("rule", ALL)
def test_a_batch_steps_like_its_members_alone(rule):
    from homeokinesis import Batched

    B, n = 4, 3
    batch = Batched(rule, B, n, n, seed=7)
    singles = [batch.member(r) for r in range(B)]
    # the rule's own step, cached on disk beside its kernel (fused.batch_step's closure,
    # for other rules, is checked against single controllers in test_dep.py)
    assert batch._run_kernel is type(singles[0]).batch_step
    rng = np.random.default_rng(0)
    for _ in range(120):
        X = rng.uniform(-1, 1, (B, n))
        Y = batch.step(X)
        for r, c in enumerate(singles):
            assert np.array_equal(Y[r], c.step(X[r]))
    for name, v in batch.params().items():
        for r, c in enumerate(singles):
            assert np.array_equal(v[r], c.params()[name]), name
    X[2, 1] = np.nan
    before = batch.params()["C"].copy()
    with pytest.raises(SensorError, match="row 2"):
        batch.step(X)
    assert np.array_equal(before, batch.params()["C"])


@pytest.mark.parametrize("rule", ALL)
def test_a_threaded_batch_gives_the_same_bits(rule):
    from homeokinesis import Batched

    a = Batched(rule, 8, 3, 3, seed=1)
    b = Batched(rule, 8, 3, 3, seed=1, threads=2)
    assert b._run_kernel is type(a.member(0)).batch_step_threads
    rng = np.random.default_rng(3)
    for _ in range(60):
        X = rng.uniform(-1, 1, (8, 3))
        assert np.array_equal(a.step(X), b.step(X))


@pytest.mark.parametrize("rule", ALL)
def test_a_members_copy_is_the_controller_it_started_as(rule, tmp_path):
    """batch.member(r) holds member r's generator too, so that what it saves is the same
    file every time (an RL run's checkpoint of its explorer) and equals what the member
    made alone with its child seed saves."""
    from homeokinesis import Batched

    batch = Batched(rule, 2, 3, 3, seed=7)
    child = np.random.SeedSequence(7).spawn(2)[1]
    alone = make_controller(rule, 3, 3, seed=int(child.generate_state(1, dtype=np.uint64)[0]))
    saved = []
    for k, c in enumerate((batch.member(1), batch.member(1), alone)):
        c.save(tmp_path / f"m{k}.npz")
        saved.append(np.load(tmp_path / f"m{k}.npz"))
    for name in saved[0].files:
        assert np.array_equal(saved[0][name], saved[1][name]), name
        assert np.array_equal(saved[0][name], saved[2][name]), name
