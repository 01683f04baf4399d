"""The fused step: sensors, noise, any rule's compiled step and motors in one call.

For a robot whose sensors and motors are linear in two arrays (x = src / divisor,
dst = y * gain), the four Python calls of a control step (read, add noise, step, write)
cost more than the arithmetic at small n. Each of our rules defines that one compiled
function, ``wired_step``, beside its kernel, where numba caches it on disk (the
``wired`` of :class:`homeokinesis.controllers.base.Kernel`); for a rule without one
:func:`fused_step` builds it around the rule's ``step_one`` once per process (a closure:
compiled anew in every process). Both do the same arithmetic in the same order as the
separate calls, so results are identical to the bit (tested).
"""

from __future__ import annotations

import functools
from typing import Any

import numba as nb

from homeokinesis.controllers.base import NONFINITE_INPUT


@functools.cache
def fused_step(step_one: Any) -> Any:
    """The compiled ``wired(src, divisor, noise, x, x_noisy, buf, ist, par, y, dst, gain,
    learn) -> status`` around ``step_one`` (one per rule; built on first use).

    x = src / divisor (the raw sensors, logged), x_noisy = x + noise (what the controller
    sees), one controller step into y, then dst = y * gain. Nothing is written to dst
    on a rejected input.
    """

    # a closure over the dispatcher: numba inlines the call; passing the dispatcher as
    # an argument instead costs ~5 us of type dispatch per call (measured)
    @nb.njit
    def wired(src, divisor, noise, x, x_noisy, buf, ist, par, y, dst, gain, learn):
        n = x.shape[0]
        for i in range(n):
            x[i] = src[i] / divisor
            x_noisy[i] = x[i] + noise[i]
        status = step_one(buf, ist, par, x_noisy, y, learn)
        if status != NONFINITE_INPUT:  # OK, or a skipped input with the motors held
            for k in range(y.shape[0]):
                dst[k] = y[k] * gain
        return status

    return wired


@functools.cache
def batch_step(step_one: Any, parallel: bool = False) -> Any:
    """The compiled ``run(buf, ist, par, X, Y, learn) -> (status, row)`` stepping B
    members of one rule: buf (B, size), ist (B, k), par (size,), X (B, n), Y (B, m).
    Our rules define the same two functions beside their kernels (``batch_step``,
    ``batch_step_threads``), where numba caches them; this closure is for other rules.

    Every row of X is checked before any member changes (unless the members skip
    non-finite input), so a rejected batch changes nothing; ``row`` names the first bad
    row (-1 if none). ``parallel`` spreads the members over numba's threads: the
    members are independent and each row's arithmetic does not depend on the thread
    that runs it, so the results are the same bit for bit; serial is the default,
    since threads collapse when another process holds a core.
    """

    def run(buf, ist, par, X, Y, learn, skip, codes):
        nb_ = X.shape[0]
        if not skip:
            for r in range(nb_):
                for i in range(X.shape[1]):
                    v = X[r, i]
                    if v - v != 0.0:  # NaN or +-Inf
                        return NONFINITE_INPUT, r
        for r in nb.prange(nb_):
            codes[r] = step_one(buf[r], ist[r], par, X[r], Y[r], learn)
        status = 0
        for r in range(nb_):
            if codes[r] != 0:
                status = codes[r]
        return status, -1

    return nb.njit(parallel=parallel)(run)
