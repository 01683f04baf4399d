"""Imported once by a local sweep's fork server, before it forks the workers.

Everything a run needs is imported and every rule's compiled steps are loaded (from
numba's on-disk cache, or compiled once here), so each worker is forked ready: no
worker re-imports the package, matplotlib or MuJoCo, or reloads the kernels (about
2.5 s a worker on this 2-core machine, measured, which a short run cannot pay back).
"""

from __future__ import annotations

import numpy as np

import homeokinesis.analysis.metrics
import homeokinesis.analysis.plots
import homeokinesis.analysis.report
import homeokinesis.experiment.rundir
import homeokinesis.experiment.sweep  # noqa: F401 (the workers' own module)
from homeokinesis.controllers import RULES, make_controller


def _load_kernels() -> None:
    for rule in RULES:
        ctrl = make_controller(rule, 2, 2, seed=0)
        k = ctrl.kernel()
        x, y = np.zeros(2), np.zeros(2)
        ctrl.step(x)
        if k is not None and k.wired is not None:
            k.wired(x, 1.0, x, x.copy(), x.copy(), k.buf, k.ist, k.par, y, y.copy(), 1.0, True)


_load_kernels()
