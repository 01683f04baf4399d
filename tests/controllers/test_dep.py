"""DEP: LpzRobots' golden trajectories, independent references of both variants, the
LpzRobots adapter, and the controller interface (bad input, persistence, settings)."""

import json
from collections import deque
from pathlib import Path

import numpy as np
import pytest

from homeokinesis import ConfigError, HomeokinesisError, SensorError
from homeokinesis.controllers.dep import DEP, DEPConfig
from homeokinesis.controllers.dep import rule as R
from homeokinesis.controllers.registry import (
    RULES,
    from_lpzrobots,
    load_controller,
    make_controller,
)

GOLDEN = Path(__file__).parent / "golden" / "dep.jsonl"
CASES = [json.loads(line) for line in GOLDEN.read_text().splitlines() if line.strip()]


# ---- LpzRobots' golden trajectories --------------------------------------------------------
@pytest.mark.parametrize("case", CASES, ids=[c["case"] for c in CASES])
def test_golden_trajectory(case):
    n, m = case["n_sensors"], case["n_motors"]
    ctrl = from_lpzrobots("DEP", n, m, params=case["params"], conf=case["conf"])
    p = ctrl.params()
    for key in ("C", "C_update", "h", "A", "normmot"):
        np.testing.assert_array_equal(p[key], np.array(case["init"][key]), err_msg=key)
    assert not np.any(case["init"]["S"]) and not np.any(case["init"]["b"])
    snaps = {s["t"]: s for s in case["snapshots"]}
    for t, x in enumerate(case["x"]):
        y = ctrl.step(np.array(x))
        np.testing.assert_allclose(y, case["y"][t], rtol=0, atol=1e-9, err_msg=f"y at {t}")
        if t in snaps:
            s = snaps[t]
            for key in ("C", "C_update", "h", "A"):
                np.testing.assert_allclose(
                    p[key], np.array(s[key]), rtol=0, atol=1e-9, err_msg=f"{key} at {t}"
                )
            # normmot is ~1e12 while a row of C_update is still zero: compare relatively
            np.testing.assert_allclose(p["normmot"], s["normmot"], rtol=1e-9, atol=0)
            assert not np.any(s["S"]) and not np.any(s["b"])  # never learned in DEP
            assert ctrl.t == s["t_internal"]


# ---- an independent reference of the README's LpzRobots DEP ------------------------------
class LpzReference:
    """golden/README.md, section DEP, written out plainly (not the package's code path)."""

    def __init__(self, n, m, p):
        self.n, self.m, self.p = n, m, p
        self.A = np.zeros((n, m))
        if p.get("init_model", True):
            if n >= 2 * m:
                for i in range(m):
                    self.A[i, i] = 1.0
                    self.A[n // 2 + i, i] = 1.0
            else:
                for i in range(min(n, m)):
                    self.A[i, i] = 1.0
        self.Cu = p.get("ifs", 0.0) * np.eye(m, n)
        self.C = np.zeros((m, n))
        self.h = np.zeros(m)
        self.normmot = np.zeros(m)
        self.xs = np.zeros(n)
        self.X = [np.zeros(n) for _ in range(150)]
        self.Y = [np.zeros(m) for _ in range(150)]
        self.t = 0

    @staticmethod
    def at(ring, index):
        return ring[0] if index < 0 else ring[index % 150]

    def step(self, x):
        p, t = self.p, self.t
        k = p.get("s4avg", 1)
        if k > 1:
            self.xs = self.xs + (x - self.xs) / k
        else:
            self.xs = x.copy()
        self.X[t % 150] = self.xs.copy()
        td = p.get("timedist", 1.0)
        chi = self.at(self.X, t) - self.at(self.X, t - 1)
        if p.get("rule", 0) == 0:
            chi = chi / (np.linalg.norm(chi) + 0.001)
        v = self.at(self.X, int(t - td)) - self.at(self.X, int(t - td - 1))
        mu = self.A.T @ chi
        self.Cu = self.Cu + p.get("urate", 0.1) * (np.outer(mu, v) - self.Cu)
        r = 10.0 ** -p.get("reg", 12)
        sb = p.get("synboost", 5.0)
        ind = p.get("indnorm", 1)
        CA = self.Cu @ self.A
        if ind == 1:
            for i in range(self.m):
                self.normmot[i] = 0.3 * sb / (np.linalg.norm(CA[i]) + r)
            self.C = self.Cu * self.normmot[:, None]
        elif ind == 0:
            self.C = np.clip(self.Cu * sb / (np.linalg.norm(CA) + r), -5, 5)
        else:
            self.C = sb * self.Cu
        epsh = p.get("epsh", 0.1)
        if epsh >= 0:
            self.h = self.h - np.clip(epsh * self.at(self.Y, t - 1), -0.05, 0.05) - 0.001 * self.h
        else:
            self.h = np.zeros(self.m)
        y = np.tanh(self.C @ self.xs + self.h)
        self.Y[t % 150] = y.copy()
        eps_a = p.get("epsA", 0.0)
        if eps_a != 0:
            e = min(max(p.get("s4delay", 1), 1), 149) - 1
            ydot = self.at(self.Y, int(t - e - td)) - self.at(self.Y, int(t - td - 1 - e))
            xdot = self.at(self.X, t) - self.at(self.X, t - 1)
            self.A = self.A + np.clip(eps_a * np.outer(xdot, ydot - self.A.T @ xdot), -0.05, 0.05)
        self.t += 1
        return y


def _plant(n, m, seed):
    rng = np.random.default_rng(seed)
    M = 0.9 * np.eye(n, m) + 0.3 * rng.uniform(-1, 1, (n, m)) / np.sqrt(n)
    return M, rng


LPZ_OPTIONS = [
    {},
    {"learningrule": 1},
    {"indnorm": 0},
    {"indnorm": 2},
    {"indnorm": 0, "learningrule": 1},
    {"timedist": 2},
    {"timedist": 1.5},
    {"epsh": -1.0},
    {"epsh": 0.5},
    {"epsA": 0.1, "s4delay": 1},
    {"epsA": 0.1, "s4delay": 3},
    {"epsA": 0.1, "s4delay": 3, "timedist": 1.5},
    {"s4avg": 3},
    {"urate": 0.3, "synboost": 2.0, "regularization": 8},
]
_REF_KEYS = {
    "learningrule": "rule",
    "regularization": "reg",
}


@pytest.mark.parametrize("opts", LPZ_OPTIONS, ids=lambda o: ",".join(map(str, o.items())) or "0")
@pytest.mark.parametrize("n,m,ifs", [(3, 3, 0.0), (4, 2, 0.5), (2, 3, 0.0), (5, 2, 0.5)])
def test_lpzrobots_against_readme_reference(opts, n, m, ifs):
    ctrl = from_lpzrobots("DEP", n, m, params=opts, conf={"initFeedbackStrength": ifs})
    ref = LpzReference(n, m, {**{_REF_KEYS.get(k, k): v for k, v in opts.items()}, "ifs": ifs})
    p = ctrl.params()
    np.testing.assert_array_equal(p["A"], ref.A)
    np.testing.assert_array_equal(p["C_update"], ref.Cu)
    M, rng = _plant(n, m, n + 10 * m)
    x = 0.05 * rng.uniform(-1, 1, n)
    for t in range(300):
        y = ctrl.step(x)
        y_ref = ref.step(x)
        np.testing.assert_allclose(y, y_ref, rtol=0, atol=1e-10, err_msg=f"y at {t}")
        for key, want in (("C_update", ref.Cu), ("h", ref.h), ("A", ref.A)):
            np.testing.assert_allclose(p[key], want, rtol=0, atol=1e-10, err_msg=f"{key} {t}")
        # C = C_update / |row of C_update A|: where A has learned a row of C_update A small
        # (m > n), C is large and carries the rounding of that cancellation (np.linalg.norm
        # and BLAS round differently from a plain loop): compare relative to C's size
        scale = max(1.0, np.abs(ref.C).max())
        np.testing.assert_allclose(p["C"], ref.C, rtol=0, atol=1e-10 * scale, err_msg=f"C {t}")
        x = M @ y + 0.05 * rng.uniform(-1, 1, n)
    assert np.abs(p["C"]).max() > 0


def test_lpzrobots_start_up_reads_slot_zero():
    """t = 0: X[-1] reads X[0] (chi = 0); t = 1: v = X[0] - X[0]: C stays 0 two steps."""
    ctrl = DEP(2, 2)
    ctrl.step(np.array([0.3, -0.2]))
    assert not np.any(ctrl.C)
    ctrl.step(np.array([0.1, 0.4]))
    assert not np.any(ctrl.C)
    ctrl.step(np.array([-0.2, 0.1]))
    assert np.any(ctrl.C)
    # rows of C A have norm 0.3 synboost = 1.5 under "independent"
    np.testing.assert_allclose(np.linalg.norm(ctrl.C @ ctrl.params()["A"], axis=1), 1.5)


def test_double_identity_model_for_delay_sensors():
    np.testing.assert_array_equal(DEP(4, 2).params()["A"], np.vstack([np.eye(2)] * 2))
    np.testing.assert_array_equal(DEP(6, 2).params()["A"], np.vstack([np.eye(3, 2)] * 2))
    np.testing.assert_array_equal(DEP(3, 2).params()["A"], np.eye(3, 2))
    np.testing.assert_array_equal(DEP(2, 3).params()["A"], np.eye(2, 3))
    assert not np.any(DEP(3, 3, init_model=False).params()["A"])


# ---- the numpy rule module against the kernel ---------------------------------------------
@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"indnorm": 0, "learning_rule": "plain", "eps_a": 0.05, "s4delay": 2},
        {"indnorm": -1, "synboost": 0.5, "timedist": 2.5, "s4avg": 2},
    ],
)
def test_kernel_matches_rule_module_lpzrobots(kw):
    n, m = 4, 3
    ctrl = DEP(n, m, init_feedback_strength=0.3, **kw)
    cfg = ctrl.config
    st = R.lpz_init(n, m, init_feedback_strength=0.3)
    M, rng = _plant(n, m, 5)
    x = np.zeros(n)
    for _ in range(200):
        y = ctrl.step(x)
        st, y_ref = R.lpz_step(
            st,
            x[None],
            urate=cfg.urate,
            synboost=cfg.synboost,
            indnorm=cfg.indnorm,
            regularization=cfg.regularization,
            timedist=cfg.timedist,
            eps_h=cfg.eps_h,
            eps_a=cfg.eps_a,
            s4avg=cfg.s4avg,
            s4delay=cfg.s4delay,
            learning_rule=cfg.learning_rule,
        )
        np.testing.assert_allclose(y, y_ref[0], rtol=0, atol=1e-12)
        for key in ("C", "C_update", "h", "A", "normmot"):
            np.testing.assert_allclose(
                ctrl.params()[key], getattr(st, key)[0], rtol=1e-12, atol=1e-12
            )
        x = M @ y + 0.05 * rng.uniform(-1, 1, n)


def test_kernel_matches_rule_module_deprl():
    n, m = 5, 3
    ctrl = DEP(n, m, variant="deprl", tau=8, buffer_size=12, time_dist=2, kappa=3.0)
    st = R.deprl_init(n, m)
    M, rng = _plant(n, m, 6)
    x = 0.1 * rng.uniform(-1, 1, n)
    for _ in range(100):
        y = ctrl.step(x)
        st, y_ref = R.deprl_step(st, x[None], tau=8, buffer_size=12, time_dist=2, kappa=3.0)
        np.testing.assert_allclose(y, y_ref[0], rtol=0, atol=1e-12)
        for key in ("C", "C_update", "h"):
            np.testing.assert_allclose(ctrl.params()[key], getattr(st, key)[0], atol=1e-12)
        x = M @ y + 0.05 * rng.uniform(-1, 1, n)


@pytest.mark.parametrize(
    "opts",
    [
        {"independent_axis": "rows"},
        {"normalization": "global"},
        {"normalization": "global", "global_scope": "batch"},
        {"normalization": "none", "time_dist": 0, "regularization": 3.0},
    ],
    ids=["rows", "global-member", "global-batch", "none"],
)
def test_kernel_matches_rule_module_deprl_options_batched(opts):
    """Batched (the kernel's batch step) against the rule module's batch axis."""
    from homeokinesis.controllers.batched import Batched

    B, n, m = 3, 4, 3
    kw = dict(tau=9, buffer_size=14, time_dist=2, kappa=3.0, bias_rate=0.01)
    kw.update(opts)
    ctrl = Batched("dep", B, n, m, variant="deprl", **kw)
    st = R.deprl_init(n, m, batch=B)
    rng = np.random.default_rng(3)
    P = -(0.9 * np.eye(n, m) + 0.3 * rng.normal(size=(B, n, m)) / np.sqrt(n))
    x = 0.1 * rng.uniform(-1, 1, (B, n))
    for _ in range(80):
        y = ctrl.step(x)
        st, y_ref = R.deprl_step(st, x, **kw)
        np.testing.assert_allclose(y, y_ref, rtol=0, atol=1e-12)
        for key in ("C", "C_update", "h"):
            ref = getattr(st, key)
            np.testing.assert_allclose(ctrl.params()[key], ref, rtol=1e-12, atol=1e-12)
        x = np.einsum("bnm,bm->bn", P, y) + 0.05 * rng.uniform(-1, 1, (B, n))


# ---- an independent reference of DEP-RL's DEP (docs/deprl-dep-reference.md) ---------------
class DeprlReference:
    """The reference text written out with a deque and plain loops."""

    def __init__(
        self,
        n,
        m,
        kappa=100.0,
        tau=20,
        bias_rate=2e-5,
        time_dist=5,
        s4avg=2,
        buffer_size=200,
        normalization="independent",
        regularization=32.0,
        independent_axis="columns",
        sign=-1.0,
    ):
        self.m = m
        self.t = 0
        self.axis = independent_axis
        self.kw = dict(
            kappa=kappa,
            tau=tau,
            bias_rate=bias_rate,
            td=time_dist,
            s4avg=s4avg,
            norm=normalization,
            reg=regularization,
        )
        self.M = sign * np.eye(m)
        self.buffer = deque(maxlen=buffer_size)
        self.xs = None
        self.C = np.zeros((m, m))
        self.Cn = np.zeros((m, m))
        self.Cb = np.zeros(m)
        self.y = np.zeros(m)

    def step(self, x):
        k = self.kw
        x = x[: self.m]
        self.xs = (
            x.copy()
            if self.xs is None or k["s4avg"] <= 1
            else (self.xs + (x - self.xs) / k["s4avg"])
        )
        self.buffer.append(self.xs.copy())
        b, td = list(self.buffer), k["td"]
        r = 10.0 ** -k["reg"]
        if len(b) > 2 + td:
            C = np.zeros((self.m, self.m))
            # the window is bounded by the step counter, not by the buffer's length
            for s in range(2, min(self.t - td, k["tau"])):
                chi = b[-s] - b[-s - 1]
                v = b[-s - td] - b[-s - 1 - td]
                C += np.outer(self.M @ chi, v)
            Rm = C @ self.M.T
            if k["norm"] == "independent":
                f = np.array([k["kappa"] / (np.linalg.norm(Rm[j]) + r) for j in range(self.m)])
                Cn = C * f[None, :] if self.axis == "columns" else C * f[:, None]
            elif k["norm"] == "global":
                Cn = k["kappa"] * C / (np.linalg.norm(Rm) + r)
            else:
                Cn = C
            self.C, self.Cn = C, Cn
            self.Cb = self.Cb - np.clip(k["bias_rate"] * self.y, -0.05, 0.05) - 0.001 * self.Cb
        q = self.Cn @ self.xs
        q = q / (np.linalg.norm(q) + r)
        self.y = np.clip(np.tanh(k["kappa"] * q + self.Cb), -1, 1)
        self.t += 1
        return self.y


@pytest.mark.parametrize(
    "normalization,axis",
    [("independent", "columns"), ("independent", "rows"), ("global", "columns"), ("none", "rows")],
)
@pytest.mark.parametrize("time_dist,s4avg", [(1, 1), (5, 2), (1, 2), (5, 1)])
def test_deprl_against_reference(normalization, axis, time_dist, s4avg):
    n, m = 5, 4
    kw = dict(
        time_dist=time_dist,
        s4avg=s4avg,
        normalization=normalization,
        independent_axis=axis,
        kappa=2.0,
        bias_rate=0.01,
        tau=12,
        buffer_size=30,
    )
    ctrl = DEP(n, m, variant="deprl", **kw)
    ref = DeprlReference(n, m, **kw)
    M, rng = _plant(n, m, 7)
    x = 0.1 * rng.uniform(-1, 1, n)
    p = ctrl.params()
    for t in range(300):
        y = ctrl.step(x)
        y_ref = ref.step(x)
        np.testing.assert_allclose(y, y_ref, rtol=0, atol=1e-10, err_msg=f"y at {t}")
        np.testing.assert_allclose(p["C"][:, :m], ref.Cn, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(p["C_update"][:, :m], ref.C, rtol=0, atol=1e-10)
        np.testing.assert_allclose(p["h"], ref.Cb, rtol=0, atol=1e-10)
        x = M @ (-y) + 0.05 * rng.uniform(-1, 1, n)  # muscles: activation shortens
    assert not np.any(p["C"][:, m:])
    assert np.abs(p["C"]).max() > 0


def test_deprl_overflowing_q_keeps_its_direction():
    """Inputs near 1e300 overflow |q| (DEP-RL's code gives NaN): y takes q's direction."""
    c = DEP(3, 3, variant="deprl", s4avg=1, kappa=2.0, bias_rate=0.1)
    _drive(c, 60)
    for scale in (1e300, -1e305):
        x = scale * np.array([0.3, -1.0, 0.01])
        y = c.step_no_learning(x)
        C = c.C / np.abs(c.C).max()
        q = C @ (x / np.abs(x).max())
        expected = np.tanh(2.0 * q / np.linalg.norm(q) + c.h)
        assert np.all(np.isfinite(y))
        np.testing.assert_allclose(y, expected, rtol=0, atol=1e-12)
        assert not np.isfinite(c.stats()["q_norm"])


def test_deprl_defaults_and_start():
    c = DEP(3, 3, variant="deprl")
    cfg = c.config
    assert (cfg.kappa, cfg.tau, cfg.bias_rate, cfg.time_dist, cfg.s4avg) == (100, 20, 2e-5, 5, 2)
    assert (cfg.buffer_size, cfg.regularization, cfg.normalization) == (200, 32, "independent")
    np.testing.assert_array_equal(c.params()["M"], -np.eye(3))
    assert set(c.params()) == {"C", "C_update", "h", "M"}
    rng = np.random.default_rng(0)
    for _ in range(7):  # the buffer holds <= 2 + time_dist = 7 vectors: no learning, y = 0
        assert not np.any(c.step(rng.uniform(-1, 1, 3)))
    assert not np.any(c.C) and c.stats()["q_norm"] == 0
    # at t = 7 the window s = 2 .. min(t - time_dist, tau) - 1 is still empty: a learning
    # step (the bias learns) with C = 0; at t = 8 it holds one term
    c.step(rng.uniform(-1, 1, 3))
    assert not np.any(c.C) and c.learned_steps == 1
    c.step(rng.uniform(-1, 1, 3))
    assert np.any(c.C) and c.learned_steps == 2
    with pytest.raises(ConfigError, match="n_sensors = 2 < n_motors = 3"):
        DEP(2, 3, variant="deprl")


# ---- the LpzRobots adapter ----------------------------------------------------------------
@pytest.mark.parametrize(
    "params,conf,needle",
    [
        ({"epsilon": 0.1}, {}, "'epsilon'"),
        ({}, {"stepsForAveraging": 1}, "'stepsForAveraging'"),
        ({"learningrule": 2}, {}, "DHLRule"),
        ({"learningrule": 7}, {}, "learningrule"),
        ({"urate": -0.1}, {}, "urate"),
        ({"timedist": -1}, {}, "timedist"),
        ({"timedist": 200}, {}, "timedist"),
        ({"epsh": "0.1"}, {}, "epsh"),
        ({"regularization": 12.5}, {}, "regularization"),
        ({"epsC": float("nan")}, {}, "epsC"),
        ({"synboost": -1.0}, {}, "synboost"),
        ({}, {"buffersize": 100}, "buffersize"),
        ({}, {"initModel": "yes"}, "initModel"),
        ({}, {"initFeedbackStrength": None}, "initFeedbackStrength"),
        ({"epsA": 0.1, "timedist": 10, "s4delay": 145}, {}, "s4delay"),
    ],
)
def test_adapter_refuses_naming_the_culprit(params, conf, needle):
    with pytest.raises(ConfigError, match=needle):
        from_lpzrobots("DEP", 3, 3, params=params, conf=conf)


def test_learningrule_parameter_wins_over_conf():
    """The C++ constructor registers learningrule (default 0) over conf.learningRule."""
    norm = {"learningRule": 1, "learningRuleName": "DEPRule"}
    assert from_lpzrobots("DEP", 2, 2, params={}, conf=norm).config.learning_rule == "norm"
    got = from_lpzrobots("DEP", 2, 2, params={"learningrule": 0}, conf=norm)
    assert got.config.learning_rule == "norm"
    got = from_lpzrobots("DEP", 2, 2, params={"learningrule": 1}, conf={"learningRule": 0})
    assert got.config.learning_rule == "plain"
    # and it acts as DEPRule: same trajectory as the setting given directly
    a, b = got, DEP(2, 2, learning_rule="plain")
    M, rng = _plant(2, 2, 3)
    x = 0.05 * rng.uniform(-1, 1, 2)
    for _ in range(50):
        ya = a.step(x)
        assert np.array_equal(ya, b.step(x))
        x = M @ ya + 0.05 * rng.uniform(-1, 1, 2)


def test_adapter_unused_parameters_change_nothing():
    base = from_lpzrobots("DEP", 3, 3, params={}, conf={})
    other = from_lpzrobots(
        "DEP",
        3,
        3,
        params={"epsC": 0.7, "damping": 0.01, "evinterval": 5},
        conf={
            "factorS": 3.0,
            "factorh": 2.0,
            "useExtendedModel": False,
            "steps4Delay": 4,
            "steps4Averaging": 3,
            "calcEigenvalues": True,
        },
    )
    assert base.config == other.config
    c = from_lpzrobots("DEP", 3, 3, params={"s4avg": 0, "s4delay": 400}, conf={})
    assert (c.config.s4avg, c.config.s4delay) == (1, 149)  # as the C++ clips them


# ---- the controller interface --------------------------------------------------------------
def _drive(ctrl, steps, seed=0, scale=1.0):
    n, m = ctrl.n_sensors, ctrl.n_motors
    M, rng = _plant(n, m, seed)
    x = np.zeros(n)
    out = np.empty(m)
    for _ in range(steps):
        ctrl.step(x, out)
        x = M @ out + 0.05 * scale * rng.uniform(-1, 1, n)
    return x


VARIANT_KW = [{}, {"variant": "deprl"}]


@pytest.mark.parametrize("kw", VARIANT_KW, ids=["lpzrobots", "deprl"])
@pytest.mark.parametrize("n,m", [(3, 2), (2, 2), (6, 3)])
def test_shapes(kw, n, m):
    c = make_controller("dep", n, m, **kw)
    y = c.step(np.zeros(n))
    assert y.shape == (m,) and y.dtype == np.float64
    shapes = {k: v.shape for k, v in c.params().items()}
    assert shapes["C"] == shapes["C_update"] == (m, n) and shapes["h"] == (m,)
    assert shapes.get("A", (n, m)) == (n, m) and shapes.get("M", (m, n)) == (m, n)
    assert len(c.stats_view()) == len(c.stats_names())
    for v in c.params().values():
        assert not v.flags.writeable


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"indnorm": 2, "eps_a": 0.2, "learning_rule": "plain"},
        {"variant": "deprl"},
        {"variant": "deprl", "normalization": "none", "bias_rate": 0.5},
    ],
)
def test_long_random_streams_stay_finite(kw):
    c = DEP(4, 3, **kw)
    rng = np.random.default_rng(1)
    out = np.empty(3)
    for scale in (1e-12, 1.0, 1e6):
        for _ in range(2000):
            c.step(scale * rng.normal(size=4), out)
            assert np.all(np.isfinite(out)) and np.all(np.abs(out) <= 1)
    assert all(np.isfinite(list(c.stats().values())))
    # absurd inputs: squares overflow, such learning steps are not applied
    for _ in range(200):
        c.step(1e160 * rng.normal(size=4), out)
    for v in c.params().values():
        assert np.all(np.isfinite(v))


@pytest.mark.parametrize("kw", VARIANT_KW, ids=["lpzrobots", "deprl"])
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
def test_bad_input_raises_and_changes_nothing(kw, bad):
    c = DEP(4, 4, **kw)
    _drive(c, 30)
    buf, ist = c._buf.copy(), c._ist.copy()
    with pytest.raises(SensorError, match="nothing changed"):
        c.step(bad)
    with pytest.raises(SensorError):
        c.step(bad, np.empty(4))
    with pytest.raises(SensorError):
        c.step_no_learning(bad)
    assert np.array_equal(c._buf, buf) and np.array_equal(c._ist, ist)


def test_skip_nonfinite_holds_motors_and_counts():
    c = DEP(3, 3, skip_nonfinite=True)
    _drive(c, 20)
    y0 = c.step(np.array([0.1, 0.2, 0.3])).copy()
    buf = c._buf.copy()
    y1 = c.step(np.array([np.nan, 0.0, 0.0]))
    assert np.array_equal(y0, y1) and c.skipped_steps == 1 and c.t == 22
    assert np.array_equal(c._buf, buf)


@pytest.mark.parametrize(
    "kw",
    [{"eps_a": 0.05, "s4avg": 2}, {"variant": "deprl", "buffer_size": 40}],
    ids=["lpzrobots", "deprl"],
)
def test_save_load_continues_bit_for_bit(tmp_path, kw):
    a = DEP(5, 4, **kw)
    _drive(a, 400)  # past the ring of 150 and the buffer
    a.save(tmp_path / "c.npz")
    b = load_controller(tmp_path / "c.npz")
    assert isinstance(b, DEP) and b.config == a.config
    xs = np.random.default_rng(9).normal(size=(200, 5)) * 0.3
    for x in xs:
        assert np.array_equal(a.step(x), b.step(x))
    assert np.array_equal(a._buf, b._buf) and np.array_equal(a._ist, b._ist)


def test_load_refuses_inconsistent_state(tmp_path):
    a = DEP(3, 3)
    a.save(tmp_path / "c.npz")
    with np.load(tmp_path / "c.npz") as f:
        buf, ist, meta = f["buf"], f["ist"].copy(), f["meta"]
    ist[-1] += 1  # an offset
    np.savez(tmp_path / "d.npz", buf=buf, ist=ist, meta=meta)
    with pytest.raises(HomeokinesisError, match="does not match"):
        load_controller(tmp_path / "d.npz")


def test_set_param_changes_learning_and_validates():
    c = DEP(3, 3)
    _drive(c, 20)
    c.set_param("urate", 0.5)
    assert c.config.urate == 0.5 and c._par[0] == 0.5
    c.set_param("indnorm", 0)
    c.set_param("timedist", 2.5)
    _drive(c, 20)
    buf = c._buf.copy()
    for name, value, needle in [
        ("urate", -1.0, "urate"),
        ("variant", "deprl", "cannot change"),
        ("buffer_size", 10, "cannot change"),
        ("kappa", 3.0, "variant 'deprl'"),
        ("learning_rule", "DHL", "norm"),
        ("timedist", 149.0, "timedist"),
        ("time_dist", 3, "variant 'deprl'"),
        ("eps_h", float("inf"), "eps_h"),
        ("epsh", 0.1, "valid keys"),
    ]:
        with pytest.raises(ConfigError, match=needle):
            c.set_param(name, value)
    assert c.config.urate == 0.5 and np.array_equal(c._buf, buf)
    d = DEP(3, 3, variant="deprl")
    d.set_param("kappa", 5.0)
    assert d._par[1] == 5.0
    with pytest.raises(ConfigError, match="integer"):
        d.set_param("time_dist", 1.5)
    with pytest.raises(ConfigError, match="variant 'lpzrobots'"):
        d.set_param("timedist", 2.0)
    with pytest.raises(ConfigError, match="variant 'lpzrobots'"):
        d.set_param("urate", 0.2)


def test_config_variant_defaults_and_cross_checks():
    assert (DEPConfig().s4avg, DEPConfig().regularization, DEPConfig().timedist) == (1, 12, 1)
    d = DEPConfig(variant="deprl")
    assert (d.s4avg, d.regularization, d.time_dist) == (2, 32, 5)
    with pytest.raises(ConfigError, match="indnorm"):
        DEPConfig(variant="deprl", indnorm=0)
    with pytest.raises(ConfigError, match="urate"):
        DEPConfig(variant="deprl", urate=0.3)
    with pytest.raises(ConfigError, match="tau"):
        DEPConfig(tau=10)
    with pytest.raises(ConfigError, match="buffer_size"):
        DEPConfig(variant="deprl", buffer_size=7)
    assert RULES["dep"].controller is DEP and "DEP" in RULES["dep"].lpzrobots


def test_sent_motors_enter_the_bias_update():
    a, b = DEP(2, 2), DEP(2, 2)
    x = np.array([0.1, -0.2])
    a.step(x)
    b.step(x)
    with pytest.raises(SensorError):
        a.set_sent_motors([np.nan, 0.0])
    a.set_sent_motors([0.9, -0.9])
    a.step(x)
    b.step(x)
    assert not np.array_equal(a.h, b.h)
    with pytest.raises(HomeokinesisError, match="before the first step"):
        DEP(2, 2).set_sent_motors([0.0, 0.0])
    c, d = DEP(2, 2, variant="deprl"), DEP(2, 2, variant="deprl")
    for _ in range(10):
        c.step(x)
        d.step(x)
    c.set_sent_motors([1.0, 1.0])
    c.step(x)
    d.step(x)
    assert not np.array_equal(c.h, d.h)


@pytest.mark.parametrize("kw", VARIANT_KW, ids=["lpzrobots", "deprl"])
def test_step_no_learning_freezes_parameters(kw):
    c = DEP(3, 3, **kw)
    _drive(c, 50)
    before = {k: v.copy() for k, v in c.params().items()}
    t = c.t
    for _ in range(5):
        c.step_no_learning(np.array([0.2, -0.1, 0.3]))
    assert c.t == t + 5
    for k, v in c.params().items():
        assert np.array_equal(v, before[k]), k


def test_inspect_reports_named_quantities():
    c = DEP(3, 2)
    assert c.stats() == dict.fromkeys(("chi_norm", "v_norm", "C_norm", "C_update_norm"), 0.0)
    _drive(c, 30)
    i = c.inspect()
    assert i["rule"] == "dep" and i["variant"] == "lpzrobots" and i["t"] == 30
    assert i["C_norm"] > 0 and i["chi_norm"] > 0 and i["rejected_updates"] == 0
    np.testing.assert_allclose(i["C_norm"], np.linalg.norm(c.C))


@pytest.mark.parametrize("kw", [{"s4avg": 3}, {"variant": "deprl"}], ids=["lpzrobots", "deprl"])
def test_constant_input_decays_to_zero_not_to_subnormals(kw):
    """Under a constant input C_update and h decay geometrically; subnormal values (which
    would never decay further and slow every step ~10x) are stored as 0."""
    c = DEP(3, 3, **kw)
    _drive(c, 100)
    for _ in range(8000):
        c.step(np.zeros(3))
    state = np.abs(c._buf[: c._layout["stats"][0]])
    assert not np.any((state > 0) & (state < np.finfo(float).tiny))
    assert not np.any(c.C_update)


@pytest.mark.parametrize("kw", VARIANT_KW, ids=["lpzrobots", "deprl"])
def test_batched_members_equal_single_controllers(kw):
    from homeokinesis.controllers.fused import batch_step

    members, single = [DEP(4, 3, **kw) for _ in range(3)], [DEP(4, 3, **kw) for _ in range(3)]
    buf = np.stack([c._buf for c in members])
    ist = np.stack([c._ist for c in members])
    run = batch_step(members[0].kernel().step_one)
    rng = np.random.default_rng(0)
    Y, codes = np.empty((3, 3)), np.empty(3, dtype=np.int64)
    for _ in range(200):
        X = 0.3 * rng.normal(size=(3, 4))
        assert run(buf, ist, members[0]._par, X, Y, True, False, codes) == (0, -1)
        for i in range(3):
            assert np.array_equal(single[i].step(X[i]), Y[i])
