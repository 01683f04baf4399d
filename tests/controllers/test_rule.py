"""The pure rule: E and its exact gradient (eqs. 8-12), exact and Tikhonov solves."""

import numpy as np
import pytest

from homeokinesis import energy, energy_batched, energy_gradient, energy_gradient_batched
from homeokinesis.controllers.rule import (
    DEFAULT_REGULARIZATION,
    learning_update,
    terms,
)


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


@pytest.mark.parametrize("solve", ["exact", "tikhonov"])
@pytest.mark.parametrize("n,m", [(5, 5), (2, 2), (10, 10), (3, 5), (6, 3), (8, 2)])
def test_gradient_matches_central_differences(n, m, solve):
    """Both solves: the gradient is exact. (Tikhonov with n > m takes lambda = 1e-3: with
    1e-6 the rounding of the part of xi outside range(L), amplified by 1 / lambda, makes
    its E too rough for differences; the exact solve has no such problem.)"""
    rng = np.random.default_rng(100 * n + m)
    kw = {"solve": solve}
    if solve == "tikhonov":
        kw["regularization"] = 1e-6 if m >= n else 1e-3
    worst = 0.0
    for _ in range(25):
        C, h, A, x, y, xn = _state(rng, n, m)
        dC, dh = energy_gradient(C, h, A, x, y, xn, **kw)
        fC = _central_difference(lambda Cp: energy(Cp, h, A, x, y, xn, **kw), C, 1e-5)
        fh = _central_difference(lambda hp: energy(C, hp, A, x, y, xn, **kw), h, 1e-5)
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
    # formerly with regularization=1e-12 and rel=1e-8: the default solve is now exact
    rng = np.random.default_rng(11)
    C, h, A, x, y, xn = _state(rng, 5, 5)
    tm = terms(C[None], h[None], A[None], x[None], y[None], xn[None])
    L, xi = tm.L[0], tm.xi[0]
    eq11 = xi @ np.linalg.solve(L @ L.T, xi)
    assert tm.E[0] == pytest.approx(eq11, rel=1e-12)
    v = np.linalg.solve(L, xi)  # v solves L v = xi
    np.testing.assert_allclose(tm.v[0], v, rtol=1e-12)
    assert tm.lam[0] == 0.0  # not regularised


def test_rectangular_case_is_the_pseudo_inverse():
    # formerly with regularization=1e-10 and rel=1e-5: the default solve is now exact
    rng = np.random.default_rng(12)
    C, h, A, x, y, xn = _state(rng, 6, 3)  # m < n: L has rank 3
    tm = terms(C[None], h[None], A[None], x[None], y[None], xn[None])
    v = np.linalg.pinv(tm.L[0], rcond=1e-10) @ tm.xi[0]
    np.testing.assert_allclose(tm.v[0], v, rtol=1e-12, atol=1e-14)
    assert tm.E[0] == pytest.approx(v @ v, rel=1e-12)
    assert tm.lam[0] == 0.0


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


# ---- the exact solve against the pseudo-inverse, well and badly conditioned ----------


def _conditioned_state(rng, n, m, cond):
    """A state whose L = A diag(g') C has rank r = min(n, m), largest singular value 1
    and condition number ``cond`` (L = U diag(s) V^T, C = W s^1/2 V^T, A = U s^1/2 W^T / g')."""
    r = min(n, m)
    x = 0.5 * rng.normal(size=n)
    h = 0.3 * rng.normal(size=m)
    y = np.tanh(rng.normal(size=m))
    xn = 0.5 * rng.normal(size=n)
    U = np.linalg.qr(rng.normal(size=(n, r)))[0]
    V = np.linalg.qr(rng.normal(size=(n, r)))[0]
    W = np.linalg.qr(rng.normal(size=(m, r)))[0]
    root = np.sqrt(np.geomspace(1.0, 1.0 / cond, r))
    C = (W * root) @ V.T
    gp = 1.0 - np.tanh(C @ x + h) ** 2
    A = ((U * root) @ W.T) / gp
    return C, h, A, x, y, xn


def _gauss_solve(M, b):
    """Gaussian elimination with partial pivoting in M's own dtype (longdouble or
    clongdouble: np.linalg has neither)."""
    M, b = M.copy(), b.copy()
    n = len(b)
    for k in range(n):
        p = k + int(np.argmax(np.abs(M[k:, k])))
        M[[k, p]], b[[k, p]] = M[[p, k]], b[[p, k]]
        for i in range(k + 1, n):
            f = M[i, k] / M[k, k]
            M[i, k:] -= f * M[k, k:]
            b[i] -= f * b[k]
    out = np.zeros_like(b)
    for i in range(n - 1, -1, -1):
        out[i] = (b[i] - M[i, i + 1 :] @ out[i + 1 :]) / M[i, i]
    return out


def _energy_hp(C, h, A, x, y, xn, dtype):
    """E = |L^+ xi|^2 in extended precision, analytic in C and h (plain transposes), so
    that a complex step gives its derivative: n <= m by L^-1, n > m by the normal
    equations of L^+ = C^T (C C^T)^-1 (F^T F)^-1 F^T, F = A diag(g')."""
    C, h, A, x, y, xn = (np.asarray(a).astype(dtype) for a in (C, h, A, x, y, xn))
    n, m = A.shape
    t = np.tanh(C @ x + h)
    F = A * (1 - t * t)
    xi = xn - A @ y
    if n <= m:
        v = _gauss_solve(F @ C, xi)
    else:
        w = _gauss_solve(F.T @ F, F.T @ xi)
        v = C.T @ _gauss_solve(C @ C.T, w)
    return v @ v


def _complex_step_gradient(C, h, A, x, y, xn, step=1e-40):
    """(dE/dC, dE/dh) by the complex step Im E(p + i step) / step in clongdouble: no
    subtraction, so exact to extended-precision rounding."""
    ct = np.clongdouble
    gC = np.zeros(C.shape)
    gh = np.zeros(h.shape)
    for idx in np.ndindex(C.shape):
        Cc = C.astype(ct)
        Cc[idx] += 1j * step
        gC[idx] = float(_energy_hp(Cc, h, A, x, y, xn, ct).imag / step)
    for i in range(len(h)):
        hc = h.astype(ct)
        hc[i] += 1j * step
        gh[i] = float(_energy_hp(C, hc, A, x, y, xn, ct).imag / step)
    return gC, gh


SHAPES = [(5, 5), (2, 2), (10, 10), (3, 5), (2, 6), (6, 3), (8, 2)]


@pytest.mark.parametrize("cond", [1.0, 50.0, 1e3])
@pytest.mark.parametrize("n,m", SHAPES)
def test_exact_solve_is_the_pseudo_inverse_to_1e9(n, m, cond):
    """E within 1e-9 of the SVD pseudo-inverse and of an extended-precision E, and the
    gradient within 1e-9 of a complex-step derivative, up to cond(L) = 1e3."""
    rng = np.random.default_rng(int(1000 * n + 10 * m + np.log10(cond)))
    for _ in range(3):
        C, h, A, x, y, xn = _conditioned_state(rng, n, m, cond)
        tm = terms(C[None], h[None], A[None], x[None], y[None], xn[None])
        L, xi = tm.L[0], tm.xi[0]
        s = np.linalg.svd(L, compute_uv=False)[: min(n, m)]
        assert s[0] / s[-1] == pytest.approx(cond, rel=1e-6)
        assert tm.lam[0] == 0.0
        v_svd = np.linalg.pinv(L, rcond=1e-12) @ xi
        E = tm.E[0]
        assert abs(E - v_svd @ v_svd) <= 1e-9 * (v_svd @ v_svd)
        E_hp = float(_energy_hp(C, h, A, x, y, xn, np.longdouble))
        assert abs(E - E_hp) <= 1e-9 * E_hp
        dC, dh = energy_gradient(C, h, A, x, y, xn)
        rC, rh = _complex_step_gradient(C, h, A, x, y, xn)
        g, r = np.concatenate([dC.ravel(), dh]), np.concatenate([rC.ravel(), rh])
        assert np.linalg.norm(g - r) <= 1e-9 * np.linalg.norm(r)


def test_the_former_fixed_lambda_was_not_negligible():
    """Why exact is the default: lambda = 1e-6 moves E by O(lambda / sigma_min^2)."""
    rng = np.random.default_rng(4)
    errors = {}
    for cond in (1.0, 50.0, 1e3):
        C, h, A, x, y, xn = _conditioned_state(rng, 5, 5, cond)
        exact = energy(C, h, A, x, y, xn)
        old = energy(C, h, A, x, y, xn, solve="tikhonov", regularization=1e-6)
        errors[cond] = abs(old - exact) / exact
    assert errors[1.0] < 1e-5
    assert errors[50.0] > 1e-4
    assert errors[1e3] > 0.1


def test_tikhonov_solve_is_the_regularised_formula():
    rng = np.random.default_rng(8)
    for n, m in [(4, 4), (5, 3), (3, 5)]:
        C, h, A, x, y, xn = _state(rng, n, m)
        tm = terms(
            C[None],
            h[None],
            A[None],
            x[None],
            y[None],
            xn[None],
            solve="tikhonov",
            regularization=1e-3,
        )
        L, xi = tm.L[0], tm.xi[0]
        v = L.T @ np.linalg.solve(L @ L.T + 1e-3 * np.eye(n), xi)
        np.testing.assert_allclose(tm.v[0], v, rtol=1e-12)
        assert tm.lam[0] == 1e-3


# ---- a singular L: regularised with lambda = regularization |L|_F^2 ---------------------


def _singular_states(rng):
    """(name, state): a rank-deficient C (square and n > m), a saturated channel, C = 0."""
    out = []
    C, h, A, x, y, xn = _state(rng, 4, 4)
    C[3] = C[0] + C[1]  # rank 3
    out.append(("rank-deficient C", (C, h, A, x, y, xn)))
    C, h, A, x, y, xn = _state(rng, 6, 3)
    C[2] = 2 * C[0]  # rank 2 < m
    out.append(("rank-deficient C, n > m", (C, h, A, x, y, xn)))
    C, h, A, x, y, xn = _state(rng, 5, 5)
    h[2] = 60.0  # tanh = 1 exactly: g'_2 = 0
    out.append(("saturated channel", (C, h, A, x, y, xn)))
    return out


@pytest.mark.parametrize("which", range(3))
def test_singular_L_is_regularised_relative_to_its_size(which):
    name, (C, h, A, x, y, xn) = _singular_states(np.random.default_rng(21))[which]
    tm = terms(C[None], h[None], A[None], x[None], y[None], xn[None])
    L = tm.L[0]
    lam = DEFAULT_REGULARIZATION * np.linalg.norm(L) ** 2
    assert tm.lam[0] == pytest.approx(lam, rel=1e-12), name
    assert np.isfinite(tm.E[0]) and np.all(np.isfinite(tm.v[0]))
    # exactly the Tikhonov solve with that lambda, E and gradient
    kw = {"solve": "tikhonov", "regularization": tm.lam[0]}
    assert tm.E[0] == energy(C, h, A, x, y, xn, **kw)
    dC, dh = energy_gradient(C, h, A, x, y, xn)
    tC, th = energy_gradient(C, h, A, x, y, xn, **kw)
    np.testing.assert_array_equal(dC, tC)
    np.testing.assert_array_equal(dh, th)
    assert np.all(np.isfinite(dC)) and np.all(np.isfinite(dh))
    # and v is near the pseudo-inverse solution on the well-determined directions, which
    # lambda moves by lambda / sigma^2 relative
    U, s, Vt = np.linalg.svd(L)
    keep = s > 1e-10 * s[0]
    v_pinv = Vt[keep].T @ ((U[:, keep].T @ tm.xi[0]) / s[keep])
    shift = tm.lam[0] / s[keep][-1] ** 2
    assert np.linalg.norm(tm.v[0] - v_pinv) <= 3 * shift * np.linalg.norm(v_pinv)


def test_zero_L_gives_zero_shift_and_gradient():
    rng = np.random.default_rng(22)
    for n, m in [(4, 4), (6, 3), (2, 5)]:
        C, h, A, x, y, xn = _state(rng, n, m)
        C[:] = 0.0
        tm = terms(C[None], h[None], A[None], x[None], y[None], xn[None])
        assert tm.E[0] == 0.0 and tm.lam[0] == 0.0 and not np.any(tm.v[0])
        dC, dh = energy_gradient(C, h, A, x, y, xn)
        assert not np.any(dC) and not np.any(dh)


def test_singular_rcond_sets_where_the_fallback_begins():
    rng = np.random.default_rng(23)
    C, h, A, x, y, xn = _conditioned_state(rng, 4, 4, 1e3)
    args = [a[None] for a in (C, h, A, x, y, xn)]
    assert terms(*args).lam[0] == 0.0  # pivot ratio ~1e-3 > 1e-10
    tm = terms(*args, singular_rcond=0.9, regularization=1e-4)  # pivot ratio <= 0.9
    L = tm.L[0]
    assert tm.lam[0] == pytest.approx(1e-4 * np.linalg.norm(L) ** 2)


@pytest.mark.parametrize("cond", [1.0, 1e3])
@pytest.mark.parametrize("n,m", [(5, 5), (3, 5), (6, 3)])
def test_compiled_kernel_is_the_pseudo_inverse_to_1e9(n, m, cond):
    """The kernel's own E and (unclipped, eps_c = 1) gradient at a state with cond(L) up
    to 1e3 against the SVD pseudo-inverse and the complex-step derivative."""
    from homeokinesis import Homeokinetic
    from homeokinesis.controllers import kernel as K

    rng = np.random.default_rng(int(7 * n + m + cond))
    C, h, A, x, y, xn = _conditioned_state(rng, n, m, cond)
    big = 1e300
    c = Homeokinetic(
        n, m, init="explicit", C=C, h=h, A=A, seed=None, eps_c=1.0, clip_c=big, clip_h=big
    )
    c.step(x)  # stores x and tanh(C x + h): the delayed pair of the next update
    c.set_sent_motors(y)
    c.step(xn)  # learns from (x, y) and xn, with C, h, A as given
    E = c.stats()["E"]
    L = terms(C[None], h[None], A[None], x[None], y[None], xn[None]).L[0]
    v = np.linalg.pinv(L, rcond=1e-12) @ (xn - A @ y)
    assert abs(E - v @ v) <= 1e-9 * (v @ v)
    o = c._layout
    grad_C = -c._buf[o["dC"][0] : o["dC"][0] + m * n].reshape(m, n)  # the update, -grad
    grad_h = -c._buf[o["dh"][0] : o["dh"][0] + m]
    rC, rh = _complex_step_gradient(C, h, A, x, y, xn)
    g, r = np.concatenate([grad_C.ravel(), grad_h]), np.concatenate([rC.ravel(), rh])
    assert np.linalg.norm(g - r) <= 1e-9 * np.linalg.norm(r)
    assert c._buf[o["stats"][0] + K.S_UPDATE_OK] == K.UPDATE_APPLIED
