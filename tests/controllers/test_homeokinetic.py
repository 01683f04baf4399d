"""The controller class: fast path against the plain reference, persistence, bad input."""

import numpy as np
import pytest

from homeokinesis import (
    BatchedHomeokinetic,
    ConfigError,
    HomeokinesisError,
    Homeokinetic,
    SensorError,
    load_controller,
)
from homeokinesis.controllers import kernel as K
from homeokinesis.controllers.rule import learning_update


class Reference:
    """The controller written plainly with the pure numpy rule, for comparison."""

    def __init__(self, ctrl: Homeokinetic):
        cfg = ctrl.config
        self.cfg = cfg
        self.C, self.h, self.A, self.b = (a.copy() for a in (ctrl.C, ctrl.h, ctrl.A, ctrl.b))
        self.xraw, self.xin, self.ysent = [], [], []

    def learn(self, x):
        cfg = self.cfg
        d = cfg.s4delay
        if len(self.xin) >= max(d, cfg.learn_after):
            xd, yd = self.xin[-d], self.ysent[-d]
            out = learning_update(
                self.C[None],
                self.h[None],
                self.A[None],
                self.b[None],
                xd[None],
                yd[None],
                x[None],
                eps_c=cfg.eps_c,
                eps_a=cfg.eps_a,
                solve=cfg.solve,
                regularization=cfg.regularization,
                singular_rcond=cfg.singular_rcond,
                clip_c=cfg.clip_c,
                clip_h=cfg.clip_h,
                clip_a=cfg.clip_a,
                error_scaling=cfg.error_scaling,
                error_offset=cfg.error_offset,
                damping=cfg.damping,
                model_bias=cfg.model_bias,
            )
            self.C, self.h, self.A, self.b = (a[0] for a in out)

    def step(self, x):
        cfg = self.cfg
        if cfg.order == "learn-act":
            self.learn(x)
        self.xraw.append(x.copy())
        xbar = np.mean(self.xraw[-cfg.s4avg :], axis=0)
        y = np.tanh(self.C @ xbar + self.h)
        if cfg.order == "act-learn":  # act with the parameters before this step's update
            self.learn(x)
        self.xin.append(xbar)
        self.ysent.append(y)
        return y


def _plant(n, seed):
    rng = np.random.default_rng(seed)
    M = 0.8 * np.eye(n) + 0.05 * rng.normal(size=(n, n))
    return M, rng


@pytest.mark.parametrize(
    "kw",
    [
        {},
        {"s4delay": 2, "s4avg": 3},
        # was {"regularization": 1e-3} with Tikhonov the default; now it needs solve=tikhonov
        {
            "model_bias": True,
            "error_scaling": "log",
            "damping": 1e-3,
            "solve": "tikhonov",
            "regularization": 1e-3,
        },
        {"error_scaling": "root", "init": "diagonal", "eps_c": 0.3},
        {"solve": "tikhonov"},  # the former default
        {"singular_rcond": 0.5},  # the regularised fallback in many steps
        {"order": "act-learn", "learn_after": 10},
        {"order": "act-learn", "s4delay": 3, "s4avg": 2, "learn_after": 5},
    ],
)
@pytest.mark.parametrize("n,m", [(5, 5), (4, 2), (2, 4)])
def test_fast_path_matches_reference(kw, n, m):
    ctrl = Homeokinetic(n, m, seed=1, **kw)
    ref = Reference(ctrl)
    rng = np.random.default_rng(2)
    M = np.eye(n, m) * 0.9 + 0.05 * rng.normal(size=(n, m))
    x = np.zeros(n)
    for _ in range(300):
        y = ctrl.step(x)
        y_ref = ref.step(x)
        np.testing.assert_allclose(y, y_ref, rtol=0, atol=1e-10)
        for name in "ChAb":
            got = getattr(ctrl, name)
            # tolerance relative to the matrix's scale: m < n has cancellations (see rule.py)
            scale = 1.0 + np.abs(got).max()
            np.testing.assert_allclose(got, getattr(ref, name), rtol=0, atol=1e-11 * scale)
            # rounding differences grow in a closed loop: compare each step from equal states
            setattr(ref, name, got.copy())
        ref.xin[-1], ref.ysent[-1] = ref.xin[-1] * 0 + ctrl._history("xin", n, 1), y.copy()
        x = M @ y + 0.05 * rng.uniform(-1, 1, n)


def _drive(ctrl, steps, seed=0):
    M, rng = _plant(ctrl.n_sensors, seed)
    x, ys = np.zeros(ctrl.n_sensors), []
    for _ in range(steps):
        y = ctrl.step(x)
        ys.append(y)
        x = M @ y[: ctrl.n_sensors] + 0.05 * rng.uniform(-1, 1, ctrl.n_sensors)
    return np.array(ys), x


def test_save_load_continues_bit_for_bit(tmp_path):
    a = Homeokinetic(5, 5, seed=3, s4delay=2, s4avg=2)
    _, x = _drive(a, 500)
    a.save(tmp_path / "c.npz")
    b = load_controller(tmp_path / "c.npz")
    assert b.config == a.config
    assert b._rng.bit_generator.state == a._rng.bit_generator.state
    xs = np.random.default_rng(9).normal(size=(300, 5))
    for x in xs:
        assert np.array_equal(a.step(x), b.step(x))
    assert np.array_equal(a._buf, b._buf) and np.array_equal(a._ist, b._ist)


def test_same_seed_same_run_other_seed_other_run():
    y1, _ = _drive(Homeokinetic(5, 5, seed=4), 1000)
    y2, _ = _drive(Homeokinetic(5, 5, seed=4), 1000)
    y3, _ = _drive(Homeokinetic(5, 5, seed=5), 1000)
    assert np.array_equal(y1, y2)
    assert not np.array_equal(y1, y3)


def _snapshot(c):
    return c._buf.copy(), c._ist.copy()


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros(4),
        np.zeros((5, 1)),
        [0, 0, np.nan, 0, 0],
        np.array([0, np.inf, 0, 0, 0.0]),
        np.full(5, -np.inf),
    ],
)
def test_bad_input_raises_and_changes_nothing(bad):
    c = Homeokinetic(5, 5, seed=0)
    _drive(c, 50)
    buf, ist = _snapshot(c)
    with pytest.raises(SensorError) as exc:
        c.step(bad)
    assert "nothing changed" in str(exc.value)
    with pytest.raises(SensorError):
        c.step_no_learning(bad)
    assert np.array_equal(c._buf, buf) and np.array_equal(c._ist, ist)


def test_skip_nonfinite_holds_motors_and_counts():
    c = Homeokinetic(3, 3, seed=0, skip_nonfinite=True)
    y0 = c.step(np.zeros(3))
    C0 = c.C.copy()
    y1 = c.step(np.array([np.nan, 0.0, 0.0]))
    assert np.array_equal(y0, y1)
    assert c.skipped_steps == 1 and c.t == 2
    assert np.array_equal(c.C, C0)


@pytest.mark.parametrize(
    "kw,needle",
    [
        ({"eps_c": -0.1}, "eps_c"),
        ({"eps_a": float("nan")}, "eps_a"),
        ({"s4delay": 0}, "s4delay"),
        ({"init": "random"}, "small-random"),
        ({"error_scaling": "sqrt"}, "root"),
        ({"epsilon": 0.1}, "valid keys"),
        ({"regularization": 0.0}, "regularization"),
        ({"s4avg": 1.5}, "s4avg"),
        ({"solve": "lu"}, "solve"),
        ({"singular_rcond": 0.0}, "singular_rcond"),
        ({"singular_rcond": 1.0}, "singular_rcond"),
        ({"order": "act"}, "order"),
        ({"learn_after": -1}, "learn_after"),
    ],
)
def test_invalid_settings_raise_naming_them(kw, needle):
    with pytest.raises(ConfigError) as exc:
        Homeokinetic(5, 5, **kw)
    assert needle in str(exc.value)


@pytest.mark.parametrize("n,m", [(0, 5), (5, -1), (2.0, 2), (True, 2)])
def test_bad_dimensions_raise(n, m):
    with pytest.raises(ConfigError):
        Homeokinetic(n, m)


def test_initialisation_modes():
    c = Homeokinetic(4, 4, seed=0, init="small-random", init_c_scale=0.05)
    assert np.abs(c.C).max() <= 0.05 and np.linalg.det(c.A @ c.C) > 0
    d = Homeokinetic(5, 5, seed=0, init="diagonal", init_c_scale=0.01, init_a_gain=0.7)
    assert np.array_equal(d.C, np.diag(np.diag(d.C)))
    assert np.all((np.diag(d.C) >= 0.005) & (np.diag(d.C) <= 0.015))
    np.testing.assert_array_equal(d.A, 0.7 * np.eye(5))
    i = Homeokinetic(3, 2, init="identity")
    np.testing.assert_array_equal(i.C, np.eye(2, 3))
    C = np.arange(6.0).reshape(2, 3)
    e = Homeokinetic(3, 2, init="explicit", C=C, A=np.ones((3, 2)), h=[1.0, 2.0])
    np.testing.assert_array_equal(e.C, C)
    np.testing.assert_array_equal(e.h, [1.0, 2.0])
    with pytest.raises(ConfigError, match="explicit"):
        Homeokinetic(3, 2, init="explicit")
    with pytest.raises(ConfigError, match="shape"):
        Homeokinetic(3, 2, C=np.zeros((3, 3)))
    # small-random: every draw of C has det(A C) < 0 when A = -I in 1-D
    with pytest.raises(HomeokinesisError, match="det > 0"):
        Homeokinetic(
            1,
            1,
            A=-np.ones((1, 1)),
            C=None,
            init_max_draws=1,
            seed=0,
            init="small-random",
            init_c_scale=0.0,
        )


def test_parameter_views_are_read_only_and_live():
    c = Homeokinetic(3, 3, seed=0)
    C = c.C
    with pytest.raises(ValueError):
        C[0, 0] = 1.0
    before = C.copy()
    _drive(c, 20)
    assert not np.array_equal(C, before)  # a live view of the state


def test_extreme_inputs_never_produce_nan():
    c = Homeokinetic(5, 5, seed=0, eps_c=1.0, eps_a=1.0)
    rng = np.random.default_rng(0)
    for k in range(3000):
        kind = k % 4
        x = [np.zeros(5), 1e8 * rng.normal(size=5), 1e-300 * np.ones(5), rng.normal(size=5)][kind]
        y = c.step(x)
        assert np.all(np.isfinite(y))
    for name in "ChAb":
        assert np.all(np.isfinite(getattr(c, name)))


def test_inspect_reports_named_quantities():
    c = Homeokinetic(4, 4, seed=0)
    _drive(c, 100)
    info = c.inspect()
    for key in (
        "E",
        "xi_norm",
        "v_norm",
        "det_L_sign",
        "det_L_logabs",
        "L_sigma_min",
        "L_spectral_radius",
        "C",
        "h",
        "A",
        "b",
        "t",
    ):
        assert key in info
    L = c.loop_jacobian()
    assert info["det_L_sign"] == np.sign(np.linalg.det(L))
    assert info["L_sigma_min"] == pytest.approx(np.linalg.svd(L, compute_uv=False)[-1])
    assert info["E"] >= 0 and info["t"] == 100


def test_set_param_changes_learning_and_validates():
    c = Homeokinetic(3, 3, seed=0)
    c.set_param("eps_c", 0.0)
    c.set_param("eps_a", 0.0)
    C0, A0 = c.C.copy(), c.A.copy()
    _drive(c, 50)
    assert np.array_equal(c.C, C0) and np.array_equal(c.A, A0)
    with pytest.raises(ConfigError, match="eps_c"):
        c.set_param("eps_c", -1.0)
    with pytest.raises(ConfigError, match="s4delay"):
        c.set_param("s4delay", 3)
    with pytest.raises(ConfigError, match="order"):
        c.set_param("order", "act-learn")


def test_motor_values_sent_enter_the_model_error():
    a = Homeokinetic(2, 2, seed=0)
    b = Homeokinetic(2, 2, seed=0)
    x = np.array([0.3, -0.2])
    a.step(x)
    b.step(x)
    b.set_sent_motors(np.array([0.5, 0.5]))
    assert b.energy_now(x) != a.energy_now(x)
    a.step(x)
    b.step(x)
    assert not np.array_equal(a.A, b.A)


def test_batched_members_equal_single_controllers():
    B, n = 7, 5
    batch = BatchedHomeokinetic(B, n, n, seed=42, s4avg=2)
    singles = [batch.member(r) for r in range(B)]
    rng = np.random.default_rng(0)
    X = np.zeros((B, n))
    for _ in range(200):
        Y = batch.step(X)
        for r in range(B):
            np.testing.assert_array_equal(Y[r], singles[r].step(X[r]))
        X = 0.8 * Y + 0.05 * rng.uniform(-1, 1, size=(B, n))
    assert not np.array_equal(batch.C[0], batch.C[1])  # independent members
    buf = batch._buf.copy()
    X[3, 2] = np.nan
    with pytest.raises(SensorError, match="row 3"):
        batch.step(X)
    assert np.array_equal(batch._buf, buf)
    with pytest.raises(SensorError, match="shape"):
        batch.step(np.zeros((B, n + 1)))


def test_save_load_of_an_explicitly_initialised_controller(tmp_path):
    C = np.array([[0.3, 0.1], [-0.1, 0.4]])
    a = Homeokinetic(2, 2, init="explicit", C=C, A=np.eye(2), seed=None)
    _drive(a, 50)
    a.save(tmp_path / "e.npz")
    b = load_controller(tmp_path / "e.npz")
    assert b.config.init == "explicit" and b.config == a.config
    for x in np.random.default_rng(1).normal(size=(20, 2)):
        assert np.array_equal(a.step(x), b.step(x))


def test_diagonal_init_takes_per_channel_model_gains():
    c = Homeokinetic(3, 3, init="diagonal", init_a_gains=(0.9, 0.5, 0.5))
    np.testing.assert_array_equal(c.A, np.diag([0.9, 0.5, 0.5]))
    r = Homeokinetic(4, 2, init="diagonal", init_a_gains=[0.7, 0.3])  # a list is fine
    np.testing.assert_array_equal(r.A, np.eye(4, 2) * [0.7, 0.3])
    with pytest.raises(ConfigError, match="min\\(n, m\\) = 3"):
        Homeokinetic(3, 3, init_a_gains=(1.0, 1.0))
    with pytest.raises(ConfigError, match="init_a_gains"):
        Homeokinetic(2, 2, init_a_gains=(1.0, float("nan")))


def _update_flag(c):
    return c._buf[c._layout["stats"][0] + K.S_UPDATE_OK]


def test_default_solve_is_exact_and_tikhonov_is_the_former_rule():
    assert Homeokinetic(3, 3).config.solve == "exact"
    rng = np.random.default_rng(3)
    exact, old = Homeokinetic(4, 4, seed=1), Homeokinetic(4, 4, seed=1, solve="tikhonov")
    x = np.zeros(4)
    for _ in range(200):
        y = exact.step(x)
        old.step(x)
        x = 0.9 * y + 0.05 * rng.uniform(-1, 1, 4)
    assert not np.array_equal(exact.C, old.C)  # a fixed lambda = 1e-6 is not negligible
    assert exact.rejected_updates == 0 and _update_flag(exact) == K.UPDATE_APPLIED


@pytest.mark.parametrize("n,m", [(4, 4), (6, 3), (3, 5)])
def test_singular_L_updates_stay_finite_regularised(n, m):
    """A rank-deficient C: solve=exact regularises (flag UPDATE_REGULARIZED), as the
    reference does, and nothing becomes NaN."""
    rng = np.random.default_rng(5)
    U, s, Vt = np.linalg.svd(0.5 * np.eye(m, n) + 0.1 * rng.normal(size=(m, n)))
    s[-1] = 0.0  # rank min(n, m) - 1, so L too
    C = (U[:, : len(s)] * s) @ Vt[: len(s)]
    c = Homeokinetic(n, m, init="explicit", C=C, A=np.eye(n, m), seed=None)
    ref = Reference(c)
    x = 0.1 * rng.normal(size=n)
    flags = []
    for _ in range(20):
        y = c.step(x)
        # looser than elsewhere: the rounding of the zero singular value (different in
        # the two) enters the regularised gradient scaled by 1 / lambda, and for n > m the
        # part of xi outside range(L) enters two terms as r / lambda that cancel
        np.testing.assert_allclose(y, ref.step(x), rtol=0, atol=1e-6)
        for name in "ChA":
            got = getattr(c, name)
            np.testing.assert_allclose(got, getattr(ref, name), rtol=0, atol=1e-6)
            setattr(ref, name, got.copy())
        ref.ysent[-1] = y.copy()
        flags.append(_update_flag(c))
        x = 0.1 * rng.normal(size=n)
    assert flags[1] == K.UPDATE_REGULARIZED  # the first update, at the second step
    assert c.rejected_updates == 0
    assert all(np.isfinite(getattr(c, name)).all() for name in "ChAb")


def test_zero_L_learns_the_model_and_leaves_C():
    """C = 0: L = 0, whose pseudo-inverse is 0: v = 0, E = 0, no C, h change; A learns."""
    h = np.array([0.5, -0.3, 0.2])  # y = tanh(h) != 0, so the model has something to learn
    c = Homeokinetic(3, 3, init="explicit", C=np.zeros((3, 3)), h=h, A=np.eye(3), seed=None)
    x = np.array([0.2, -0.1, 0.3])
    for _ in range(3):
        c.step(x)
        assert c.rejected_updates == 0
        assert np.array_equal(c.C, np.zeros((3, 3))) and np.array_equal(c.h, h)
    assert c.stats()["E"] == 0.0 and c.stats()["v_norm"] == 0.0
    assert _update_flag(c) == K.UPDATE_APPLIED  # exact: the pseudo-inverse of 0 is 0
    assert not np.array_equal(c.A, np.eye(3))


def test_act_learn_acts_with_the_parameters_before_the_update():
    kw = {"init": "identity", "eps_c": 0.3, "eps_a": 0.3}
    a = Homeokinetic(3, 3, order="act-learn", **kw)
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = 0.2 * rng.normal(size=3)
        C, h = a.C.copy(), a.h.copy()
        y = a.step(x)
        np.testing.assert_allclose(y, np.tanh(C @ x + h), rtol=0, atol=1e-15)  # the old C, h
        assert a.t < 2 or not np.array_equal(a.C, C)  # then it learned


def test_learn_after_holds_learning_back():
    c = Homeokinetic(2, 2, init="identity", learn_after=10, order="act-learn")
    rng = np.random.default_rng(1)
    for t in range(12):
        before = c.C.copy()
        c.step(0.1 * rng.normal(size=2))
        changed = not np.array_equal(c.C, before)
        assert changed == (t >= 10), t


def test_a_file_saved_before_the_new_settings_loads_with_their_defaults(tmp_path):
    """The state layout is unchanged (par is not stored), so a file written before
    solve / singular_rcond / order / learn_after existed loads, with the defaults."""
    import json

    a = Homeokinetic(3, 3, seed=2)
    _drive(a, 30)
    a.save(tmp_path / "new.npz")
    with np.load(tmp_path / "new.npz") as f:
        buf, ist, meta = f["buf"], f["ist"], json.loads(str(f["meta"]))
    for key in ("solve", "singular_rcond", "order", "learn_after"):
        del meta["config"][key]
    with open(tmp_path / "old.npz", "wb") as fh:
        np.savez(fh, buf=buf, ist=ist, meta=np.array(json.dumps(meta)))
    b = load_controller(tmp_path / "old.npz")
    assert b.config == a.config
    x = np.array([0.1, -0.2, 0.05])
    assert np.array_equal(a.step(x), b.step(x))
