"""Sox: LpzRobots' golden trajectories, an independent numpy reference, the interface."""

import json
from pathlib import Path

import numpy as np
import pytest

from homeokinesis.controllers.base import Controller
from homeokinesis.controllers.registry import (
    RULES,
    from_lpzrobots,
    load_controller,
    make_controller,
)
from homeokinesis.controllers.sox import LPZROBOTS, Sox, SoxConfig
from homeokinesis.controllers.sox import kernel as K
from homeokinesis.controllers.sox import rule as R
from homeokinesis.errors import ConfigError, HomeokinesisError, SensorError

GOLDEN = Path(__file__).parent / "golden" / "sox.jsonl"
CASES = [json.loads(line) for line in GOLDEN.read_text().splitlines() if line.strip()]
STATE = ("C", "h", "A", "S", "b")


# ---- an independent reference: the README's description, written plainly -------------------
def _inv(G):
    try:
        return np.linalg.inv(G)
    except np.linalg.LinAlgError:
        return np.full_like(G, np.nan)


def _pinv(M):
    """The README's pinv: M^T (M M^T)^-1 or (M^T M)^-1 M^T, +1e-8 on the diagonal if needed."""
    wide = M.shape[0] <= M.shape[1]
    G = M @ M.T if wide else M.T @ M
    Gi = _inv(G)
    if not np.all(np.isfinite(Gi)):
        Gi = _inv(G + 1e-8 * np.eye(len(G)))
    return M.T @ Gi if wide else Gi @ M.T


class Reference:
    """Sox as tests/controllers/golden/README.md describes it, with np.linalg.inv."""

    def __init__(self, n, m, **kw):
        cfg = SoxConfig(**kw)
        self.cfg = cfg
        self.ca = (
            cfg.causeaware if cfg.causeaware is not None else (0.01 if cfg.extended_model else 0.0)
        )
        self.C = cfg.init_feedback_strength * np.eye(m, n)
        self.h = np.zeros(m)
        self.A = np.eye(n, m)
        self.S = 0.05 * np.eye(n)
        self.b = np.zeros(n)
        self.v_avg = np.zeros(n)
        self.xs = np.zeros(n)
        self.X = np.zeros((10, n))
        self.Y = np.zeros((10, m))
        self.t = 0
        self.E = 0.0

    def step(self, x, y_sent=None):
        c = self.cfg
        k = c.s4avg
        self.xs = self.xs + (x - self.xs) / k if k > 1 else np.array(x, dtype=float)
        self.X[self.t % 10] = self.xs
        y = np.tanh(self.C @ (self.xs + c.creativity * self.v_avg) + self.h)
        self.Y[self.t % 10] = y if y_sent is None else y_sent
        self.t += 1
        if self.t > 10:
            self.learn()
        return y

    def learn(self):
        c = self.cfg
        tau = self.t - 1
        x = self.X[(tau - c.s4delay) % 10]
        yc = self.Y[(tau - c.s4delay) % 10]
        x1 = self.X[tau % 10]
        A, C, S = self.A, self.C, self.S
        xi = x1 - (A @ yc + self.b + S @ x)
        yr = np.tanh(C @ x + self.h)
        gp = 1 - yr**2
        L = A @ np.diag(gp) @ C + S
        eta = _pinv(A) @ xi
        yhat = yr + self.ca * eta
        Lp = {
            0: lambda: _pinv(L),
            1: lambda: C.T @ _inv(A.T @ L @ C.T) @ A.T,
            2: lambda: A @ _inv(A.T @ L @ A) @ A.T,
            3: lambda: A @ _inv(C @ L @ A) @ C,
        }[c.pseudo]()
        v = Lp @ xi
        chi = Lp.T @ v
        mu = gp * (A.T @ chi)
        eps = 2 * c.sense * mu * (C @ v)
        vhat = v + c.harmony * x
        self.v_avg = self.v_avg + 0.1 * (v - self.v_avg)
        self.E = v @ v
        s = 0.1 / (v @ v + 0.001) if c.logarithmic else 1.0
        d = c.damping
        if c.eps_a > 0:
            cm = c.clip_model
            self.A = A + np.clip(c.eps_a * np.outer(xi, yhat), -cm, cm)
            if d:
                self.A = self.A + np.clip(d * (np.eye(*A.shape) - self.A) ** 3, -cm, cm)
            if c.extended_model:
                dS = c.eps_a * c.factor_s * np.outer(xi, x) - 10 * d * S
                self.S = S + np.clip(dS, -cm, cm)
            self.b = self.b + np.clip(c.eps_a * c.factor_b * xi - d * self.b, -cm, cm)
        if c.eps_c > 0:
            cc = c.clip_controller
            dC = s * c.eps_c * (np.outer(mu, vhat) - np.outer(eps * yr, x))
            self.C = C + np.clip(dC, -cc, cc)
            if d:
                self.C = self.C + np.clip(d * (1.2 * np.eye(*C.shape) - self.C) ** 3, -cc, cc)
            dh = s * c.eps_c * c.factor_h * (c.harmony * mu - eps * yr)
            self.h = self.h + np.clip(dh, -cc, cc)


def _replay(case, params=None, conf=None):
    """Feed a golden case's x through our Sox; max |y - y_golden| and |state - snapshot|."""
    n, m = case["n_sensors"], case["n_motors"]
    ctrl = from_lpzrobots("Sox", n, m, params=params or case["params"], conf=conf or case["conf"])
    snaps = {s["t"]: s for s in case["snapshots"]}
    out = np.empty(m)
    dy = dstate = 0.0
    for t, x in enumerate(case["x"]):
        ctrl.step(np.array(x), out)
        dy = max(dy, float(np.abs(out - case["y"][t]).max()))
        if t in snaps:
            got = {**ctrl.params(), "v_avg": ctrl.v_avg, "L": ctrl.L}
            for k in (*STATE, "v_avg", "L"):
                dstate = max(dstate, float(np.abs(got[k] - np.array(snaps[t][k])).max()))
            assert ctrl.t == snaps[t]["t_internal"]
    return ctrl, dy, dstate


# ---- LpzRobots' golden trajectories ----------------------------------------------------------
@pytest.mark.parametrize("case", CASES, ids=[c["case"] for c in CASES])
def test_golden_trajectory(case):
    n, m = case["n_sensors"], case["n_motors"]
    ctrl = from_lpzrobots("Sox", n, m, params=case["params"], conf=case["conf"])
    for k in STATE:
        assert np.array_equal(ctrl.params()[k], np.array(case["init"][k], dtype=float)), k
    _, dy, dstate = _replay(case)
    assert dy < 1e-9 and dstate < 1e-9, (dy, dstate)


@pytest.mark.parametrize("case", CASES[::2], ids=[c["case"] for c in CASES[::2]])
def test_reference_reproduces_golden(case):
    n, m = case["n_sensors"], case["n_motors"]
    ref = Reference(n, m)
    for t, x in enumerate(case["x"]):
        np.testing.assert_allclose(ref.step(np.array(x)), case["y"][t], rtol=0, atol=1e-12)
    last = case["snapshots"][-1]
    for k in STATE:
        np.testing.assert_allclose(getattr(ref, k), last[k], rtol=0, atol=1e-12)


@pytest.mark.parametrize("change", [{"causeaware": 0.0}, {"damping": 0.0}])
def test_dropping_causeaware_or_damping_is_detected(change):
    """The README's sanity figures: these terms move the trajectory by ~2e-6 and ~3e-5,
    far above the 1e-9 tolerance, so the tests separate right from wrong."""
    case = CASES[0]
    _, dy, dstate = _replay(case, params={**case["params"], **change})
    assert max(dy, dstate) > 1e-10
    assert max(dy, dstate) < 1e-2


# ---- every option against the reference ------------------------------------------------------
OPTIONS = [
    {},
    {"pseudo": 1},
    {"pseudo": 2},
    {"pseudo": 3},
    {"creativity": 0.5, "harmony": 0.1},
    {"logarithmic": True},
    {"s4avg": 3, "s4delay": 2},
    {"s4avg": 9, "s4delay": 9},
    {"extended_model": False},
    {"extended_model": False, "causeaware": 0.05},
    {"damping": 0.0},
    {"eps_a": 0.0},
    {"eps_c": 0.0},
    {"factor_s": 0.5, "factor_b": 2.0, "factor_h": 1.5, "sense": 2.0},
    {"init_feedback_strength": 0.5, "damping": 1e-3, "clip_model": 0.05, "clip_controller": 0.1},
    {"pseudo": 2, "logarithmic": True, "harmony": 0.05, "s4delay": 3},
]
DIMS = [(3, 3), (3, 2), (2, 3)]


def _plant(n, m, seed):
    rng = np.random.default_rng(seed)
    M = 0.9 * np.eye(n, m) + 0.3 * rng.uniform(-1, 1, (n, m)) / np.sqrt(max(n, m))
    return M, rng


@pytest.mark.parametrize("n,m", DIMS)
@pytest.mark.parametrize("kw", OPTIONS, ids=[",".join(o) or "defaults" for o in OPTIONS])
def test_options_match_reference(kw, n, m):
    if kw.get("pseudo", 0) and m > n:
        pytest.skip("pseudo 1-3 invert an m x m matrix of rank <= n: singular for m > n")
    ctrl = Sox(n, m, **kw)
    ref = Reference(n, m, **kw)
    M, rng = _plant(n, m, 7)
    x = 0.05 * rng.uniform(-1, 1, n)
    out = np.empty(m)
    for _ in range(300):
        ctrl.step(x, out)
        np.testing.assert_allclose(out, ref.step(x), rtol=0, atol=1e-10)
        x = M @ out + 0.05 * rng.uniform(-1, 1, n)
    for k in STATE:
        np.testing.assert_allclose(ctrl.params()[k], getattr(ref, k), rtol=0, atol=1e-10)
    np.testing.assert_allclose(ctrl.v_avg, ref.v_avg, rtol=0, atol=1e-10)
    assert ctrl.stats()["E"] == pytest.approx(ref.E, rel=1e-8, abs=1e-14)
    assert ctrl.rejected_updates == 0


@pytest.mark.parametrize("kw", [{}, {"pseudo": 3, "creativity": 0.2}, {"s4avg": 2}])
def test_batched_numpy_rule_matches_kernel(kw):
    n, m, B = 3, 2, 2
    cfg = SoxConfig(**kw)
    ctrls = [Sox(n, m, config=cfg) for _ in range(B)]
    state = R.initial_state(B, n, m, cfg.init_feedback_strength)
    p = cfg.rule_params()
    rng = np.random.default_rng(3)
    M = 0.9 * np.eye(n, m) + 0.2 * rng.uniform(-1, 1, (B, n, m))
    X = 0.05 * rng.uniform(-1, 1, (B, n))
    for _ in range(200):
        state, Y, _ = R.sox_step(state, X, p)
        for i, c in enumerate(ctrls):
            np.testing.assert_allclose(c.step(X[i]), Y[i], rtol=0, atol=1e-10)
        X = np.einsum("bnm,bm->bn", M, Y) + 0.05 * rng.uniform(-1, 1, (B, n))
    for i, c in enumerate(ctrls):
        for k in STATE:
            np.testing.assert_allclose(c.params()[k], getattr(state, k)[i], rtol=0, atol=1e-10)


def test_rule_and_kernel_share_constants():
    assert R.BUFFER == K.BUFFER and R.PINV_FALLBACK == K.PINV_FALLBACK


def test_pinv_fallback_on_a_singular_gram():
    A = np.array([[[1.0, 1.0], [1.0, 1.0]]])  # A A^T singular: 1e-8 is added
    xi = np.array([[1.0, 0.0]])
    expect = A[0].T @ np.linalg.inv(A[0] @ A[0].T + 1e-8 * np.eye(2)) @ xi[0]
    np.testing.assert_allclose(R.pinv_apply(A, xi)[0], expect, rtol=1e-12)


# ---- the interface ---------------------------------------------------------------------------
def test_registry_and_protocol():
    assert "sox" in RULES and RULES["sox"].lpzrobots == LPZROBOTS
    c = make_controller("sox", 4, 3, eps_c=0.2)
    assert isinstance(c, Sox) and isinstance(c, Controller)
    assert c.config.eps_c == 0.2
    shapes = {k: v.shape for k, v in c.params().items()}
    assert shapes == {"C": (3, 4), "h": (3,), "A": (4, 3), "S": (4, 4), "b": (4,)}
    assert all(not v.flags.writeable for v in c.params().values())
    assert c.stats_names() == ("E", "xi_norm", "v_norm", "eta_norm")
    assert c.kernel() is not None


@pytest.mark.parametrize("n,m", [(2, 5), (5, 2), (1, 1)])
def test_long_random_stream_stays_finite(n, m):
    c = Sox(n, m)
    rng = np.random.default_rng(0)
    xs = rng.uniform(-1, 1, (20_000, n))
    out = np.empty(m)
    stats_before = None
    for t, x in enumerate(xs):
        c.step(x, out)
        if t == 9:
            stats_before = c.stats()
        assert out.shape == (m,)
    assert stats_before == dict.fromkeys(c.stats_names(), 0.0)  # no learning yet
    for v in c.params().values():
        assert np.all(np.isfinite(v))
    assert np.all(np.abs(out) <= 1)
    assert c.learned_steps == 20_000 - 10 and c.rejected_updates == 0
    s = c.stats()
    assert s["E"] == pytest.approx(s["v_norm"] ** 2) and s["xi_norm"] > 0


def test_stats_and_first_learning_at_the_eleventh_call():
    c = Sox(2, 2)
    rng = np.random.default_rng(1)
    for t in range(11):
        C0 = c.C.copy()
        c.step(rng.uniform(-1, 1, 2))
        changed = not np.array_equal(c.C, C0)
        assert changed == (t == 10)
    assert c.stats()["E"] > 0


def _state(c):
    return c._buf.copy(), c._ist.copy()


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros(3),
        np.zeros((4, 1)),
        [0, 0, np.nan, 0],
        np.array([0, np.inf, 0, 0.0]),
        np.zeros(4, dtype=complex),
        ["a", "b", "c", "d"],
    ],
)
def test_bad_input_raises_and_changes_nothing(bad):
    c = Sox(4, 3)
    rng = np.random.default_rng(0)
    for _ in range(30):
        c.step(rng.uniform(-1, 1, 4))
    buf, ist = _state(c)
    for step in (c.step, c.step_no_learning):
        with pytest.raises(SensorError):
            step(bad)
    assert np.array_equal(c._buf, buf) and np.array_equal(c._ist, ist)


def test_skip_nonfinite_holds_motors_and_counts():
    c = Sox(3, 2, skip_nonfinite=True)
    for _ in range(12):
        y0 = c.step(np.full(3, 0.1))
    buf = c._buf.copy()
    y1 = c.step(np.array([np.nan, 0.0, 0.0]))
    assert np.array_equal(y0, y1)
    assert c.skipped_steps == 1 and c.t == 13
    assert np.array_equal(c._buf, buf)


def test_step_no_learning_freezes_parameters():
    c = Sox(3, 3)
    rng = np.random.default_rng(0)
    for _ in range(20):
        c.step(rng.uniform(-1, 1, 3))
    before = {k: v.copy() for k, v in c.params().items()}
    for _ in range(5):
        c.step_no_learning(rng.uniform(-1, 1, 3))
    assert c.t == 25
    for k, v in c.params().items():
        assert np.array_equal(v, before[k])


def test_save_load_continues_bit_for_bit(tmp_path):
    a = Sox(4, 3, s4avg=2, s4delay=3, creativity=0.1)
    rng = np.random.default_rng(5)
    for _ in range(57):
        a.step(rng.uniform(-1, 1, 4))
    a.save(tmp_path / "sox.npz")
    b = load_controller(tmp_path / "sox.npz")
    assert type(b) is Sox and b.config == a.config
    for x in rng.uniform(-1, 1, (200, 4)):
        assert np.array_equal(a.step(x), b.step(x))
    assert np.array_equal(a._buf, b._buf) and np.array_equal(a._ist, b._ist)


def test_load_rejects_inconsistent_state(tmp_path):
    a = Sox(3, 2)
    a._ist[10] += 1  # a block offset
    a.save(tmp_path / "bad.npz")
    with pytest.raises(HomeokinesisError):
        load_controller(tmp_path / "bad.npz")


def test_set_sent_motors_enters_xi():
    n = m = 2
    c = Sox(n, m)
    ref = Reference(n, m)
    M, rng = _plant(n, m, 1)
    x = np.zeros(n)
    for _ in range(60):
        y = c.step(x)
        sent = np.clip(y + 0.1 * rng.uniform(-1, 1, m), -1, 1)
        c.set_sent_motors(sent)
        np.testing.assert_allclose(ref.step(x, y_sent=sent), y, rtol=0, atol=1e-12)
        x = M @ sent + 0.05 * rng.uniform(-1, 1, n)
    for k in STATE:
        np.testing.assert_allclose(c.params()[k], getattr(ref, k), rtol=0, atol=1e-12)
    with pytest.raises(SensorError):
        c.set_sent_motors(np.zeros(3))
    with pytest.raises(HomeokinesisError):
        Sox(2, 2).set_sent_motors(np.zeros(2))


def test_set_param():
    c = Sox(3, 3)
    for _ in range(15):
        c.step(np.full(3, 0.1))
    c.set_param("eps_c", 0.3)
    c.set_param("s4delay", 4)
    c.set_param("pseudo", 2)
    c.set_param("extended_model", False)  # causeaware follows: LpzRobots' default is then 0
    assert c.config.eps_c == 0.3 and c.config.causeaware_value == 0.0
    c.step(np.full(3, 0.1))
    buf, ist, cfg = c._buf.copy(), c._ist.copy(), c.config
    for name, value, needle in [
        ("eps_c", -1.0, "eps_c"),
        ("pseudo", 4, "pseudo"),
        ("s4avg", 10, "s4avg"),
        ("damping", float("inf"), "damping"),
        ("init_feedback_strength", 2.0, "cannot change"),
        ("epsC", 0.1, "valid keys"),
    ]:
        with pytest.raises(ConfigError) as exc:
            c.set_param(name, value)
        assert needle in str(exc.value)
    with pytest.raises(ConfigError) as exc:
        c.set_param("buffer_length", 20)
    assert "eps_a" in str(exc.value) and "s4delay" in str(exc.value)
    assert c.config == cfg and np.array_equal(c._buf, buf) and np.array_equal(c._ist, ist)


def test_causeaware_default_follows_the_model():
    assert SoxConfig().causeaware_value == 0.01
    assert SoxConfig(extended_model=False).causeaware_value == 0.0
    assert SoxConfig(extended_model=False, causeaware=0.02).causeaware_value == 0.02


# ---- the LpzRobots adapter -------------------------------------------------------------------
def test_adapter_maps_every_name():
    conf = {**CASES[0]["conf"], "onlyMainParameters": False, "steps4Averaging": 15}
    params = {
        **CASES[0]["params"],
        "s4delay": 0,
        "factorS": 0.5,
        "factorb": 0.25,
        "factorh": 2,
        "Logarithmic": 1,
        "pseudo": 2.0,
    }
    c = from_lpzrobots("Sox", 3, 2, params=params, conf=conf)
    cfg = c.config
    assert (cfg.s4avg, cfg.s4delay) == (9, 1)  # clamped to [1, 9] as LpzRobots does
    assert (cfg.factor_s, cfg.factor_b, cfg.factor_h) == (0.5, 0.25, 2.0)
    assert cfg.logarithmic is True and cfg.pseudo == 2
    no_ext = from_lpzrobots("Sox", 2, 2, params={}, conf={"useExtendedModel": False})
    assert no_ext.config.causeaware_value == 0.0


@pytest.mark.parametrize(
    "params,conf,needle",
    [
        ({"epsilonC": 0.1}, {}, "epsilonC"),
        ({}, {"bufferSize": 10}, "bufferSize"),
        ({}, {"useTeaching": True}, "useTeaching"),
        ({}, {"buffersize": 20}, "buffersize"),
        ({"epsC": "fast"}, {}, "epsC"),
        ({"s4avg": 1.5}, {}, "s4avg"),
        ({"pseudo": 7}, {}, "pseudo"),
        ({"epsC": -0.1}, {}, "eps_c"),
    ],
)
def test_adapter_refuses_what_it_cannot_honour(params, conf, needle):
    with pytest.raises(ConfigError) as exc:
        from_lpzrobots("Sox", 2, 2, params=params, conf=conf)
    assert needle in str(exc.value)


def test_adapter_lists_known_names():
    with pytest.raises(ConfigError) as exc:
        from_lpzrobots("Sox", 2, 2, params={"nope": 1}, conf={})
    assert "epsC" in str(exc.value) and "Logarithmic" in str(exc.value)
    with pytest.raises(ConfigError) as exc:
        from_lpzrobots("Sox", 2, 2, params={}, conf={"nope": 1})
    assert "initFeedbackStrength" in str(exc.value)


# ---- degenerate cases ------------------------------------------------------------------------
def test_pinv_fallback_in_the_kernel_matches_reference():
    """A singular A (A A^T has no inverse): both add 1e-8 to the Gram diagonal."""
    n = m = 2
    c = Sox(n, m, eps_a=0.0)
    ref = Reference(n, m, eps_a=0.0)
    off = c._layout["A"][0]
    c._buf[off : off + 4] = 1.0
    ref.A = np.ones((2, 2))
    M, rng = _plant(n, m, 2)
    x = np.zeros(n)
    for _ in range(80):
        y = c.step(x)
        np.testing.assert_allclose(y, ref.step(x), rtol=0, atol=1e-10)
        x = M @ y + 0.05 * rng.uniform(-1, 1, n)
    for k in STATE:
        np.testing.assert_allclose(c.params()[k], getattr(ref, k), rtol=0, atol=1e-10)
    assert c.rejected_updates == 0 and c.stats()["eta_norm"] > 0


def test_non_finite_terms_change_nothing_and_are_counted():
    c = Sox(2, 2, sense=1e308)  # eps = 2 sense mu (C v) overflows
    for _ in range(10):
        c.step(np.full(2, 0.1))
    before = {k: v.copy() for k, v in c.params().items()}
    c.step(np.full(2, 0.2))
    assert c.rejected_updates == 1 and c.learned_steps == 0
    for k, v in c.params().items():
        assert np.array_equal(v, before[k])


@pytest.mark.parametrize("pseudo", [1, 2, 3])
def test_singular_plain_inverse_keeps_the_state_finite(pseudo):
    c = Sox(2, 3, pseudo=pseudo)  # an m x m matrix of rank <= n < m
    rng = np.random.default_rng(0)
    for x in rng.uniform(-1, 1, (300, 2)):
        c.step(x)
    assert all(np.all(np.isfinite(v)) for v in c.params().values())
