"""Everything a sweep's run needs, imported and loaded before the workers are forked.

A local sweep's workers are forked from a process that has called :func:`warm_up`: this
process itself where that is safe, else a fork server (which imports this module with
:data:`ENV` set to the rules and whether to plot). Each worker then starts ready: no
worker re-imports the package, MuJoCo, pyarrow (or matplotlib, when it plots) or reloads
the compiled kernels, which takes about 2 s a worker on this 2-core machine (measured),
more than a short run can pay back.
"""

from __future__ import annotations

import os
from collections.abc import Iterable

# "RULE,RULE;plots" (or ";") in the fork server's environment: what to warm up
ENV = "HOMEOKINESIS_WARM_UP"


def warm_up(rules: Iterable[str], *, plots: bool) -> None:
    """Import what a run imports and load every ``rules``' compiled steps (from numba's
    on-disk cache, or compiled once here); matplotlib too when the runs draw plots."""
    import numpy as np

    import homeokinesis.analysis.metrics
    import homeokinesis.analysis.report
    import homeokinesis.run.rundir
    import homeokinesis.sweeps.job  # the workers' own module
    from homeokinesis.controllers import make_controller

    if plots:
        import homeokinesis.analysis.plots  # noqa: F401
    for rule in sorted(set(rules)):
        ctrl = make_controller(rule, 2, 2, seed=0)
        k = ctrl.kernel()
        x, y = np.zeros(2), np.zeros(2)
        ctrl.step(x)
        if k is not None and k.wired is not None:
            k.wired(x, 1.0, x, x.copy(), x.copy(), k.buf, k.ist, k.par, y, y.copy(), 1.0, True)


def env_value(rules: Iterable[str], *, plots: bool) -> str:
    """The :data:`ENV` value that makes an import of this module warm up as given."""
    return ",".join(sorted(set(rules))) + (";plots" if plots else ";")


if ENV in os.environ:  # imported by a fork server: warm up once, before it forks
    _rules, _, _plots = os.environ[ENV].partition(";")
    warm_up([r for r in _rules.split(",") if r], plots=_plots == "plots")
