"""Deprecated import paths: a module that moved keeps its old name for one release.

A module left at the old path holds only a docstring and ``alias(__name__, NEW)``: the
old name then *is* the new module (the same object in ``sys.modules``), so that
``from OLD import name``, ``isinstance`` and pickles written before the move (which name
classes by their old module) all keep working, with one DeprecationWarning.

Where the old module also held names that now live elsewhere (a function that moved up
a layer, say), ``alias(__name__, NEW, extras={name: "module:attr"})`` makes the old name
a module that looks up those names where they are now and every other name in NEW.
"""

from __future__ import annotations

import importlib
import sys
import types
import warnings
from collections.abc import Mapping
from typing import Any

#: the release that removes the old paths
REMOVED_IN = "0.3"


class _Forward(types.ModuleType):
    """An old module whose names are NEW's, and a few that moved elsewhere."""

    def __init__(self, old: str, new: types.ModuleType, extras: Mapping[str, str]) -> None:
        super().__init__(old, new.__doc__)
        self._new, self._extras = new, dict(extras)

    def __getattr__(self, name: str) -> Any:
        ref = self._extras.get(name)
        if ref is not None:
            module, _, attr = ref.partition(":")
            return getattr(importlib.import_module(module), attr)
        return getattr(self._new, name)

    def __dir__(self) -> list[str]:
        return sorted({*dir(self._new), *self._extras})


def _caller_level(old: str) -> int:
    """The stacklevel of the line that imported the old module: past this module, the
    old module itself and the import machinery (``importlib.import_module`` too; the
    bootstrap's frames are skipped by ``warnings`` itself, so they are not counted)."""
    level, frame = 1, sys._getframe(1)
    while frame is not None:
        name = frame.f_code.co_filename
        if "importlib" in name and "_bootstrap" in name:
            frame = frame.f_back
            continue
        if frame.f_globals.get("__name__") in (__name__, old) or "importlib" in name:
            frame, level = frame.f_back, level + 1
            continue
        break
    return level


def alias(old: str, new: str, *, extras: Mapping[str, str] | None = None) -> None:
    """Make module ``old`` the module ``new`` (with ``extras`` looked up where they are
    now) and warn the code that imported it."""
    module = importlib.import_module(new)
    warnings.warn(
        f"{old} has moved to {new}; the old path goes in {REMOVED_IN}",
        DeprecationWarning,
        stacklevel=_caller_level(old),
    )
    sys.modules[old] = _Forward(old, module, extras) if extras else module
