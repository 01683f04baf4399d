"""DEP as pure numpy functions: state in, state out, a leading batch axis B everywhere.

Notation: sensors x in R^n, motors y in R^m, g = tanh, clip_a clips each element to
[-a, a], |.| the Euclidean (Frobenius for matrices) norm. Nothing here mutates its
arguments. These functions are the plain reference of the compiled step in
:mod:`.kernel` (same formulas, same order of operations; the kernel in addition stores
subnormal values as 0, does not apply a non-finite learning step and, in variant deprl,
takes the direction of an overflowing q = C x from C and x scaled down); the controller
class is in :mod:`.controller`, whose docstring lists the quirks kept and declined.

Variant "lpzrobots" (LpzRobots' DEP, Der & Martius, PNAS 2015), at step tau, learn first:

    x_s     <- x_s + (x - x_s)/s4avg   (x_s = x when s4avg <= 1);   X[tau] = x_s
    chi      = X[tau] - X[tau-1];  DEPNormRule: chi <- chi / (|chi| + 0.001)
    v        = X[int(tau - timedist)] - X[int(tau - timedist - 1)]
    mu       = A^T chi
    C_update <- C_update + (mu v^T - C_update) urate
    C        = normalise(C_update, A)      (indnorm 1, 0 or other; see normalise)
    h       <- h - (clip_0.05(eps_h Y[tau-1]) + 0.001 h)      (h = 0 if eps_h < 0)
    y        = g(C x_s + h);  Y[tau] = y
    A       <- A + clip_0.05(eps_a xdot (ydot - A^T xdot)^T)    (only if eps_a != 0)
               xdot = X[tau] - X[tau-1],  e = s4delay - 1,
               ydot = Y[int(tau - e - timedist)] - Y[int(tau - timedist - 1 - e)]

X and Y are rings of 150 vectors; a negative index reads slot 0 (see :func:`ring_slot`).

Variant "deprl" (DEP-RL, Schumacher et al., ICLR 2023; its code, deprl 0.5.0), at step
t (steps taken before this one), with a buffer b of the last buffer_size smoothed sensor
vectors (first m sensors), b[-1] the newest, r = 10^-regularization:

    x_s <- x_s + (x - x_s)/s4avg   (x_s = x at t = 0 or when s4avg <= 1);   b.append(x_s)
    once len b > 2 + time_dist (else C_n = 0 and Cb stays):
    C   = sum_{s=2}^{min(t - time_dist, tau) - 1} M (b[-s] - b[-s-1])
                                                  (b[-s-time_dist] - b[-s-1-time_dist])^T
    C_n = normalise_deprl(C), R = C M^T:
          independent  C_n[i, j] = C[i, j] f_j,  f_j = kappa / (|R_j| + r)  (columns; the
                       code's form) or C_n[j, :] = C[j, :] f_j (rows, an option)
          global       kappa C / (|R| + r), |R| per member or over the whole batch
          none         C
    Cb <- Cb - (clip_0.05(bias_rate y_prev) + 0.001 Cb)     (Cb = 0 if bias_rate < 0)
    q   = C_n x_s;  q <- q (1/(|q| + r));  y = clip_1(g(kappa q + Cb))

The window's bound is the step counter t, not the buffer's length; it reads back to
b[-min(t - time_dist, tau) - time_dist], so buffer_size >= tau + time_dist is needed.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

RING = 150
"""Length of LpzRobots DEP's ring buffers of sensor and motor vectors."""


def ring_slot(index: int) -> int:
    """LpzRobots' ring index: a negative index reads slot 0 (no wrap), others mod 150."""
    return 0 if index < 0 else index % RING


def initial_model(n: int, m: int, init_model: bool = True) -> np.ndarray:
    """LpzRobots DEP's initial model A (n x m).

    n < 2m: the identity eye(n, m). n >= 2m: two stacked identities of n//2 rows each
    (eye(n//2, m) over eye(n - n//2, m); for odd n the last row stays 0). init_model
    False: A = 0 (to be learned).
    """
    if not init_model:
        return np.zeros((n, m))
    if n >= 2 * m:
        return np.vstack([np.eye(n // 2, m), np.eye(n - n // 2, m)])
    return np.eye(n, m)


def smooth(x_smooth: np.ndarray, x: np.ndarray, s4avg: float) -> np.ndarray:
    """x_s + (x - x_s) (1/s4avg) for s4avg > 1 (exponential, not a window), else x. (B, n)."""
    if s4avg > 1:
        return x_smooth + (x - x_smooth) * (1.0 / s4avg)
    return x.copy()


def chi_and_v(
    X: np.ndarray, tau: int, timedist: float, learning_rule: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(chi, v, |chi| before the DEPNormRule scaling), each (B, n), from the ring X (B, 150, n).

    chi = X[tau] - X[tau-1]; "norm" (DEPNormRule): chi / (|chi| + 0.001); "plain" (DEPRule)
    leaves it. v = X[int(tau - timedist)] - X[int(tau - timedist - 1)] (truncated).
    """
    chi = X[:, ring_slot(tau)] - X[:, ring_slot(tau - 1)]
    chi_norm = np.sqrt(np.sum(chi * chi, axis=1))
    if learning_rule == "norm":
        chi = chi * (1.0 / (chi_norm + 0.001))[:, None]
    ft = float(tau) - timedist
    v = X[:, ring_slot(int(ft))] - X[:, ring_slot(int(ft - 1.0))]
    return chi, v, chi_norm


def update_c(
    C_update: np.ndarray, A: np.ndarray, chi: np.ndarray, v: np.ndarray, urate: float
) -> np.ndarray:
    """C_update + (mu v^T - C_update) urate with mu = A^T chi. (B, m, n)."""
    mu = np.einsum("bik,bi->bk", A, chi)
    return C_update + (mu[:, :, None] * v[:, None, :] - C_update) * urate


def normalise(
    C_update: np.ndarray,
    A: np.ndarray,
    normmot: np.ndarray,
    *,
    indnorm: int,
    synboost: float,
    regularization: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(C, normmot) of LpzRobots DEP, r = 10^-regularization.

    indnorm 1: C_i = C_update_i normmot_i, normmot_i = 0.3 synboost / (|(C_update A)_i| + r)
    (each row of C A gets norm 0.3 synboost; a zero row stays zero);
    indnorm 0: C = clip_5(C_update (synboost / (|C_update A| + r))); any other indnorm:
    C = synboost C_update. normmot changes only under indnorm 1.
    """
    r = 10.0**-regularization
    CA = np.einsum("bkj,bjq->bkq", C_update, A)
    if indnorm == 1:
        nm = 0.3 * synboost / (np.sqrt(np.sum(CA * CA, axis=2)) + r)
        return C_update * nm[:, :, None], nm
    if indnorm == 0:
        f = synboost / (np.sqrt(np.sum(CA * CA, axis=(1, 2))) + r)
        return np.clip(C_update * f[:, None, None], -5.0, 5.0), normmot.copy()
    return C_update * synboost, normmot.copy()


def update_bias(h: np.ndarray, y_prev: np.ndarray, rate: float) -> np.ndarray:
    """h - (clip_0.05(rate y_prev) + 0.001 h); a negative rate gives h = 0. (B, m)."""
    if rate < 0:
        return np.zeros_like(h)
    return h - (np.clip(y_prev * rate, -0.05, 0.05) + h * 0.001)


def update_model(
    A: np.ndarray,
    X: np.ndarray,
    Y: np.ndarray,
    tau: int,
    *,
    eps_a: float,
    timedist: float,
    s4delay: int,
) -> np.ndarray:
    """A + clip_0.05((xdot (ydot - A^T xdot)^T) eps_a) (LpzRobots' learnModel). (B, n, m)."""
    e = s4delay - 1
    ydot = (
        Y[:, ring_slot(int(float(tau - e) - timedist))]
        - Y[:, ring_slot(int(float(tau) - timedist - 1.0 - e))]
    )
    xdot = X[:, ring_slot(tau)] - X[:, ring_slot(tau - 1)]
    xi = ydot - np.einsum("bik,bi->bk", A, xdot)
    return A + np.clip(xdot[:, :, None] * xi[:, None, :] * eps_a, -0.05, 0.05)


def act(C: np.ndarray, h: np.ndarray, x: np.ndarray) -> np.ndarray:
    """y = tanh(C x + h). (B, m)."""
    return np.tanh(np.einsum("bkj,bj->bk", C, x) + h)


class LpzState(NamedTuple):
    """State of LpzRobots DEP for a batch of B controllers (all at the same step t)."""

    C: np.ndarray  # (B, m, n) acting, normalised
    C_update: np.ndarray  # (B, m, n)
    h: np.ndarray  # (B, m)
    A: np.ndarray  # (B, n, m) model; mu = A^T chi uses its transpose as the inverse model
    normmot: np.ndarray  # (B, m)
    x_smooth: np.ndarray  # (B, n)
    X: np.ndarray  # (B, 150, n) ring of smoothed sensors
    Y: np.ndarray  # (B, 150, m) ring of motors
    t: int


def lpz_init(
    n: int,
    m: int,
    *,
    batch: int = 1,
    init_feedback_strength: float = 0.0,
    init_model: bool = True,
) -> LpzState:
    """C = 0, C_update = init_feedback_strength eye(m, n), h = 0, A = initial_model, t = 0."""
    B = batch
    return LpzState(
        C=np.zeros((B, m, n)),
        C_update=np.broadcast_to(init_feedback_strength * np.eye(m, n), (B, m, n)).copy(),
        h=np.zeros((B, m)),
        A=np.broadcast_to(initial_model(n, m, init_model), (B, n, m)).copy(),
        normmot=np.zeros((B, m)),
        x_smooth=np.zeros((B, n)),
        X=np.zeros((B, RING, n)),
        Y=np.zeros((B, RING, m)),
        t=0,
    )


def lpz_step(
    state: LpzState,
    x: np.ndarray,
    *,
    urate: float = 0.1,
    synboost: float = 5.0,
    indnorm: int = 1,
    regularization: float = 12.0,
    timedist: float = 1.0,
    eps_h: float = 0.1,
    eps_a: float = 0.0,
    s4avg: int = 1,
    s4delay: int = 1,
    learning_rule: str = "norm",
    learn: bool = True,
) -> tuple[LpzState, np.ndarray]:
    """One step of LpzRobots DEP (learn first, then act): (new state, y (B, m))."""
    tau = state.t
    xs = smooth(state.x_smooth, x, s4avg)
    X = state.X.copy()
    X[:, ring_slot(tau)] = xs
    C, Cu, h, A, nm = state.C, state.C_update, state.h, state.A, state.normmot
    if learn:
        chi, v, _ = chi_and_v(X, tau, timedist, learning_rule)
        Cu = update_c(Cu, A, chi, v, urate)
        C, nm = normalise(
            Cu,
            A,
            nm,
            indnorm=indnorm,
            synboost=synboost,
            regularization=regularization,
        )
        h = update_bias(h, state.Y[:, ring_slot(tau - 1)], eps_h)
    y = act(C, h, xs)
    Y = state.Y.copy()
    Y[:, ring_slot(tau)] = y
    if learn and eps_a != 0:
        A = update_model(A, X, Y, tau, eps_a=eps_a, timedist=timedist, s4delay=s4delay)
    return LpzState(C, Cu, h, A, nm, xs, X, Y, tau + 1), y


# ---- variant "deprl" ---------------------------------------------------------------------
def deprl_model(n: int, m: int, sign: float = -1.0) -> np.ndarray:
    """DEP-RL's M (m x n): sign times eye(m, n); it reads the first m sensors."""
    return sign * np.eye(m, n)


def deprl_c(window: np.ndarray, M: np.ndarray, time_dist: int, tau: int, t: int) -> np.ndarray:
    """The plain window sum C (B, m, n) from the buffer window (B, L, k), newest last.

    C = sum_{s=2}^{min(t - time_dist, tau) - 1} M (b[-s] - b[-s-1]) (b[-s-td] - b[-s-1-td])^T,
    with t the steps taken before this one (the bound is the step counter, not L), the
    k = m buffered sensors padded to n by zeros (the unused sensors).
    """
    B, L, k = window.shape
    m, n = M.shape
    top = min(t - time_dist, tau)
    if top + time_dist > L:
        raise IndexError(f"the window reads {top + time_dist} vectors, the buffer holds {L}")
    C = np.zeros((B, m, n))
    for s in range(2, top):
        chi = np.zeros((B, n))
        v = np.zeros((B, n))
        chi[:, :k] = window[:, L - s] - window[:, L - s - 1]
        v[:, :k] = window[:, L - s - time_dist] - window[:, L - s - 1 - time_dist]
        C = C + np.einsum("bi,bj->bij", np.einsum("mi,bi->bm", M, chi), v)
    return C


def deprl_normalise(
    C: np.ndarray,
    M: np.ndarray,
    *,
    normalization: str,
    kappa: float,
    regularization: float,
    independent_axis: str = "columns",
    global_scope: str = "member",
) -> np.ndarray:
    """C_n (B, m, n) with R = C M^T (B, m, m) and r = 10^-regularization.

    independent: f_j = kappa / (|R_j| + r) for each row j of R; "columns" (DEP-RL's
    code) scales column j of C by f_j, "rows" row j. global: kappa C / (|R| + r), the
    norm of each member's R ("member") or of all the batch's at once ("batch", DEP-RL's
    code with a batch of environments). none: C.
    """
    R = np.einsum("bjk,mk->bjm", C, M)
    r = 10.0**-regularization
    if normalization == "independent":
        f = kappa / (np.sqrt(np.sum(R * R, axis=2)) + r)  # (B, m), one per row of R
        if independent_axis == "rows":
            return C * f[:, :, None]
        Cn = C.copy()
        Cn[:, :, : f.shape[1]] = C[:, :, : f.shape[1]] * f[:, None, :]
        return Cn
    if normalization == "global":
        if global_scope == "batch":
            d = np.full(C.shape[0], np.sqrt(np.sum(R * R)) + r)
        else:
            d = np.sqrt(np.sum(R * R, axis=(1, 2))) + r
        return C * kappa / d[:, None, None]
    return C.copy()


def deprl_act(
    C_n: np.ndarray, Cb: np.ndarray, x: np.ndarray, kappa: float, regularization: float
) -> np.ndarray:
    """y = clip_1(tanh(kappa q (1/(|q| + r)) + Cb)), q = C_n x, r = 10^-regularization.

    (B, m). q = 0 (before learning) gives 0 times 1/r = 0, so y = tanh(Cb).
    """
    q = np.einsum("bkj,bj->bk", C_n, x)
    f = 1.0 / (np.sqrt(np.sum(q * q, axis=1)) + 10.0**-regularization)
    return np.clip(np.tanh(kappa * (q * f[:, None]) + Cb), -1.0, 1.0)


class DeprlState(NamedTuple):
    """State of DEP-RL's DEP for a batch of B controllers (all at the same step t)."""

    C: np.ndarray  # (B, m, n) acting, normalised (DEP-RL's C_norm)
    C_update: np.ndarray  # (B, m, n) the window sum (DEP-RL's C)
    h: np.ndarray  # (B, m) DEP-RL's Cb
    M: np.ndarray  # (m, n)
    x_smooth: np.ndarray  # (B, m) the first m sensors, smoothed
    buffer: np.ndarray  # (B, L, m) the last L <= buffer_size smoothed vectors, newest last
    y_prev: np.ndarray  # (B, m)
    t: int


def deprl_init(n: int, m: int, *, batch: int = 1, sign: float = -1.0) -> DeprlState:
    """Everything 0, M = sign eye(m, n), an empty buffer."""
    B = batch
    z = np.zeros((B, m, n))
    return DeprlState(
        z,
        z.copy(),
        np.zeros((B, m)),
        deprl_model(n, m, sign),
        np.zeros((B, m)),
        np.zeros((B, 0, m)),
        np.zeros((B, m)),
        0,
    )


def deprl_step(
    state: DeprlState,
    x: np.ndarray,
    *,
    kappa: float = 100.0,
    tau: int = 20,
    bias_rate: float = 2e-5,
    time_dist: int = 5,
    s4avg: float = 2,
    buffer_size: int = 200,
    normalization: str = "independent",
    regularization: float = 32.0,
    independent_axis: str = "columns",
    global_scope: str = "member",
    learn: bool = True,
) -> tuple[DeprlState, np.ndarray]:
    """One step of DEP-RL's DEP: (new state, y (B, m)). x: (B, n)."""
    m = state.h.shape[1]
    xm = x[:, :m]
    if s4avg > 1 and state.t > 0:
        xs = state.x_smooth + (xm - state.x_smooth) / s4avg
    else:
        xs = xm.copy()
    buffer = np.concatenate([state.buffer, xs[:, None]], axis=1)[:, -buffer_size:]
    C, Cu, h = state.C, state.C_update, state.h
    if learn and buffer.shape[1] > 2 + time_dist:
        Cu = deprl_c(buffer, state.M, time_dist, tau, state.t)
        C = deprl_normalise(
            Cu,
            state.M,
            normalization=normalization,
            kappa=kappa,
            regularization=regularization,
            independent_axis=independent_axis,
            global_scope=global_scope,
        )
        h = update_bias(h, state.y_prev, bias_rate)
    y = deprl_act(C[:, :, :m], h, xs, kappa, regularization)
    return DeprlState(C, Cu, h, state.M, xs, buffer, y, state.t + 1), y
