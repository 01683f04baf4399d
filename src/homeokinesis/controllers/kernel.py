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

Speed (at n = m = 5 about 0.45 us a member step in a batch on the 2-core machine: a
few hundred flops, mostly waiting on the LU and the triangular solves, tanh, and
~0.05 us of the batch loop's array views):

- the kernel works on the arrays' data pointers (:func:`_data`) with unsigned offsets
  and numpy's error model, so nothing is reference counted (an atomic increment and
  decrement per array and call otherwise), index-checked (no negative-index
  wraparound) or branches to an exception (no division here can see a zero divisor:
  each is guarded or has a positive divisor);
- the step is compiled twice from the same source (a literal ``small`` argument): for
  size where max(n, m) <= SMALL (no vectorised or unrolled loops: at these sizes their
  set-up, remainders and code size cost more than they save) and for speed; the
  helpers are inlined into each (LLVM's alwaysinline, :data:`_hot`); the rarely taken
  paths are separate functions;
- the arithmetic is that of the plain loops, bit for bit, only evaluated in another
  order across independent quantities: the model update while the LU's latency is
  pending, the row permutation by gathers, the forward substitutions column by column,
  L two rows at a time, clipping branch-free.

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
from numba import literally
from numba.core import types
from numba.extending import intrinsic, overload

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


# sizes (max(n, m)) up to this run the step compiled for size, larger ones the one
# compiled for speed (vectorised loops)
SMALL = 7

_U0 = np.uint64(0)
_U1 = np.uint64(1)
_U_STATS = np.uint64(STATS_SIZE)
_U_S_E, _U_S_XI, _U_S_V, _U_S_OK = (np.uint64(i) for i in (S_E, S_XI, S_V, S_UPDATE_OK))

_JIT = {"cache": True, "error_model": "numpy", "boundscheck": False}


@intrinsic
def _data(typingctx, arr):
    """The data pointer of a contiguous array, indexed like the array (ptr[i]).

    Numba does no reference counting of a pointer and no index checks. The caller's
    arrays stay alive for the whole call. Only for arrays that are contiguous (see
    :func:`_if_strided`)."""
    if not isinstance(arr, types.Array):
        return None
    sig = types.CPointer(arr.dtype)(arr)

    def codegen(context, builder, signature, args):
        return context.make_array(signature.args[0])(context, builder, args[0]).data

    return sig, codegen


def _attributes(*names):
    """An intrinsic ``f(small)`` that gives the LLVM function it is called in the
    attributes ``names``, and "optsize" where the literal ``small`` is True."""

    @intrinsic
    def attributes(typingctx, small):
        if not isinstance(small, types.BooleanLiteral):
            return None

        def codegen(context, builder, signature, args):
            for name in names:
                builder.function.attributes.add(name)
            if signature.args[0].literal_value:
                builder.function.attributes.add("optsize")
            return context.get_dummy_value()

        return types.none(small), codegen

    return attributes


# a helper, inlined into its caller (compiled like it, for size or for speed)
_hot = _attributes("alwaysinline")
# the step of one size class; never inlined, so that it keeps its own attributes
_entry = _attributes("noinline")
# a rarely taken path: a call of its own, compiled for speed
_cold = _attributes("noinline")


@nb.njit(**_JIT)
def _clip(v: float, c: float) -> float:
    """v clipped to [-c, c] (NaN stays NaN), as two selects: no branch to mispredict."""
    _hot(False)
    w = c if v > c else v
    return -c if w < -c else w


@nb.njit(**_JIT)
def _lu(buf, o, n, operm, orecip, small):
    """In-place LU with partial pivoting of the n x n matrix at buf[o:] (P M = L U, unit
    lower L below the diagonal, U on and above); the row permutation at buf[operm:]
    (as floats: row i of P M is row perm[i] of M), 1 / U_kk at buf[orecip:]. Returns
    (min |U_kk|, max |U_kk|); the minimum is NaN if M is not finite. The first largest
    |entry| is the pivot, as in the reference (rule._lu_pivots). Unsigned indices."""
    literally(small)
    _hot(small)
    minpiv = math.inf
    maxpiv = 0.0
    for k in range(n):
        buf[operm + k] = k
    for k in range(n):
        ok = o + k * n
        p = k
        best = abs(buf[ok + k])
        for i in range(k + _U1, n):
            a = abs(buf[o + i * n + k])
            if a > best:
                best = a
                p = i
        tmp = buf[operm + k]
        buf[operm + k] = buf[operm + p]
        buf[operm + p] = tmp
        # rows k and p swapped unconditionally (a no-op for p = k): no data-dependent
        # branch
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


@nb.njit(**_JIT)
def _form_L(buf, n, m, oC, oA, ogp, oL, oL2, small) -> None:
    """L = A diag(g') C (n x n) at buf[oL:], row by row, and a copy at buf[oL2:] (oL2 =
    oL for none). The first term initialises each row (no zeroing pass: 0 + a c, as a
    zeroed row would give) and the last writes both copies. Unsigned indices."""
    literally(small)
    _hot(small)
    last = m - _U1
    i = _U0
    if small:  # two rows at a time: each C entry loaded once for both
        while i + _U1 < n:
            oi = oL + i * n
            oi2 = oL2 + i * n
            oAi = oA + i * m
            a = buf[oAi] * buf[ogp]
            b = buf[oAi + m] * buf[ogp]
            if last == _U0:
                for j in range(n):
                    c = buf[oC + j]
                    s = 0.0 + a * c
                    t = 0.0 + b * c
                    buf[oi + j] = s
                    buf[oi + n + j] = t
                    buf[oi2 + j] = s
                    buf[oi2 + n + j] = t
                i += _U1 + _U1
                continue
            for j in range(n):
                c = buf[oC + j]
                buf[oi + j] = 0.0 + a * c
                buf[oi + n + j] = 0.0 + b * c
            for k in range(_U1, last):
                a = buf[oAi + k] * buf[ogp + k]
                b = buf[oAi + m + k] * buf[ogp + k]
                ok = oC + k * n
                for j in range(n):
                    c = buf[ok + j]
                    buf[oi + j] += a * c
                    buf[oi + n + j] += b * c
            a = buf[oAi + last] * buf[ogp + last]
            b = buf[oAi + m + last] * buf[ogp + last]
            ok = oC + last * n
            for j in range(n):
                c = buf[ok + j]
                s = buf[oi + j] + a * c
                t = buf[oi + n + j] + b * c
                buf[oi + j] = s
                buf[oi + n + j] = t
                buf[oi2 + j] = s
                buf[oi2 + n + j] = t
            i += _U1 + _U1
    start = i
    for i in range(start, n):
        oi = oL + i * n
        oi2 = oL2 + i * n
        oAi = oA + i * m
        a = buf[oAi] * buf[ogp]
        if last == _U0:
            for j in range(n):
                s = 0.0 + a * buf[oC + j]
                buf[oi + j] = s
                buf[oi2 + j] = s
            continue
        for j in range(n):
            buf[oi + j] = 0.0 + a * buf[oC + j]
        for k in range(_U1, last):
            a = buf[oAi + k] * buf[ogp + k]
            ok = oC + k * n
            for j in range(n):
                buf[oi + j] += a * buf[ok + j]
        a = buf[oAi + last] * buf[ogp + last]
        ok = oC + last * n
        for j in range(n):
            s = buf[oi + j] + a * buf[ok + j]
            buf[oi + j] = s
            buf[oi2 + j] = s


@nb.njit(**_JIT)
def _cholesky(buf, oQ, n) -> bool:
    """In-place lower Cholesky factor R of the SPD n x n matrix at buf[oQ:]; False if
    it is not positive definite (or not finite). Unsigned indices."""
    _hot(False)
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


@nb.njit(**_JIT)
def _cholesky_solve(buf, oQ, n, orhs, oout) -> None:
    """buf[oout:] = Q^-1 buf[orhs:], with Q = R R^T factored at buf[oQ:] (unsigned)."""
    _hot(False)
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


@nb.njit(**_JIT)
def _householder(buf, o, r, c, obeta) -> None:
    """In-place Householder QR of the r x c (r >= c) row-major matrix at buf[o:].

    R on and above the diagonal (R_kk = -sign(M_kk) |column|, LAPACK's convention), the
    reflectors H_k = I - beta_k w w^T, w = (1, buf[below the diagonal]), below it;
    beta_k at buf[obeta + k] (0 for a zero column)."""
    _cold(False)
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


@nb.njit(**_JIT)
def _solve_square(buf, n, m, oA, ogp, oxi, ow, oQ, ochi, ov, oq, ou, omu, small) -> None:
    """solve "exact", n <= m, from the LU of L (see :func:`_learn`):
    v = L^-1 xi, chi = L^-T v (buf[ow:], the L block, free then, holds P chi), and
    mu = g' A^T chi (into the z block). Unsigned indices."""
    literally(small)
    _hot(small)
    # v = U^-1 L^-1 P xi
    for i in range(n):
        buf[ov + i] = buf[oxi + np.uint64(buf[oq + i])]
    if small:
        # column by column: the terms of each row in the same order as row by row,
        # and the next v_k, in a register, waits for one term only (latency is what
        # counts at small n; at larger n the rows' contiguous reads are faster)
        vk = buf[ov]
        for k in range(n - _U1):
            k1 = k + _U1
            nxt = buf[ov + k1] - buf[oQ + k1 * n + k] * vk
            buf[ov + k1] = nxt
            for i in range(k1 + _U1, n):
                buf[ov + i] -= buf[oQ + i * n + k] * vk
            vk = nxt
    else:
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
    if small:  # column by column, as above
        for i in range(n):
            buf[ow + i] = buf[ov + i]
        sk = buf[ow]
        for k in range(n):
            wk = sk * buf[ou + k]
            buf[ow + k] = wk
            ok = oQ + k * n
            k1 = k + _U1
            if k1 < n:
                sk = buf[ow + k1] - buf[ok + k1] * wk
                buf[ow + k1] = sk
                for i in range(k1 + _U1, n):
                    buf[ow + i] -= buf[ok + i] * wk
    else:
        for i in range(n):
            s = buf[ov + i]
            for k in range(i):
                s -= buf[oQ + k * n + i] * buf[ow + k]
            buf[ow + i] = s * buf[ou + i]
    for r in range(_U1, n):
        i = n - _U1 - r
        s = buf[ow + i]
        for k in range(i + _U1, n):
            s -= buf[oQ + k * n + i] * buf[ow + k]
        buf[ow + i] = s
    for i in range(n):
        buf[ochi + np.uint64(buf[oq + i])] = buf[ow + i]
    # mu = g' A^T chi
    for k in range(m):
        s = 0.0
        for i in range(n):
            s += buf[oA + i * m + k] * buf[ochi + i]
        buf[omu + k] = buf[ogp + k] * s


@nb.njit(**_JIT)
def _exact_factored(buf, n, m, oC, oA, ogp, oxi, oF, oD, ochi, ov, oq, ou, omu, rcond) -> int:
    """solve "exact", n > m: L = F C of rank m, v = L^+ xi = C^+ F^+ xi by QR.

    F = Q_F R_F (dA block, betas in the z block), y = Q_F^T xi (chi block),
    D^T = C^T R_F^T (Q block, n x m; L = Q_F D), D^T = Q_D R_D (betas in the v block),
    e = R_D^-T y (q block), k = R_D^-1 e (u block), mu = R_F^T k = F^T chi (z block),
    v = C^T mu = D^T k. Returns _SOLVED, or _SINGULAR where
    min |R_D,kk| <= rcond max |R_D,kk|. Signed indices."""
    _cold(False)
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


@nb.njit(**_JIT)
def _tikhonov(buf, n, m, oC, oA, ogp, oxi, oL, oQ, ochi, ov, oq, ou, lam, relative, have_L):
    """Q = L L^T + lambda I (Cholesky), chi = Q^-1 xi, v = L^T chi, q = Q^-1 chi,
    u = v - lambda L^T q, with lambda = lam, or lam |L|_F^2 if relative; L is formed at
    buf[oL:] unless have_L. All offsets unsigned.

    Returns (status, lambda): _SOLVED; _ZERO if relative and L = 0 (nothing solved);
    _SINGULAR if Q is not positive definite (L not finite, or lambda too small)."""
    _cold(False)
    if not have_L:
        _form_L(buf, n, m, oC, oA, ogp, oL, oL, False)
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


@nb.njit(**_JIT)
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
) -> bool:
    """The clipped C, h update from the gradient of the regularised E (docs/gradient.md):
    dE/dz = -4 t g' [lam (A^T q)(C v) - (A^T chi)(C u)],
    dE/dC = 2 g' [lam (A^T q) v^T - (A^T chi) u^T] + dE/dz x^T. Returns whether an
    update is not finite. Unsigned offsets."""
    _cold(False)
    bad = False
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
        bad |= not math.isfinite(u)
        da = 2.0 * g * lam * a_q
        dc = 2.0 * g * a_chi
        odCk = odC + k * n
        for j in range(n):
            grad = da * buf[ov + j] - dc * buf[ou + j] + dz * buf[oxd + j]
            u = _clip(step * grad - damping * buf[okC + j], clip_c)
            buf[odCk + j] = u
            bad |= not math.isfinite(u)
    return bad


@nb.njit(**_JIT)
def _add_into(buf, odst, osrc, count) -> None:
    """buf[odst:odst + count] += buf[osrc:osrc + count], compiled for speed (vectorised)
    also where inlined into the step compiled for size."""
    _hot(False)
    for r in range(count):
        buf[odst + r] += buf[osrc + r]


@nb.njit(**_JIT)
def _offsets(n, m, avg, d):
    """Unsigned offsets of the state blocks in buf, as :func:`layout` lays them out, from
    unsigned n, m, s4avg, s4delay (flat indexing: no array views)."""
    _hot(False)
    oC = _U0
    oh = oC + m * n
    oA = oh + m
    ob = oA + n * m
    oxraw = ob + n
    oxin = oxraw + avg * n
    oys = oxin + d * n
    oy = oys + d * m
    ost = oy + m
    oz = ost + _U_STATS
    return oC, oh, oA, ob, oxraw, oxin, oys, oy, ost, oz


@nb.njit(inline="always", **_JIT)
def _learn(buf, ist, par, x_new, n, m, oC, oh, oA, ob, ost, o, oy, oxd, oyd, reuse_y, small):
    """One learning step (eq. 9 for C, h; delta rule for A, b) from the delayed pair
    (x_d, y_d) at buf[oxd:], buf[oyd:] and x_new. All sizes and offsets unsigned.

    reuse_y: t = tanh(C x_d + h) is the last output y (s4delay = 1, learn-act order):
    the previous step computed it with these very C, h and the same arithmetic (nothing
    else changes C, h between steps; "order" is fixed), so it is reused bit for bit.

    Inlined by numba into :func:`_step` (its one caller, whose literal ``small`` it
    passes on): one library less to compile and to optimise again where linked."""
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

    # t = tanh(z), z = C x_d + h, g' = 1 - t^2 (z itself is not needed: its block
    # holds mu)
    if reuse_y:
        for k in range(m):
            tk = buf[oy + k]
            buf[oth + k] = tk
            buf[ogp + k] = 1.0 - tk * tk
    else:
        for k in range(m):
            s = buf[oh + k]
            ok = oC + k * n
            for j in range(n):
                s += buf[ok + j] * buf[oxd + j]
            tk = math.tanh(s)
            buf[oth + k] = tk
            buf[ogp + k] = 1.0 - tk * tk
    # xi = x_t - A y_d - b
    use_bias = ist[I_BIAS] != 0
    for i in range(n):
        s = x_new[i]
        oi = oA + i * m
        for k in range(m):
            s -= buf[oi + k] * buf[oyd + k]
        if use_bias:
            s -= buf[ob + i]
        buf[oxi + i] = s

    # v: the exact pseudo-inverse solution, or regularised (lam > 0)
    exact_mode = par[P_SOLVE] == 0.0
    lam = 0.0
    status = _SINGULAR
    if exact_mode:
        rcond = par[P_RCOND]
        if n <= m:
            # L = A G C (n x n, invertible) into the Q block and, for the regularised
            # fallback, the L block; its LU in the Q block (permutation in q,
            # 1 / U_kk in u); singular where min |U_kk| <= rcond max |U_kk|
            _form_L(buf, n, m, oC, oA, ogp, oQ, oL, small)
            minpiv, maxpiv = _lu(buf, oQ, n, oq, ou, small)
            status = _SOLVED if minpiv > rcond * maxpiv else _SINGULAR
        else:
            status = _exact_factored(
                buf,
                np.int64(n),
                np.int64(m),
                np.int64(oC),
                np.int64(oA),
                np.int64(ogp),
                np.int64(oxi),
                np.int64(odA),
                np.int64(oQ),
                np.int64(ochi),
                np.int64(ov),
                np.int64(oq),
                np.int64(ou),
                np.int64(o),
                rcond,
            )
    # the delta rule for the model, A += eps_a xi y_d^T, b += eps_a xi, first: it does
    # not depend on the solve and fills the wait on the LU
    bad = False  # an update is not finite (then nothing is applied)
    eps_a = par[P_EPS_A]
    clip_a = par[P_CLIP_A]
    xi2 = 0.0
    for i in range(n):
        exi = eps_a * buf[oxi + i]
        oi = odA + i * m
        for k in range(m):
            u = _clip(exi * buf[oyd + k], clip_a)
            buf[oi + k] = u
            bad |= not math.isfinite(u)
        u = _clip(exi, clip_a) if use_bias else 0.0
        buf[odb + i] = u
        bad |= not math.isfinite(u)
        xi2 += buf[oxi + i] * buf[oxi + i]
    if status == _SOLVED and n <= m:
        _solve_square(buf, n, m, oA, ogp, oxi, oL, oQ, ochi, ov, oq, ou, o, small)
    regularized = status != _SOLVED
    ok = True
    if regularized:
        have_L = exact_mode and n <= m  # L is in its block
        status, lam = _tikhonov(
            buf, n, m, oC, oA, ogp, oxi, oL, oQ, ochi, ov, oq, ou, par[P_REG], exact_mode, have_L
        )
        if status == _ZERO:  # L = 0: v = 0, E = 0, no C, h gradient (L^+ = 0)
            regularized = False
            for j in range(n):
                buf[ov + j] = 0.0
            for k in range(m):
                buf[o + k] = 0.0
        ok = status != _SINGULAR
    # Every update is computed and clipped first, and applied only if all are finite:
    # the parameter dynamics never produces NaN/Inf (a clipped value is finite unless
    # it is NaN, or the clip is infinite).
    E = math.nan
    if ok:
        E = 0.0
        for j in range(n):
            E += buf[ov + j] * buf[ov + j]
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
            for k in range(m):
                okC = oC + k * n
                cv = 0.0
                for j in range(n):
                    cv += buf[okC + j] * buf[ov + j]
                mu = buf[o + k]
                dz = 4.0 * buf[oth + k] * mu * cv
                u = _clip(step * dz, clip_h)
                buf[odh + k] = u
                bad |= not math.isfinite(u)
                dc = 2.0 * mu
                odCk = odC + k * n
                for j in range(n):
                    grad = dz * buf[oxd + j] - dc * buf[ov + j]
                    u = _clip(step * grad - damping * buf[okC + j], clip_c)
                    buf[odCk + j] = u
                    bad |= not math.isfinite(u)
        else:
            bad |= _tikhonov_gradient(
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
            )
    buf[ost + _U_S_E] = E
    buf[ost + _U_S_XI] = math.sqrt(xi2)
    buf[ost + _U_S_V] = math.sqrt(E)
    if ok and not bad:
        _add_into(buf, oC, odC, m * n + m)  # C, h and dC, dh are adjacent
        _add_into(buf, oA, odA, n * m + n)  # A, b and dA, db are adjacent
        ist[I_LEARNED] += 1
        buf[ost + _U_S_OK] = UPDATE_REGULARIZED if regularized and exact_mode else UPDATE_APPLIED
    else:
        ist[I_REJECTED] += 1
        buf[ost + _U_S_OK] = UPDATE_REJECTED


@nb.njit(**_JIT)
def _mean_into(buf, n, oxraw, avg, t, oout, small) -> None:
    """buf[oout:] = mean of the last min(t + 1, s4avg) raw sensor vectors (unsigned)."""
    literally(small)
    _hot(small)
    count = min(t + _U1, avg)
    if count == _U1:  # s4avg = 1 or the first step: the raw vector itself, in slot 0
        for j in range(n):
            buf[oout + j] = buf[oxraw + j]
        return
    for j in range(n):
        s = 0.0
        for r in range(count):
            s += buf[oxraw + r * n + j]
        buf[oout + j] = s / count


@nb.njit(**_JIT)
def _act(buf, x_new, n, m, oC, oh, oy, oxraw, avg, t, oin, oring, ring, small) -> None:
    """Push x_t into the raw ring; xbar_t -> buf[oin:]; y_t = tanh(C xbar_t + h) into
    the y block, and into buf[oring:] if ring (unsigned sizes and offsets)."""
    literally(small)
    _hot(small)
    orow = oxraw + (t % avg if avg != _U1 else _U0) * n
    for j in range(n):
        buf[orow + j] = x_new[j]
    _mean_into(buf, n, oxraw, avg, t, oin, small)
    for k in range(m):
        s = buf[oh + k]
        ok = oC + k * n
        for j in range(n):
            s += buf[ok + j] * buf[oin + j]
        yk = math.tanh(s)
        buf[oy + k] = yk
        if ring:
            buf[oring + k] = yk


@nb.njit(**_JIT)
def _step(buf, ist, par, x, y_out, nx, learn, small) -> int:
    """:func:`step_one` on the arrays' data pointers (nx: the length of x), compiled for
    size (small) or for speed."""
    literally(small)
    _entry(small)
    U = np.uint64
    n = U(ist[I_N])
    m = U(ist[I_M])
    avg = U(ist[I_AVG])
    d = U(ist[I_DELAY])
    oC, oh, oA, ob, oxraw, oxin, oys, oy, ost, oz = _offsets(n, m, avg, d)
    for i in range(nx):
        if not math.isfinite(x[i]):
            if ist[I_SKIP_NONFINITE] != 0:
                ist[I_SKIPPED] += 1
                for k in range(m):
                    y_out[k] = buf[oy + k]
                return SKIPPED_INPUT
            return NONFINITE_INPUT
    t_now = ist[I_T]
    t = U(t_now)
    # the ring slot of step t: x_t, y_t go there, and the pair (x_{t-d}, y_{t-d}) that
    # the update reads is there ((t - d) mod d = t mod d)
    slot = t % d if d != _U1 else _U0
    oxs = oxin + slot * n
    oyr = oys + slot * m
    learn_act = par[P_ORDER] == 0.0
    do_learn = learn and t_now >= ist[I_DELAY] and t_now >= par[P_LEARN_AFTER]
    if not learn_act:  # act-learn: y_t from the parameters before this step's update
        # the xi scratch holds xbar_t until the update; the rings are written after it
        _act(buf, x, n, m, oC, oh, oy, oxraw, avg, t, oz + U(3) * m, oy, learn_act, small)
    if do_learn:
        reuse_y = learn_act and d == _U1
        _learn(buf, ist, par, x, n, m, oC, oh, oA, ob, ost, oz, oy, oxs, oyr, reuse_y, small)
    if learn_act:  # learn-act: y_t from the parameters updated with x_t
        _act(buf, x, n, m, oC, oh, oy, oxraw, avg, t, oxs, oyr, learn_act, small)
    else:
        _mean_into(buf, n, oxraw, avg, t, oxs, small)
        for k in range(m):
            buf[oyr + k] = buf[oy + k]
    ist[I_T] = t_now + 1
    for k in range(m):
        y_out[k] = buf[oy + k]
    return OK


@nb.njit(**_JIT)
def _step_strided(buf, ist, par, x, y_out, learn) -> int:
    """:func:`step_one` for arrays that are not all C-contiguous (a strided x or out,
    say): on contiguous copies, written back."""
    _cold(False)
    bc = np.ascontiguousarray(buf)
    ic = np.ascontiguousarray(ist)
    xc = np.ascontiguousarray(x)
    yc = np.ascontiguousarray(y_out)
    pc = np.ascontiguousarray(par)
    small = ist[I_N] <= SMALL and ist[I_M] <= SMALL
    b, i, p, xp, yp = _data(bc), _data(ic), _data(pc), _data(xc), _data(yc)
    if small:
        status = _step(b, i, p, xp, yp, x.shape[0], learn, True)
    else:
        status = _step(b, i, p, xp, yp, x.shape[0], learn, False)
    buf[:] = bc
    ist[:] = ic
    y_out[:] = yc
    return status


def _if_strided(buf, ist, par, x, y_out, learn):
    """:func:`_step_strided` if an array is not C-contiguous by its type, else -1."""


@overload(_if_strided)
def _if_strided_impl(buf, ist, par, x, y_out, learn):
    if all(isinstance(a, types.Array) and a.layout == "C" for a in (buf, ist, par, x, y_out)):
        # compiled for C-contiguous arrays, step_one needs no copies, and this branch
        # (with all of _step_strided) is not compiled in
        return lambda buf, ist, par, x, y_out, learn: -1
    return lambda buf, ist, par, x, y_out, learn: _step_strided(buf, ist, par, x, y_out, learn)


@nb.njit(**_JIT)
def step_one(buf, ist, par, x, y_out, learn) -> int:
    """One controller step: check x; then, by the order setting, learn (if asked and
    the history and learn_after allow) and output y, in either order."""
    status = _if_strided(buf, ist, par, x, y_out, learn)
    if status >= 0:
        return status
    b = _data(buf)
    i = _data(ist)
    p = _data(par)
    xp = _data(x)
    yp = _data(y_out)
    if i[I_N] <= SMALL and i[I_M] <= SMALL:
        return _step(b, i, p, xp, yp, x.shape[0], learn, True)
    return _step(b, i, p, xp, yp, x.shape[0], learn, False)


@nb.njit(**_JIT)
def wired_step(src, divisor, noise, x, x_noisy, buf, ist, par, y, dst, gain, learn) -> int:
    """The fused step of this rule (controllers/fused.py): x = src / divisor, x_noisy =
    x + noise, one step_one into y, dst = y * gain (not on a rejected input).

    Defined here, beside step_one, and not built by fused.fused_step: numba caches only
    module-level functions, and a cached copy in this file is invalidated with the
    kernel it inlines (a closure recompiled in every process, 5-8 s at start-up).
    """
    for i in range(x.shape[0]):
        x[i] = src[i] / divisor
        x_noisy[i] = x[i] + noise[i]
    status = step_one(buf, ist, par, x_noisy, y, learn)
    if status != NONFINITE_INPUT:  # OK, or a skipped input with the motors held
        for k in range(y.shape[0]):
            dst[k] = y[k] * gain
    return status


@nb.njit(**_JIT)
def batch_step(buf, ist, par, X, Y, learn, skip, codes):
    """Batched's step of this rule (controllers/fused.py: batch_step): every row of X
    checked first (unless non-finite input is skipped), then step_one for each member,
    in order. Returns (status, first bad row or -1).

    Defined here, beside step_one, to be cached on disk with it, as wired_step is: the
    closure fused.batch_step builds is compiled anew in every process (2-5 s here, 7-15 s
    threaded), and numba does not invalidate a cached function when one it calls in
    another file changes, so each rule's kernel file has its own copy.
    """
    if not skip:
        for r in range(X.shape[0]):
            for i in range(X.shape[1]):
                v = X[r, i]
                if v - v != 0.0:  # NaN or +-Inf
                    return NONFINITE_INPUT, r
    for r in range(X.shape[0]):
        codes[r] = step_one(buf[r], ist[r], par, X[r], Y[r], learn)
    status = 0
    for r in range(X.shape[0]):
        if codes[r] != 0:
            status = codes[r]
    return status, -1


@nb.njit(parallel=True, **_JIT)
def batch_step_threads(buf, ist, par, X, Y, learn, skip, codes):
    """:func:`batch_step` with the members spread over numba's threads (the same bits:
    each member's arithmetic does not depend on the thread that runs it)."""
    if not skip:
        for r in range(X.shape[0]):
            for i in range(X.shape[1]):
                v = X[r, i]
                if v - v != 0.0:  # NaN or +-Inf
                    return NONFINITE_INPUT, r
    for r in nb.prange(X.shape[0]):
        codes[r] = step_one(buf[r], ist[r], par, X[r], Y[r], learn)
    status = 0
    for r in range(X.shape[0]):
        if codes[r] != 0:
            status = codes[r]
    return status, -1
