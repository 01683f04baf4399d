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
order of learning), and tests check the two agree to rounding.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

# ist: int64 state and dimensions
I_N, I_M, I_AVG, I_DELAY, I_T, I_SKIPPED, I_REJECTED, I_LEARNED, I_BIAS, I_SKIP_NONFINITE = range(
    10
)
IST_SIZE = 10

# par: float64 settings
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
) = range(9)
PAR_SIZE = 9

SCALING_CODES = {"none": 0, "log": 1, "root": 2}

# step status codes
OK = 0
NONFINITE_INPUT = 1  # input rejected: nothing changed
SKIPPED_INPUT = 2  # non-finite input skipped (skip_nonfinite): motors held, counter raised

# stats written by each learning step, at the end of buf
S_E, S_XI, S_V, S_UPDATE_OK = range(4)
STATS_SIZE = 4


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


@nb.njit(cache=True, inline="always")
def _cholesky(buf, oQ, n) -> bool:
    """In-place lower Cholesky factor R of the SPD n x n matrix at buf[oQ:]; False if
    it is not positive definite (or not finite)."""
    for j in range(n):
        s = buf[oQ + j * n + j]
        for k in range(j):
            s -= buf[oQ + j * n + k] * buf[oQ + j * n + k]
        if not s > 0.0:  # also catches NaN
            return False
        dj = math.sqrt(s)
        buf[oQ + j * n + j] = dj
        for i in range(j + 1, n):
            s = buf[oQ + i * n + j]
            for k in range(j):
                s -= buf[oQ + i * n + k] * buf[oQ + j * n + k]
            buf[oQ + i * n + j] = s / dj
    return True


@nb.njit(cache=True, inline="always")
def _cholesky_solve(buf, oQ, n, orhs, oout) -> None:
    """buf[oout:] = Q^-1 buf[orhs:], with Q = R R^T factored at buf[oQ:]."""
    for i in range(n):
        s = buf[orhs + i]
        for k in range(i):
            s -= buf[oQ + i * n + k] * buf[oout + k]
        buf[oout + i] = s / buf[oQ + i * n + i]
    for i in range(n - 1, -1, -1):
        s = buf[oout + i]
        for k in range(i + 1, n):
            s -= buf[oQ + k * n + i] * buf[oout + k]
        buf[oout + i] = s / buf[oQ + i * n + i]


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
    """One learning step (eq. 9 for C, h; delta rule for A, b) from the delayed pair."""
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
    lam = par[P_REG]

    # z = C x_d + h, g' = 1 - tanh^2
    for k in range(m):
        s = buf[oh + k]
        for j in range(n):
            s += buf[oC + k * n + j] * buf[oxd + j]
        buf[o + k] = s
        tk = math.tanh(s)
        buf[oth + k] = tk
        buf[ogp + k] = 1.0 - tk * tk
    # xi = x_t - A y_d - b
    use_bias = ist[I_BIAS] != 0
    for i in range(n):
        s = x_new[i]
        for k in range(m):
            s -= buf[oA + i * m + k] * buf[oyd + k]
        if use_bias:
            s -= buf[ob + i]
        buf[oxi + i] = s
    # L = A diag(g') C  (eq. 12) and Q = L L^T + lambda I (lower triangle suffices for
    # Cholesky). These O(n^3) loops use 2-D views: LLVM vectorises them, which pays for
    # the views' cost from n ~ 10 on.
    C = buf[oC : oC + m * n].reshape((m, n))
    AG = buf[odA : odA + n * m].reshape((n, m))  # A g', in the dA scratch (dA comes later)
    L = buf[oL : oL + n * n].reshape((n, n))
    Q = buf[oQ : oQ + n * n].reshape((n, n))
    for i in range(n):
        for k in range(m):
            AG[i, k] = buf[oA + i * m + k] * buf[ogp + k]
    for i in range(n):
        Li = L[i]
        Li[:] = 0.0
        for k in range(m):
            a = AG[i, k]
            Ck = C[k]
            for j in range(n):
                Li[j] += a * Ck[j]
    for i in range(n):
        Li = L[i]
        for j in range(i + 1):
            Lj = L[j]
            s = 0.0
            for k in range(n):
                s += Li[k] * Lj[k]
            Q[i, j] = s
        Q[i, i] += lam
    ok = _cholesky(buf, oQ, n)
    E = math.nan
    if ok:
        _cholesky_solve(buf, oQ, n, oxi, ochi)
        E = 0.0
        for j in range(n):  # v = L^T chi
            s = 0.0
            for i in range(n):
                s += buf[oL + i * n + j] * buf[ochi + i]
            buf[ov + j] = s
            E += s * s
        _cholesky_solve(buf, oQ, n, ochi, oq)
        for j in range(n):  # u = v - lambda L^T q
            s = 0.0
            for i in range(n):
                s += buf[oL + i * n + j] * buf[oq + i]
            buf[ou + j] = buf[ov + j] - lam * s
        scaling = par[P_SCALING]
        if scaling == 1.0:
            fac = 1.0 / (E + par[P_OFFSET])
        elif scaling == 2.0:
            fac = 0.5 / math.sqrt(E + par[P_OFFSET])
        else:
            fac = 1.0
        eps_c = par[P_EPS_C]
        clip_c = par[P_CLIP_C]
        clip_h = par[P_CLIP_H]
        damping = par[P_DAMPING]
        for k in range(m):
            a_chi = 0.0
            a_q = 0.0
            for i in range(n):
                a_chi += buf[oA + i * m + k] * buf[ochi + i]
                a_q += buf[oA + i * m + k] * buf[oq + i]
            cv = 0.0
            cu = 0.0
            for j in range(n):
                cv += buf[oC + k * n + j] * buf[ov + j]
                cu += buf[oC + k * n + j] * buf[ou + j]
            g = buf[ogp + k]
            dz = -4.0 * buf[oth + k] * g * (lam * a_q * cv - a_chi * cu)
            buf[odh + k] = _clip(-eps_c * fac * dz, clip_h)
            da = 2.0 * g * lam * a_q
            dc = 2.0 * g * a_chi
            for j in range(n):
                grad = da * buf[ov + j] - dc * buf[ou + j] + dz * buf[oxd + j]
                buf[odC + k * n + j] = _clip(
                    -eps_c * fac * grad - damping * buf[oC + k * n + j], clip_c
                )
    # delta rule for the model: A += eps_a xi y_d^T, b += eps_a xi
    eps_a = par[P_EPS_A]
    clip_a = par[P_CLIP_A]
    for i in range(n):
        for k in range(m):
            buf[odA + i * m + k] = _clip(eps_a * buf[oxi + i] * buf[oyd + k], clip_a)
        buf[odb + i] = _clip(eps_a * buf[oxi + i], clip_a) if use_bias else 0.0

    # apply only if every update is finite: the parameter dynamics never produces NaN/Inf
    finite = ok
    if finite:
        for r in range(m * n + m):  # dC and dh are adjacent
            if not math.isfinite(buf[odC + r]):
                finite = False
    for r in range(n * m + n):  # dA and db are adjacent
        if not math.isfinite(buf[odA + r]):
            finite = False
    xi2 = 0.0
    for i in range(n):
        xi2 += buf[oxi + i] * buf[oxi + i]
    buf[ost + S_E] = E
    buf[ost + S_XI] = math.sqrt(xi2)
    buf[ost + S_V] = math.sqrt(E)
    if finite:
        for r in range(m * n):
            buf[oC + r] += buf[odC + r]
        for k in range(m):
            buf[oh + k] += buf[odh + k]
        for r in range(n * m):
            buf[oA + r] += buf[odA + r]
        for i in range(n):
            buf[ob + i] += buf[odb + i]
        ist[I_LEARNED] += 1
        buf[ost + S_UPDATE_OK] = 1.0
    else:
        ist[I_REJECTED] += 1
        buf[ost + S_UPDATE_OK] = 0.0


@nb.njit(cache=True)
def _control(buf, ist, x_new) -> None:
    """Push x_t, form the controller input (mean of the last s4avg), output y_t."""
    n = ist[I_N]
    m = ist[I_M]
    avg = ist[I_AVG]
    d = ist[I_DELAY]
    t_now = ist[I_T]
    oC, oh, oA, ob, oxraw, oxin, oys, oy, ost, o = _offsets(n, m, avg, d)
    orow = oxraw + (t_now % avg) * n
    for j in range(n):
        buf[orow + j] = x_new[j]
    count = min(t_now + 1, avg)
    oxs = oxin + (t_now % d) * n
    oyd = oys + (t_now % d) * m
    for j in range(n):
        s = 0.0
        for r in range(count):
            s += buf[oxraw + r * n + j]
        buf[oxs + j] = s / count
    for k in range(m):
        s = buf[oh + k]
        for j in range(n):
            s += buf[oC + k * n + j] * buf[oxs + j]
        yk = math.tanh(s)
        buf[oy + k] = yk
        buf[oyd + k] = yk
    ist[I_T] = t_now + 1


@nb.njit(cache=True)
def step_one(buf, ist, par, x, y_out, learn) -> int:
    """One controller step: check x, learn (if asked and history allows), output y."""
    m = ist[I_M]
    oy = _offsets(ist[I_N], m, ist[I_AVG], ist[I_DELAY])[7]
    if not _all_finite(x):
        if ist[I_SKIP_NONFINITE] != 0:
            ist[I_SKIPPED] += 1
            for k in range(m):
                y_out[k] = buf[oy + k]
            return SKIPPED_INPUT
        return NONFINITE_INPUT
    if learn and ist[I_T] >= ist[I_DELAY]:
        _learn(buf, ist, par, x)
    _control(buf, ist, x)
    for k in range(m):
        y_out[k] = buf[oy + k]
    return OK


@nb.njit(cache=True)
def wired_step(src, divisor, noise, x, x_noisy, buf, ist, par, y, dst, gain, learn) -> int:
    """One fused step for a robot whose sensors and motors are linear in two arrays.

    x = src / divisor (the raw sensors, logged), x_noisy = x + noise (what the controller
    sees), one controller step into y, then dst = y * gain. The same arithmetic as the
    separate calls, so the results are identical to the bit; only the per-call cost of
    four Python and numpy calls is saved. Nothing is written on a rejected input.
    """
    n = x.shape[0]
    for i in range(n):
        x[i] = src[i] / divisor
        x_noisy[i] = x[i] + noise[i]
    status = step_one(buf, ist, par, x_noisy, y, learn)
    if status != NONFINITE_INPUT:  # OK, or a skipped input with the motors held
        for k in range(y.shape[0]):
            dst[k] = y[k] * gain
    return status


@nb.njit(cache=True)
def step(buf, ist, par, x, learn):
    """Single-controller entry: returns (status, freshly allocated y: (m,))."""
    y_out = np.empty(ist[I_M])
    status = step_one(buf, ist, par, x, y_out, learn)
    return status, y_out


@nb.njit(cache=True, parallel=True)
def step_batch(buf, ist, par, X, learn):
    """Batched entry: buf (B, size), ist (B, IST_SIZE), X (B, n) -> (status, row, Y (B, m)).

    Every row of X is checked before any controller changes, so a rejected batch
    changes nothing; ``row`` names the first bad row (-1 if none).
    """
    nb_ = X.shape[0]
    Y = np.empty((nb_, ist[0, I_M]))
    skip = ist[0, I_SKIP_NONFINITE] != 0
    if not skip:
        for r in range(nb_):
            if not _all_finite(X[r]):
                return NONFINITE_INPUT, r, Y
    codes = np.empty(nb_, dtype=np.int64)
    # members are independent, so the rows run in parallel; each row's arithmetic is the
    # same whichever thread runs it, so results do not depend on the thread count
    for r in nb.prange(nb_):
        codes[r] = step_one(buf[r], ist[r], par, X[r], Y[r], learn)
    status = OK
    for r in range(nb_):
        if codes[r] != OK:
            status = codes[r]
    return status, -1, Y
