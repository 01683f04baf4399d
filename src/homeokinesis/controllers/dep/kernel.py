"""The compiled DEP step (numba): both variants, one entry point, no allocation per step.

The state of one controller is the three flat arrays of :mod:`..base`: ``buf`` (float64
blocks laid out by :func:`lpz_layout` or :func:`deprl_layout`), ``ist`` (int64: the
dimensions, counters and the block offsets, written once in Python) and ``par`` (float64
settings). The kernel reads every offset from ``ist``; it never recomputes the layout.

The arithmetic is that of :mod:`.rule` (same formulas, same order of operations, so the
same bits), written as flat loops; the tests check the two against each other and
against the golden trajectories of LpzRobots and of DEP-RL's code. The equations are in
:mod:`.rule` and in the docstring of :mod:`.controller`. DEP-RL's buffer is kept as the
differences of its entries (each computed once, when its entry arrives), since chi and v
are differences. Under deprl's "global" norm over a batch (global_scope = batch),
:func:`batch_step` makes two passes: every member's window sum (which reads only the
buffer's earlier entries, so it can come before the step), the batch's norm, then each
member's step with it.

How it is compiled, each point measured at n = m = 5 (a step costs ~0.3 us, a third of
it the five tanh):

- One function, :func:`_step`, with the arrays borrowed (:func:`_borrow`) by the inlined
  :func:`step_one`. numba keeps a reference to every array argument of a function, an
  atomic increment and decrement (~6 ns each), unless LLVM can remove them, which it
  does not in a function this long or around a call. Borrowed, a caller's loop over
  rows (``batch_step``) does not count references to its row views either.
- ``buf`` is indexed directly, never through a view (a slice or a reshape costs a
  struct and a reference per view), with unsigned (uint64) indices: numba wraps a
  negative signed index around, a select per access that also keeps LLVM from
  vectorising the small loops.
- A block written by one loop is read back by loops over the same ranges (whole rows),
  or one entry at a time: LLVM vectorises some of these loops, and a vector load of
  entries that were stored one by one, or by two vector stores, waits for the stores to
  complete (a failed store forwarding, ~15 cycles).
- The finiteness of a learning step is settled by the sums of squares that the stats
  need anyway; entry by entry only if a sum is not finite.
- error_model="numpy": a division by zero gives Inf or NaN (a learning step then
  rejected as non-finite), not a Python exception, and no test per division.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from numba.core import cgutils
from numba.extending import intrinsic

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
    "dX": O_XR,  # deprl: in the slot of lpzrobots' X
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
    P_TIMEDIST,  # lpzrobots: real timedist; deprl: integer time_dist
    P_BIAS,  # lpzrobots: eps_h; deprl: bias_rate (negative: the bias is held at 0)
    P_EPS_A,  # lpzrobots: eps_a
    P_S4AVG,
    P_S4DELAY,  # lpzrobots
    P_RULE,  # lpzrobots: 0 DEPNormRule, 1 DEPRule
    P_TAU,  # deprl
    P_SIGN,  # deprl: the sign of M = +-I
    P_AXIS,  # deprl independent: AXIS_CODES (what the factor of row j of R scales)
    P_SCOPE,  # deprl global: SCOPE_CODES (whose R the norm is taken over)
) = range(14)
PAR_SIZE = 14

NORM_CODES = {"global": 0, "independent": 1, "none": 2}
RULE_CODES = {"norm": 0, "plain": 1}
AXIS_CODES = {"columns": 0, "rows": 1}
SCOPE_CODES = {"member": 0, "batch": 1}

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
            ("v", n),  # unused (kept: the layout of saved states)
            ("mu", m),
            ("C_update_new", m * n),
            ("C_new", m * n),
            ("h_new", m),
            ("normmot_new", m),
            ("row", m),  # unused (kept: the layout of saved states)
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
            ("x_smooth", m),  # the newest entry b[-1] of the buffer
            # the buffer as its differences b[k] - b[k-1] (each computed once), slot t mod
            # size (the oldest one, whose b[k-1] is gone, is never read)
            ("dX", buffer_size * m),
            ("y", m),  # the last output (held on a skipped input)
            ("y_prev", m),  # the motors of the last step (set_sent_motors overwrites it)
            ("stats", len(DEPRL_STATS)),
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


JIT = {"cache": True, "boundscheck": False, "error_model": "numpy"}
U = nb.uint64  # indices and offsets; their constants (a literal int would make an int64)
U0 = np.uint64(0)
U1 = np.uint64(1)
U2 = np.uint64(2)
U3 = np.uint64(3)
U4 = np.uint64(4)


@intrinsic
def _borrow(typingctx, arr):
    """arr as a view without a reference count (meminfo and parent NULL): for the
    arguments of a compiled function, which its caller holds for the whole call. The
    view must not outlive the call."""
    sig = arr(arr)

    def codegen(context, builder, signature, args):
        src = context.make_array(arr)(context, builder, value=args[0])
        out = context.make_array(arr)(context, builder)
        out.meminfo = cgutils.get_null_value(out.meminfo.type)
        out.parent = cgutils.get_null_value(out.parent.type)
        out.nitems = src.nitems
        out.itemsize = src.itemsize
        out.data = src.data
        out.shape = src.shape
        out.strides = src.strides
        return out._getvalue()

    return sig, codegen


@nb.njit(inline="always", **JIT)
def _clip(v: float, c: float) -> float:
    if v > c:
        return c
    if v < -c:
        return -c
    return v


@nb.njit(inline="always", **JIT)
def _slot(index: int) -> int:
    """LpzRobots' ring index: a negative index reads slot 0, others wrap mod 150."""
    if index < 0:
        return 0
    return index % RING


TINY = 2.2250738585072014e-308
"""The smallest normal float64; what is smaller in magnitude is stored as 0."""


@nb.njit(inline="always", **JIT)
def _ftz(v: float) -> float:
    """v, or 0 for a subnormal v: decaying state (C_update, h under a constant input)
    would otherwise end in subnormals that are never left and slow every step ~10x."""
    return 0.0 if abs(v) < TINY else v


@nb.njit(inline="always", **JIT)
def _wrap(index: int, size: int) -> int:
    """index mod size for -size <= index < size (no integer division)."""
    return index + size if index < 0 else index


@nb.njit(inline="always", **JIT)
def _deprl_learns(ist, par, t, learn) -> bool:
    """Variant deprl learns at step t once the buffer holds more than 2 + time_dist."""
    return learn and min(t + 1, ist[I_BUFSIZE]) > 2 + int(par[P_TIMEDIST])


@nb.njit(inline="always", **JIT)
def _deprl_window(buf, ist, par, t) -> None:
    """Variant deprl at step t: the window sum C into C_update_new, |chi_2|, |v_2| into
    the stats. It reads only the buffer's earlier entries (the newest dx is not used),
    so it gives the same before or after this step's entry goes in.

    C = sum_{s=2}^{top-1} (M chi_s) v_s^T, top = min(t - time_dist, tau) (the step
    counter bounds it, not the buffer's length), chi_s = b[-s] - b[-s-1] at slot
    p - s + 1, v_s = b[-s-td] - b[-s-1-td] at slot p - s - td + 1 (mod size, p = t mod
    size the newest); buffer_size >= tau + time_dist (validated) keeps them in the
    buffer. Each entry summed over s in order; four columns at a time in registers,
    over the runs of s in which neither slot wraps around (three at most).
    """
    n = U(ist[I_N])
    m = U(ist[I_M])
    mi = ist[I_M]
    oX = ist[O_XR]
    ost = U(ist[O_STATS])
    ocun = U(ist[O_CUN])
    size = ist[I_BUFSIZE]
    p = t % size
    td = int(par[P_TIMEDIST])
    sign = par[P_SIGN]
    top = min(t - td, int(par[P_TAU]))
    rk = ocun
    for i in range(m):
        j = U0
        while j + U4 <= m:
            a0 = a1 = a2 = a3 = 0.0
            s = 2
            while s < top:
                sc = _wrap(p - s + 1, size)
                sv = _wrap(p - s - td + 1, size)
                run = min(top - s, sc + 1, sv + 1)
                oc = U(oX + sc * mi) + i
                ovs = U(oX + sv * mi) + j
                for _s in range(run):
                    c = sign * buf[oc]
                    a0 += c * buf[ovs]
                    a1 += c * buf[ovs + U1]
                    a2 += c * buf[ovs + U2]
                    a3 += c * buf[ovs + U3]
                    oc -= m
                    ovs -= m
                s += run
            buf[rk + j] = a0
            buf[rk + j + U1] = a1
            buf[rk + j + U2] = a2
            buf[rk + j + U3] = a3
            j += U4
        while j < m:
            a0 = 0.0
            s = 2
            while s < top:
                sc = _wrap(p - s + 1, size)
                sv = _wrap(p - s - td + 1, size)
                run = min(top - s, sc + 1, sv + 1)
                oc = U(oX + sc * mi) + i
                ovs = U(oX + sv * mi) + j
                for _s in range(run):
                    a0 += (sign * buf[oc]) * buf[ovs]
                    oc -= m
                    ovs -= m
                s += run
            buf[rk + j] = a0
            j += U1
        while j < n:  # the sensors beyond the first m: no column of C
            buf[rk + j] = 0.0
            j += U1
        rk += n
    if top > 2:  # the stats: |chi_2|, |v_2| (four partial sums)
        oc0 = U(oX + _wrap(p - 1, size) * mi)
        ov0 = U(oX + _wrap(p - 1 - td, size) * mi)
        a0 = a1 = a2 = a3 = 0.0
        b0 = b1 = b2 = b3 = 0.0
        j = U0
        while j + U4 <= m:
            a0 += buf[oc0 + j] * buf[oc0 + j]
            a1 += buf[oc0 + j + U1] * buf[oc0 + j + U1]
            a2 += buf[oc0 + j + U2] * buf[oc0 + j + U2]
            a3 += buf[oc0 + j + U3] * buf[oc0 + j + U3]
            b0 += buf[ov0 + j] * buf[ov0 + j]
            b1 += buf[ov0 + j + U1] * buf[ov0 + j + U1]
            b2 += buf[ov0 + j + U2] * buf[ov0 + j + U2]
            b3 += buf[ov0 + j + U3] * buf[ov0 + j + U3]
            j += U4
        while j < m:
            a0 += buf[oc0 + j] * buf[oc0 + j]
            b0 += buf[ov0 + j] * buf[ov0 + j]
            j += U1
        buf[ost + U(S_CHI)] = math.sqrt((a0 + a1) + (a2 + a3))
        buf[ost + U(S_V)] = math.sqrt((b0 + b1) + (b2 + b3))


@nb.njit(**JIT)
def _step(buf, ist, par, x, y_out, learn, gdiv) -> int:
    """:func:`step_one` on borrowed arrays. gdiv: -1, or (variant deprl, "global" over
    the batch) |R| + 10^-regularization of the whole batch, with this member's window
    sum already in C_update_new (:func:`batch_step`'s first pass)."""
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            if ist[I_SKIP_NONFINITE] != 0:
                ist[I_SKIPPED] += 1
                oy = ist[O_Y]
                for k in range(ist[I_M]):
                    y_out[k] = buf[oy + k]
                return SKIPPED_INPUT
            return NONFINITE_INPUT
    lpz = ist[I_VARIANT] == VARIANT_LPZROBOTS
    n = U(ist[I_N])
    m = U(ist[I_M])
    ni = ist[I_N]
    mi = ist[I_M]
    t = ist[I_T]
    oX = ist[O_XR]
    oxs = U(ist[O_XS])
    oC = U(ist[O_C])
    oCU = U(ist[O_CU])
    oh = U(ist[O_H])
    oy = U(ist[O_Y])
    ost = U(ist[O_STATS])
    ochi = U(ist[O_CHI])
    ocun = U(ist[O_CUN])
    ocn = U(ist[O_CN])
    ohn = U(ist[O_HN])
    gain = par[P_GAIN]
    norm = par[P_NORM]
    reg = par[P_REG]
    bias = par[P_BIAS]
    k4 = par[P_S4AVG]
    commit = False

    if lpz:
        # x_smooth += (x - x_smooth) / s4avg (exponential), or x itself for s4avg <= 1;
        # X[t] = x_smooth
        o0 = U(oX + _slot(t) * ni)
        if k4 > 1.0:
            f = 1.0 / k4
            for j in range(n):
                xs = buf[oxs + j]
                xs = _ftz(xs + (x[j] - xs) * f)
                buf[oxs + j] = xs
                buf[o0 + j] = xs
        else:
            for j in range(n):
                buf[oxs + j] = x[j]
                buf[o0 + j] = x[j]
        if learn:  # C_update, C (normalised), normmot, h; learn first, then act
            commit = True
            oA = U(ist[O_A])
            onmn = U(ist[O_NMN])
            # chi = X[t] - X[t-1] (S = 0); DEPNormRule: chi / (|chi| + 0.001), the
            # factor applied where chi is used (times 1 for DEPRule)
            o1 = U(oX + _slot(t - 1) * ni)
            s = 0.0
            for j in range(n):
                c = buf[o0 + j] - buf[o1 + j]
                buf[ochi + j] = c
                s += c * c
            buf[ost + U(S_CHI)] = math.sqrt(s)
            fchi = 1.0 if par[P_RULE] != 0.0 else 1.0 / (buf[ost + U(S_CHI)] + 0.001)
            # v = X[int(t - timedist)] - X[int(t - timedist - 1)]: real timedist,
            # truncated; taken from the ring where it is used
            ft = float(t) - par[P_TIMEDIST]
            oa = U(oX + _slot(int(ft)) * ni)
            ob = U(oX + _slot(int(ft - 1.0)) * ni)
            s = 0.0
            for j in range(n):
                c = buf[oa + j] - buf[ob + j]
                s += c * c
            buf[ost + U(S_V)] = math.sqrt(s)
            # C_update += (mu v^T - C_update) urate with mu = A^T chi, each sum over i
            # in order (as a plain product)
            rate = par[P_RATE]
            rk = U0
            for k in range(m):
                mk = 0.0
                r = oA + k
                for i in range(n):
                    mk += buf[r] * (buf[ochi + i] * fchi)
                    r += m
                for j in range(n):
                    cu = buf[oCU + rk + j]
                    vj = buf[oa + j] - buf[ob + j]
                    buf[ocun + rk + j] = cu + (mk * vj - cu) * rate
                rk += n
            # normalisation of C = C_update with the model A, reg = 10^-regularization
            if norm == 1.0 or norm == 0.0:
                # independent: row k of C A gets norm 0.3 synboost; global: |C A|_F,
                # then C clipped to +-5. |row k of C A|^2 (into the normmot scratch)
                # sums over the columns in order, each entry over j in order (as a
                # plain product does), 4 columns at once
                rk = ocun
                for k in range(m):
                    s = 0.0
                    q = U0
                    while q + U4 <= m:
                        a0 = a1 = a2 = a3 = 0.0
                        r = oA + q
                        for j in range(n):
                            c = buf[rk + j]
                            a0 += c * buf[r]
                            a1 += c * buf[r + U1]
                            a2 += c * buf[r + U2]
                            a3 += c * buf[r + U3]
                            r += m
                        s += a0 * a0
                        s += a1 * a1
                        s += a2 * a2
                        s += a3 * a3
                        q += U4
                    while q < m:
                        a0 = 0.0
                        r = oA + q
                        for j in range(n):
                            a0 += buf[rk + j] * buf[r]
                            r += m
                        s += a0 * a0
                        q += U1
                    buf[onmn + k] = s
                    rk += n
                if norm == 1.0:
                    g = 0.3 * gain
                    for k in range(m):
                        buf[onmn + k] = g / (math.sqrt(buf[onmn + k]) + reg)
                    rk = U0
                    for k in range(m):
                        nm = buf[onmn + k]
                        for j in range(n):
                            buf[ocn + rk + j] = buf[ocun + rk + j] * nm
                        rk += n
                else:
                    s = 0.0
                    for k in range(m):
                        s += buf[onmn + k]
                    f = gain / (math.sqrt(s) + reg)
                    rk = U0
                    for _k in range(m):
                        for j in range(n):
                            buf[ocn + rk + j] = _clip(buf[ocun + rk + j] * f, 5.0)
                        rk += n
            else:  # none
                rk = U0
                for _k in range(m):
                    for j in range(n):
                        buf[ocn + rk + j] = buf[ocun + rk + j] * gain
                    rk += n
            # h -= clip_0.05(eps_h Y[t-1]) + 0.001 h; a negative eps_h holds h at 0
            if bias >= 0.0:
                oyl = U(ist[O_YR] + _slot(t - 1) * mi)
                for k in range(m):
                    hk = buf[oh + k]
                    buf[ohn + k] = hk - (_clip(buf[oyl + k] * bias, 0.05) + hk * 0.001)
            else:
                for k in range(m):
                    buf[ohn + k] = 0.0
    else:
        # smoothing of the first m sensors, the first step takes x itself; the buffer's
        # new entry b[-1] = x_smooth goes in as b[-1] - b[-2] (b[-2]: the old x_smooth)
        size = ist[I_BUFSIZE]
        p = t % size  # slot of b[-1]
        od = U(oX + p * mi)
        if k4 > 1.0 and t > 0:
            for j in range(m):
                xo = buf[oxs + j]
                xs = _ftz(xo + (x[j] - xo) / k4)
                buf[oxs + j] = xs
                buf[od + j] = xs - xo
        else:
            for j in range(m):
                xo = buf[oxs + j]
                buf[oxs + j] = x[j]
                buf[od + j] = x[j] - xo
        if _deprl_learns(ist, par, t, learn):  # C as the window sum, normalised; the bias
            commit = True
            if gdiv < 0.0:  # else the batch's first pass has put C into C_update_new
                _deprl_window(buf, ist, par, t)
            # normalisation with R = C M^T = sign C[:, :m] (M = sign eye(m, n)), each
            # factor f = kappa / (|.| + 10^-regularization)
            if norm == 1.0 and par[P_AXIS] == 0.0:
                # independent, DEP-RL's code: the factor of row k of R scales column k
                rk = U0
                for k in range(m):
                    s2 = 0.0
                    for j in range(m):
                        c = buf[ocun + rk + j]
                        s2 += c * c
                    f = gain / (math.sqrt(s2) + reg)
                    r = U(k)
                    for _i in range(m):
                        buf[ocn + r] = buf[ocun + r] * f
                        r += n
                    rk += n
                rk = U0
                for _i in range(m):  # the sensors beyond the first m: zero columns
                    for j in range(m, n):
                        buf[ocn + rk + j] = buf[ocun + rk + j]
                    rk += n
            elif norm == 1.0:  # independent by rows (an option): row k by its own factor
                rk = U0
                for _i in range(m):
                    s2 = 0.0
                    for j in range(m):
                        c = buf[ocun + rk + j]
                        s2 += c * c
                    f = gain / (math.sqrt(s2) + reg)
                    for j in range(n):
                        buf[ocn + rk + j] = buf[ocun + rk + j] * f
                    rk += n
            elif norm == 0.0:  # global: this member's |R|, or the batch's (gdiv)
                if gdiv < 0.0:
                    s2 = 0.0
                    for r in range(m * n):
                        s2 += buf[ocun + r] * buf[ocun + r]
                    d = math.sqrt(s2) + reg
                else:
                    d = gdiv
                rk = U0
                for _i in range(m):
                    for j in range(n):
                        buf[ocn + rk + j] = buf[ocun + rk + j] * gain / d
                    rk += n
            else:
                rk = U0
                for _i in range(m):
                    for j in range(n):
                        buf[ocn + rk + j] = buf[ocun + rk + j]
                    rk += n
            # Cb -= clip_0.05(bias_rate y_prev) + 0.001 Cb; a negative rate holds Cb at 0
            if bias >= 0.0:
                oyp = U(ist[O_YPREV])
                for k in range(m):
                    hk = buf[oh + k]
                    buf[ohn + k] = hk - (_clip(buf[oyp + k] * bias, 0.05) + hk * 0.001)
            else:
                for k in range(m):
                    buf[ohn + k] = 0.0

    if commit:
        # C_update, C, h (and normmot) <- the new values, subnormals stored as 0, with the
        # norms of C and C_update into the stats, only if all of them are finite. The
        # sums of squares (four partial sums, as the norms) settle that: a non-finite
        # entry makes a sum Inf or NaN; a sum that overflowed is a false alarm, settled
        # entry by entry. A non-finite normmot makes its row of C non-finite; a
        # subnormal squares to 0, so the sums over the flushed values are the same.
        mn = m * n
        a0 = a1 = a2 = a3 = 0.0
        b0 = b1 = b2 = b3 = 0.0
        r = U0
        while r + U4 <= mn:
            a0 += buf[ocun + r] * buf[ocun + r]
            a1 += buf[ocun + r + U1] * buf[ocun + r + U1]
            a2 += buf[ocun + r + U2] * buf[ocun + r + U2]
            a3 += buf[ocun + r + U3] * buf[ocun + r + U3]
            b0 += buf[ocn + r] * buf[ocn + r]
            b1 += buf[ocn + r + U1] * buf[ocn + r + U1]
            b2 += buf[ocn + r + U2] * buf[ocn + r + U2]
            b3 += buf[ocn + r + U3] * buf[ocn + r + U3]
            r += U4
        while r < mn:
            a0 += buf[ocun + r] * buf[ocun + r]
            b0 += buf[ocn + r] * buf[ocn + r]
            r += U1
        sCU = (a0 + a1) + (a2 + a3)
        sC = (b0 + b1) + (b2 + b3)
        ok = math.isfinite(sCU) and math.isfinite(sC)
        if not ok:
            ok = True
            for r in range(mn):
                if not (math.isfinite(buf[ocun + r]) and math.isfinite(buf[ocn + r])):
                    ok = False
        for k in range(m):
            if not math.isfinite(buf[ohn + k]):
                ok = False
        if ok:
            rk = U0
            for _k in range(m):
                for j in range(n):
                    buf[oCU + rk + j] = _ftz(buf[ocun + rk + j])
                    buf[oC + rk + j] = _ftz(buf[ocn + rk + j])
                rk += n
            for k in range(m):
                buf[oh + k] = _ftz(buf[ohn + k])
            if lpz and norm == 1.0:  # normmot is left as it is under the others
                onm = U(ist[O_NORMMOT])
                onmn = U(ist[O_NMN])
                for k in range(m):
                    buf[onm + k] = buf[onmn + k]
            buf[ost + U(S_C)] = math.sqrt(sC)
            buf[ost + U(S_CU)] = math.sqrt(sCU)
            ist[I_LEARNED] += 1
        else:
            ist[I_REJECTED] += 1

    if lpz:
        # y = tanh(C x_smooth + h) with the new C, h, each sum over j in order; Y[t] = y
        oyt = U(ist[O_YR] + _slot(t) * mi)
        rk = oC
        for k in range(m):
            a0 = 0.0
            for j in range(n):
                a0 += buf[rk + j] * buf[oxs + j]
            yk = _ftz(math.tanh(a0 + buf[oh + k]))
            buf[oyt + k] = yk
            buf[oy + k] = yk
            y_out[k] = yk
            rk += n
        eps_a = par[P_EPS_A]
        if learn and eps_a != 0.0:
            # the model, after the action: A += clip_0.05(eps_a xdot (ydot - A^T xdot)^T)
            oA = U(ist[O_A])
            omu = U(ist[O_MU])  # ydot - A^T xdot
            oda = U(ist[O_DA])
            td = par[P_TIMEDIST]
            e = int(par[P_S4DELAY]) - 1  # validated to 1..149
            oa = U(ist[O_YR] + _slot(int(float(t - e) - td)) * mi)
            ob = U(ist[O_YR] + _slot(int(float(t) - td - 1.0 - e)) * mi)
            o0 = U(oX + _slot(t) * ni)
            o1 = U(oX + _slot(t - 1) * ni)
            for i in range(n):  # xdot, in the chi scratch
                buf[ochi + i] = buf[o0 + i] - buf[o1 + i]
            for k in range(m):
                s = 0.0
                r = oA + k
                for i in range(n):
                    s += buf[r] * buf[ochi + i]
                    r += m
                buf[omu + k] = (buf[oa + k] - buf[ob + k]) - s
            ok = True
            r = oda
            for i in range(n):
                xd = buf[ochi + i]
                for k in range(m):
                    d = _clip(xd * buf[omu + k] * eps_a, 0.05)
                    buf[r + k] = d
                    if not math.isfinite(d):
                        ok = False
                r += m
            if ok:
                r = U0
                for _i in range(n):
                    for k in range(m):
                        buf[oA + r + k] = _ftz(buf[oA + r + k] + buf[oda + r + k])
                    r += m
            else:
                ist[I_REJECTED] += 1
    else:
        # q = C x; q (1/(|q| + 10^-regularization)); y = clip(tanh(kappa q + Cb), -1, 1)
        oq = U(ist[O_Q])
        oyp = U(ist[O_YPREV])
        s2 = 0.0
        rk = oC
        for k in range(m):
            a0 = 0.0
            for j in range(m):
                a0 += buf[rk + j] * buf[oxs + j]
            buf[oq + k] = a0
            s2 += a0 * a0
            rk += n
        qn = math.sqrt(s2)
        buf[ost + U(S_Q)] = qn
        f = 1.0 / (qn + reg)
        if not math.isfinite(qn):
            # |q| (or q) overflowed (inputs near 1e300; DEP-RL's code gives NaN): q's
            # direction, to which r is nothing, from C and x_smooth each scaled to at
            # most 1, then scaled again to a largest entry of 1
            cmax = 0.0
            xmax = 0.0
            rk = oC
            for _k in range(m):
                for j in range(m):
                    cmax = max(cmax, abs(buf[rk + j]))
                rk += n
            for j in range(m):
                xmax = max(xmax, abs(buf[oxs + j]))
            qmax = 0.0
            rk = oC
            for k in range(m):
                a0 = 0.0
                if cmax > 0.0 and 0.0 < xmax < math.inf:  # C is finite (committed so)
                    for j in range(m):
                        a0 += (buf[rk + j] / cmax) * (buf[oxs + j] / xmax)
                buf[oq + k] = a0
                qmax = max(qmax, abs(a0))
                rk += n
            s2 = 0.0
            for k in range(m):
                if qmax > 0.0:
                    buf[oq + k] = buf[oq + k] / qmax
                s2 += buf[oq + k] * buf[oq + k]
            f = 1.0 / math.sqrt(s2) if s2 > 0.0 else 0.0
        for k in range(m):
            yk = _ftz(math.tanh(gain * (buf[oq + k] * f) + buf[oh + k]))
            if yk > 1.0:
                yk = 1.0
            elif yk < -1.0:
                yk = -1.0
            buf[oy + k] = yk
            buf[oyp + k] = yk
            y_out[k] = yk

    ist[I_T] = t + 1
    return OK


@nb.njit(inline="always", **JIT)
def step_one(buf, ist, par, x, y_out, learn) -> int:
    """One DEP step of either variant: check x, learn (if asked), act, into y_out.

    Inlined into compiled callers (``fused_step``, ``batch_step``): the arrays are
    borrowed there, so that no reference is counted per call."""
    return _step(_borrow(buf), _borrow(ist), _borrow(par), _borrow(x), _borrow(y_out), learn, -1.0)


@nb.njit(inline="always", **JIT)
def _step_shared(buf, ist, par, x, y_out, learn, gdiv) -> int:
    """step_one with the batch's global divisor gdiv (see :func:`_step`)."""
    return _step(_borrow(buf), _borrow(ist), _borrow(par), _borrow(x), _borrow(y_out), learn, gdiv)


@nb.njit(**JIT)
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


@nb.njit(**JIT)
def _window_pass(buf, ist, par, x, learn) -> int:
    """The first pass of a batch under deprl's global norm over the batch: this member's
    window sum into C_update_new, if it learns at this step (1) and its input is finite;
    else 0 (it does not count in the batch's norm)."""
    b = _borrow(buf)
    i = _borrow(ist)
    for k in range(x.shape[0]):
        if not math.isfinite(x[k]):
            return 0
    t = i[I_T]
    if not _deprl_learns(i, par, t, learn):
        return 0
    _deprl_window(b, i, _borrow(par), t)
    return 1


@nb.njit(**JIT)
def _batch_divisor(buf, ist, par, codes) -> float:
    """|R| + 10^-regularization over the members with codes[r] = 1 (R = +-C: the sum of
    the squares of their C_update_new, member by member, in order)."""
    total = 0.0
    for r in range(buf.shape[0]):
        if codes[r] == 1:
            o = ist[r, O_CUN]
            s2 = 0.0
            for k in range(ist[r, I_M] * ist[r, I_N]):
                s2 += buf[r, o + k] * buf[r, o + k]
            total += s2
    return math.sqrt(total) + par[P_REG]


@nb.njit(inline="always", **JIT)
def _shares_norm(ist, par) -> bool:
    """deprl's "global" normalisation with the norm taken over the whole batch."""
    return (
        ist.shape[0] > 0
        and ist[0, I_VARIANT] == VARIANT_DEPRL
        and par[P_NORM] == 0.0
        and par[P_SCOPE] == 1.0
    )


@nb.njit(**JIT)
def batch_step(buf, ist, par, X, Y, learn, skip, codes):
    """Batched's step of this rule (controllers/fused.py: batch_step): every row of X
    checked first (unless non-finite input is skipped), then step_one for each member,
    in order. Returns (status, first bad row or -1). Under deprl's "global" norm over the
    batch, a first pass forms every member's window sum and the batch's norm, and the
    members then step with it (DEP-RL's code, whose batch of environments shares it).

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
    if _shares_norm(ist, par):
        for r in range(X.shape[0]):
            codes[r] = _window_pass(buf[r], ist[r], par, X[r], learn)
        gdiv = _batch_divisor(buf, ist, par, codes)
        for r in range(X.shape[0]):
            if codes[r] == 1:
                codes[r] = _step_shared(buf[r], ist[r], par, X[r], Y[r], learn, gdiv)
            else:
                codes[r] = step_one(buf[r], ist[r], par, X[r], Y[r], learn)
    else:
        for r in range(X.shape[0]):
            codes[r] = step_one(buf[r], ist[r], par, X[r], Y[r], learn)
    status = 0
    for r in range(X.shape[0]):
        if codes[r] != 0:
            status = codes[r]
    return status, -1


@nb.njit(parallel=True, **JIT)
def batch_step_threads(buf, ist, par, X, Y, learn, skip, codes):
    """:func:`batch_step` with the members spread over numba's threads (the same bits:
    each member's arithmetic does not depend on the thread that runs it, and the batch's
    norm is summed in member order)."""
    if not skip:
        for r in range(X.shape[0]):
            for i in range(X.shape[1]):
                v = X[r, i]
                if v - v != 0.0:  # NaN or +-Inf
                    return NONFINITE_INPUT, r
    if _shares_norm(ist, par):
        for r in nb.prange(X.shape[0]):
            codes[r] = _window_pass(buf[r], ist[r], par, X[r], learn)
        gdiv = _batch_divisor(buf, ist, par, codes)
        for r in nb.prange(X.shape[0]):
            if codes[r] == 1:
                codes[r] = _step_shared(buf[r], ist[r], par, X[r], Y[r], learn, gdiv)
            else:
                codes[r] = step_one(buf[r], ist[r], par, X[r], Y[r], learn)
    else:
        for r in nb.prange(X.shape[0]):
            codes[r] = step_one(buf[r], ist[r], par, X[r], Y[r], learn)
    status = 0
    for r in range(X.shape[0]):
        if codes[r] != 0:
            status = codes[r]
    return status, -1
