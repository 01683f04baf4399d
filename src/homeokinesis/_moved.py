"""Deprecated import paths: a module that moved keeps its old name for one release.

A module left at the old path holds only a docstring and ``alias(__name__, NEW)``: the
old name then *is* the new module (the same object in ``sys.modules``), so that
``from OLD import name``, ``isinstance`` and pickles written before the move (which name
classes by their old module) all keep working, with one DeprecationWarning.
"""

from __future__ import annotations

import importlib
import sys
import warnings

#: the release that removes the old paths
REMOVED_IN = "0.3"


def alias(old: str, new: str) -> None:
    """Make module ``old`` the module ``new`` and warn the code that imported it."""
    module = importlib.import_module(new)
    level, frame = 1, sys._getframe(1)
    # point the warning at the importing line, past the import machinery's frames
    while frame is not None and (
        frame.f_globals.get("__name__") == old or frame.f_code.co_filename.startswith("<frozen")
    ):
        frame, level = frame.f_back, level + 1
    warnings.warn(
        f"{old} has moved to {new}; the old path goes in {REMOVED_IN}",
        DeprecationWarning,
        stacklevel=level + 1,
    )
    sys.modules[old] = module
