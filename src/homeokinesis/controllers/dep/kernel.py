"""The compiled DEP step (numba): both variants, one entry point, no allocation per step.

The state of one controller is the three flat arrays of :mod:`..base`: ``buf`` (float64
blocks laid out by :func:`lpz_layout` or :func:`deprl_layout`), ``ist`` (int64: the
dimensions, counters and the block offsets, written once in Python) and ``par`` (float64
settings). The kernel reads every offset from ``ist``; it never recomputes the layout.

The arithmetic is that of :mod:`.rule` (same formulas, same order of operations), written
as flat loops; the tests check the two against each other and against the LpzRobots
golden trajectories. The equations are in :mod:`.rule` and in the docstring of
:mod:`.controller`.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from homeokinesis.controllers.base import NONFINITE_INPUT, OK, SKIPPED_INPUT, make_layout

RING = 150
"""Length of LpzRobots DEP's sensor and motor ring buffers (a constant of its class)."""

VARIANT_LPZROBOTS = 0
VARIANT_DEPRL = 1

# ist: dimensions, counters, flags, then the block offsets (written once by write_layout)
(
    I_N,
    I_M,
    I_T,
    I_SKIPPED,
    I_SKIP_NONFINITE,
    I_VARIANT,
    I_LEARNED,
    I_REJECTED,
    I_BUFSIZE,
    O_C,
    O_CU,
    O_H,
    O_A,
    O_NORMMOT,
    O_XS,
    O_XR,
    O_YR,
    O_Y,
    O_YPREV,
    O_STATS,
    O_CHI,
    O_V,
    O_MU,
    O_CUN,
    O_CN,
    O_HN,
    O_NMN,
    O_ROW,
    O_DA,
    O_Q,
) = range(30)
IST_SIZE = 30

# ist slot of each block name (the blocks a variant lacks keep offset 0 and are not read)
OFFSET_SLOTS = {
    "C": O_C,
    "C_update": O_CU,
    "h": O_H,
    "A": O_A,
    "M": O_A,
    "normmot": O_NORMMOT,
    "x_smooth": O_XS,
    "X": O_XR,
    "Y": O_YR,
    "y": O_Y,
    "y_prev": O_YPREV,
    "stats": O_STATS,
    "chi": O_CHI,
    "v": O_V,
    "mu": O_MU,
    "C_update_new": O_CUN,
    "C_new": O_CN,
    "h_new": O_HN,
    "normmot_new": O_NMN,
    "row": O_ROW,
    "dA": O_DA,
    "q": O_Q,
}

# par: float64 settings, shared slots where the variants mean the same thing
(
    P_RATE,  # lpzrobots: urate
    P_GAIN,  # lpzrobots: synboost; deprl: kappa
    P_NORM,  # normalisation code, NORM_CODES
    P_REG,  # 10^-regularization
    P_REG_RAW,  # regularization itself (deprl "global" adds it as it is)
    P_TIMEDIST,  # lpzrobots: real timedist; deprl: integer time_dist
    P_BIAS,  # lpzrobots: eps_h; deprl: bias_rate (negative: the bias is held at 0)
    P_EPS_A,  # lpzrobots: eps_a
    P_S4AVG,
    P_S4DELAY,  # lpzrobots
    P_RULE,  # lpzrobots: 0 DEPNormRule, 1 DEPRule
    P_TAU,  # deprl
    P_SIGN,  # deprl: the sign of M = +-I
) = range(13)
PAR_SIZE = 13

NORM_CODES = {"global": 0, "independent": 1, "none": 2}
RULE_CODES = {"norm": 0, "plain": 1}

# stats, in this order (deprl adds q_norm)
S_CHI, S_V, S_C, S_CU, S_Q = range(5)
LPZ_STATS = ("chi_norm", "v_norm", "C_norm", "C_update_norm")
DEPRL_STATS = (*LPZ_STATS, "q_norm")


def lpz_layout(n: int, m: int) -> dict[str, tuple[int, int]]:
    """Blocks of the LpzRobots variant: parameters, histories, stats, scratch."""
    return make_layout(
        [
            ("C", m * n),
            ("C_update", m * n),
            ("h", m),
            ("A", n * m),
            ("normmot", m),
            ("x_smooth", n),
            ("X", RING * n),  # ring of smoothed sensor vectors, slot t mod 150
            ("Y", RING * m),  # ring of motor vectors (set_sent_motors overwrites the last)
            ("y", m),  # the last output (held on a skipped input)
            ("stats", len(LPZ_STATS)),
            ("chi", n),
            ("v", n),
            ("mu", m),
            ("C_update_new", m * n),
            ("C_new", m * n),
            ("h_new", m),
            ("normmot_new", m),
            ("row", m),
            ("dA", n * m),
        ]
    )


def deprl_layout(n: int, m: int, buffer_size: int) -> dict[str, tuple[int, int]]:
    """Blocks of the DEP-RL variant; its buffer holds the first m smoothed sensors."""
    return make_layout(
        [
            ("C", m * n),
            ("C_update", m * n),
            ("h", m),
            ("M", m * n),
            ("x_smooth", m),
            ("X", buffer_size * m),  # the deque of smoothed sensors, slot t mod size
            ("y", m),  # the last output (held on a skipped input)
            ("y_prev", m),  # the motors of the last step (set_sent_motors overwrites it)
            ("stats", len(DEPRL_STATS)),
            ("chi", m),
            ("v", m),
            ("C_update_new", m * n),
            ("C_new", m * n),
            ("h_new", m),
            ("q", m),
        ]
    )


def write_layout(ist: np.ndarray, layout: dict[str, tuple[int, int]]) -> None:
    """Store the block offsets in ``ist`` (done once, at allocation)."""
    for name, (off, _size) in layout.items():
        if name in OFFSET_SLOTS:
            ist[OFFSET_SLOTS[name]] = off


@nb.njit(cache=True, inline="always")
def _clip(v: float, c: float) -> float:
    if v > c:
        return c
    if v < -c:
        return -c
    return v


@nb.njit(cache=True, inline="always")
def _slot(index: int) -> int:
    """LpzRobots' ring index: a negative index reads slot 0, others wrap mod 150."""
    if index < 0:
        return 0
    return index % RING


TINY = 2.2250738585072014e-308
"""The smallest normal float64; what is smaller in magnitude is stored as 0."""


@nb.njit(cache=True, inline="always")
def _ftz(v: float) -> float:
    """v, or 0 for a subnormal v: decaying state (C_update, h under a constant input)
    would otherwise end in subnormals that are never left and slow every step ~10x."""
    return 0.0 if -TINY < v < TINY else v


@nb.njit(cache=True, inline="always")
def _wrap(index: int, size: int) -> int:
    """index mod size for -size <= index < size (no integer division)."""
    return index + size if index < 0 else index


@nb.njit(cache=True)
def _all_finite(x) -> bool:
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return False
    return True


@nb.njit(cache=True, inline="always")
def _finite_range(buf, off, size) -> bool:
    for r in range(off, off + size):
        if not math.isfinite(buf[r]):
            return False
    return True


@nb.njit(cache=True, inline="always")
def _norm(buf, off, size) -> float:
    """Euclidean norm of buf[off:off+size] (for the stats: four partial sums)."""
    s0 = s1 = s2 = s3 = 0.0
    end4 = off + size - size % 4
    for r in range(off, end4, 4):
        s0 += buf[r] * buf[r]
        s1 += buf[r + 1] * buf[r + 1]
        s2 += buf[r + 2] * buf[r + 2]
        s3 += buf[r + 3] * buf[r + 3]
    for r in range(end4, off + size):
        s0 += buf[r] * buf[r]
    return math.sqrt((s0 + s1) + (s2 + s3))


@nb.njit(cache=True, inline="always")
def _matvec(buf, oM, ld, ox, rows, cols, oout) -> None:
    """out[k] = sum_j M[k, j] x[j] over j < cols (row stride ld), each sum in the order
    of j as a plain product does; four rows at a time for independent chains."""
    k = 0
    while k + 4 <= rows:
        a0 = a1 = a2 = a3 = 0.0
        r0 = oM + k * ld
        r1 = r0 + ld
        r2 = r1 + ld
        r3 = r2 + ld
        for j in range(cols):
            xj = buf[ox + j]
            a0 += buf[r0 + j] * xj
            a1 += buf[r1 + j] * xj
            a2 += buf[r2 + j] * xj
            a3 += buf[r3 + j] * xj
        buf[oout + k] = a0
        buf[oout + k + 1] = a1
        buf[oout + k + 2] = a2
        buf[oout + k + 3] = a3
        k += 4
    while k < rows:
        a0 = 0.0
        r0 = oM + k * ld
        for j in range(cols):
            a0 += buf[r0 + j] * buf[ox + j]
        buf[oout + k] = a0
        k += 1


@nb.njit(cache=True, inline="always")
def _row_times_a_sq(buf, orow_c, oA, orow, n, m) -> float:
    """|r|^2 of the row r = c A (c: n values at orow_c, A: n x m at oA), r kept at orow.

    The sums run over j in order, as a plain matrix product does; the inner loop runs
    over contiguous views so that LLVM vectorises it.
    """
    row = buf[orow : orow + m]
    A = buf[oA : oA + n * m].reshape((n, m))
    for q in range(m):
        row[q] = 0.0
    for j in range(n):
        c = buf[orow_c + j]
        Aj = A[j]
        for q in range(m):
            row[q] += c * Aj[q]
    s = 0.0
    for q in range(m):
        s += row[q] * row[q]
    return s


# ---- variant "lpzrobots" -----------------------------------------------------------------
@nb.njit(cache=True)
def _lpz_learn_controller(buf, ist, par, tau) -> None:
    """C_update, C (normalised), normmot and h from the sensor history (learn first)."""
    n = ist[I_N]
    m = ist[I_M]
    oC = ist[O_C]
    oCU = ist[O_CU]
    oh = ist[O_H]
    oA = ist[O_A]
    onm = ist[O_NORMMOT]
    oX = ist[O_XR]
    oY = ist[O_YR]
    ost = ist[O_STATS]
    ochi = ist[O_CHI]
    ov = ist[O_V]
    omu = ist[O_MU]
    ocun = ist[O_CUN]
    ocn = ist[O_CN]
    ohn = ist[O_HN]
    onmn = ist[O_NMN]
    orow = ist[O_ROW]

    # chi = X[tau] - X[tau-1] (S = 0); DEPNormRule: chi / (|chi| + 0.001)
    o0 = oX + _slot(tau) * n
    o1 = oX + _slot(tau - 1) * n
    s = 0.0
    for j in range(n):
        c = buf[o0 + j] - buf[o1 + j]
        buf[ochi + j] = c
        s += c * c
    chi_norm = math.sqrt(s)
    if par[P_RULE] == 0.0:
        f = 1.0 / (chi_norm + 0.001)
        for j in range(n):
            buf[ochi + j] *= f
    # v = X[int(tau - timedist)] - X[int(tau - timedist - 1)]: real timedist, truncated
    td = par[P_TIMEDIST]
    ft = float(tau) - td
    oa = oX + _slot(int(ft)) * n
    ob = oX + _slot(int(ft - 1.0)) * n
    s = 0.0
    for j in range(n):
        c = buf[oa + j] - buf[ob + j]
        buf[ov + j] = c
        s += c * c
    v_norm = math.sqrt(s)
    # mu = A^T chi
    mu = buf[omu : omu + m]
    for k in range(m):
        mu[k] = 0.0
    for i in range(n):
        ci = buf[ochi + i]
        Ai = buf[oA + i * m : oA + i * m + m]
        for k in range(m):
            mu[k] += Ai[k] * ci
    # C_update += (mu v^T - C_update) urate
    urate = par[P_RATE]
    v = buf[ov : ov + n]
    for k in range(m):
        mk = buf[omu + k]
        cu = buf[oCU + k * n : oCU + k * n + n]
        cun = buf[ocun + k * n : ocun + k * n + n]
        for j in range(n):
            cun[j] = cu[j] + (mk * v[j] - cu[j]) * urate
    # normalisation of C = C_update (with the model A), r = 10^-regularization
    norm = par[P_NORM]
    synboost = par[P_GAIN]
    reg = par[P_REG]
    for k in range(m):
        buf[onmn + k] = buf[onm + k]
    if norm == 1.0:  # independent: row k of C A gets norm 0.3 synboost
        for k in range(m):
            s = _row_times_a_sq(buf, ocun + k * n, oA, orow, n, m)
            nm = 0.3 * synboost / (math.sqrt(s) + reg)
            buf[onmn + k] = nm
            for j in range(n):
                buf[ocn + k * n + j] = buf[ocun + k * n + j] * nm
    elif norm == 0.0:  # global: |C A|_F, then clipped to +-5
        s = 0.0
        for k in range(m):
            s += _row_times_a_sq(buf, ocun + k * n, oA, orow, n, m)
        f = synboost / (math.sqrt(s) + reg)
        for r in range(m * n):
            buf[ocn + r] = _clip(buf[ocun + r] * f, 5.0)
    else:  # none
        for r in range(m * n):
            buf[ocn + r] = buf[ocun + r] * synboost
    # h -= clip_0.05(eps_h Y[tau-1]) + 0.001 h; a negative eps_h holds h at 0
    eps_h = par[P_BIAS]
    oyl = oY + _slot(tau - 1) * m
    if eps_h >= 0.0:
        for k in range(m):
            hk = buf[oh + k]
            buf[ohn + k] = hk - (_clip(buf[oyl + k] * eps_h, 0.05) + hk * 0.001)
    else:
        for k in range(m):
            buf[ohn + k] = 0.0
    buf[ost + S_CHI] = chi_norm
    buf[ost + S_V] = v_norm
    # commit only a finite update: the parameters never become NaN or Inf
    if (
        _finite_range(buf, ocun, m * n)
        and _finite_range(buf, ocn, m * n)
        and _finite_range(buf, ohn, m)
        and _finite_range(buf, onmn, m)
    ):
        for r in range(m * n):
            buf[oCU + r] = _ftz(buf[ocun + r])
            buf[oC + r] = _ftz(buf[ocn + r])
        for k in range(m):
            buf[oh + k] = _ftz(buf[ohn + k])
            buf[onm + k] = buf[onmn + k]
        buf[ost + S_C] = _norm(buf, oC, m * n)
        buf[ost + S_CU] = _norm(buf, oCU, m * n)
        ist[I_LEARNED] += 1
    else:
        ist[I_REJECTED] += 1


@nb.njit(cache=True)
def _lpz_learn_model(buf, ist, par, tau) -> None:
    """A += clip_0.05(eps_a xdot (ydot - A^T xdot)^T), after the action (eps_a != 0)."""
    n = ist[I_N]
    m = ist[I_M]
    oA = ist[O_A]
    oX = ist[O_XR]
    oY = ist[O_YR]
    ochi = ist[O_CHI]  # xdot, in the chi scratch
    omu = ist[O_MU]  # ydot, then xi, in the mu scratch
    oda = ist[O_DA]
    eps = par[P_EPS_A]
    td = par[P_TIMEDIST]
    e = int(par[P_S4DELAY])  # validated to 1..149
    e = e - 1
    ia = int(float(tau - e) - td)
    ib = int(float(tau) - td - 1.0 - e)
    oa = oY + _slot(ia) * m
    ob = oY + _slot(ib) * m
    o0 = oX + _slot(tau) * n
    o1 = oX + _slot(tau - 1) * n
    for i in range(n):
        buf[ochi + i] = buf[o0 + i] - buf[o1 + i]
    for k in range(m):
        s = 0.0
        for i in range(n):
            s += buf[oA + i * m + k] * buf[ochi + i]
        buf[omu + k] = (buf[oa + k] - buf[ob + k]) - s
    for i in range(n):
        xd = buf[ochi + i]
        for k in range(m):
            buf[oda + i * m + k] = _clip(xd * buf[omu + k] * eps, 0.05)
    if _finite_range(buf, oda, n * m):
        for r in range(n * m):
            buf[oA + r] = _ftz(buf[oA + r] + buf[oda + r])
    else:
        ist[I_REJECTED] += 1


@nb.njit(cache=True)
def _lpz_step(buf, ist, par, x, y_out, learn) -> None:
    n = ist[I_N]
    m = ist[I_M]
    tau = ist[I_T]
    oxs = ist[O_XS]
    oC = ist[O_C]
    oh = ist[O_H]
    oy = ist[O_Y]
    # x_smooth += (x - x_smooth) / s4avg (exponential), or x itself for s4avg <= 1
    k4 = par[P_S4AVG]
    if k4 > 1.0:
        f = 1.0 / k4
        for j in range(n):
            buf[oxs + j] = _ftz(buf[oxs + j] + (x[j] - buf[oxs + j]) * f)
    else:
        for j in range(n):
            buf[oxs + j] = x[j]
    ox = ist[O_XR] + _slot(tau) * n
    for j in range(n):
        buf[ox + j] = buf[oxs + j]
    if learn:
        _lpz_learn_controller(buf, ist, par, tau)
    # y = tanh(C x_smooth + h) with the new C, h
    oyt = ist[O_YR] + _slot(tau) * m
    orow = ist[O_ROW]
    _matvec(buf, oC, n, oxs, m, n, orow)
    for k in range(m):
        yk = _ftz(math.tanh(buf[orow + k] + buf[oh + k]))
        buf[oyt + k] = yk
        buf[oy + k] = yk
        y_out[k] = yk
    if learn and par[P_EPS_A] != 0.0:
        _lpz_learn_model(buf, ist, par, tau)
    ist[I_T] = tau + 1


# ---- variant "deprl" ---------------------------------------------------------------------
@nb.njit(cache=True)
def _deprl_learn(buf, ist, par, count) -> None:
    """C as the plain window sum, its normalisation, the bias (buffer long enough)."""
    n = ist[I_N]
    m = ist[I_M]
    size = ist[I_BUFSIZE]
    oC = ist[O_C]
    oCU = ist[O_CU]
    oh = ist[O_H]
    oX = ist[O_XR]
    oyp = ist[O_YPREV]
    ost = ist[O_STATS]
    ochi = ist[O_CHI]
    ov = ist[O_V]
    ocun = ist[O_CUN]
    ocn = ist[O_CN]
    ohn = ist[O_HN]
    length = min(count, size)
    td = int(par[P_TIMEDIST])
    tau = int(par[P_TAU])
    sign = par[P_SIGN]
    newest = count - 1  # absolute index of buffer[-1]
    for r in range(m * n):
        buf[ocun + r] = 0.0
    Cw = buf[ocun : ocun + m * n].reshape((m, n))
    v = buf[ov : ov + m]
    top = min(length - td, tau)
    p = newest % size  # slot of b[-1]; b[-k] is slot p - k + 1, wrapped once at most
    for s in range(2, top):
        # chi = b[-s] - b[-s-1], v = b[-s-td] - b[-s-1-td], C += (M chi) v^T
        o0 = oX + _wrap(p - s + 1, size) * m
        o1 = oX + _wrap(p - s, size) * m
        o2 = oX + _wrap(p - s - td + 1, size) * m
        o3 = oX + _wrap(p - s - td, size) * m
        for j in range(m):
            buf[ochi + j] = buf[o0 + j] - buf[o1 + j]
            buf[ov + j] = buf[o2 + j] - buf[o3 + j]
        for i in range(m):
            mi = sign * buf[ochi + i]
            Ci = Cw[i]
            for j in range(m):
                Ci[j] += mi * v[j]
        if s == 2:
            buf[ost + S_CHI] = _norm(buf, ochi, m)
            buf[ost + S_V] = _norm(buf, ov, m)
    # normalisation with R = C M^T = sign C (M = sign I)
    norm = par[P_NORM]
    kappa = par[P_GAIN]
    if norm == 1.0:  # independent
        reg = par[P_REG]
        for i in range(m):
            s2 = 0.0
            for j in range(m):
                c = buf[ocun + i * n + j]
                s2 += c * c
            f = kappa / (math.sqrt(s2) + reg)
            for j in range(n):
                buf[ocn + i * n + j] = buf[ocun + i * n + j] * f
    elif norm == 0.0:  # global: the regularization is added as it is
        s2 = 0.0
        for r in range(m * n):
            s2 += buf[ocun + r] * buf[ocun + r]
        d = math.sqrt(s2) + par[P_REG_RAW]
        for r in range(m * n):
            buf[ocn + r] = buf[ocun + r] * kappa / d
    else:
        for r in range(m * n):
            buf[ocn + r] = buf[ocun + r]
    # Cb -= clip_0.05(bias_rate y_prev) + 0.001 Cb; a negative rate holds Cb at 0
    rate = par[P_BIAS]
    if rate >= 0.0:
        for k in range(m):
            hk = buf[oh + k]
            buf[ohn + k] = hk - (_clip(buf[oyp + k] * rate, 0.05) + hk * 0.001)
    else:
        for k in range(m):
            buf[ohn + k] = 0.0
    if (
        _finite_range(buf, ocun, m * n)
        and _finite_range(buf, ocn, m * n)
        and _finite_range(buf, ohn, m)
    ):
        for r in range(m * n):
            buf[oCU + r] = _ftz(buf[ocun + r])
            buf[oC + r] = _ftz(buf[ocn + r])
        for k in range(m):
            buf[oh + k] = _ftz(buf[ohn + k])
        buf[ost + S_C] = _norm(buf, oC, m * n)
        buf[ost + S_CU] = _norm(buf, oCU, m * n)
        ist[I_LEARNED] += 1
    else:
        ist[I_REJECTED] += 1


@nb.njit(cache=True)
def _deprl_step(buf, ist, par, x, y_out, learn) -> None:
    n = ist[I_N]
    m = ist[I_M]
    size = ist[I_BUFSIZE]
    t = ist[I_T]
    oxs = ist[O_XS]
    oC = ist[O_C]
    oh = ist[O_H]
    oy = ist[O_Y]
    oyp = ist[O_YPREV]
    oq = ist[O_Q]
    ost = ist[O_STATS]
    # smoothing of the first m sensors; the first step takes x itself
    k4 = par[P_S4AVG]
    if k4 > 1.0 and t > 0:
        for j in range(m):
            buf[oxs + j] = _ftz(buf[oxs + j] + (x[j] - buf[oxs + j]) / k4)
    else:
        for j in range(m):
            buf[oxs + j] = x[j]
    ox = ist[O_XR] + (t % size) * m
    for j in range(m):
        buf[ox + j] = buf[oxs + j]
    count = t + 1
    if learn and min(count, size) > 2 + int(par[P_TIMEDIST]):
        _deprl_learn(buf, ist, par, count)
    # q = C x, l2-normalised (0 stays 0); y = clip(tanh(kappa q + Cb), -1, 1)
    _matvec(buf, oC, n, oxs, m, m, oq)
    s2 = 0.0
    for k in range(m):
        s2 += buf[oq + k] * buf[oq + k]
    qn = math.sqrt(s2)
    buf[ost + S_Q] = qn
    f = 1.0 / qn if qn > 0.0 else 0.0
    kappa = par[P_GAIN]
    for k in range(m):
        yk = _ftz(math.tanh(kappa * (buf[oq + k] * f) + buf[oh + k]))
        if yk > 1.0:
            yk = 1.0
        elif yk < -1.0:
            yk = -1.0
        buf[oy + k] = yk
        buf[oyp + k] = yk
        y_out[k] = yk
    ist[I_T] = count


# ---- entry point -------------------------------------------------------------------------
@nb.njit(cache=True)
def step_one(buf, ist, par, x, y_out, learn) -> int:
    """One DEP step of either variant: check x, learn (if asked), act, into y_out."""
    m = ist[I_M]
    if not _all_finite(x):
        if ist[I_SKIP_NONFINITE] != 0:
            ist[I_SKIPPED] += 1
            oy = ist[O_Y]
            for k in range(m):
                y_out[k] = buf[oy + k]
            return SKIPPED_INPUT
        return NONFINITE_INPUT
    if ist[I_VARIANT] == VARIANT_LPZROBOTS:
        _lpz_step(buf, ist, par, x, y_out, learn)
    else:
        _deprl_step(buf, ist, par, x, y_out, learn)
    return OK
