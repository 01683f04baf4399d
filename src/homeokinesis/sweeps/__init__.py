"""Sweeps: a grid of settings times seeds, each point a run directory, one results table.

- :mod:`.sweep`: the driver (``run_sweep``, ``run_seeds``) and the user reference;
  every public name of the modules below is importable from it;
- :mod:`.grid`: the options, the grid points and their folder names;
- :mod:`.job`: one run in a worker (the workers' own module);
- :mod:`.table`: the results table ``sweep.parquet``;
- :mod:`.backends`: where the runs run (this process, a local pool, Ray);
- :mod:`.warm`: what a worker imports and compiles before it is forked;
- :mod:`.cli`: ``homeokinesis sweep``.
"""
