"""The homeokinetic learning rule as pure numpy functions (the plain reference).

Notation (paper, Section 2). Sensors x in R^n, motors y in R^m, controller
y = g(C x + h), g = tanh (eqs. 2, 3), world model x' = A y + b + xi (eq. 6). With
z = C x + h and g'(z) = 1 - tanh(z)^2, the Jacobian of the sensorimotor loop (eq. 12) is

    L = A diag(g'(z)) C = F C,   F = A diag(g')  (n x m),  C  (m x n)      (n x n)

of rank min(n, m) where A and C have full rank. The virtual shift is the pseudo-inverse
solution of L v = xi (note 2), E = v^T v (eqs. 8, 11). Two solves (``solve``):

``"exact"`` (the default): v = L^+ xi, with no regularisation.
  - n <= m: L is n x n and invertible: v = L^-1 xi and chi = L^-T v by one LU
    decomposition with partial pivoting (E = xi^T (L L^T)^-1 xi, eq. 11 exactly).
  - n > m: L has rank m. With the full-rank factorisation L = F C, L^+ = C^+ F^+, solved
    by Householder QR in m x m pieces only: F = Q_F R_F, D = R_F C (m x n, so
    L = Q_F D and D has the singular values of L), D^T = Q_D R_D; then with
    y = Q_F^T xi, e = R_D^-T y, k = R_D^-1 e:  v = D^T k,  chi = L^+T v = Q_F k.
  - L is numerically singular when its smallest pivot (|U_kk| of the LU, |R_D,kk| for
    n > m) is at most ``singular_rcond`` (1e-10) times its largest. Then v is
    *regularised*: the Tikhonov solution below with lambda = ``regularization`` |L|_F^2
    (relative: 1e-6 |L|_F^2), close to the pseudo-inverse on the well-determined
    directions (relative change lambda / sigma^2), the near-null ones damped.
    L = 0 gives v = 0, E = 0 and a zero gradient (the pseudo-inverse of 0).

``"tikhonov"``: with a fixed, absolute lambda = ``regularization`` > 0 (the former rule,
    1e-6), Q = L L^T + lambda I, chi = Q^-1 xi, v = L^T chi; it differs from L^+ xi by
    O(lambda / sigma_min(L)^2) relative.

The exact gradient (derived in docs/gradient.md), t = tanh(z), with the lambda in use
(0 for the exact solve), q = Q^-1 chi and u = v - lambda L^T q (u = v for lambda = 0):

    dE/dC = diag(g') A^T dE/dL  +  (dE/dz) x^T,    dE/dL = 2 (lambda q v^T - chi u^T)
    dE/dh = dE/dz = -4 t g' [lambda (A^T q) (C v) - (A^T chi) (C u)]   (element-wise)

For the exact solve this is dE/dC = -2 mu v^T + dE/dz x^T, dE/dz = 4 t mu (C v), with
mu = g' A^T chi, chi = L^+T v. For n > m the derivative of L^+ has one more term, in the
unexplained part r = (I - L L^+) xi, but every change of L through C, h lies in
range(A) = range(L), to which r is orthogonal, so it drops out (docs/gradient.md).

Every function takes arrays with a leading batch axis ``B``; the unbatched forms in
:mod:`homeokinesis.controllers` wrap them. These functions are the reference that the
compiled fast path (:mod:`homeokinesis.controllers.kernel`) is tested against.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

SOLVES = ("exact", "tikhonov")
DEFAULT_SOLVE = "exact"
"""The pseudo-inverse solution v = L^+ xi, unregularised where L has full rank."""

DEFAULT_REGULARIZATION = 1e-6
"""lambda of solve="tikhonov" (the rule's default before the exact solve); for
solve="exact" the singular fallback's lambda relative to |L|_F^2. At 1e-6 |L|_F^2 the
fallback stays smooth: a rounding-size singular value (1e-16 |L|) moves the gradient by
~1e-16 / lambda^2 * |L|^3, about 1e-4 of its scale, where a lambda of 1e-12 |L|_F^2 would
make the near-null direction's update pure rounding noise, clipped to full size."""

DEFAULT_SINGULAR_RCOND = 1e-10
"""solve="exact": L counts as singular when its smallest pivot is at most this times its
largest (roughly cond(L) >= 1e10; the exact solve is still accurate to ~1e-6 there,
and a rounding-size pivot, ~1e-16 n, is far below)."""


class Terms(NamedTuple):
    """Intermediate quantities of the rule for one batch (leading axis B everywhere)."""

    z: np.ndarray  # (B, m) controller pre-activation C x + h
    t: np.ndarray  # (B, m) tanh(z)
    gp: np.ndarray  # (B, m) g'(z) = 1 - tanh(z)^2
    xi: np.ndarray  # (B, n) model error x' - A y - b
    L: np.ndarray  # (B, n, n) Jacobian of the sensorimotor loop, eq. 12
    chi: np.ndarray  # (B, n) L^+T v (exact) or Q^-1 xi (regularised)
    v: np.ndarray  # (B, n) virtual shift, the pseudo-inverse solution of L v = xi
    E: np.ndarray  # (B,) v^T v
    lam: np.ndarray  # (B,) lambda used: 0 for the exact solve, > 0 where regularised


def _bmv(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Batched matrix-vector product: (B, r, c) @ (B, c) -> (B, r)."""
    return np.einsum("brc,bc->br", M, x)


def _lu_pivots(L: np.ndarray) -> np.ndarray:
    """|U_kk| of the LU decomposition with partial pivoting of each (n x n) member.

    The same algorithm as the kernel's (first largest |entry| wins a tie), so both take
    the same decision on singularity.
    """
    U = L.copy()
    B, n, _ = U.shape
    rows = np.arange(B)
    piv = np.empty((B, n))
    for k in range(n):
        p = k + np.argmax(np.abs(U[:, k:, k]), axis=1)
        top = U[rows, k].copy()
        U[rows, k] = U[rows, p]
        U[rows, p] = top
        d = U[:, k, k]
        piv[:, k] = np.abs(d)
        safe = np.where(d != 0.0, d, 1.0)
        f = np.where(d[:, None] != 0.0, U[:, k + 1 :, k] / safe[:, None], 0.0)
        U[:, k + 1 :, k + 1 :] -= f[:, :, None] * U[:, k, None, k + 1 :]
    return piv


def _tikhonov(L: np.ndarray, xi: np.ndarray, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """chi = (L L^T + lam I)^-1 xi and v = L^T chi for each member (lam: (B,), > 0)."""
    n = L.shape[-1]
    Q = L @ np.swapaxes(L, -1, -2) + lam[:, None, None] * np.eye(n)
    chi = np.linalg.solve(Q, xi[..., None])[..., 0]
    v = np.einsum("bji,bj->bi", L, chi)
    return chi, v


def _exact(
    C: np.ndarray,
    gp: np.ndarray,
    A: np.ndarray,
    xi: np.ndarray,
    L: np.ndarray,
    rcond: float,
    regularization: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(chi, v, lam): the pseudo-inverse solution, regularised only where L is singular."""
    B, n, m = A.shape
    chi = np.zeros((B, n))
    v = np.zeros((B, n))
    if n <= m:
        piv = _lu_pivots(L)
        M = L
    else:
        F = A * gp[:, None, :]
        QF, RF = np.linalg.qr(F)  # (B, n, m), (B, m, m)
        D = RF @ C  # (B, m, n): L = QF D
        _, RD = np.linalg.qr(np.swapaxes(D, -1, -2))  # D^T = QD RD
        piv = np.abs(np.diagonal(RD, axis1=-2, axis2=-1))
    regular = piv.min(axis=1) > rcond * piv.max(axis=1)  # False also for NaN
    scale = np.sqrt(np.einsum("bij,bij->b", L, L))
    zero = ~regular & (scale == 0.0)
    singular = ~regular & ~zero
    if regular.any():
        r = regular
        if n <= m:
            v[r] = np.linalg.solve(M[r], xi[r][..., None])[..., 0]
            chi[r] = np.linalg.solve(np.swapaxes(M[r], -1, -2), v[r][..., None])[..., 0]
        else:
            y = np.einsum("bij,bi->bj", QF[r], xi[r])  # Q_F^T xi
            e = np.linalg.solve(np.swapaxes(RD[r], -1, -2), y[..., None])[..., 0]
            k = np.linalg.solve(RD[r], e[..., None])[..., 0]
            v[r] = np.einsum("bkj,bk->bj", D[r], k)  # D^T k
            chi[r] = _bmv(QF[r], k)
    lam = np.zeros(B)
    if singular.any():
        s = singular
        lam[s] = regularization * scale[s] ** 2
        chi[s], v[s] = _tikhonov(L[s], xi[s], lam[s])
    # zero L: v = chi = 0, lam = 0 (the pseudo-inverse of the zero matrix)
    return chi, v, lam


def terms(
    C: np.ndarray,
    h: np.ndarray,
    A: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    x_next: np.ndarray,
    b: np.ndarray | None = None,
    *,
    solve: str = DEFAULT_SOLVE,
    regularization: float = DEFAULT_REGULARIZATION,
    singular_rcond: float = DEFAULT_SINGULAR_RCOND,
) -> Terms:
    """All intermediate quantities of E for a batch.

    Args:
        C: (B, m, n) controller matrix.
        h: (B, m) controller bias.
        A: (B, n, m) world model matrix.
        x: (B, n) controller input at time t.
        y: (B, m) motor values sent at time t.
        x_next: (B, n) sensor values at time t+1.
        b: (B, n) world model bias, or None for none.
        solve: "exact" (pseudo-inverse; regularised only where L is singular) or
            "tikhonov" (fixed lambda), see the module docstring.
        regularization: lambda > 0 of solve="tikhonov"; for solve="exact" the singular
            fallback's lambda relative to |L|_F^2.
        singular_rcond: solve="exact": the pivot ratio at or below which L is singular.
    """
    if solve not in SOLVES:
        raise ValueError(f"solve must be one of {SOLVES}, got {solve!r}")
    z = _bmv(C, x) + h
    t = np.tanh(z)
    gp = 1.0 - t * t
    xi = x_next - _bmv(A, y)
    if b is not None:
        xi = xi - b
    L = np.einsum("bik,bk,bkj->bij", A, gp, C)
    if solve == "tikhonov":
        lam = np.full(L.shape[0], float(regularization))
        chi, v = _tikhonov(L, xi, lam)
    else:
        chi, v, lam = _exact(C, gp, A, xi, L, singular_rcond, regularization)
    E = np.einsum("bi,bi->b", v, v)
    return Terms(z, t, gp, xi, L, chi, v, E, lam)


def _gradient(tm: Terms, C: np.ndarray, A: np.ndarray, x: np.ndarray):
    """(dE/dC, dE/dh) from the terms of a batch."""
    lam = tm.lam
    q = np.zeros_like(tm.chi)
    reg = lam > 0.0
    if reg.any():
        n = tm.L.shape[-1]
        Lr = tm.L[reg]
        Q = Lr @ np.swapaxes(Lr, -1, -2) + lam[reg][:, None, None] * np.eye(n)
        q[reg] = np.linalg.solve(Q, tm.chi[reg][..., None])[..., 0]
    u = tm.v - lam[:, None] * np.einsum("bji,bj->bi", tm.L, q)
    At = np.swapaxes(A, -1, -2)
    a_chi = _bmv(At, tm.chi)
    a_q = _bmv(At, q)
    Cv = _bmv(C, tm.v)
    Cu = _bmv(C, u)
    lq = lam[:, None] * a_q
    direct = (
        2.0
        * tm.gp[..., None]
        * (lq[..., None] * tm.v[:, None, :] - a_chi[..., None] * u[:, None, :])
    )
    dz = -4.0 * tm.t * tm.gp * (lq * Cv - a_chi * Cu)
    dC = direct + dz[..., None] * x[:, None, :]
    return dC, dz


def energy_batched(
    C: np.ndarray,
    h: np.ndarray,
    A: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    x_next: np.ndarray,
    b: np.ndarray | None = None,
    *,
    solve: str = DEFAULT_SOLVE,
    regularization: float = DEFAULT_REGULARIZATION,
    singular_rcond: float = DEFAULT_SINGULAR_RCOND,
) -> np.ndarray:
    """E = v^T v for each member of a batch (arguments as in :func:`terms`); returns (B,)."""
    return terms(
        C,
        h,
        A,
        x,
        y,
        x_next,
        b,
        solve=solve,
        regularization=regularization,
        singular_rcond=singular_rcond,
    ).E


def energy_gradient_batched(
    C: np.ndarray,
    h: np.ndarray,
    A: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    x_next: np.ndarray,
    b: np.ndarray | None = None,
    *,
    solve: str = DEFAULT_SOLVE,
    regularization: float = DEFAULT_REGULARIZATION,
    singular_rcond: float = DEFAULT_SINGULAR_RCOND,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact (dE/dC: (B, m, n), dE/dh: (B, m)) for a batch (arguments as in :func:`terms`).

    Before clipping, error scaling and learning rates.
    """
    tm = terms(
        C,
        h,
        A,
        x,
        y,
        x_next,
        b,
        solve=solve,
        regularization=regularization,
        singular_rcond=singular_rcond,
    )
    return _gradient(tm, C, A, x)


def _one(*arrays: np.ndarray | None) -> list[np.ndarray | None]:
    return [None if a is None else np.asarray(a, dtype=np.float64)[None] for a in arrays]


def energy(
    C: np.ndarray,
    h: np.ndarray,
    A: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    x_next: np.ndarray,
    b: np.ndarray | None = None,
    *,
    solve: str = DEFAULT_SOLVE,
    regularization: float = DEFAULT_REGULARIZATION,
    singular_rcond: float = DEFAULT_SINGULAR_RCOND,
) -> float:
    """E = v^T v (eqs. 8, 11) as the controller uses it.

    Args:
        C: (m, n) controller matrix. h: (m,) bias. A: (n, m) world model.
        x: (n,) controller input at t. y: (m,) motors sent at t. x_next: (n,) sensors at t+1.
        b: (n,) world model bias or None.
        solve, regularization, singular_rcond: the solve for v (see :func:`terms`).
    """
    return float(
        energy_batched(
            *_one(C, h, A, x, y, x_next, b),
            solve=solve,
            regularization=regularization,
            singular_rcond=singular_rcond,
        )[0]
    )


def energy_gradient(
    C: np.ndarray,
    h: np.ndarray,
    A: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    x_next: np.ndarray,
    b: np.ndarray | None = None,
    *,
    solve: str = DEFAULT_SOLVE,
    regularization: float = DEFAULT_REGULARIZATION,
    singular_rcond: float = DEFAULT_SINGULAR_RCOND,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact gradient (dE/dC: (m, n), dE/dh: (m,)) of :func:`energy`; arguments alike.

    Before clipping, error scaling and learning rates.
    """
    dC, dh = energy_gradient_batched(
        *_one(C, h, A, x, y, x_next, b),
        solve=solve,
        regularization=regularization,
        singular_rcond=singular_rcond,
    )
    return dC[0], dh[0]


def learning_update(
    C: np.ndarray,
    h: np.ndarray,
    A: np.ndarray,
    b: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    x_next: np.ndarray,
    *,
    eps_c: float,
    eps_a: float,
    solve: str = DEFAULT_SOLVE,
    regularization: float = DEFAULT_REGULARIZATION,
    singular_rcond: float = DEFAULT_SINGULAR_RCOND,
    clip_c: float = 0.1,
    clip_h: float = 0.1,
    clip_a: float = 0.1,
    error_scaling: str = "none",
    error_offset: float = 1e-3,
    damping: float = 0.0,
    model_bias: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One learning step for a batch, state in, state out (shapes as in :func:`terms`).

    dC = clip(-eps_c s dE/dC - damping C, clip_c), dh = clip(-eps_c s dE/dh, clip_h)
    (eq. 9), s = 1, 1/(E + e0) ("log") or 1/(2 sqrt(E + e0)) ("root");
    dA = clip(eps_a xi y^T, clip_a), db = clip(eps_a xi, clip_a) (delta rule).
    """
    bb = b if model_bias else None
    tm = terms(
        C,
        h,
        A,
        x,
        y,
        x_next,
        bb,
        solve=solve,
        regularization=regularization,
        singular_rcond=singular_rcond,
    )
    dC, dh = _gradient(tm, C, A, x)
    if error_scaling == "log":
        s = 1.0 / (tm.E + error_offset)
    elif error_scaling == "root":
        s = 0.5 / np.sqrt(tm.E + error_offset)
    else:
        s = np.ones_like(tm.E)
    C_new = C + np.clip(-eps_c * s[:, None, None] * dC - damping * C, -clip_c, clip_c)
    h_new = h + np.clip(-eps_c * s[:, None] * dh, -clip_h, clip_h)
    A_new = A + np.clip(eps_a * tm.xi[:, :, None] * y[:, None, :], -clip_a, clip_a)
    b_new = b + np.clip(eps_a * tm.xi, -clip_a, clip_a) if model_bias else b
    return C_new, h_new, A_new, b_new
