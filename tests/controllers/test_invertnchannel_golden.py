"""LpzRobots' InvertNChannelController (golden/invertnchannel.jsonl) against ours.

(a) An independent numpy re-implementation of the rule as golden/README.md describes it
    (forward-difference gradient, step delta) reproduces every golden case to 1e-10:
    the description is understood.
(b) Our Homeokinetic built through lpz_invertnchannel.adapter, fed the same sensors,
    differs from the golden trajectory only by the forward-difference error: the
    differences are measured and bounded.
(c) That difference is O(delta): it shrinks tenfold per tenfold smaller delta.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np
import pytest

from homeokinesis import ConfigError, Homeokinetic, HomeokineticConfig
from homeokinesis.controllers.lpz_invertnchannel import adapter

GOLDEN = Path(__file__).parent / "golden" / "invertnchannel.jsonl"
CASES = {c["case"]: c for c in map(json.loads, GOLDEN.read_text().splitlines())}
TOL = 1e-10  # golden/README.md: separates right from wrong


def fd_rule(case: dict, delta: float | None = None) -> tuple[np.ndarray, dict[int, tuple]]:
    """The README's InvertNChannelController, step by step: returns y (T, m) and the
    state (C, h, A, L) after each step. L is that of the last E evaluated (the README's
    snapshot: h is perturbed first, then C, so the last is C[m-1, n-1] + delta)."""
    p, conf = case["params"], case["conf"]
    n, m = case["n_sensors"], case["n_motors"]
    eps, delta = p["eps"], p["delta"] if delta is None else delta
    d, avg, buf = p["s4delay"], p["s4avg"], conf["buffersize"]
    C, A, h = np.eye(m, n), np.eye(n, m), np.zeros(m)
    X, Y = np.zeros((buf, n)), np.zeros((buf, m))
    L_last = np.zeros((n, n))
    ys, states = [], {}
    for t, x in enumerate(np.asarray(case["x"], dtype=float)):
        # act first, with the parameters from before this step
        X[t % buf] = x
        xbar = np.mean([X[(t - k) % buf] for k in range(avg)], axis=0)
        y = np.tanh(C @ xbar + h)
        Y[t % buf] = y
        ys.append(y)
        if t >= buf:  # then learn, from the 11th call
            xd, yd = X[(t - d) % buf], Y[(t - d) % buf]
            xi = X[t % buf] - A @ yd

            def E(C, h):
                g = 1.0 - np.tanh(C @ xd + h) ** 2
                L = A @ np.diag(g) @ C
                v = np.linalg.solve(L, xi)
                return v @ v, L

            E0, _ = E(C, h)
            dh, dC = np.zeros(m), np.zeros((m, n))
            for i in range(m):
                h[i] += delta
                Ei, L_last = E(C, h)
                h[i] -= delta
                dh[i] = -eps * (Ei - E0) / delta
            for i in range(m):
                for j in range(n):
                    C[i, j] += delta
                    Ei, L_last = E(C, h)
                    dC[i, j] = -eps * (Ei - E0) / delta - p["damping_c"] * C[i, j]
                    C[i, j] -= delta
            h += np.clip(dh, -0.1, 0.1)
            C += np.clip(dC, -0.1, 0.1)
            A += np.clip(eps * p["factor_a"] * np.outer(xi, yd), -0.1, 0.1)
        states[t] = (C.copy(), h.copy(), A.copy(), L_last.copy())
    return np.array(ys), states


@functools.cache
def _fd(name: str, delta: float | None = None):
    return fd_rule(CASES[name], delta)


def build(case: dict) -> Homeokinetic:
    """Our controller through the adapter (from_lpzrobots goes the same way; tested below)."""
    n, m = case["n_sensors"], case["n_motors"]
    settings, keywords = adapter(n, m, case["params"], case["conf"])
    return Homeokinetic(n, m, config=HomeokineticConfig(**settings), **keywords)


def ours(case: dict) -> tuple[np.ndarray, dict[int, tuple], Homeokinetic]:
    """Our controller, fed the golden sensors: y (T, m) and (C, h, A) after each step."""
    ctrl = build(case)
    ys, states = [], {}
    for t, x in enumerate(np.asarray(case["x"], dtype=float)):
        ys.append(ctrl.step(x).copy())
        states[t] = (ctrl.C.copy(), ctrl.h.copy(), ctrl.A.copy())
    return np.array(ys), states, ctrl


@functools.cache
def _ours(name: str):
    return ours(CASES[name])


def test_all_four_cases_are_there():
    assert len(CASES) == 4
    assert {(c["n_sensors"], c["seed"]) for c in CASES.values()} == {(2, 1), (2, 2), (5, 1), (5, 2)}


@pytest.mark.parametrize("name", sorted(CASES))
def test_fd_reimplementation_reproduces_the_golden_case(name):
    case = CASES[name]
    ys, states = _fd(name)
    np.testing.assert_allclose(ys, case["y"], rtol=0, atol=TOL)
    for snap in case["snapshots"]:
        for key, got in zip("ChAL", states[snap["t"]]):
            np.testing.assert_allclose(
                got, snap[key], rtol=0, atol=TOL, err_msg=f"{name} {key} at step {snap['t']}"
            )


# (b) measured on the four cases (max |y difference| over the 300 steps; C, h, A
# differences, max abs, at step 299): all within 1.0e-3 .. 5.1e-3, the O(delta) error
# of the C++ forward differences at delta = 0.01
BOUND = 1e-2


@pytest.mark.parametrize("name", sorted(CASES))
def test_adapter_controller_differs_from_golden_only_by_the_fd_error(name):
    case = CASES[name]
    fresh = build(case)
    for key in "ChA":  # starts from the C++ initial state
        np.testing.assert_array_equal(getattr(fresh, key), case["init"][key])
    ys, states, ctrl = _ours(name)
    golden_y = np.asarray(case["y"])
    # before learning starts (the first 11 steps) the same arithmetic: the same y
    np.testing.assert_allclose(ys[:11], golden_y[:11], rtol=0, atol=1e-15)
    dy = float(np.abs(ys - golden_y).max())
    last = case["snapshots"][-1]
    assert last["t"] == 299
    diffs = {
        k: float(np.abs(states[299][i] - np.asarray(last[k])).max()) for i, k in enumerate("ChA")
    }
    print(
        f"{name}: max|dy| {dy:.2e}; at 299 " + ", ".join(f"d{k} {v:.2e}" for k, v in diffs.items())
    )
    assert 1e-4 < dy < BOUND  # differs (the gradient is exact), but only a little
    assert all(1e-5 < v < BOUND for v in diffs.values())
    assert ctrl.rejected_updates == 0


@pytest.mark.parametrize("name", sorted(CASES))
def test_difference_shrinks_linearly_with_delta(name):
    """Forward differences err by O(delta): our exact-gradient trajectory is their
    delta -> 0 limit. Measured ratios per tenfold delta: 9.8 .. 10.2."""
    ys, states, _ = _ours(name)
    diff = {}
    for delta in (1e-2, 1e-3, 1e-4):
        fy, fs = _fd(name, delta)
        diff[delta] = max(
            float(np.abs(fy - ys).max()),
            *(float(np.abs(fs[299][i] - states[299][i]).max()) for i in range(3)),
        )
    print(name, {k: f"{v:.2e}" for k, v in diff.items()})
    for big, small in ((1e-2, 1e-3), (1e-3, 1e-4)):
        assert 7.0 < diff[big] / diff[small] < 13.0, (big, diff)
    assert diff[1e-4] < 1e-4


# ---- the adapter ---------------------------------------------------------------------


def test_adapter_maps_the_settings():
    case = next(iter(CASES.values()))
    settings, keywords = adapter(2, 2, case["params"], case["conf"])
    assert keywords == {}
    assert settings["eps_c"] == 0.3 and settings["eps_a"] == 0.3
    assert settings["order"] == "act-learn" and settings["learn_after"] == 10
    assert settings["init"] == "identity" and settings["solve"] == "exact"
    assert settings["clip_c"] == settings["clip_h"] == settings["clip_a"] == 0.1
    s, _ = adapter(
        3, 3, {"eps": 0.2, "factor_a": 0.5, "delta": 1e-5, "s4delay": 3}, {"buffersize": 20}
    )
    assert s["eps_a"] == pytest.approx(0.1) and s["s4delay"] == 3 and s["learn_after"] == 20
    assert adapter(2, 2, {}, {})[0] == settings  # the C++ defaults
    HomeokineticConfig(**s)  # valid settings


@pytest.mark.parametrize(
    "params,conf,n,needle",
    [
        ({"epsilon": 0.1}, {}, 2, "epsilon"),
        ({}, {"buffer": 10}, 2, "buffer"),
        ({"desens": 0.1}, {}, 2, "desens"),
        ({"rho": 1.0}, {}, 2, "rho"),
        ({"epsilon_it": 0.1}, {}, 2, "epsilon_it"),
        ({"number_it": 2}, {}, 2, "number_it"),
        ({}, {"update_only_1": True}, 2, "update_only_1"),
        ({"s4avg": 2}, {}, 2, "s4avg"),
        ({"s4delay": 10}, {}, 2, "s4delay"),
        ({"eps": -0.1}, {}, 2, "eps"),
        ({"delta": 0.0}, {}, 2, "delta"),
        ({"eps": "fast"}, {}, 2, "eps"),
        ({}, {}, 3, "n_sensors"),
    ],
)
def test_adapter_refuses_what_it_cannot_honour(params, conf, n, needle):
    with pytest.raises(ConfigError) as exc:
        adapter(n, 2, params, conf)
    assert needle in str(exc.value)


def test_from_lpzrobots_builds_the_adapters_controller():
    from homeokinesis import from_lpzrobots

    case = CASES["invertnchannel-n2-seed1"]
    a = from_lpzrobots("InvertNChannelController", 2, 2, params=case["params"], conf=case["conf"])
    b = build(case)
    assert type(a) is type(b) and a.config == b.config
    for x in np.asarray(case["x"])[:50]:
        assert np.array_equal(a.step(x), b.step(x))
