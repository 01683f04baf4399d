"""The compiled fast path of the homeokinetic step (numba).

Why compiled: at the paper's sizes (n = 2..20) numpy spends far more time on per-call
overhead than on arithmetic (a plain numpy step with np.linalg takes 60-130 us on a
2-core machine, the arithmetic well under 1 us). One jitted call per step does the
input check, the learning update and the control output, with no allocation.

All state of one controller lives in one float64 vector ``buf`` and one int64 vector
``ist``; scalar settings in ``par``. The layout is computed by :func:`layout` and is
shared with the Python wrapper, which exposes read-only views of it. The batched
kernel runs the same per-controller code over a leading batch axis.

The arithmetic is that of :mod:`homeokinesis.controllers.rule` (same formulas, same
order of learning, the same singularity test), and tests check the two agree to
rounding. The solves, all in place in the scratch blocks of ``buf``:

- solve "exact", n <= m: LU of L with partial pivoting (Q block), v = L^-1 xi,
  chi = L^-T v;
- solve "exact", n > m: Householder QR of F = A diag(g') (dA block), D^T = C^T R_F^T
  (Q block) and its Householder QR, then m x m triangular solves only;
- solve "tikhonov" (lambda = regularization), and "exact" where L is singular
  (lambda = regularization |L|_F^2): Cholesky of L L^T + lambda I.

Speed: the hot loops index ``buf`` with unsigned integers, so numba emits no
negative-index wraparound and LLVM vectorises (at n = 5 the step is ~30 % faster for
it, at n = 20 twice as fast); the rarely taken paths are separate functions.

One invariant: C and h change only inside this kernel (nothing outside writes them
after construction). With s4delay = 1 in learn-act order the learning step therefore
reuses the last output y as tanh(C x_{t-1} + h) instead of recomputing it (the same
bits: the same C, h, input and arithmetic). Code that ever writes C or h between steps
must drop that shortcut.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from homeokinesis.controllers.base import NONFINITE_INPUT, OK, SKIPPED_INPUT

# ist: int64 state and dimensions
I_N, I_M, I_AVG, I_DELAY, I_T, I_SKIPPED, I_REJECTED, I_LEARNED, I_BIAS, I_SKIP_NONFINITE = range(
    10
)
IST_SIZE = 10

# par: float64 settings (not part of a saved state: rebuilt from the config)
(
    P_EPS_C,
    P_EPS_A,
    P_REG,
    P_CLIP_C,
    P_CLIP_H,
    P_CLIP_A,
    P_SCALING,
    P_OFFSET,
    P_DAMPING,
    P_SOLVE,
    P_RCOND,
    P_ORDER,
    P_LEARN_AFTER,
) = range(13)
PAR_SIZE = 13

SCALING_CODES = {"none": 0, "log": 1, "root": 2}
SOLVE_CODES = {"exact": 0, "tikhonov": 1}
ORDER_CODES = {"learn-act": 0, "act-learn": 1}

# step status codes
# step status codes: those of every rule (base.py)

# stats written by each learning step, at the end of buf
S_E, S_XI, S_V, S_UPDATE_OK = range(4)
STATS_SIZE = 4
# values of stats[S_UPDATE_OK]
UPDATE_REJECTED = 0.0  # not finite: nothing applied (counted in ist[I_REJECTED])
UPDATE_APPLIED = 1.0
UPDATE_REGULARIZED = 2.0  # applied; solve "exact" found L singular and regularised it

# how a solve ended
_SOLVED = 0  # v, mu (z block) hold the pseudo-inverse solution; lambda = 0
_SINGULAR = 1  # L numerically singular: regularise
_ZERO = 2  # L = 0: v = 0, E = 0 (its pseudo-inverse is 0)


def layout(n: int, m: int, s4avg: int, s4delay: int) -> dict[str, tuple[int, int]]:
    """Offsets and sizes in ``buf`` of every named block, in order."""
    blocks = [
        ("C", m * n),
        ("h", m),
        ("A", n * m),
        ("b", n),
        ("xraw", s4avg * n),  # ring of raw sensor vectors, for the s4avg mean
        ("xin", s4delay * n),  # ring of controller inputs (means), for the delayed update
        ("ysent", s4delay * m),  # ring of motor values sent
        ("y", m),  # the last output
        ("stats", STATS_SIZE),
        # scratch: intermediate vectors and matrices of a learning step
        ("z", m),
        ("t", m),
        ("gp", m),
        ("xi", n),
        ("L", n * n),
        ("Q", n * n),
        ("chi", n),
        ("v", n),
        ("q", n),
        ("u", n),
        ("dC", m * n),
        ("dh", m),
        ("dA", n * m),
        ("db", n),
    ]
    out = {}
    off = 0
    for name, size in blocks:
        out[name] = (off, size)
        off += size
    out["_total"] = (off, 0)
    return out


@nb.njit(cache=True, inline="always")
def _clip(v: float, c: float) -> float:
    if v > c:
        return c
    if v < -c:
        return -c
    return v


_U1 = np.uint64(1)


@nb.njit(cache=True, inline="always")
def _lu(buf, o, n, operm, orecip):
    """In-place LU with partial pivoting of the n x n matrix at buf[o:] (P M = L U, unit
    lower L below the diagonal, U on and above); the row swaps at buf[operm:] (as
    floats), 1 / U_kk at buf[orecip:]. Returns (min |U_kk|, max |U_kk|); the minimum is
    NaN if M is not finite. The first largest |entry| is the pivot, as in the reference
    (rule._lu_pivots).

    Unsigned indices: numba then emits no negative-index wraparound, which lets LLVM
    vectorise the row updates (2x faster at n = 20)."""
    o = np.uint64(o)
    n = np.uint64(n)
    operm = np.uint64(operm)
    orecip = np.uint64(orecip)
    minpiv = math.inf
    maxpiv = 0.0
    for k in range(n):
        ok = o + k * n
        p = k
        best = abs(buf[ok + k])
        for i in range(k + _U1, n):
            a = abs(buf[o + i * n + k])
            if a > best:
                best = a
                p = i
        buf[operm + k] = p
        if p != k:
            op = o + p * n
            for j in range(n):
                tmp = buf[ok + j]
                buf[ok + j] = buf[op + j]
                buf[op + j] = tmp
        d = buf[ok + k]
        ad = abs(d)
        if not ad >= minpiv:  # NaN-sticky minimum
            minpiv = ad
        if ad > maxpiv:
            maxpiv = ad
        if d != 0.0:
            r = 1.0 / d
            buf[orecip + k] = r
            for i in range(k + _U1, n):
                oi = o + i * n
                f = buf[oi + k] * r
                buf[oi + k] = f
                for j in range(k + _U1, n):
                    buf[oi + j] -= f * buf[ok + j]
        else:
            buf[orecip + k] = math.inf
    return minpiv, maxpiv


@nb.njit(cache=True, inline="always")
def _form_L(buf, n, m, oC, oA, ogp, oL) -> None:
    """L = A diag(g') C (n x n) at buf[oL:], row by row (unsigned indices, see _lu)."""
    n = np.uint64(n)
    m = np.uint64(m)
    oC = np.uint64(oC)
    oA = np.uint64(oA)
    ogp = np.uint64(ogp)
    oL = np.uint64(oL)
    for i in range(n):
        oi = oL + i * n
        for j in range(n):
            buf[oi + j] = 0.0
        for k in range(m):
            a = buf[oA + i * m + k] * buf[ogp + k]
            ok = oC + k * n
            for j in range(n):
                buf[oi + j] += a * buf[ok + j]


@nb.njit(cache=True, inline="always")
def _cholesky(buf, oQ, n) -> bool:
    """In-place lower Cholesky factor R of the SPD n x n matrix at buf[oQ:]; False if
    it is not positive definite (or not finite). Unsigned indices (see _lu)."""
    for j in range(n):
        oj = oQ + j * n
        s = buf[oj + j]
        for k in range(j):
            s -= buf[oj + k] * buf[oj + k]
        if not s > 0.0:  # also catches NaN
            return False
        dj = math.sqrt(s)
        buf[oj + j] = dj
        for i in range(j + _U1, n):
            oi = oQ + i * n
            s = buf[oi + j]
            for k in range(j):
                s -= buf[oi + k] * buf[oj + k]
            buf[oi + j] = s / dj
    return True


@nb.njit(cache=True, inline="always")
def _cholesky_solve(buf, oQ, n, orhs, oout) -> None:
    """buf[oout:] = Q^-1 buf[orhs:], with Q = R R^T factored at buf[oQ:] (unsigned)."""
    for i in range(n):
        s = buf[orhs + i]
        oi = oQ + i * n
        for k in range(i):
            s -= buf[oi + k] * buf[oout + k]
        buf[oout + i] = s / buf[oi + i]
    for r in range(n):
        i = n - _U1 - r
        s = buf[oout + i]
        for k in range(i + _U1, n):
            s -= buf[oQ + k * n + i] * buf[oout + k]
        buf[oout + i] = s / buf[oQ + i * n + i]


@nb.njit(cache=True)
def _householder(buf, o, r, c, obeta) -> None:
    """In-place Householder QR of the r x c (r >= c) row-major matrix at buf[o:].

    R on and above the diagonal (R_kk = -sign(M_kk) |column|, LAPACK's convention), the
    reflectors H_k = I - beta_k w w^T, w = (1, buf[below the diagonal]), below it;
    beta_k at buf[obeta + k] (0 for a zero column)."""
    for k in range(c):
        s = 0.0
        for i in range(k, r):
            a = buf[o + i * c + k]
            s += a * a
        norm = math.sqrt(s)
        if norm == 0.0:
            buf[obeta + k] = 0.0
            continue
        x0 = buf[o + k * c + k]
        alpha = -norm if x0 >= 0.0 else norm
        w0 = x0 - alpha
        beta = -w0 / alpha
        buf[obeta + k] = beta
        for i in range(k + 1, r):
            buf[o + i * c + k] /= w0
        buf[o + k * c + k] = alpha
        for j in range(k + 1, c):
            s = buf[o + k * c + j]
            for i in range(k + 1, r):
                s += buf[o + i * c + k] * buf[o + i * c + j]
            s *= beta
            buf[o + k * c + j] -= s
            for i in range(k + 1, r):
                buf[o + i * c + j] -= s * buf[o + i * c + k]


@nb.njit(cache=True, inline="always")
def _exact_square(buf, n, m, oC, oA, ogp, oxi, oL, oQ, ochi, ov, oq, ou, omu, rcond) -> int:
    """solve "exact", n <= m: L = A G C (n x n, invertible), v = L^-1 xi, chi = L^-T v,
    mu = g' A^T chi (into the z block). L is formed in the L block and factored in the
    Q block (row swaps in q, 1 / U_kk in u). Returns _SOLVED, or _SINGULAR where
    min |U_kk| <= rcond max |U_kk| (nothing else is written then). Unsigned indices."""
    _form_L(buf, n, m, oC, oA, ogp, oL)
    for r in range(n * n):
        buf[oQ + r] = buf[oL + r]
    minpiv, maxpiv = _lu(buf, oQ, n, oq, ou)
    if not minpiv > rcond * maxpiv:
        return _SINGULAR
    # v = U^-1 L^-1 P xi
    for i in range(n):
        buf[ov + i] = buf[oxi + i]
    for k in range(n):
        p = np.uint64(buf[oq + k])
        if p != k:
            tmp = buf[ov + k]
            buf[ov + k] = buf[ov + p]
            buf[ov + p] = tmp
    for i in range(_U1, n):
        s = buf[ov + i]
        oi = oQ + i * n
        for k in range(i):
            s -= buf[oi + k] * buf[ov + k]
        buf[ov + i] = s
    for r in range(n):
        i = n - _U1 - r
        s = buf[ov + i]
        oi = oQ + i * n
        for k in range(i + _U1, n):
            s -= buf[oi + k] * buf[ov + k]
        buf[ov + i] = s * buf[ou + i]
    # chi = P^T L^-T U^-T v
    for i in range(n):
        s = buf[ov + i]
        for k in range(i):
            s -= buf[oQ + k * n + i] * buf[ochi + k]
        buf[ochi + i] = s * buf[ou + i]
    for r in range(_U1, n):
        i = n - _U1 - r
        s = buf[ochi + i]
        for k in range(i + _U1, n):
            s -= buf[oQ + k * n + i] * buf[ochi + k]
        buf[ochi + i] = s
    for r in range(n):
        k = n - _U1 - r
        p = np.uint64(buf[oq + k])
        if p != k:
            tmp = buf[ochi + k]
            buf[ochi + k] = buf[ochi + p]
            buf[ochi + p] = tmp
    # mu = g' A^T chi
    for k in range(m):
        s = 0.0
        for i in range(n):
            s += buf[oA + i * m + k] * buf[ochi + i]
        buf[omu + k] = buf[ogp + k] * s
    return _SOLVED


@nb.njit(cache=True)
def _exact_factored(buf, n, m, oC, oA, ogp, oxi, oF, oD, ochi, ov, oq, ou, omu, rcond) -> int:
    """solve "exact", n > m: L = F C of rank m, v = L^+ xi = C^+ F^+ xi by QR.

    F = Q_F R_F (dA block, betas in the z block), y = Q_F^T xi (chi block),
    D^T = C^T R_F^T (Q block, n x m; L = Q_F D), D^T = Q_D R_D (betas in the v block),
    e = R_D^-T y (q block), k = R_D^-1 e (u block), mu = R_F^T k = F^T chi (z block),
    v = C^T mu = D^T k. Returns _SOLVED, or _SINGULAR where
    min |R_D,kk| <= rcond max |R_D,kk|."""
    for i in range(n):
        for k in range(m):
            buf[oF + i * m + k] = buf[oA + i * m + k] * buf[ogp + k]
    _householder(buf, oF, n, m, omu)
    for i in range(n):
        buf[ochi + i] = buf[oxi + i]
    for k in range(m):
        beta = buf[omu + k]
        s = buf[ochi + k]
        for i in range(k + 1, n):
            s += buf[oF + i * m + k] * buf[ochi + i]
        s *= beta
        buf[ochi + k] -= s
        for i in range(k + 1, n):
            buf[ochi + i] -= s * buf[oF + i * m + k]
    # D^T[j, k] = sum_{l >= k} R_F[k, l] C[l, j]
    for j in range(n):
        for k in range(m):
            s = 0.0
            for l in range(k, m):
                s += buf[oF + k * m + l] * buf[oC + l * n + j]
            buf[oD + j * m + k] = s
    _householder(buf, oD, n, m, ov)
    minpiv = math.inf
    maxpiv = 0.0
    for k in range(m):
        a = abs(buf[oD + k * m + k])
        if not a >= minpiv:
            minpiv = a
        if a > maxpiv:
            maxpiv = a
    if not minpiv > rcond * maxpiv:
        return _SINGULAR
    # e = R_D^-T y
    for k in range(m):
        s = buf[ochi + k]
        for l in range(k):
            s -= buf[oD + l * m + k] * buf[oq + l]
        buf[oq + k] = s / buf[oD + k * m + k]
    # k = R_D^-1 e
    for k in range(m - 1, -1, -1):
        s = buf[oq + k]
        for l in range(k + 1, m):
            s -= buf[oD + k * m + l] * buf[ou + l]
        buf[ou + k] = s / buf[oD + k * m + k]
    # mu = R_F^T k
    for l in range(m):
        s = 0.0
        for k in range(l + 1):
            s += buf[oF + k * m + l] * buf[ou + k]
        buf[omu + l] = s
    # v = C^T mu
    for j in range(n):
        s = 0.0
        for l in range(m):
            s += buf[oC + l * n + j] * buf[omu + l]
        buf[ov + j] = s
    return _SOLVED


@nb.njit(cache=True)
def _tikhonov(buf, n, m, oC, oA, ogp, oxi, oL, oQ, ochi, ov, oq, ou, lam, relative, have_L):
    """Q = L L^T + lambda I (Cholesky), chi = Q^-1 xi, v = L^T chi, q = Q^-1 chi,
    u = v - lambda L^T q, with lambda = lam, or lam |L|_F^2 if relative; L is formed at
    buf[oL:] unless have_L. All offsets unsigned.

    Returns (status, lambda): _SOLVED; _ZERO if relative and L = 0 (nothing solved);
    _SINGULAR if Q is not positive definite (L not finite, or lambda too small)."""
    if not have_L:
        _form_L(buf, n, m, oC, oA, ogp, oL)
    if relative:
        s2 = 0.0
        for r in range(n * n):
            s2 += buf[oL + r] * buf[oL + r]
        lam = lam * s2
        if lam == 0.0:
            return _ZERO, lam
    # Q = L L^T + lambda I, the lower triangle (all Cholesky reads)
    for i in range(n):
        oi = oL + i * n
        for j in range(i + _U1):
            oj = oL + j * n
            s = 0.0
            for k in range(n):
                s += buf[oi + k] * buf[oj + k]
            buf[oQ + i * n + j] = s
        buf[oQ + i * n + i] += lam
    if not _cholesky(buf, oQ, n):
        return _SINGULAR, lam
    _cholesky_solve(buf, oQ, n, oxi, ochi)
    for j in range(n):  # v = L^T chi
        s = 0.0
        for i in range(n):
            s += buf[oL + i * n + j] * buf[ochi + i]
        buf[ov + j] = s
    _cholesky_solve(buf, oQ, n, ochi, oq)
    for j in range(n):  # u = v - lambda L^T q
        s = 0.0
        for i in range(n):
            s += buf[oL + i * n + j] * buf[oq + i]
        buf[ou + j] = buf[ov + j] - lam * s
    return _SOLVED, lam


@nb.njit(cache=True)
def _tikhonov_gradient(
    buf,
    n,
    m,
    oC,
    oA,
    oth,
    ogp,
    oxd,
    ochi,
    ov,
    oq,
    ou,
    odC,
    odh,
    lam,
    step,
    clip_c,
    clip_h,
    damping,
) -> float:
    """The clipped C, h update from the gradient of the regularised E (docs/gradient.md):
    dE/dz = -4 t g' [lam (A^T q)(C v) - (A^T chi)(C u)],
    dE/dC = 2 g' [lam (A^T q) v^T - (A^T chi) u^T] + dE/dz x^T. Returns the sum of u * 0
    over the updates u (0, or NaN if one is NaN). Unsigned offsets."""
    bad = 0.0
    for k in range(m):
        a_chi = 0.0
        a_q = 0.0
        for i in range(n):
            a_chi += buf[oA + i * m + k] * buf[ochi + i]
            a_q += buf[oA + i * m + k] * buf[oq + i]
        okC = oC + k * n
        cv = 0.0
        cu = 0.0
        for j in range(n):
            cv += buf[okC + j] * buf[ov + j]
            cu += buf[okC + j] * buf[ou + j]
        g = buf[ogp + k]
        dz = -4.0 * buf[oth + k] * g * (lam * a_q * cv - a_chi * cu)
        u = _clip(step * dz, clip_h)
        buf[odh + k] = u
        bad += u * 0.0
        da = 2.0 * g * lam * a_q
        dc = 2.0 * g * a_chi
        odCk = odC + k * n
        for j in range(n):
            grad = da * buf[ov + j] - dc * buf[ou + j] + dz * buf[oxd + j]
            u = _clip(step * grad - damping * buf[okC + j], clip_c)
            buf[odCk + j] = u
            bad += u * 0.0
    return bad


@nb.njit(cache=True)
def _all_finite(x) -> bool:
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return False
    return True


@nb.njit(cache=True, inline="always")
def _offsets(n, m, avg, d):
    """Offsets of the blocks in buf, as :func:`layout` lays them out (flat indexing
    avoids the cost of creating array views in the hot loop)."""
    oC = 0
    oh = oC + m * n
    oA = oh + m
    ob = oA + n * m
    oxraw = ob + n
    oxin = oxraw + avg * n
    oys = oxin + d * n
    oy = oys + d * m
    ost = oy + m
    oz = ost + STATS_SIZE
    return oC, oh, oA, ob, oxraw, oxin, oys, oy, ost, oz


@nb.njit(cache=True)
def _learn(buf, ist, par, x_new) -> None:
    """One learning step (eq. 9 for C, h; delta rule for A, b) from the delayed pair.

    The hot loops index with unsigned integers (u-prefixed offsets): numba then emits no
    negative-index wraparound, and LLVM can vectorise. The n > m solve takes signed ones."""
    n = ist[I_N]
    m = ist[I_M]
    d = ist[I_DELAY]
    oC, oh, oA, ob, oxraw, oxin, oys, oy, ost, o = _offsets(n, m, ist[I_AVG], d)
    # scratch blocks, in the order of layout()
    oth = o + m
    ogp = oth + m
    oxi = ogp + m
    oL = oxi + n
    oQ = oL + n * n
    ochi = oQ + n * n
    ov = ochi + n
    oq = ov + n
    ou = oq + n
    odC = ou + n
    odh = odC + m * n
    odA = odh + m
    odb = odA + n * m
    slot = (ist[I_T] - d) % d
    oxd = oxin + slot * n
    oyd = oys + slot * m
    # unsigned copies of the offsets for the hot loops
    U = np.uint64
    un, um = U(n), U(m)
    uC, uh, uA, ub, uy, uz = U(oC), U(oh), U(oA), U(ob), U(oy), U(o)
    uth, ugp, uxi, uL, uQ = U(oth), U(ogp), U(oxi), U(oL), U(oQ)
    uchi, uv, uq, uu = U(ochi), U(ov), U(oq), U(ou)
    udC, udh, udA, udb = U(odC), U(odh), U(odA), U(odb)
    uxd, uyd = U(oxd), U(oyd)

    # t = tanh(z), z = C x_d + h, g' = 1 - t^2 (z itself is not needed: its block holds
    # mu). With d = 1 in learn-act order, t is the last output y: the previous step
    # computed tanh(C x_d + h) with these very C, h and the same arithmetic (nothing
    # else changes C, h between steps; "order" is fixed), so it is reused bit for bit.
    if d == 1 and par[P_ORDER] == 0.0:
        for k in range(um):
            tk = buf[uy + k]
            buf[uth + k] = tk
            buf[ugp + k] = 1.0 - tk * tk
    else:
        for k in range(um):
            s = buf[uh + k]
            ok = uC + k * un
            for j in range(un):
                s += buf[ok + j] * buf[uxd + j]
            tk = math.tanh(s)
            buf[uth + k] = tk
            buf[ugp + k] = 1.0 - tk * tk
    # xi = x_t - A y_d - b
    use_bias = ist[I_BIAS] != 0
    for i in range(un):
        s = x_new[i]
        oi = uA + i * um
        for k in range(um):
            s -= buf[oi + k] * buf[uyd + k]
        if use_bias:
            s -= buf[ub + i]
        buf[uxi + i] = s

    # v: the exact pseudo-inverse solution, or regularised (lam > 0)
    exact_mode = par[P_SOLVE] == 0.0
    lam = 0.0
    status = _SINGULAR
    if exact_mode:
        rcond = par[P_RCOND]
        if n <= m:
            status = _exact_square(
                buf, un, um, uC, uA, ugp, uxi, uL, uQ, uchi, uv, uq, uu, uz, rcond
            )
        else:
            status = _exact_factored(
                buf, n, m, oC, oA, ogp, oxi, odA, oQ, ochi, ov, oq, ou, o, rcond
            )
    regularized = status != _SOLVED
    ok = True
    if regularized:
        have_L = exact_mode and n <= m  # _exact_square left L in its block
        status, lam = _tikhonov(
            buf,
            un,
            um,
            uC,
            uA,
            ugp,
            uxi,
            uL,
            uQ,
            uchi,
            uv,
            uq,
            uu,
            par[P_REG],
            exact_mode,
            have_L,
        )
        if status == _ZERO:  # L = 0: v = 0, E = 0, no C, h gradient (L^+ = 0)
            regularized = False
            for j in range(un):
                buf[uv + j] = 0.0
            for k in range(um):
                buf[uz + k] = 0.0
        ok = status != _SINGULAR
    # Every update is computed and clipped first, and applied only if all are finite:
    # the parameter dynamics never produces NaN/Inf. ``bad`` collects u * 0, which is 0
    # for a finite u and NaN otherwise (a clipped value is finite unless it is NaN).
    bad = 0.0
    E = math.nan
    if ok:
        E = 0.0
        for j in range(un):
            E += buf[uv + j] * buf[uv + j]
        scaling = par[P_SCALING]
        if scaling == 1.0:
            fac = 1.0 / (E + par[P_OFFSET])
        elif scaling == 2.0:
            fac = 0.5 / math.sqrt(E + par[P_OFFSET])
        else:
            fac = 1.0
        step = -par[P_EPS_C] * fac
        clip_c = par[P_CLIP_C]
        clip_h = par[P_CLIP_H]
        damping = par[P_DAMPING]
        if not regularized:
            # dE/dC = -2 mu v^T + dz x^T, dz = 4 t mu (C v), mu = g' A^T chi
            for k in range(um):
                okC = uC + k * un
                cv = 0.0
                for j in range(un):
                    cv += buf[okC + j] * buf[uv + j]
                mu = buf[uz + k]
                dz = 4.0 * buf[uth + k] * mu * cv
                u = _clip(step * dz, clip_h)
                buf[udh + k] = u
                bad += u * 0.0
                dc = 2.0 * mu
                odCk = udC + k * un
                for j in range(un):
                    grad = dz * buf[uxd + j] - dc * buf[uv + j]
                    u = _clip(step * grad - damping * buf[okC + j], clip_c)
                    buf[odCk + j] = u
                    bad += u * 0.0
        else:
            bad += _tikhonov_gradient(
                buf,
                un,
                um,
                uC,
                uA,
                uth,
                ugp,
                uxd,
                uchi,
                uv,
                uq,
                uu,
                udC,
                udh,
                lam,
                step,
                clip_c,
                clip_h,
                damping,
            )
    # delta rule for the model: A += eps_a xi y_d^T, b += eps_a xi
    eps_a = par[P_EPS_A]
    clip_a = par[P_CLIP_A]
    xi2 = 0.0
    for i in range(un):
        exi = eps_a * buf[uxi + i]
        oi = udA + i * um
        for k in range(um):
            u = _clip(exi * buf[uyd + k], clip_a)
            buf[oi + k] = u
            bad += u * 0.0
        u = _clip(exi, clip_a) if use_bias else 0.0
        buf[udb + i] = u
        bad += u * 0.0
        xi2 += buf[uxi + i] * buf[uxi + i]
    buf[ost + S_E] = E
    buf[ost + S_XI] = math.sqrt(xi2)
    buf[ost + S_V] = math.sqrt(E)
    if ok and bad == 0.0:
        for r in range(um * un + um):  # C, h and dC, dh are adjacent
            buf[uC + r] += buf[udC + r]
        for r in range(un * um + un):  # A, b and dA, db are adjacent
            buf[uA + r] += buf[udA + r]
        ist[I_LEARNED] += 1
        buf[ost + S_UPDATE_OK] = (
            UPDATE_REGULARIZED if regularized and exact_mode else UPDATE_APPLIED
        )
    else:
        ist[I_REJECTED] += 1
        buf[ost + S_UPDATE_OK] = UPDATE_REJECTED


@nb.njit(cache=True, inline="always")
def _mean_into(buf, ist, oout) -> None:
    """buf[oout:] = mean of the last min(t + 1, s4avg) raw sensor vectors."""
    n = ist[I_N]
    avg = ist[I_AVG]
    oxraw = _offsets(n, ist[I_M], avg, ist[I_DELAY])[4]
    count = min(ist[I_T] + 1, avg)
    un = np.uint64(n)
    uout = np.uint64(oout)
    if count == 1:  # s4avg = 1 (or the first step): the raw vector itself
        orow = np.uint64(oxraw + (ist[I_T] % avg) * n)
        for j in range(un):
            buf[uout + j] = buf[orow + j]
        return
    ux = np.uint64(oxraw)
    for j in range(un):
        s = 0.0
        for r in range(np.uint64(count)):
            s += buf[ux + r * un + j]
        buf[uout + j] = s / count


@nb.njit(cache=True, inline="always")
def _act(buf, ist, x_new, oin, oring) -> None:
    """Push x_t into the raw ring; xbar_t -> buf[oin:]; y_t = tanh(C xbar_t + h) into
    the y block, and into buf[oring:] if oring >= 0."""
    n = ist[I_N]
    m = ist[I_M]
    avg = ist[I_AVG]
    oC, oh, oA, ob, oxraw, oxin, oys, oy, ost, o = _offsets(n, m, avg, ist[I_DELAY])
    un, um = np.uint64(n), np.uint64(m)
    orow = np.uint64(oxraw + (ist[I_T] % avg) * n)
    for j in range(un):
        buf[orow + j] = x_new[j]
    _mean_into(buf, ist, oin)
    uin, uC, uh, uy = np.uint64(oin), np.uint64(oC), np.uint64(oh), np.uint64(oy)
    ring = oring >= 0
    uring = np.uint64(max(oring, 0))
    for k in range(um):
        s = buf[uh + k]
        ok = uC + k * un
        for j in range(un):
            s += buf[ok + j] * buf[uin + j]
        yk = math.tanh(s)
        buf[uy + k] = yk
        if ring:
            buf[uring + k] = yk


@nb.njit(cache=True)
def _control(buf, ist, x_new) -> None:
    """Push x_t, form the controller input (mean of the last s4avg), output y_t."""
    n = ist[I_N]
    m = ist[I_M]
    d = ist[I_DELAY]
    t_now = ist[I_T]
    oxin, oys = _offsets(n, m, ist[I_AVG], d)[5:7]
    _act(buf, ist, x_new, oxin + (t_now % d) * n, oys + (t_now % d) * m)
    ist[I_T] = t_now + 1


@nb.njit(cache=True)
def step_one(buf, ist, par, x, y_out, learn) -> int:
    """One controller step: check x; then, by the order setting, learn (if asked and
    the history and learn_after allow) and output y, in either order."""
    n = ist[I_N]
    m = ist[I_M]
    d = ist[I_DELAY]
    offs = _offsets(n, m, ist[I_AVG], d)
    oy = offs[7]
    if not _all_finite(x):
        if ist[I_SKIP_NONFINITE] != 0:
            ist[I_SKIPPED] += 1
            for k in range(m):
                y_out[k] = buf[oy + k]
            return SKIPPED_INPUT
        return NONFINITE_INPUT
    t_now = ist[I_T]
    do_learn = learn and t_now >= d and t_now >= par[P_LEARN_AFTER]
    if par[P_ORDER] == 0.0:  # learn-act: y_t from the parameters updated with x_t
        if do_learn:
            _learn(buf, ist, par, x)
        _control(buf, ist, x)
    else:  # act-learn: y_t from the parameters before this step's update
        oxi = offs[9] + 3 * m  # the xi scratch holds xbar_t until the update
        _act(buf, ist, x, oxi, -1)
        if do_learn:
            _learn(buf, ist, par, x)  # reads the delayed pair, still in the rings
        slot = t_now % d
        oxs = offs[5] + slot * n
        oys = offs[6] + slot * m
        _mean_into(buf, ist, oxs)
        for k in range(m):
            buf[oys + k] = buf[oy + k]
        ist[I_T] = t_now + 1
    for k in range(m):
        y_out[k] = buf[oy + k]
    return OK
