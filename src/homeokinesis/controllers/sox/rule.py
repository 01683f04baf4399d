"""The Sox rule as pure numpy functions, state in, state out, over a leading batch axis B.

Sox (Der & Martius, "The Playful Machine", ch. 5 and 15) as LpzRobots' C++ class does it
(tests/controllers/golden/README.md, section "Sox"). Sensors x in R^n, motors y in R^m,
g = tanh, g' = 1 - g^2, clip_a clips each element to [-a, a].

Controller and extended world model::

    y = g(C (x_smooth + creativity v_avg) + h)          C (m, n), h (m,)
    x' = A y + b + S x + xi                             A (n, m), b (n,), S (n, n)

Acting (every call, with the parameters from before the call's update): with
k = s4avg, x_smooth += (x - x_smooth) / k if k > 1, else x_smooth = x (an exponential
smoothing, not a window mean); X[t mod 10] = x_smooth; y as above; Y[t mod 10] = y;
t += 1.

Learning (from the 11th call on, at tau = t - 1, d = s4delay; x = X[tau - d],
y_c = Y[tau - d], x' = X[tau], all indices mod 10)::

    xi    = x' - (A y_c + b + S x)
    z     = C x + h,  y_r = g(z),  L = A diag(g'(z)) C + S         (n, n)
    eta   = pinv(A) xi,  y_hat = y_r + causeaware eta
    L+    = pinv(L)                     (pseudo 0)
            C^T (A^T L C^T)^-1 A^T      (pseudo 1)
            A (A^T L A)^-1 A^T          (pseudo 2)
            A (C L A)^-1 C              (pseudo 3)
    v     = L+ xi,  chi = L+^T v,  mu = diag(g') A^T chi
    eps   = 2 sense mu o (C v),  v_hat = v + harmony x
    v_avg += 0.1 (v - v_avg);  s = 0.1 / (v.v + 0.001) if logarithmic else 1
    if eps_a > 0:  A += clip_cm(eps_a xi y_hat^T);  A += clip_cm(damping (I - A)^o3)
                   S += clip_cm(eps_a factor_s xi x^T - 10 damping S)  (extended_model)
                   b += clip_cm(eps_a factor_b xi - damping b)
    if eps_c > 0:  C += clip_cc(s eps_c (mu v_hat^T - (eps o y_r) x^T))
                   C += clip_cc(damping (1.2 I - C)^o3)
                   h += clip_cc(s eps_c factor_h (harmony mu - eps o y_r))

with cm = clip_model (0.1), cc = clip_controller (0.05). Every term is computed from the
state before the update; each damping term acts on the matrix just updated and is
skipped when damping = 0. pinv(M) = M^T (M M^T)^-1 if M has no more rows than columns,
else (M^T M)^-1 M^T; if that inverse is not finite, 1e-8 is added to the Gram diagonal
and it is inverted again. The other inverses are plain.

A learning step whose intermediate terms (xi, eta, v, chi, mu, eps) are not all finite
changes nothing (see :mod:`homeokinesis.controllers.sox`). The compiled kernel
(:mod:`.kernel`) is tested against these functions.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

BUFFER = 10
PINV_FALLBACK = 1e-8


class SoxParams(NamedTuple):
    """The numeric settings of the rule (causeaware already resolved to a number)."""

    eps_c: float = 0.1
    eps_a: float = 0.1
    sense: float = 1.0
    creativity: float = 0.0
    harmony: float = 0.0
    causeaware: float = 0.01
    pseudo: int = 0
    damping: float = 1e-5
    logarithmic: bool = False
    s4avg: int = 1
    s4delay: int = 1
    extended_model: bool = True
    factor_s: float = 1.0
    factor_b: float = 1.0
    factor_h: float = 1.0
    clip_model: float = 0.1
    clip_controller: float = 0.05


class SoxState(NamedTuple):
    """The complete state of B controllers (t is shared: they step together)."""

    C: np.ndarray  # (B, m, n)
    h: np.ndarray  # (B, m)
    A: np.ndarray  # (B, n, m)
    S: np.ndarray  # (B, n, n)
    b: np.ndarray  # (B, n)
    v_avg: np.ndarray  # (B, n)
    x_smooth: np.ndarray  # (B, n)
    X: np.ndarray  # (B, BUFFER, n) ring of smoothed sensors
    Y: np.ndarray  # (B, BUFFER, m) ring of motors
    t: int  # calls so far


class LearnTerms(NamedTuple):
    """Intermediate quantities of one learning step (leading axis B)."""

    xi: np.ndarray  # (B, n)
    y_r: np.ndarray  # (B, m)
    L: np.ndarray  # (B, n, n)
    eta: np.ndarray  # (B, m)
    v: np.ndarray  # (B, n)
    chi: np.ndarray  # (B, n)
    mu: np.ndarray  # (B, m)
    eps: np.ndarray  # (B, m)
    E: np.ndarray  # (B,)
    ok: np.ndarray  # (B,) bool: the update was applied


def initial_state(batch: int, n: int, m: int, init_feedback_strength: float = 1.0) -> SoxState:
    """C = init_feedback_strength I, h = 0, A = I, S = 0.05 I, b = 0, buffers zero, t = 0."""
    return SoxState(
        C=np.tile(np.eye(m, n) * init_feedback_strength, (batch, 1, 1)),
        h=np.zeros((batch, m)),
        A=np.tile(np.eye(n, m), (batch, 1, 1)),
        S=np.tile(0.05 * np.eye(n), (batch, 1, 1)),
        b=np.zeros((batch, n)),
        v_avg=np.zeros((batch, n)),
        x_smooth=np.zeros((batch, n)),
        X=np.zeros((batch, BUFFER, n)),
        Y=np.zeros((batch, BUFFER, m)),
        t=0,
    )


def _bmv(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(B, r, c) @ (B, c) -> (B, r)."""
    return np.einsum("brc,bc->br", M, x)


def _bmtv(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(B, r, c)^T @ (B, r) -> (B, c)."""
    return np.einsum("brc,br->bc", M, x)


def _clip(a: np.ndarray, c: float) -> np.ndarray:
    return np.clip(a, -c, c)


def _solve(G: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(G^-1 r for each member, finite flag); a singular member gives NaN, not an error."""
    out = np.full(r.shape, np.nan)
    ok = np.all(np.isfinite(G), axis=(-2, -1))
    for i in np.flatnonzero(ok):
        try:
            out[i] = np.linalg.solve(G[i], r[i])
        except np.linalg.LinAlgError:
            ok[i] = False
    ok &= np.all(np.isfinite(out), axis=-1)
    return out, ok


def _solve_t(G: np.ndarray, r: np.ndarray) -> np.ndarray:
    return _solve(np.swapaxes(G, -1, -2), r)[0]


def pinv_apply(M: np.ndarray, r: np.ndarray, transpose: bool = False) -> np.ndarray:
    """pinv(M) r (or pinv(M)^T r) by the README's definition, with its 1e-8 fallback.

    M (B, rows, cols). pinv(M) = M^T G^-1 with G = M M^T when rows <= cols, else
    G^-1 M^T with G = M^T M.
    """
    rows, cols = M.shape[-2:]
    Mt = np.swapaxes(M, -1, -2)
    G = M @ Mt if rows <= cols else Mt @ M
    eye = np.eye(G.shape[-1])

    def apply(G_: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if rows <= cols:  # M^T G^-1 r, or its transpose G^-T M r
            if transpose:
                return _solve(np.swapaxes(G_, -1, -2), _bmv(M, r))
            w, ok = _solve(G_, r)
            return _bmv(Mt, w), ok
        if transpose:  # (G^-1 M^T)^T r = M G^-T r
            w, ok = _solve(np.swapaxes(G_, -1, -2), r)
            return _bmv(M, w), ok
        return _solve(G_, _bmv(Mt, r))

    out, ok = apply(G)
    if not np.all(ok):
        redo, _ = apply(G + PINV_FALLBACK * eye)
        out = np.where(ok[:, None], out, redo)
    return out


def shift(
    L: np.ndarray, A: np.ndarray, C: np.ndarray, xi: np.ndarray, pseudo: int
) -> tuple[np.ndarray, np.ndarray]:
    """(v = L+ xi, chi = L+^T v) for the inverse ``pseudo`` of L (see the module doc)."""
    At = np.swapaxes(A, -1, -2)
    Ct = np.swapaxes(C, -1, -2)
    if pseudo == 0:
        v = pinv_apply(L, xi)
        return v, pinv_apply(L, v, transpose=True)
    if pseudo == 1:  # C^T M^-1 A^T, M = A^T L C^T
        M = At @ L @ Ct
        v = _bmv(Ct, _solve(M, _bmv(At, xi))[0])
        return v, _bmv(A, _solve_t(M, _bmv(C, v)))
    if pseudo == 2:  # A M^-1 A^T, M = A^T L A
        M = At @ L @ A
        v = _bmv(A, _solve(M, _bmv(At, xi))[0])
        return v, _bmv(A, _solve_t(M, _bmv(At, v)))
    if pseudo == 3:  # A M^-1 C, M = C L A
        M = C @ L @ A
        v = _bmv(A, _solve(M, _bmv(C, xi))[0])
        return v, _bmv(Ct, _solve_t(M, _bmv(At, v)))
    raise ValueError(f"pseudo must be 0, 1, 2 or 3, got {pseudo!r}")


def sox_learn(
    C: np.ndarray,
    h: np.ndarray,
    A: np.ndarray,
    S: np.ndarray,
    b: np.ndarray,
    v_avg: np.ndarray,
    x: np.ndarray,
    y_c: np.ndarray,
    x_next: np.ndarray,
    p: SoxParams,
) -> tuple[np.ndarray, ...]:
    """One learning step for a batch: returns (C, h, A, S, b, v_avg, LearnTerms).

    Args:
        C, h, A, S, b, v_avg: the state (shapes as in :class:`SoxState`).
        x: (B, n) X[tau - d]. y_c: (B, m) Y[tau - d]. x_next: (B, n) X[tau].
        p: the settings.
    """
    xi = x_next - ((_bmv(A, y_c) + b) + _bmv(S, x))
    y_r = np.tanh(_bmv(C, x) + h)
    gp = 1.0 - y_r * y_r
    L = np.einsum("bik,bk,bkj->bij", A, gp, C) + S
    eta = pinv_apply(A, xi)
    y_hat = y_r + p.causeaware * eta
    v, chi = shift(L, A, C, xi, p.pseudo)
    mu = gp * _bmtv(A, chi)
    eps = 2.0 * p.sense * mu * _bmv(C, v)
    E = np.einsum("bi,bi->b", v, v)
    ok = np.isfinite(E)
    for a in (xi, eta, chi, mu, eps):
        ok &= np.all(np.isfinite(a), axis=-1)
    terms = LearnTerms(xi, y_r, L, eta, v, chi, mu, eps, E, ok)

    v_avg_new = v_avg + 0.1 * (v - v_avg)
    s = 0.1 / (E + 0.001) if p.logarithmic else np.ones_like(E)
    A_new, S_new, b_new = A, S, b
    if p.eps_a > 0:
        cm = p.clip_model
        A_new = A + _clip(p.eps_a * xi[:, :, None] * y_hat[:, None, :], cm)
        if p.damping != 0:
            A_new = A_new + _clip(p.damping * (np.eye(*A.shape[1:]) - A_new) ** 3, cm)
        if p.extended_model:
            S_new = S + _clip(
                p.eps_a * p.factor_s * xi[:, :, None] * x[:, None, :] - 10 * p.damping * S, cm
            )
        b_new = b + _clip(p.eps_a * p.factor_b * xi - p.damping * b, cm)
    C_new, h_new = C, h
    if p.eps_c > 0:
        cc = p.clip_controller
        se = (s * p.eps_c)[:, None]
        v_hat = v + p.harmony * x
        ey = eps * y_r
        C_new = C + _clip(
            se[:, :, None] * (mu[:, :, None] * v_hat[:, None, :] - ey[:, :, None] * x[:, None, :]),
            cc,
        )
        if p.damping != 0:
            C_new = C_new + _clip(p.damping * (1.2 * np.eye(*C.shape[1:]) - C_new) ** 3, cc)
        h_new = h + _clip(se * p.factor_h * (p.harmony * mu - ey), cc)

    def keep(new: np.ndarray, old: np.ndarray) -> np.ndarray:
        return np.where(ok.reshape((-1,) + (1,) * (old.ndim - 1)), new, old)

    return (
        keep(C_new, C),
        keep(h_new, h),
        keep(A_new, A),
        keep(S_new, S),
        keep(b_new, b),
        keep(v_avg_new, v_avg),
        terms,
    )


def sox_act(state: SoxState, x: np.ndarray, p: SoxParams) -> tuple[SoxState, np.ndarray]:
    """Smooth x (B, n), push it, output y (B, m) with the current parameters, push y."""
    k = p.s4avg
    xs = state.x_smooth + (x - state.x_smooth) / k if k > 1 else x.copy()
    y = np.tanh(_bmv(state.C, xs + p.creativity * state.v_avg) + state.h)
    slot = state.t % BUFFER
    X = state.X.copy()
    Y = state.Y.copy()
    X[:, slot] = xs
    Y[:, slot] = y
    return state._replace(x_smooth=xs, X=X, Y=Y, t=state.t + 1), y


def sox_step(
    state: SoxState, x: np.ndarray, p: SoxParams, learn: bool = True
) -> tuple[SoxState, np.ndarray, LearnTerms | None]:
    """One call of B controllers: act first, then (from the 11th call) learn.

    Returns (new state, y (B, m), the learning terms or None when no learning happened).
    """
    state, y = sox_act(state, x, p)
    if not learn or state.t <= BUFFER:
        return state, y, None
    tau = state.t - 1
    sd = (tau - p.s4delay) % BUFFER
    C, h, A, S, b, v_avg, terms = sox_learn(
        state.C,
        state.h,
        state.A,
        state.S,
        state.b,
        state.v_avg,
        state.X[:, sd],
        state.Y[:, sd],
        state.X[:, tau % BUFFER],
        p,
    )
    return state._replace(C=C, h=h, A=A, S=S, b=b, v_avg=v_avg), y, terms
