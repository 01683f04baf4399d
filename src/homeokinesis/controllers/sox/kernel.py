"""The compiled Sox step (numba): ``step_one(buf, ist, par, x, y_out, learn) -> status``.

The arithmetic is that of :mod:`homeokinesis.controllers.sox.rule` (the equations are
written out there), done in place on flat arrays with no allocation per step:

* ``buf`` (float64) holds every block of :func:`layout`: the parameters C, h, A, S, b,
  the running mean v_avg, the smoothed sensors, the two ring buffers X, Y, the last
  output, the latest Jacobian L, the stats and the scratch of a learning step.
* ``ist`` (int64) holds the dimensions, the counters, the offsets of the blocks (written
  once by :func:`write_offsets` from the layout made by ``base.make_layout``; the kernel
  reads them from there and never recomputes them) and the LU pivots.
* ``par`` (float64) holds the settings (``controller.params_vector``).

Every function uses numba's numpy error model: a division by zero gives Inf/NaN (caught
by the finiteness checks) instead of raising, and no zero checks slow the loops.

Inverses: the learning step never forms an inverse matrix. Where the rule multiplies a
vector by ``G^-1`` (or by its transpose) it solves with an LU factorisation with partial
pivoting of G, factored once per matrix and step. That equals the reference's explicit
inverse to rounding (relative error ~ cond(G) * 1e-16). The README's fallback of the
pseudo-inverse (add 1e-8 to the Gram diagonal and invert again when the inverse has a
NaN/Inf) is taken when the factorisation meets a zero or non-finite pivot or entry, which
is when an explicit inverse would have one.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from homeokinesis.controllers.base import NONFINITE_INPUT, OK, SKIPPED_INPUT, make_layout

BUFFER = 10
"""Length of the ring buffers X, Y; learning starts at the (BUFFER + 1)-th call."""

PINV_FALLBACK = 1e-8
"""Added to the Gram diagonal when the pseudo-inverse's inverse is not finite."""

# ---- ist: counters, then the offsets of the blocks in buf, then the LU pivots ------------
I_N, I_M, I_T, I_SKIPPED, I_REJECTED, I_LEARNED = range(6)

BLOCKS = (
    "C",
    "h",
    "A",
    "S",
    "b",
    "v_avg",
    "x_smooth",
    "X",
    "Y",
    "y",
    "L",
    "stats",
    # scratch of a learning step
    "xi",
    "yr",
    "gp",
    "eta",
    "yhat",
    "v",
    "chi",
    "mu",
    "eps",
    "r",
    "w",
    "q",
    "p",
    "G",
    "T",
)
I_OFF = 6  # ist[I_OFF + i] is the offset in buf of BLOCKS[i]
(
    I_OC,
    I_OH,
    I_OA,
    I_OS,
    I_OB,
    I_OVAVG,
    I_OXS,
    I_OX,
    I_OY,
    I_OYOUT,
    I_OL,
    I_OSTATS,
    I_OXI,
    I_OYR,
    I_OGP,
    I_OETA,
    I_OYHAT,
    I_OV,
    I_OCHI,
    I_OMU,
    I_OEPS,
    I_OR,
    I_OW,
    I_OQ,
    I_OP,
    I_OG,
    I_OT,
) = range(I_OFF, I_OFF + len(BLOCKS))
I_PIV = I_OFF + len(BLOCKS)  # max(n, m) pivot indices of the current LU factorisation

# ---- par: settings ---------------------------------------------------------------------
(
    P_EPS_C,
    P_EPS_A,
    P_SENSE,
    P_CREATIVITY,
    P_HARMONY,
    P_CAUSEAWARE,
    P_PSEUDO,
    P_DAMPING,
    P_LOG,
    P_S4AVG,
    P_S4DELAY,
    P_EXTENDED,
    P_FACTOR_S,
    P_FACTOR_B,
    P_FACTOR_H,
    P_CLIP_MODEL,
    P_CLIP_CONTROLLER,
    P_SKIP_NONFINITE,
) = range(18)
PAR_SIZE = 18

# ---- stats, written by each learning step ------------------------------------------------
S_E, S_XI, S_V, S_ETA = range(4)
STATS_FIELDS = ("E", "xi_norm", "v_norm", "eta_norm")


def block_sizes(n: int, m: int) -> list[tuple[str, int]]:
    """(name, size) of every block of ``buf``, in the order of :data:`BLOCKS`."""
    k = max(n, m)
    sizes = {
        "C": m * n,
        "h": m,
        "A": n * m,
        "S": n * n,
        "b": n,
        "v_avg": n,
        "x_smooth": n,
        "X": BUFFER * n,
        "Y": BUFFER * m,
        "y": m,
        "L": n * n,
        "stats": len(STATS_FIELDS),
        "xi": n,
        "yr": m,
        "gp": m,
        "eta": m,
        "yhat": m,
        "v": n,
        "chi": n,
        "mu": m,
        "eps": m,
        "r": k,
        "w": k,
        "q": k,
        "p": k,
        "G": k * k,
        "T": k * k,
    }
    return [(name, sizes[name]) for name in BLOCKS]


def layout(n: int, m: int) -> dict[str, tuple[int, int]]:
    """Offsets and sizes in ``buf`` of every named block."""
    return make_layout(block_sizes(n, m))


def ist_size(n: int, m: int) -> int:
    return I_PIV + max(n, m)


def write_offsets(ist: np.ndarray, lay: dict[str, tuple[int, int]]) -> None:
    """Store the offsets of the blocks in ``ist`` (the kernel reads them from there)."""
    for i, name in enumerate(BLOCKS):
        ist[I_OFF + i] = lay[name][0]


def offsets_match(ist: np.ndarray, lay: dict[str, tuple[int, int]]) -> bool:
    return all(int(ist[I_OFF + i]) == lay[name][0] for i, name in enumerate(BLOCKS))


# ---- small dense linear algebra on row-major blocks of buf -------------------------------
# The helpers take buf and the offsets of their blocks (an array argument or a view kept
# across loops costs atomic reference counting, which at n = 5 outweighs the arithmetic).
# Inner loops run over a row view made in the loop body (free: its reference counts are
# pruned) with a plain range index, which LLVM vectorises; flat offset arithmetic in the
# O(k^3) loops would keep numba's negative-index checks there and stay scalar.
@nb.njit(cache=True, inline="always", error_model="numpy")
def _clip(v: float, c: float) -> float:
    if v > c:
        return c
    if v < -c:
        return -c
    return v


@nb.njit(cache=True, inline="always", error_model="numpy")
def _row(buf, o, i, cols):
    """Row i of the row-major matrix at buf[o:] with ``cols`` columns, a view."""
    s = o + i * cols
    return buf[s : s + cols]


@nb.njit(cache=True, error_model="numpy")
def _all_finite(x) -> bool:
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return False
    return True


@nb.njit(cache=True, error_model="numpy")
def _finite(buf, o, size) -> bool:
    ok = True
    for i in range(o, o + size):
        if not math.isfinite(buf[i]):
            ok = False
    return ok


@nb.njit(cache=True, error_model="numpy")
def _lu(buf, ist, oG, k) -> bool:
    """P G = L U in place of the k x k matrix at buf[oG:] (partial pivoting; the row
    swaps go to ist[I_PIV:]); False if a pivot is zero or an entry is not finite, i.e.
    when an explicit inverse would have NaN/Inf entries."""
    for c in range(k):
        p = c
        best = abs(buf[oG + c * k + c])
        for r in range(c + 1, k):
            a = abs(buf[oG + r * k + c])
            if a > best:
                best = a
                p = r
        ist[I_PIV + c] = p
        if p != c:
            Gc = _row(buf, oG, c, k)
            Gp = _row(buf, oG, p, k)
            for j in range(k):
                tmp = Gc[j]
                Gc[j] = Gp[j]
                Gp[j] = tmp
        pv = buf[oG + c * k + c]
        if pv == 0.0 or not math.isfinite(pv):
            return False
        for r in range(c + 1, k):
            Gc = _row(buf, oG, c, k)
            Gr = _row(buf, oG, r, k)
            f = Gr[c] / pv
            Gr[c] = f
            if f != 0.0:
                for j in range(c + 1, k):
                    Gr[j] -= f * Gc[j]
    return _finite(buf, oG, k * k)


@nb.njit(cache=True, error_model="numpy")
def _lu_solve(buf, ist, oG, k, orhs, oout) -> None:
    """buf[oout:] = G^-1 buf[orhs:] with G factored at buf[oG:] by :func:`_lu`."""
    for i in range(k):
        buf[oout + i] = buf[orhs + i]
    for c in range(k):
        p = ist[I_PIV + c]
        if p != c:
            tmp = buf[oout + c]
            buf[oout + c] = buf[oout + p]
            buf[oout + p] = tmp
    for i in range(k):
        Gi = _row(buf, oG, i, k)
        out = buf[oout : oout + k]
        s = out[i]
        for j in range(i):
            s -= Gi[j] * out[j]
        out[i] = s
    for i in range(k - 1, -1, -1):
        Gi = _row(buf, oG, i, k)
        out = buf[oout : oout + k]
        s = out[i]
        for j in range(i + 1, k):
            s -= Gi[j] * out[j]
        out[i] = s / Gi[i]


@nb.njit(cache=True, error_model="numpy")
def _lu_solve_t(buf, ist, oG, k, orhs, oout) -> None:
    """buf[oout:] = G^-T buf[orhs:] with G factored at buf[oG:] (G^T = U^T L^T P)."""
    for i in range(k):
        buf[oout + i] = buf[orhs + i]
    for i in range(k):  # U^T a = rhs, by rows of U
        Gi = _row(buf, oG, i, k)
        out = buf[oout : oout + k]
        a = out[i] / Gi[i]
        out[i] = a
        for j in range(i + 1, k):
            out[j] -= Gi[j] * a
    for i in range(k - 1, -1, -1):  # L^T c = a (unit diagonal), by rows of L
        Gi = _row(buf, oG, i, k)
        out = buf[oout : oout + k]
        a = out[i]
        for j in range(i):
            out[j] -= Gi[j] * a
    for c in range(k - 1, -1, -1):  # out = P^T c
        p = ist[I_PIV + c]
        if p != c:
            tmp = buf[oout + c]
            buf[oout + c] = buf[oout + p]
            buf[oout + p] = tmp


@nb.njit(cache=True, error_model="numpy")
def _transpose(buf, oM, rows, cols, oT) -> None:
    """buf[oT:] (cols x rows) = M^T for M (rows x cols) at buf[oM:]."""
    for i in range(rows):
        for j in range(cols):
            buf[oT + j * rows + i] = buf[oM + i * cols + j]


@nb.njit(cache=True, error_model="numpy")
def _gram_cols(buf, oM, rows, cols, oG, diag) -> None:
    """buf[oG:] = M^T M + diag I (cols x cols): lower triangle by row updates, mirrored."""
    for i in range(oG, oG + cols * cols):
        buf[i] = 0.0
    for r in range(rows):
        for i in range(cols):
            Mr = _row(buf, oM, r, cols)
            Gi = _row(buf, oG, i, cols)
            a = Mr[i]
            for j in range(i + 1):
                Gi[j] += a * Mr[j]
    for i in range(cols):
        buf[oG + i * cols + i] += diag
        for j in range(i):
            buf[oG + j * cols + i] = buf[oG + i * cols + j]


@nb.njit(cache=True, error_model="numpy")
def _pinv_factor(buf, ist, oM, rows, cols, oG, oT) -> bool:
    """Factor (at buf[oG:]) the Gram matrix of the README's pinv of M (rows x cols at
    buf[oM:]): M M^T (order rows) if rows <= cols, else M^T M (order cols), adding 1e-8
    to its diagonal (once) when it has no finite inverse. False if it still has none.
    buf[oT:] is scratch."""
    if rows <= cols:
        _transpose(buf, oM, rows, cols, oT)
        src = oT
        r = cols
        k = rows
    else:
        src = oM
        r = rows
        k = cols
    _gram_cols(buf, src, r, k, oG, 0.0)
    if _lu(buf, ist, oG, k):
        return True
    _gram_cols(buf, src, r, k, oG, PINV_FALLBACK)
    return _lu(buf, ist, oG, k)


@nb.njit(cache=True, error_model="numpy")
def _mv(buf, oM, rows, cols, ov, oout) -> None:
    """out = M v."""
    for i in range(rows):
        Mi = _row(buf, oM, i, cols)
        v = buf[ov : ov + cols]
        s = 0.0
        for j in range(cols):
            s += Mi[j] * v[j]
        buf[oout + i] = s


@nb.njit(cache=True, error_model="numpy")
def _mtv(buf, oM, rows, cols, ov, oout) -> None:
    """out = M^T v (M rows x cols)."""
    for j in range(cols):
        buf[oout + j] = 0.0
    for i in range(rows):
        Mi = _row(buf, oM, i, cols)
        out = buf[oout : oout + cols]
        a = buf[ov + i]
        for j in range(cols):
            out[j] += Mi[j] * a


@nb.njit(cache=True, error_model="numpy")
def _mm(buf, oP, p, q, oQ, r, oout) -> None:
    """out (p x r) = P (p x q) Q (q x r), by row updates."""
    for i in range(oout, oout + p * r):
        buf[i] = 0.0
    for i in range(p):
        for k in range(q):
            Oi = _row(buf, oout, i, r)
            Qk = _row(buf, oQ, k, r)
            a = buf[oP + i * q + k]
            for j in range(r):
                Oi[j] += a * Qk[j]


@nb.njit(cache=True, error_model="numpy")
def _mtm(buf, oP, q, p, oQ, r, oout) -> None:
    """out (p x r) = P^T Q for P (q x p), Q (q x r), by row updates."""
    for i in range(oout, oout + p * r):
        buf[i] = 0.0
    for k in range(q):
        for i in range(p):
            Oi = _row(buf, oout, i, r)
            Qk = _row(buf, oQ, k, r)
            a = buf[oP + k * p + i]
            for j in range(r):
                Oi[j] += a * Qk[j]


@nb.njit(cache=True, error_model="numpy")
def _mmt(buf, oP, p, q, oQ, r, oout) -> None:
    """out (p x r) = P Q^T for P (p x q), Q (r x q), by dot products."""
    for i in range(p):
        for j in range(r):
            s = 0.0
            for k in range(q):
                s += buf[oP + i * q + k] * buf[oQ + j * q + k]
            buf[oout + i * r + j] = s


# ---- the rule ------------------------------------------------------------------------------
@nb.njit(cache=True, error_model="numpy")
def _reject(buf, ist, ost) -> None:
    """A learning step without finite terms: it changes nothing but the stats and count."""
    buf[ost + S_E] = math.nan
    buf[ost + S_V] = math.nan
    buf[ost + S_ETA] = math.nan
    ist[I_REJECTED] += 1


@nb.njit(cache=True, error_model="numpy")
def _act(buf, ist, par, x, y_out) -> None:
    """Smooth x, push it to X, output y = g(C (x_smooth + creativity v_avg) + h), push y."""
    n = ist[I_N]
    m = ist[I_M]
    oC = ist[I_OC]
    oh = ist[I_OH]
    oxs = ist[I_OXS]
    ova = ist[I_OVAVG]
    oy = ist[I_OYOUT]
    t = ist[I_T]
    slot = t % BUFFER
    oxt = ist[I_OX] + slot * n
    oyt = ist[I_OY] + slot * m
    k = par[P_S4AVG]
    if k > 1.0:
        for j in range(n):
            buf[oxs + j] += (x[j] - buf[oxs + j]) / k
    else:
        for j in range(n):
            buf[oxs + j] = x[j]
    cr = par[P_CREATIVITY]
    for j in range(n):
        buf[oxt + j] = buf[oxs + j]
    for i in range(m):
        Ci = _row(buf, oC, i, n)
        xs = buf[oxs : oxs + n]
        va = buf[ova : ova + n]
        s = 0.0
        for j in range(n):
            s += Ci[j] * (xs[j] + cr * va[j])
        yi = math.tanh(s + buf[oh + i])
        buf[oyt + i] = yi
        buf[oy + i] = yi
        y_out[i] = yi
    ist[I_T] = t + 1


@nb.njit(cache=True, error_model="numpy")
def _learn(buf, ist, par) -> None:
    """One learning step at tau = t - 1 from X[tau - d], Y[tau - d] and X[tau]."""
    n = ist[I_N]
    m = ist[I_M]
    oC = ist[I_OC]  # (m, n)
    oh = ist[I_OH]
    oA = ist[I_OA]  # (n, m)
    oS = ist[I_OS]  # (n, n)
    ob = ist[I_OB]
    ova = ist[I_OVAVG]
    oL = ist[I_OL]  # (n, n)
    ost = ist[I_OSTATS]
    oxi = ist[I_OXI]
    oyr = ist[I_OYR]
    ogp = ist[I_OGP]
    oeta = ist[I_OETA]
    oyh = ist[I_OYHAT]
    ov = ist[I_OV]
    ochi = ist[I_OCHI]
    omu = ist[I_OMU]
    oeps = ist[I_OEPS]
    o_r = ist[I_OR]
    ow = ist[I_OW]
    oq = ist[I_OQ]
    op = ist[I_OP]
    oG = ist[I_OG]
    oT = ist[I_OT]

    tau = ist[I_T] - 1
    sd = (tau - int(par[P_S4DELAY])) % BUFFER
    ox = ist[I_OX] + sd * n  # x = X[tau - d]
    oyc = ist[I_OY] + sd * m  # y_c = Y[tau - d]
    ox1 = ist[I_OX] + (tau % BUFFER) * n  # x' = X[tau]

    # xi = x' - (A y_c + b + S x)
    for i in range(n):
        Ai = _row(buf, oA, i, m)
        Si = _row(buf, oS, i, n)
        yc = buf[oyc : oyc + m]
        x = buf[ox : ox + n]
        s = 0.0
        for k in range(m):
            s += Ai[k] * yc[k]
        s += buf[ob + i]
        s2 = 0.0
        for j in range(n):
            s2 += Si[j] * x[j]
        buf[oxi + i] = buf[ox1 + i] - (s + s2)
    # z = C x + h, y_r = g(z), g'(z) = 1 - y_r^2
    for k in range(m):
        Ck = _row(buf, oC, k, n)
        x = buf[ox : ox + n]
        s = 0.0
        for j in range(n):
            s += Ck[j] * x[j]
        yk = math.tanh(s + buf[oh + k])
        buf[oyr + k] = yk
        buf[ogp + k] = 1.0 - yk * yk
    # L = A diag(g') C + S
    for i in range(oL, oL + n * n):
        buf[i] = 0.0
    for i in range(n):
        for k in range(m):
            Li = _row(buf, oL, i, n)
            Ck = _row(buf, oC, k, n)
            a = buf[oA + i * m + k] * buf[ogp + k]
            for j in range(n):
                Li[j] += a * Ck[j]
        for j in range(n):
            buf[oL + i * n + j] += buf[oS + i * n + j]
    xi2 = 0.0
    for i in range(n):
        xi2 += buf[oxi + i] * buf[oxi + i]
    buf[ost + S_XI] = math.sqrt(xi2)
    # eta = pinv(A) xi; y_hat = y_r + causeaware eta
    if not _pinv_factor(buf, ist, oA, n, m, oG, oT):
        _reject(buf, ist, ost)
        return
    if n <= m:  # pinv(A) = A^T (A A^T)^-1
        _lu_solve(buf, ist, oG, n, oxi, ow)
        _mtv(buf, oA, n, m, ow, oeta)
    else:  # pinv(A) = (A^T A)^-1 A^T
        _mtv(buf, oA, n, m, oxi, o_r)
        _lu_solve(buf, ist, oG, m, o_r, oeta)
    ca = par[P_CAUSEAWARE]
    for k in range(m):
        buf[oyh + k] = buf[oyr + k] + ca * buf[oeta + k]
    # v = L+ xi, chi = L+^T v
    pseudo = int(par[P_PSEUDO])
    if pseudo == 0:  # L+ = pinv(L) = L^T (L L^T)^-1
        if not _pinv_factor(buf, ist, oL, n, n, oG, oT):
            _reject(buf, ist, ost)
            return
        _lu_solve(buf, ist, oG, n, oxi, ow)
        _mtv(buf, oL, n, n, ow, ov)
        _mv(buf, oL, n, n, ov, oq)
        _lu_solve_t(buf, ist, oG, n, oq, ochi)
    else:
        # M (m x m, at G): 1 A^T L C^T, 2 A^T L A, 3 C L A; T = A^T L or C L (m x n)
        if pseudo == 3:
            _mm(buf, oC, m, n, oL, n, oT)
        else:
            _mtm(buf, oA, n, m, oL, n, oT)
        if pseudo == 1:
            _mmt(buf, oT, m, n, oC, m, oG)
        else:
            _mm(buf, oT, m, n, oA, m, oG)
        if not _lu(buf, ist, oG, m):  # a plain inverse: nothing regularises it
            _reject(buf, ist, ost)
            return
        if pseudo == 3:  # u = M^-1 r, r = A^T xi (1, 2) or C xi (3)
            _mv(buf, oC, m, n, oxi, o_r)
        else:
            _mtv(buf, oA, n, m, oxi, o_r)
        _lu_solve(buf, ist, oG, m, o_r, ow)
        if pseudo == 1:  # v = C^T u; chi = A M^-T C v
            _mtv(buf, oC, m, n, ow, ov)
            _mv(buf, oC, m, n, ov, oq)
        else:  # v = A u; chi = (A or C^T) M^-T A^T v
            _mv(buf, oA, n, m, ow, ov)
            _mtv(buf, oA, n, m, ov, oq)
        _lu_solve_t(buf, ist, oG, m, oq, op)
        if pseudo == 3:
            _mtv(buf, oC, m, n, op, ochi)
        else:
            _mv(buf, oA, n, m, op, ochi)
    # E = v.v, mu = diag(g') A^T chi, eps = 2 sense mu o (C v)
    E = 0.0
    for i in range(n):
        E += buf[ov + i] * buf[ov + i]
    eta2 = 0.0
    for k in range(m):
        eta2 += buf[oeta + k] * buf[oeta + k]
    _mtv(buf, oA, n, m, ochi, omu)
    sense2 = 2.0 * par[P_SENSE]
    for k in range(m):
        buf[omu + k] *= buf[ogp + k]
        Ck = _row(buf, oC, k, n)
        v = buf[ov : ov + n]
        s = 0.0
        for j in range(n):
            s += Ck[j] * v[j]
        buf[oeps + k] = sense2 * buf[omu + k] * s
    buf[ost + S_E] = E
    buf[ost + S_V] = math.sqrt(E)
    buf[ost + S_ETA] = math.sqrt(eta2)
    # a step whose terms are not finite changes nothing (LpzRobots would write NaN)
    if not (
        math.isfinite(E)
        and math.isfinite(xi2)
        and math.isfinite(eta2)
        and _finite(buf, ochi, n)
        and _finite(buf, omu, m)
        and _finite(buf, oeps, m)
    ):
        _reject(buf, ist, ost)
        return

    for i in range(n):
        buf[ova + i] += 0.1 * (buf[ov + i] - buf[ova + i])
    s_log = 0.1 / (E + 0.001) if par[P_LOG] != 0.0 else 1.0
    damping = par[P_DAMPING]
    eps_a = par[P_EPS_A]
    if eps_a > 0.0:
        cm = par[P_CLIP_MODEL]
        for i in range(n):
            Ai = _row(buf, oA, i, m)
            yh = buf[oyh : oyh + m]
            exi = eps_a * buf[oxi + i]
            for k in range(m):
                Ai[k] += _clip(exi * yh[k], cm)
        if damping != 0.0:  # A += clip(damping (A_nat - A)^3), A_nat = I, the new A
            for i in range(n):
                Ai = _row(buf, oA, i, m)
                for k in range(m):
                    dd = (1.0 if i == k else 0.0) - Ai[k]
                    Ai[k] += _clip(damping * dd * dd * dd, cm)
        if par[P_EXTENDED] != 0.0:
            fs = eps_a * par[P_FACTOR_S]
            dS = 10.0 * damping
            for i in range(n):
                Si = _row(buf, oS, i, n)
                x = buf[ox : ox + n]
                fxi = fs * buf[oxi + i]
                for j in range(n):
                    Si[j] += _clip(fxi * x[j] - dS * Si[j], cm)
        fb = eps_a * par[P_FACTOR_B]
        for i in range(n):
            buf[ob + i] += _clip(fb * buf[oxi + i] - damping * buf[ob + i], cm)
    eps_c = par[P_EPS_C]
    if eps_c > 0.0:
        cc = par[P_CLIP_CONTROLLER]
        se = s_log * eps_c
        harmony = par[P_HARMONY]
        for k in range(m):
            Ck = _row(buf, oC, k, n)
            x = buf[ox : ox + n]
            v = buf[ov : ov + n]
            mk = buf[omu + k]
            ey = buf[oeps + k] * buf[oyr + k]
            for j in range(n):
                Ck[j] += _clip(se * (mk * (v[j] + harmony * x[j]) - ey * x[j]), cc)
        if damping != 0.0:  # C += clip(damping (C_nat - C)^3), C_nat = 1.2 I, the new C
            for k in range(m):
                Ck = _row(buf, oC, k, n)
                for j in range(n):
                    dd = (1.2 if k == j else 0.0) - Ck[j]
                    Ck[j] += _clip(damping * dd * dd * dd, cc)
        sh = se * par[P_FACTOR_H]
        for k in range(m):
            buf[oh + k] += _clip(sh * (harmony * buf[omu + k] - buf[oeps + k] * buf[oyr + k]), cc)
    ist[I_LEARNED] += 1


@nb.njit(cache=True, error_model="numpy")
def step_one(buf, ist, par, x, y_out, learn) -> int:
    """One Sox step: check x, act (y from the parameters before this step), then learn."""
    if not _all_finite(x):
        if par[P_SKIP_NONFINITE] != 0.0:
            ist[I_SKIPPED] += 1
            oy = ist[I_OYOUT]
            for k in range(ist[I_M]):
                y_out[k] = buf[oy + k]
            return SKIPPED_INPUT
        return NONFINITE_INPUT
    _act(buf, ist, par, x, y_out)
    if learn and ist[I_T] > BUFFER:
        _learn(buf, ist, par)
    return OK
