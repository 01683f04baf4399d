"""The compiled Sox step (numba): ``step_one(buf, ist, par, x, y_out, learn) -> status``.

The arithmetic is that of :mod:`homeokinesis.controllers.sox.rule` (the equations are
written out there), done in place on flat arrays with no allocation per step:

* ``buf`` (float64) holds every block of :func:`layout`: the parameters C, h, A, S, b,
  the running mean v_avg, the smoothed sensors, the two ring buffers X, Y, the last
  output, the latest Jacobian L, the stats and the scratch of a learning step.
* ``ist`` (int64) holds the dimensions, the counters, the offsets of the blocks (written
  once by :func:`write_offsets` from the layout made by ``base.make_layout``; the kernel
  reads them from there and never recomputes them) and the row order of the latest LU
  factorisation.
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

Speed (at n = 5 a step is ~0.8 us, so per-call costs of ~10 ns count): step_one turns its
arrays into raw pointers and the rest works on those (see :func:`_ptr`), so no call
counts references; a matrix product sums each entry in a register where the matrices
are small (see :data:`SMALL`). Every sum adds the same terms in the same order as the
plain loops would, so the results do not depend on these choices.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from llvmlite import ir as llvm_ir
from numba.core import types
from numba.extending import intrinsic

from homeokinesis.controllers.base import NONFINITE_INPUT, OK, SKIPPED_INPUT, make_layout

BUFFER = 10
"""Length of the ring buffers X, Y; learning starts at the (BUFFER + 1)-th call."""

PINV_FALLBACK = 1e-8
"""Added to the Gram diagonal when the pseudo-inverse's inverse is not finite."""

# ---- ist: counters, then the offsets of the blocks in buf, then the LU row order ---------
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
I_PIV = I_OFF + len(BLOCKS)  # max(n, m): the row order of the latest LU factorisation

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


# ---- pointers into buf ---------------------------------------------------------------------
# step_one turns its arrays into raw pointers at once and everything below works on those.
# A numba function taking an array (even a view without reference count) increments and
# decrements its reference count at every call, where the pass that removes such pairs
# gives up on the larger functions: an atomic operation or a call each, which at n = 5
# costs more than the arithmetic. Pointers have no reference count, and indexing them has
# no negative-index check. buf and ist are the controller's own C-contiguous arrays and
# the offsets are checked when a state is loaded (Sox._fixed_ist_slots), so every access
# lies inside them.
@intrinsic
def _ptr(typingctx, base, off):
    """The address of base[off], base a C-contiguous array or a pointer (no checks)."""
    if not isinstance(off, types.Integer):
        return None
    if isinstance(base, types.Array) and base.layout == "C":
        sig = types.CPointer(base.dtype)(base, off)

        def codegen(context, builder, signature, args):
            ary = context.make_array(signature.args[0])(context, builder, args[0])
            return builder.gep(ary.data, [args[1]])

        return sig, codegen
    if isinstance(base, types.CPointer):
        sig = base(base, off)

        def codegen(context, builder, signature, args):
            return builder.gep(args[0], [args[1]])

        return sig, codegen
    return None


def _raw_typer(writable):
    def typer(typingctx, arr):
        if not (
            isinstance(arr, types.Array)
            and arr.ndim == 1
            and arr.dtype == types.float64
            and (arr.mutable or not writable)
        ):
            return None
        sig = types.CPointer(types.uint8)(arr)

        def codegen(context, builder, signature, args):
            ary = context.make_array(signature.args[0])(context, builder, args[0])
            return builder.bitcast(ary.data, llvm_ir.IntType(8).as_pointer())

        return sig, codegen

    return typer


_raw = intrinsic(_raw_typer(False))
_raw.__doc__ = """The data address, as bytes, of a float64 vector of any strides and alignment:
the caller's x is read through :func:`_load` with its byte stride."""
_raw_out = intrinsic(_raw_typer(True))
_raw_out.__doc__ = """:func:`_raw` of a writable vector (y_out, written through :func:`_store`)."""


@intrinsic
def _load(typingctx, p, off):
    """The float64 at byte offset off of p (unaligned)."""
    if not (isinstance(p, types.CPointer) and isinstance(off, types.Integer)):
        return None
    sig = types.float64(p, off)

    def codegen(context, builder, signature, args):
        q = builder.gep(args[0], [args[1]])
        q = builder.bitcast(q, llvm_ir.DoubleType().as_pointer())
        return builder.load(q, align=1)

    return sig, codegen


@intrinsic
def _store(typingctx, p, off, v):
    """Store the float64 v at byte offset off of p (unaligned)."""
    if not (isinstance(p, types.CPointer) and isinstance(off, types.Integer)):
        return None
    sig = types.void(p, off, types.float64)

    def codegen(context, builder, signature, args):
        q = builder.gep(args[0], [args[1]])
        q = builder.bitcast(q, llvm_ir.DoubleType().as_pointer())
        builder.store(args[2], q, align=1)
        return context.get_dummy_value()

    return sig, codegen


# ---- small dense linear algebra on row-major blocks ----------------------------------------
# Matrices are pointers to row-major blocks with their dimensions. Up to SMALL columns,
# every entry of a product is summed in a register (a dot product); wider, products go by
# row updates, which LLVM vectorises. At small sizes a vectorised row update costs more
# than it saves: its vector loads meet the scalar stores just made (a failed store-to-load
# forwarding each). Both forms sum the same terms in the same order (ascending, from
# 0.0), so they give the same numbers to the bit.
SMALL = 8


@nb.njit(cache=True, inline="always", error_model="numpy")
def _clip(v: float, c: float) -> float:
    if v > c:
        return c
    if v < -c:
        return -c
    return v


@nb.njit(cache=True, error_model="numpy")
def _finite(p, size) -> bool:
    ok = True
    for i in range(size):
        if not math.isfinite(p[i]):
            ok = False
    return ok


@nb.njit(cache=True, error_model="numpy")
def _lu(G, k, perm) -> bool:
    """P G = L U in place of the k x k matrix G by partial pivoting, the row order in
    perm; False if a pivot is zero or an entry is not finite, i.e. when an explicit
    inverse would have NaN/Inf entries."""
    for i in range(k):
        perm[i] = i
    for c in range(k):
        p = c
        best = abs(G[c * k + c])
        for r in range(c + 1, k):
            a = abs(G[r * k + c])
            if a > best:
                best = a
                p = r
        if p != c:
            for j in range(k):
                tmp = G[c * k + j]
                G[c * k + j] = G[p * k + j]
                G[p * k + j] = tmp
            t = perm[c]
            perm[c] = perm[p]
            perm[p] = t
        pv = G[c * k + c]
        if pv == 0.0 or not math.isfinite(pv):
            return False
        for r in range(c + 1, k):
            f = G[r * k + c] / pv
            G[r * k + c] = f
            if f != 0.0:
                for j in range(c + 1, k):
                    G[r * k + j] -= f * G[c * k + j]
    return _finite(G, k * k)


@nb.njit(cache=True, error_model="numpy")
def _lu_solve(G, k, perm, rhs, out) -> None:
    """out = G^-1 rhs with G factored by :func:`_lu` (out is not rhs)."""
    for i in range(k):  # L c = P rhs
        s = rhs[perm[i]]
        for j in range(i):
            s -= G[i * k + j] * out[j]
        out[i] = s
    for i in range(k - 1, -1, -1):  # U out = c
        s = out[i]
        for j in range(i + 1, k):
            s -= G[i * k + j] * out[j]
        out[i] = s / G[i * k + i]


@nb.njit(cache=True, error_model="numpy")
def _lu_solve_t(G, k, perm, rhs, out) -> None:
    """out = G^-T rhs with G factored by :func:`_lu` (G^T = U^T L^T P); rhs is
    overwritten (out is not rhs)."""
    for j in range(k):  # U^T a = rhs
        s = rhs[j]
        for i in range(j):
            s -= G[i * k + j] * rhs[i]
        rhs[j] = s / G[j * k + j]
    for j in range(k - 2, -1, -1):  # L^T c = a (unit diagonal)
        s = rhs[j]
        for i in range(k - 1, j, -1):
            s -= G[i * k + j] * rhs[i]
        rhs[j] = s
    for j in range(k):  # out = P^T c
        out[perm[j]] = rhs[j]


@nb.njit(cache=True, error_model="numpy")
def _gram_rows(M, rows, cols, G, diag, T) -> None:
    """G = M M^T + diag I (M rows x cols, G rows x rows); T (cols x rows) is scratch
    for M^T when cols > SMALL."""
    if cols <= SMALL:
        for i in range(rows):
            for j in range(i + 1):
                s = 0.0
                for r in range(cols):
                    s += M[i * cols + r] * M[j * cols + r]
                G[i * rows + j] = s
    else:
        for i in range(rows):
            for j in range(cols):
                T[j * rows + i] = M[i * cols + j]
        for i in range(rows):
            for j in range(i + 1):
                G[i * rows + j] = 0.0
        for r in range(cols):
            for i in range(rows):
                a = T[r * rows + i]
                for j in range(i + 1):
                    G[i * rows + j] += a * T[r * rows + j]
    for i in range(rows):
        G[i * rows + i] += diag
        for j in range(i):
            G[j * rows + i] = G[i * rows + j]


@nb.njit(cache=True, error_model="numpy")
def _gram_cols(M, rows, cols, G, diag) -> None:
    """G = M^T M + diag I (M rows x cols, G cols x cols)."""
    if cols <= SMALL:
        for i in range(cols):
            for j in range(i + 1):
                s = 0.0
                for r in range(rows):
                    s += M[r * cols + i] * M[r * cols + j]
                G[i * cols + j] = s
    else:
        for i in range(cols):
            for j in range(i + 1):
                G[i * cols + j] = 0.0
        for r in range(rows):
            for i in range(cols):
                a = M[r * cols + i]
                for j in range(i + 1):
                    G[i * cols + j] += a * M[r * cols + j]
    for i in range(cols):
        G[i * cols + i] += diag
        for j in range(i):
            G[j * cols + i] = G[i * cols + j]


@nb.njit(cache=True, error_model="numpy")
def _pinv_factor(M, rows, cols, G, perm, T) -> bool:
    """Factor G, the Gram matrix of the README's pinv of M (rows x cols): M M^T (order
    rows) if rows <= cols, else M^T M (order cols), adding 1e-8 to its diagonal (once)
    when it has no finite inverse. False if it still has none. T is scratch."""
    if rows <= cols:
        _gram_rows(M, rows, cols, G, 0.0, T)
        if _lu(G, rows, perm):
            return True
        _gram_rows(M, rows, cols, G, PINV_FALLBACK, T)
        return _lu(G, rows, perm)
    _gram_cols(M, rows, cols, G, 0.0)
    if _lu(G, cols, perm):
        return True
    _gram_cols(M, rows, cols, G, PINV_FALLBACK)
    return _lu(G, cols, perm)


@nb.njit(cache=True, error_model="numpy")
def _mv(M, rows, cols, v, out) -> None:
    """out = M v (M rows x cols)."""
    for i in range(rows):
        s = 0.0
        for j in range(cols):
            s += M[i * cols + j] * v[j]
        out[i] = s


@nb.njit(cache=True, error_model="numpy")
def _mtv(M, rows, cols, v, out) -> None:
    """out = M^T v (M rows x cols)."""
    if cols <= SMALL:
        for j in range(cols):
            s = 0.0
            for i in range(rows):
                s += M[i * cols + j] * v[i]
            out[j] = s
    else:
        for j in range(cols):
            out[j] = 0.0
        for i in range(rows):
            a = v[i]
            for j in range(cols):
                out[j] += M[i * cols + j] * a


@nb.njit(cache=True, error_model="numpy")
def _mm(P, p, q, Q, r, out) -> None:
    """out (p x r) = P (p x q) Q (q x r)."""
    if r <= SMALL:
        for i in range(p):
            for j in range(r):
                s = 0.0
                for k in range(q):
                    s += P[i * q + k] * Q[k * r + j]
                out[i * r + j] = s
    else:
        for i in range(p):
            for j in range(r):
                out[i * r + j] = 0.0
            for k in range(q):
                a = P[i * q + k]
                for j in range(r):
                    out[i * r + j] += a * Q[k * r + j]


@nb.njit(cache=True, error_model="numpy")
def _mtm(P, q, p, Q, r, out) -> None:
    """out (p x r) = P^T Q for P (q x p), Q (q x r)."""
    if r <= SMALL:
        for i in range(p):
            for j in range(r):
                s = 0.0
                for k in range(q):
                    s += P[k * p + i] * Q[k * r + j]
                out[i * r + j] = s
    else:
        for i in range(p * r):
            out[i] = 0.0
        for k in range(q):
            for i in range(p):
                a = P[k * p + i]
                for j in range(r):
                    out[i * r + j] += a * Q[k * r + j]


@nb.njit(cache=True, error_model="numpy")
def _mmt(P, p, q, Q, r, out) -> None:
    """out (p x r) = P Q^T for P (p x q), Q (r x q), by dot products."""
    for i in range(p):
        for j in range(r):
            s = 0.0
            for k in range(q):
                s += P[i * q + k] * Q[j * q + k]
            out[i * r + j] = s


# ---- the rule ------------------------------------------------------------------------------
@nb.njit(cache=True, error_model="numpy")
def _reject(st, it) -> None:
    """A learning step without finite terms: it changes nothing but the stats and count."""
    st[S_E] = math.nan
    st[S_V] = math.nan
    st[S_ETA] = math.nan
    it[I_REJECTED] += 1


@nb.njit(cache=True, error_model="numpy")
def _act(bp, it, pp) -> None:
    """x_smooth (already updated) to X; y = g(C (x_smooth + creativity v_avg) + h) to Y
    and the y block; t += 1."""
    n = it[I_N]
    m = it[I_M]
    t = it[I_T]
    slot = t % BUFFER
    C = _ptr(bp, it[I_OC])
    h = _ptr(bp, it[I_OH])
    xs = _ptr(bp, it[I_OXS])
    va = _ptr(bp, it[I_OVAVG])
    xt = _ptr(bp, it[I_OX] + slot * n)
    yt = _ptr(bp, it[I_OY] + slot * m)
    y = _ptr(bp, it[I_OYOUT])
    for j in range(n):
        xt[j] = xs[j]
    cr = pp[P_CREATIVITY]
    for i in range(m):
        s = 0.0
        for j in range(n):
            s += C[i * n + j] * (xs[j] + cr * va[j])
        yi = math.tanh(s + h[i])
        yt[i] = yi
        y[i] = yi
    it[I_T] = t + 1


@nb.njit(cache=True, error_model="numpy")
def _learn(bp, it, pp) -> None:
    """One learning step at tau = t - 1 from X[tau - d], Y[tau - d] and X[tau]."""
    n = it[I_N]
    m = it[I_M]
    C = _ptr(bp, it[I_OC])  # (m, n)
    h = _ptr(bp, it[I_OH])
    A = _ptr(bp, it[I_OA])  # (n, m)
    S = _ptr(bp, it[I_OS])  # (n, n)
    b = _ptr(bp, it[I_OB])
    va = _ptr(bp, it[I_OVAVG])
    L = _ptr(bp, it[I_OL])  # (n, n)
    st = _ptr(bp, it[I_OSTATS])
    xi = _ptr(bp, it[I_OXI])
    yr = _ptr(bp, it[I_OYR])
    gp = _ptr(bp, it[I_OGP])
    eta = _ptr(bp, it[I_OETA])
    yh = _ptr(bp, it[I_OYHAT])
    v = _ptr(bp, it[I_OV])
    chi = _ptr(bp, it[I_OCHI])
    mu = _ptr(bp, it[I_OMU])
    eps = _ptr(bp, it[I_OEPS])
    r_ = _ptr(bp, it[I_OR])
    w = _ptr(bp, it[I_OW])
    q_ = _ptr(bp, it[I_OQ])
    p_ = _ptr(bp, it[I_OP])
    G = _ptr(bp, it[I_OG])
    T = _ptr(bp, it[I_OT])
    perm = _ptr(it, I_PIV)

    tau = it[I_T] - 1
    sd = (tau - int(pp[P_S4DELAY])) % BUFFER
    x = _ptr(bp, it[I_OX] + sd * n)  # X[tau - d]
    yc = _ptr(bp, it[I_OY] + sd * m)  # Y[tau - d]
    x1 = _ptr(bp, it[I_OX] + (tau % BUFFER) * n)  # X[tau]

    # xi = x' - (A y_c + b + S x)
    xi2 = 0.0
    for i in range(n):
        s = 0.0
        for k in range(m):
            s += A[i * m + k] * yc[k]
        s += b[i]
        s2 = 0.0
        for j in range(n):
            s2 += S[i * n + j] * x[j]
        e = x1[i] - (s + s2)
        xi[i] = e
        xi2 += e * e
    st[S_XI] = math.sqrt(xi2)
    # z = C x + h, y_r = g(z), g'(z) = 1 - y_r^2
    for k in range(m):
        s = 0.0
        for j in range(n):
            s += C[k * n + j] * x[j]
        yk = math.tanh(s + h[k])
        yr[k] = yk
        gp[k] = 1.0 - yk * yk
    # L = A diag(g') C + S
    if n <= SMALL:  # four entries of a row at a time, each summed in a register
        for i in range(n):
            Ai = _ptr(A, i * m)
            Li = _ptr(L, i * n)
            Si = _ptr(S, i * n)
            j = 0
            while j + 4 <= n:
                s0 = 0.0
                s1 = 0.0
                s2 = 0.0
                s3 = 0.0
                for k in range(m):
                    a = Ai[k] * gp[k]
                    Ck = _ptr(C, k * n + j)
                    s0 += a * Ck[0]
                    s1 += a * Ck[1]
                    s2 += a * Ck[2]
                    s3 += a * Ck[3]
                Li[j] = s0 + Si[j]
                Li[j + 1] = s1 + Si[j + 1]
                Li[j + 2] = s2 + Si[j + 2]
                Li[j + 3] = s3 + Si[j + 3]
                j += 4
            while j < n:
                s = 0.0
                for k in range(m):
                    s += (Ai[k] * gp[k]) * C[k * n + j]
                Li[j] = s + Si[j]
                j += 1
    else:
        for i in range(n):
            for j in range(n):
                L[i * n + j] = 0.0
            for k in range(m):
                a = A[i * m + k] * gp[k]
                for j in range(n):
                    L[i * n + j] += a * C[k * n + j]
            for j in range(n):
                L[i * n + j] += S[i * n + j]
    # eta = pinv(A) xi; y_hat = y_r + causeaware eta
    if not _pinv_factor(A, n, m, G, perm, T):
        _reject(st, it)
        return
    if n <= m:  # pinv(A) = A^T (A A^T)^-1
        _lu_solve(G, n, perm, xi, w)
        _mtv(A, n, m, w, eta)
    else:  # pinv(A) = (A^T A)^-1 A^T
        _mtv(A, n, m, xi, r_)
        _lu_solve(G, m, perm, r_, eta)
    ca = pp[P_CAUSEAWARE]
    for k in range(m):
        yh[k] = yr[k] + ca * eta[k]
    # v = L+ xi, chi = L+^T v
    pseudo = int(pp[P_PSEUDO])
    if pseudo == 0:  # L+ = pinv(L) = L^T (L L^T)^-1
        if not _pinv_factor(L, n, n, G, perm, T):
            _reject(st, it)
            return
        _lu_solve(G, n, perm, xi, w)
        _mtv(L, n, n, w, v)
        _mv(L, n, n, v, q_)
        _lu_solve_t(G, n, perm, q_, chi)
    else:
        # M (m x m, at G): 1 A^T L C^T, 2 A^T L A, 3 C L A; T = A^T L or C L (m x n)
        if pseudo == 3:
            _mm(C, m, n, L, n, T)
        else:
            _mtm(A, n, m, L, n, T)
        if pseudo == 1:
            _mmt(T, m, n, C, m, G)
        else:
            _mm(T, m, n, A, m, G)
        if not _lu(G, m, perm):  # a plain inverse: nothing regularises it
            _reject(st, it)
            return
        if pseudo == 3:  # u = M^-1 r, r = A^T xi (1, 2) or C xi (3)
            _mv(C, m, n, xi, r_)
        else:
            _mtv(A, n, m, xi, r_)
        _lu_solve(G, m, perm, r_, w)
        if pseudo == 1:  # v = C^T u; chi = A M^-T C v
            _mtv(C, m, n, w, v)
            _mv(C, m, n, v, q_)
        else:  # v = A u; chi = (A or C^T) M^-T A^T v
            _mv(A, n, m, w, v)
            _mtv(A, n, m, v, q_)
        _lu_solve_t(G, m, perm, q_, p_)
        if pseudo == 3:
            _mtv(C, m, n, p_, chi)
        else:
            _mv(A, n, m, p_, chi)
    # E = v.v, mu = diag(g') A^T chi, eps = 2 sense mu o (C v); the finiteness of chi,
    # mu and eps is checked in the loops that read or make them
    finite = math.isfinite(xi2)
    E = 0.0
    for i in range(n):
        E += v[i] * v[i]
        if not math.isfinite(chi[i]):
            finite = False
    _mtv(A, n, m, chi, mu)
    sense2 = 2.0 * pp[P_SENSE]
    eta2 = 0.0
    for k in range(m):
        eta2 += eta[k] * eta[k]
        mk = mu[k] * gp[k]
        mu[k] = mk
        s = 0.0
        for j in range(n):
            s += C[k * n + j] * v[j]
        ek = sense2 * mk * s
        eps[k] = ek
        if not (math.isfinite(mk) and math.isfinite(ek)):
            finite = False
    st[S_E] = E
    st[S_V] = math.sqrt(E)
    st[S_ETA] = math.sqrt(eta2)
    # a step whose terms are not finite changes nothing (LpzRobots would write NaN)
    if not (finite and math.isfinite(E) and math.isfinite(eta2)):
        _reject(st, it)
        return

    for i in range(n):
        va[i] += 0.1 * (v[i] - va[i])
    s_log = 0.1 / (E + 0.001) if pp[P_LOG] != 0.0 else 1.0
    damping = pp[P_DAMPING]
    eps_a = pp[P_EPS_A]
    if eps_a > 0.0:
        cm = pp[P_CLIP_MODEL]
        # A += clip(eps_a xi y_hat^T), then A += clip(damping (I - A)^3) on the new A
        for i in range(n):
            exi = eps_a * xi[i]
            for k in range(m):
                A[i * m + k] += _clip(exi * yh[k], cm)
        if damping != 0.0:
            for i in range(n):
                for k in range(m):
                    dd = (1.0 if i == k else 0.0) - A[i * m + k]
                    A[i * m + k] += _clip(damping * dd * dd * dd, cm)
        if pp[P_EXTENDED] != 0.0:
            fs = eps_a * pp[P_FACTOR_S]
            dS = 10.0 * damping
            for i in range(n):
                fxi = fs * xi[i]
                for j in range(n):
                    S[i * n + j] += _clip(fxi * x[j] - dS * S[i * n + j], cm)
        fb = eps_a * pp[P_FACTOR_B]
        for i in range(n):
            b[i] += _clip(fb * xi[i] - damping * b[i], cm)
    eps_c = pp[P_EPS_C]
    if eps_c > 0.0:
        cc = pp[P_CLIP_CONTROLLER]
        se = s_log * eps_c
        harmony = pp[P_HARMONY]
        for k in range(m):
            mk = mu[k]
            ey = eps[k] * yr[k]
            for j in range(n):
                C[k * n + j] += _clip(se * (mk * (v[j] + harmony * x[j]) - ey * x[j]), cc)
        if damping != 0.0:  # C += clip(damping (C_nat - C)^3), C_nat = 1.2 I, the new C
            for k in range(m):
                for j in range(n):
                    dd = (1.2 if k == j else 0.0) - C[k * n + j]
                    C[k * n + j] += _clip(damping * dd * dd * dd, cc)
        sh = se * pp[P_FACTOR_H]
        for k in range(m):
            h[k] += _clip(sh * (harmony * mu[k] - eps[k] * yr[k]), cc)
    it[I_LEARNED] += 1


@nb.njit(cache=True, error_model="numpy")
def _take_x(xp, sx, nx, bp, it, pp) -> bool:
    """False if x (nx values at xp, sx bytes apart) has a NaN/Inf; else
    x_smooth += (x - x_smooth) / s4avg, or x_smooth = x."""
    for j in range(nx):
        if not math.isfinite(_load(xp, j * sx)):
            return False
    n = it[I_N]
    xs = _ptr(bp, it[I_OXS])
    k = pp[P_S4AVG]
    if k > 1.0:
        for j in range(n):
            xs[j] += (_load(xp, j * sx) - xs[j]) / k
    else:
        for j in range(n):
            xs[j] = _load(xp, j * sx)
    return True


@nb.njit(cache=True, error_model="numpy")
def _give_y(yp, sy, bp, it) -> None:
    """y_out (at yp, sy bytes apart) = the y block, the latest output."""
    y = _ptr(bp, it[I_OYOUT])
    for i in range(it[I_M]):
        _store(yp, i * sy, y[i])


@nb.njit(cache=True, inline="always", error_model="numpy")
def step_one(buf, ist, par, x, y_out, learn) -> int:
    """One Sox step: check x, act (y from the parameters before this step), then learn.

    Inlined where another compiled function calls it (the batch and fused steps), so
    that the views of their arrays that they pass need no reference counting either.
    """
    # pointers from here on (see _ptr); x and y_out are the caller's vectors, of any
    # strides, read and written through their byte strides
    bp = _ptr(buf, 0)
    it = _ptr(ist, 0)
    pp = _ptr(par, 0)
    xp = _raw(x)
    sx = x.strides[0]
    yp = _raw_out(y_out)
    sy = y_out.strides[0]
    if not _take_x(xp, sx, x.shape[0], bp, it, pp):
        if pp[P_SKIP_NONFINITE] != 0.0:
            it[I_SKIPPED] += 1
            _give_y(yp, sy, bp, it)
            return SKIPPED_INPUT
        return NONFINITE_INPUT
    _act(bp, it, pp)
    _give_y(yp, sy, bp, it)
    if learn and it[I_T] > BUFFER:
        _learn(bp, it, pp)
    return OK


@nb.njit(cache=True, error_model="numpy")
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


@nb.njit(cache=True, error_model="numpy")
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


@nb.njit(parallel=True, cache=True, error_model="numpy")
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
