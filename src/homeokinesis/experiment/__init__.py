"""Deprecated: the old home of the run, its storage, sweeps and watching.

Each module here is the module it moved to (docs/architecture.md): the run
(:mod:`homeokinesis.run`), the run directory's storage (:mod:`homeokinesis.storage`),
sweeps (:mod:`homeokinesis.sweeps`) and watching (:mod:`homeokinesis.watch`). The old
paths go in 0.3.
"""
