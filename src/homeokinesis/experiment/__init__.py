"""Deprecated: the old home of the run, its storage, sweeps and watching.

Each module here is the module it moved to (docs/architecture.md): the run
(:mod:`homeokinesis.run`), the run directory's storage (:mod:`homeokinesis.storage`),
sweeps (:mod:`homeokinesis.sweeps`) and watching (:mod:`homeokinesis.watch`). The old
paths go in 0.3.
"""

from __future__ import annotations

from typing import Any


def execute(sim: Any, until: int, *, progress: bool = True) -> Any:
    """``homeokinesis.experiment.rundir.execute`` as it was: the run, then its metrics,
    plots and report (:func:`homeokinesis.analysis.finish.finish`); the new
    :func:`homeokinesis.run.rundir.execute` is given what to do at the end."""
    from homeokinesis.analysis.finish import finish
    from homeokinesis.run import rundir

    return rundir.execute(sim, until, finish=finish, progress=progress)
