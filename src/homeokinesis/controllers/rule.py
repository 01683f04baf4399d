"""The homeokinetic learning rule as pure numpy functions (the plain reference).

Notation (paper, Section 2). Sensors x in R^n, motors y in R^m, controller
y = g(C x + h), g = tanh (eqs. 2, 3), world model x' = A y + b + xi (eq. 6). With
z = C x + h and g'(z) = 1 - tanh(z)^2, the Jacobian of the sensorimotor loop (eq. 12) is

    L = A diag(g'(z)) C                                   (n x n)

The virtual shift v solves L v = xi in the pseudo-inverse sense (note 2) with a Tikhonov
regularisation lambda > 0, which keeps it defined where L is singular (m < n, or a
degenerate C) and smooth everywhere:

    Q = L L^T + lambda I,   chi = Q^-1 xi,   v = L^T chi,   E = v^T v      (eqs. 8, 11)

For lambda -> 0 and L invertible this is E = xi^T (L L^T)^-1 xi, eq. 11 exactly. The
exact gradient (derived in docs/gradient.md) with q = Q^-1 chi, u = v - lambda L^T q,
t = tanh(z):

    dE/dL = 2 (lambda q v^T - chi u^T)
    dE/dC = diag(g') A^T dE/dL  +  (dE/dz) x^T           (direct term, and through g'')
    dE/dh = dE/dz = -4 t g' [lambda (A^T q) (C v) - (A^T chi) (C u)]   (element-wise)

Every function takes arrays with a leading batch axis ``B``; the unbatched forms in
:mod:`homeokinesis.controllers` wrap them. These functions are the reference that the
compiled fast path (:mod:`homeokinesis.controllers.kernel`) is tested against.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

DEFAULT_REGULARIZATION = 1e-6
"""lambda: added to L L^T before the solve; negligible against its eigenvalues in normal
operation (L is of order 0.01-1, so L L^T of order 1e-4-1)."""


class Terms(NamedTuple):
    """Intermediate quantities of the rule for one batch (leading axis B everywhere)."""

    z: np.ndarray  # (B, m) controller pre-activation C x + h
    t: np.ndarray  # (B, m) tanh(z)
    gp: np.ndarray  # (B, m) g'(z) = 1 - tanh(z)^2
    xi: np.ndarray  # (B, n) model error x' - A y - b
    L: np.ndarray  # (B, n, n) Jacobian of the sensorimotor loop, eq. 12
    chi: np.ndarray  # (B, n) Q^-1 xi
    v: np.ndarray  # (B, n) virtual shift, L v = xi (regularised pseudo-inverse)
    E: np.ndarray  # (B,) v^T v


def _bmv(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Batched matrix-vector product: (B, r, c) @ (B, c) -> (B, r)."""
    return np.einsum("brc,bc->br", M, x)


def terms(
    C: np.ndarray,
    h: np.ndarray,
    A: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    x_next: np.ndarray,
    b: np.ndarray | None = None,
    *,
    regularization: float = DEFAULT_REGULARIZATION,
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
        regularization: lambda > 0 of the regularised solve.
    """
    z = _bmv(C, x) + h
    t = np.tanh(z)
    gp = 1.0 - t * t
    xi = x_next - _bmv(A, y)
    if b is not None:
        xi = xi - b
    L = np.einsum("bik,bk,bkj->bij", A, gp, C)
    n = L.shape[-1]
    Q = L @ np.swapaxes(L, -1, -2) + regularization * np.eye(n)
    chi = np.linalg.solve(Q, xi[..., None])[..., 0]
    v = np.einsum("bji,bj->bi", L, chi)
    E = np.einsum("bi,bi->b", v, v)
    return Terms(z, t, gp, xi, L, chi, v, E)


def energy_batched(
    C: np.ndarray,
    h: np.ndarray,
    A: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    x_next: np.ndarray,
    b: np.ndarray | None = None,
    *,
    regularization: float = DEFAULT_REGULARIZATION,
) -> np.ndarray:
    """E = v^T v for each member of a batch (shapes as in :func:`terms`); returns (B,)."""
    return terms(C, h, A, x, y, x_next, b, regularization=regularization).E


def energy_gradient_batched(
    C: np.ndarray,
    h: np.ndarray,
    A: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    x_next: np.ndarray,
    b: np.ndarray | None = None,
    *,
    regularization: float = DEFAULT_REGULARIZATION,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact (dE/dC: (B, m, n), dE/dh: (B, m)) for a batch (shapes as in :func:`terms`).

    Before clipping, error scaling and learning rates.
    """
    tm = terms(C, h, A, x, y, x_next, b, regularization=regularization)
    lam = regularization
    n = tm.L.shape[-1]
    Q = tm.L @ np.swapaxes(tm.L, -1, -2) + lam * np.eye(n)
    q = np.linalg.solve(Q, tm.chi[..., None])[..., 0]
    u = tm.v - lam * np.einsum("bji,bj->bi", tm.L, q)
    At = np.swapaxes(A, -1, -2)
    a_chi = _bmv(At, tm.chi)
    a_q = _bmv(At, q)
    Cv = _bmv(C, tm.v)
    Cu = _bmv(C, u)
    direct = (
        2.0
        * tm.gp[..., None]
        * (lam * a_q[..., None] * tm.v[:, None, :] - a_chi[..., None] * u[:, None, :])
    )
    dz = -4.0 * tm.t * tm.gp * (lam * a_q * Cv - a_chi * Cu)
    dC = direct + dz[..., None] * x[:, None, :]
    return dC, dz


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
    regularization: float = DEFAULT_REGULARIZATION,
) -> float:
    """E = v^T v (eqs. 8, 11) as the controller uses it.

    Args:
        C: (m, n) controller matrix. h: (m,) bias. A: (n, m) world model.
        x: (n,) controller input at t. y: (m,) motors sent at t. x_next: (n,) sensors at t+1.
        b: (n,) world model bias or None.
        regularization: lambda > 0 of the regularised solve (see module docstring).
    """
    return float(energy_batched(*_one(C, h, A, x, y, x_next, b), regularization=regularization)[0])


def energy_gradient(
    C: np.ndarray,
    h: np.ndarray,
    A: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    x_next: np.ndarray,
    b: np.ndarray | None = None,
    *,
    regularization: float = DEFAULT_REGULARIZATION,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact gradient (dE/dC: (m, n), dE/dh: (m,)) of :func:`energy`; arguments alike.

    Before clipping, error scaling and learning rates.
    """
    dC, dh = energy_gradient_batched(*_one(C, h, A, x, y, x_next, b), regularization=regularization)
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
    regularization: float = DEFAULT_REGULARIZATION,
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
    tm = terms(C, h, A, x, y, x_next, bb, regularization=regularization)
    dC, dh = energy_gradient_batched(C, h, A, x, y, x_next, bb, regularization=regularization)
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
