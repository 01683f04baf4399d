"""The pure rule: E and its exact gradient (eqs. 8-12)."""

import numpy as np
import pytest

from homeokinesis import energy, energy_batched, energy_gradient, energy_gradient_batched
from homeokinesis.controllers.rule import learning_update, terms


def _state(rng, n, m):
    """A random, well-conditioned state: L = A G' C with condition number below 20."""
    while True:
        C = np.eye(m, n) * rng.uniform(0.5, 1.5) + 0.3 * rng.normal(size=(m, n))
        h = 0.3 * rng.normal(size=m)
        A = np.eye(n, m) + 0.3 * rng.normal(size=(n, m))
        x = 0.5 * rng.normal(size=n)
        y = np.tanh(rng.normal(size=m))
        x_next = 0.5 * rng.normal(size=n)
        L = terms(C[None], h[None], A[None], x[None], y[None], x_next[None]).L[0]
        s = np.linalg.svd(L, compute_uv=False)[: min(n, m)]
        if s[0] / s[-1] < 20:
            return C, h, A, x, y, x_next


def _central_difference(f, X, eps):
    g = np.zeros_like(X)
    for idx in np.ndindex(X.shape):
        Xp, Xm = X.copy(), X.copy()
        Xp[idx] += eps
        Xm[idx] -= eps
        g[idx] = (f(Xp) - f(Xm)) / (2 * eps)
    return g


@pytest.mark.parametrize("n,m", [(5, 5), (2, 2), (10, 10), (3, 5), (6, 3)])
def test_gradient_matches_central_differences(n, m):
    rng = np.random.default_rng(100 * n + m)
    lam = 1e-6 if m >= n else 1e-3
    worst = 0.0
    for _ in range(25):
        C, h, A, x, y, xn = _state(rng, n, m)
        dC, dh = energy_gradient(C, h, A, x, y, xn, regularization=lam)
        fC = _central_difference(lambda Cp: energy(Cp, h, A, x, y, xn, regularization=lam), C, 1e-5)
        fh = _central_difference(lambda hp: energy(C, hp, A, x, y, xn, regularization=lam), h, 1e-5)
        g = np.concatenate([dC.ravel(), dh])
        f = np.concatenate([fC.ravel(), fh])
        worst = max(worst, np.linalg.norm(g - f) / np.linalg.norm(f))
    assert worst < 1e-5


def test_model_bias_enters_xi():
    rng = np.random.default_rng(3)
    C, h, A, x, y, xn = _state(rng, 4, 4)
    b = 0.1 * rng.normal(size=4)
    assert energy(C, h, A, x, y, xn, b) == pytest.approx(energy(C, h, A, x, y, xn - b))
    g_b = energy_gradient(C, h, A, x, y, xn, b)
    g_shift = energy_gradient(C, h, A, x, y, xn - b)
    np.testing.assert_allclose(g_b[0], g_shift[0])


def test_small_step_against_gradient_lowers_energy():
    rng = np.random.default_rng(7)
    for _ in range(50):
        C, h, A, x, y, xn = _state(rng, 5, 5)
        dC, dh = energy_gradient(C, h, A, x, y, xn)
        E0 = energy(C, h, A, x, y, xn)
        step = 1e-4 / max(np.abs(dC).max(), np.abs(dh).max())
        assert energy(C - step * dC, h - step * dh, A, x, y, xn) < E0


def test_square_case_is_equation_11():
    rng = np.random.default_rng(11)
    C, h, A, x, y, xn = _state(rng, 5, 5)
    tm = terms(C[None], h[None], A[None], x[None], y[None], xn[None], regularization=1e-12)
    L, xi = tm.L[0], tm.xi[0]
    eq11 = xi @ np.linalg.solve(L @ L.T, xi)
    assert tm.E[0] == pytest.approx(eq11, rel=1e-8)
    v = np.linalg.solve(L, xi)  # v solves L v = xi
    np.testing.assert_allclose(tm.v[0], v, rtol=1e-8)


def test_rectangular_case_is_the_pseudo_inverse():
    rng = np.random.default_rng(12)
    C, h, A, x, y, xn = _state(rng, 6, 3)  # m < n: L has rank 3
    tm = terms(C[None], h[None], A[None], x[None], y[None], xn[None], regularization=1e-10)
    v = np.linalg.pinv(tm.L[0], rcond=1e-8) @ tm.xi[0]
    np.testing.assert_allclose(tm.v[0], v, rtol=1e-5, atol=1e-8)
    assert tm.E[0] == pytest.approx(v @ v, rel=1e-5)


def test_batched_equals_unbatched():
    rng = np.random.default_rng(5)
    states = [_state(rng, 4, 3) for _ in range(6)]
    stacked = [np.stack(a) for a in zip(*states)]
    E = energy_batched(*stacked)
    dC, dh = energy_gradient_batched(*stacked)
    for i, s in enumerate(states):
        assert E[i] == pytest.approx(energy(*s), rel=1e-12)
        g = energy_gradient(*s)
        np.testing.assert_allclose(dC[i], g[0], rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(dh[i], g[1], rtol=1e-10, atol=1e-14)


def test_learning_update_clips_every_element():
    rng = np.random.default_rng(9)
    C, h, A, x, y, xn = _state(rng, 4, 4)
    args = [a[None] for a in (C, h, A, np.zeros(4), x, y, xn)]
    C1, h1, A1, _ = learning_update(
        *args, eps_c=1e6, eps_a=1e6, clip_c=0.01, clip_h=0.02, clip_a=0.03
    )
    assert np.abs(C1[0] - C).max() == pytest.approx(0.01)
    assert np.abs(h1[0] - h).max() <= 0.02 + 1e-15
    assert np.abs(A1[0] - A).max() == pytest.approx(0.03)
