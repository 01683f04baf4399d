"""The run: its settings, the one hot loop, interrupts, progress, its run directory.

- :mod:`.config`: ``RunConfig`` (world, bodies, controllers, events), scenarios by name,
  ``--set``, settings files and their older forms;
- :mod:`.runner`: ``Simulation``, the hot loop, logs and checkpoints;
- :mod:`.rundir`: a run directory's life: create, execute, resume;
- :mod:`.control`: live changes (``homeokinesis set``) reaching a run;
- :mod:`.interrupts`, :mod:`.progress`: signals and the progress bar.
"""
