"""DEP variant "deprl" against DEP-RL's own code: trajectories of deprl 0.5.0's DEP run in
float64 (golden/deprl.jsonl, recorded by golden/record_deprl.py), replayed through
make_controller and Batched; the options that depart from the code."""

import json
from pathlib import Path

import numpy as np
import pytest

from homeokinesis import ConfigError
from homeokinesis.controllers.batched import Batched
from homeokinesis.controllers.dep import deprl_settings
from homeokinesis.controllers.dep import kernel as K
from homeokinesis.controllers.registry import load_controller, make_controller

GOLDEN = Path(__file__).parent / "golden" / "deprl.jsonl"
CASES = [json.loads(line) for line in GOLDEN.read_text().splitlines() if line.strip()]
BY_NAME = {c["case"]: c for c in CASES}
SINGLE = [c for c in CASES if c["batch"] == 1]
BATCHES = [c for c in CASES if c["batch"] > 1]
TOL = 1e-9


def _arrays(case):
    """x (T, B, m), y (T, B, m), snapshots by step."""
    snaps = {s["t"]: s for s in case["snapshots"]}
    return np.array(case["x"]), np.array(case["y"]), snaps


def _check_state(params, snap, batch, label):
    """C, C_update, h after a recorded step, relative to the size of each matrix."""
    for key in ("C", "C_update", "h"):
        ref = np.array(snap[key])
        ours = np.asarray(params[key]).reshape(ref.shape) if batch > 1 else params[key]
        if batch == 1:
            ref = ref[0]
        scale = max(1.0, float(np.abs(ref).max()))
        np.testing.assert_allclose(
            ours, ref, rtol=0, atol=TOL * scale, err_msg=f"{label}: {key} at t {snap['t']}"
        )


def test_recordings_cover_the_brief():
    """What the file holds: DEP-RL's published settings, m = 1 and m >= 2, a batch under
    "global", every normalisation, a buffer of exactly tau + time_dist."""
    assert len(CASES) >= 15 and GOLDEN.stat().st_size < 2_000_000
    assert {c["source"]["deprl"] for c in CASES} == {"0.5.0"}
    params = [c["params"] for c in CASES]
    assert {p["normalization"] for p in params} == {"independent", "global", "none"}
    assert {"defaults_m1", "myoleg_m8", "ostrich_m4", "global_m3_batch3"} <= set(BY_NAME)
    myoleg = BY_NAME["myoleg_m8"]["params"]
    assert (myoleg["kappa"], myoleg["tau"], myoleg["bias_rate"]) == (1169.7, 40, 0.002)
    tight = BY_NAME["tight_buffer_m3"]["params"]
    assert tight["buffer_size"] == tight["tau"] + tight["time_dist"]
    for c in CASES:  # every recorded run did learn and act
        assert np.abs(np.array(c["snapshots"][-1]["C"])).max() > 0
        assert np.abs(np.array(c["y"])).max() > 0.5


@pytest.mark.parametrize("case", SINGLE, ids=[c["case"] for c in SINGLE])
def test_replay_single(case):
    m = case["n_motors"]
    ctrl = make_controller("dep", m, m, **deprl_settings(case["params"]))
    assert ctrl.config.independent_axis == "columns" and ctrl.config.global_scope == "member"
    x, y, snaps = _arrays(case)
    p = ctrl.params()
    for t in range(case["T"]):
        yt = ctrl.step(x[t, 0])
        np.testing.assert_allclose(yt, y[t, 0], rtol=0, atol=TOL, err_msg=f"y at t {t}")
        if t in snaps:
            assert ctrl.t == snaps[t]["t_internal"]
            _check_state(p, snaps[t], 1, case["case"])


@pytest.mark.parametrize("case", BATCHES, ids=[c["case"] for c in BATCHES])
def test_replay_batched(case):
    """A batch of environments is a Batched; under "global" with global_scope = batch
    (DEP-RL's shared norm), serial and threaded."""
    B, m = case["batch"], case["n_motors"]
    extra = {"global_scope": "batch"} if case["params"]["normalization"] == "global" else {}
    x, y, snaps = _arrays(case)
    for threads in (1, 2):
        ctrl = Batched("dep", B, m, m, threads=threads, **deprl_settings(case["params"]), **extra)
        for t in range(case["T"]):
            np.testing.assert_allclose(ctrl.step(x[t]), y[t], rtol=0, atol=TOL, err_msg=str(t))
            if t in snaps:
                _check_state(ctrl.params(), snaps[t], B, f"{case['case']} threads {threads}")


def test_batched_single_members_replay_the_batch():
    """Independent normalisation needs no batch: each environment of the recorded batch
    is a controller of its own."""
    case = BY_NAME["defaults_m3_batch2"]
    x, y, _ = _arrays(case)
    for b in range(case["batch"]):
        ctrl = make_controller("dep", 3, 3, **deprl_settings(case["params"]))
        got = np.array([ctrl.step(xt[b]) for xt in x])
        np.testing.assert_allclose(got, y[:, b], rtol=0, atol=TOL)


def test_global_per_member_gives_the_same_motors_another_scale():
    """The default global_scope = member: the l2 normalisation of q cancels C's scale, so
    y matches DEP-RL's batch-shared norm to rounding; C differs by one factor per member,
    (|R_all| + r) / (|R_b| + r)."""
    case = BY_NAME["global_m3_batch3"]
    B, m = case["batch"], case["n_motors"]
    x, y, snaps = _arrays(case)
    ctrl = Batched("dep", B, m, m, **deprl_settings(case["params"]))
    for t in range(case["T"]):
        np.testing.assert_allclose(ctrl.step(x[t]), y[t], rtol=0, atol=TOL)
    ref = np.array(snaps[case["T"] - 1]["C"])
    C, Cu = ctrl.params()["C"], ctrl.params()["C_update"]
    assert np.abs(C - ref).max() > 1.0  # a different scale...
    norm_all = np.linalg.norm(Cu)
    for b in range(B):
        factor = (norm_all + 1e-32) / (np.linalg.norm(Cu[b]) + 1e-32)
        np.testing.assert_allclose(C[b] * (1.0 / factor), ref[b], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ["defaults_m5", "myoleg_m3", "tight_buffer_m3"])
def test_rows_option_departs_from_the_code(name):
    """independent_axis = rows (the row-wise reading) is not what DEP-RL runs: for m >= 2
    it moves the motors by O(1)."""
    case = BY_NAME[name]
    m = case["n_motors"]
    ctrl = make_controller("dep", m, m, **deprl_settings(case["params"]), independent_axis="rows")
    x, y, _ = _arrays(case)
    got = np.array([ctrl.step(xt[0]) for xt in x])
    assert np.abs(got - y[:, 0]).max() > 0.5


def test_rows_option_equals_columns_for_one_motor():
    case = BY_NAME["defaults_m1"]
    a, b = (
        make_controller("dep", 1, 1, **deprl_settings(case["params"]), independent_axis=ax)
        for ax in ("columns", "rows")
    )
    for xt in np.array(case["x"]):
        assert np.array_equal(a.step(xt[0]), b.step(xt[0]))


def test_extra_sensors_are_ignored():
    """n > m: the variant reads the first m sensors (DEP-RL cuts its observation)."""
    case = BY_NAME["myoleg_m3"]
    x, y, _ = _arrays(case)
    ctrl = make_controller("dep", 5, 3, **deprl_settings(case["params"]))
    junk = np.random.default_rng(0).uniform(-1, 1, (case["T"], 2))
    for t in range(case["T"]):
        yt = ctrl.step(np.concatenate([x[t, 0], junk[t]]))
        np.testing.assert_allclose(yt, y[t, 0], rtol=0, atol=TOL)
    assert not np.any(ctrl.C[:, 3:])


def test_checkpoint_midway_continues_the_recording(tmp_path):
    case = BY_NAME["tight_buffer_m3"]  # its buffer wraps around many times
    x, y, _ = _arrays(case)
    a = make_controller("dep", 3, 3, **deprl_settings(case["params"]))
    for t in range(120):
        a.step(x[t, 0])
    a.save(tmp_path / "c.npz")
    b = load_controller(tmp_path / "c.npz")
    for t in range(120, case["T"]):
        np.testing.assert_allclose(b.step(x[t, 0]), y[t, 0], rtol=0, atol=TOL)


def test_global_scope_batch_alone_is_per_member():
    """A single controller is a batch of one: both scopes give the same bits."""
    case = BY_NAME["global_m4"]
    a, b = (
        make_controller("dep", 4, 4, **deprl_settings(case["params"]), global_scope=s)
        for s in ("member", "batch")
    )
    for xt in np.array(case["x"]):
        assert np.array_equal(a.step(xt[0]), b.step(xt[0]))


def test_global_scope_batch_skips_a_member_with_bad_input():
    """skip_nonfinite: a member whose input is skipped neither steps nor enters the norm:
    the others go on as a batch without it would."""
    case = BY_NAME["global_m3_batch3"]
    x, _, _ = _arrays(case)
    kw = {**deprl_settings(case["params"]), "global_scope": "batch", "skip_nonfinite": True}
    full, two = Batched("dep", 3, 3, 3, **kw), Batched("dep", 2, 3, 3, **kw)
    for t in range(30):
        full.step(x[t])
    two._buf[:], two._ist[:] = full._buf[:2], full._ist[:2]
    for t in range(30, 80):
        X = x[t].copy()
        X[2] = np.nan
        assert np.array_equal(full.step(X)[:2], two.step(X[:2]))
    assert np.array_equal(full._buf[:2], two._buf) and full._ist[2, K.I_SKIPPED] == 50


def test_deprl_settings_refuses_what_it_cannot_honour():
    assert deprl_settings({}) == {"variant": "deprl"}
    for params, needle in [
        ({"q_norm_selector": "max"}, "q_norm_selector"),
        ({"with_learning": False}, "with_learning"),
        ({"kappa_": 1.0}, "unknown DEP-RL DEP parameter 'kappa_'"),
        ({"tau": 40, "buffer_size": 40}, "buffer_size = 40 is shorter than tau \\+ time_dist"),
        ({"normalization": "Global"}, "normalization"),
    ]:
        with pytest.raises(ConfigError, match=needle):
            deprl_settings(params)


def test_option_choices_are_validated():
    with pytest.raises(ConfigError, match="independent_axis"):
        make_controller("dep", 2, 2, variant="deprl", independent_axis="diagonal")
    with pytest.raises(ConfigError, match="global_scope"):
        make_controller("dep", 2, 2, variant="deprl", global_scope="world")
    with pytest.raises(ConfigError, match="variant 'deprl'"):
        make_controller("dep", 2, 2, independent_axis="rows")  # lpzrobots
    c = make_controller("dep", 2, 2, variant="deprl")
    c.set_param("independent_axis", "rows")
    with pytest.raises(ConfigError, match="tau \\+ time_dist"):
        c.set_param("tau", 196)
    assert c.config.independent_axis == "rows" and c.config.tau == 20
