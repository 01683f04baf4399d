"""Sweeps: a grid of settings times seeds, each point a run directory, one results table.

- :mod:`.sweep`: the grid, the table and the backends (a local pool, Ray);
- :mod:`.warm`: what a worker imports and compiles before it is forked;
- :mod:`.cli`: ``homeokinesis sweep``.
"""
